"""
DAQP (a dense dual active-set solver) as a :class:`~microflu_mpc.qp.QPBackend`.

The MPC's QP is small and dense (a few tens of variables), which is where an
active-set method shines: DAQP solves it exactly on the working set it
identifies, and each step starts from the working set of the last solve (a
*hot start*: between two control steps the active set rarely changes, so a
solve is a few iterations).  There are no tolerances to tighten and no
polishing: a solution is always "polished" and never needs the second pass of
:mod:`microflu_mpc.qp_osqp`.

The interface's rows ``l <= A z <= u`` are split at set-up: a row of ``A``
with a single entry 1 (a bound on one variable, such as the MPC's move bounds
and slack signs) becomes a DAQP *simple bound* on that variable, the first
such row of each variable; the other rows are DAQP's dense general
constraints.  Infinite bounds become DAQP's ``1e30``.  ``P`` must be positive
definite (the MPC's is: moves weighted by ``alpha``, slack by the quadratic
penalty); for a singular ``P`` DAQP regularises on its own (proximal point).

Status codes (DAQP's ``exitflag``) map to the one vocabulary
(:class:`~microflu_mpc.qp.QPStatus`): 1 (optimal) and 2 (soft optimal) are
solved; -1 primal infeasible; -3 unbounded (dual infeasible); -4 iteration
limit; -5 non-convex; -7 time limit; anything else unsolved.

Examples
--------
>>> from scipy import sparse
>>> from microflu_mpc.qp import QPSettings, QPStatus
>>> qp = DAQPBackend()
>>> qp.setup(sparse.csc_matrix([[2.0]]), np.array([-2.0]), sparse.csc_matrix([[1.0]]),
...          np.array([-np.inf]), np.array([0.5]),
...          QPSettings(1e-6, 1e-6, 1e-9, max_iter=4000, polish=True, time_limit_s=0.0))
>>> res = qp.solve()
>>> res.status is QPStatus.SOLVED, round(float(res.x[0]), 6)
(True, 0.5)

"""

from __future__ import annotations

import time

import daqp
import numpy as np
from scipy import sparse

from .qp import QPBackend, QPResult, QPSettings, QPStatus

#: DAQP's infinity (DAQP_INF)
DAQP_INF = 1.0e30
#: DAQP exitflag -> the one vocabulary
STATUS = {
    1: QPStatus.SOLVED,
    2: QPStatus.SOLVED,
    -1: QPStatus.PRIMAL_INFEASIBLE,
    -3: QPStatus.DUAL_INFEASIBLE,
    -4: QPStatus.MAX_ITER,
    -5: QPStatus.NON_CONVEX,
    -7: QPStatus.TIME_LIMIT,
}


def _bounded(v: np.ndarray) -> np.ndarray:
    return np.clip(np.asarray(v, dtype=float), -DAQP_INF, DAQP_INF)


def simple_bound_rows(a) -> np.ndarray:
    """
    For each column of ``a``, the first row that is a plain bound on it (one
    entry, equal to 1), or -1.
    """
    a = sparse.csr_matrix(a)
    counts = np.diff(a.indptr)
    rows = np.full(a.shape[1], -1)
    for r in np.flatnonzero(counts == 1):
        k = a.indptr[r]
        col = a.indices[k]
        if a.data[k] == 1.0 and rows[col] < 0:
            rows[col] = r
    return rows


class DAQPBackend(QPBackend):
    """
    DAQP on the dense problem; plain bound rows as simple bounds (module doc).

    Attributes
    ----------
    model : daqp.Model or None
        The DAQP workspace (``None`` before :meth:`setup`).

    """

    drop_infinite_slack = True

    def __init__(self):
        self.model = None
        self._p = self._a = None
        self._simple: np.ndarray | None = None   # row of each variable's bound, or -1
        self._general: np.ndarray | None = None  # rows handed to DAQP as A
        self._l = self._u = None

    def setup(self, p, q, a, l, u, settings: QPSettings) -> None:  # noqa: E741 (OSQP's l)
        n = p.shape[0]
        rows = simple_bound_rows(a)
        self._simple = rows
        self._general = np.setdiff1d(np.arange(a.shape[0]), rows[rows >= 0])
        self._p = np.ascontiguousarray(sparse.csc_matrix(p).toarray(), dtype=float)
        self._a = np.ascontiguousarray(sparse.csr_matrix(a)[self._general].toarray(),
                                       dtype=float)
        self._shape_p, self._shape_a = p.shape, a.shape
        # DAQP's bound vector = [simple bound of each variable; general rows]:
        # where each of the interface's rows goes, computed once
        has = rows >= 0
        self._src = np.concatenate([rows[has], self._general])
        self._dst = np.concatenate([np.flatnonzero(has), n + np.arange(len(self._general))])
        self._dense_dst = np.array_equal(self._dst, np.arange(len(self._dst)))
        # (lower; upper) in one array: clipped with one ufunc call per side
        self._lh_buf = np.stack([np.full(n + len(self._general), -DAQP_INF),
                                 np.full(n + len(self._general), DAQP_INF)])
        self._lo_buf, self._hi_buf = self._lh_buf
        self._q = np.asarray(q, dtype=float).copy()
        self._l, self._u = np.asarray(l, dtype=float).copy(), np.asarray(u, dtype=float).copy()
        self._n = n
        self.model = self._new_model(settings)

    def _new_model(self, settings: QPSettings):
        model = daqp.Model()
        lo, hi = self._stacked()
        flag, _ = model.setup(self._p, self._q, self._a, hi, lo)
        if flag < 0:
            raise ValueError(f"DAQP could not set up the problem (exitflag {flag}): is P "
                             "positive definite?")
        model.settings = {"iter_limit": int(settings.max_iter),
                          "time_limit": float(settings.time_limit_s)}
        self._settings = settings
        return model

    def _stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """
        The (lower, upper) of DAQP: one simple bound per variable (+-1e30 for a
        variable without), then the general rows; filled in place.
        """
        lo, hi = self._lo_buf, self._hi_buf
        if self._dense_dst:              # every variable has its simple bound
            self._l.take(self._src, out=lo)
            self._u.take(self._src, out=hi)
        else:
            lo[self._dst] = self._l[self._src]
            hi[self._dst] = self._u[self._src]
        lh = self._lh_buf                # np.clip, without its Python wrapper
        np.maximum(lh, -DAQP_INF, out=lh)
        np.minimum(lh, DAQP_INF, out=lh)
        return lo, hi

    def update(self, *, q=None, l=None, u=None) -> None:  # noqa: E741 (OSQP's l)
        kw = {}
        if q is not None:
            np.copyto(self._q, q)        # same length as at set-up
            kw["f"] = self._q
        if l is not None:
            self._l = np.asarray(l, dtype=float)
        if u is not None:
            self._u = np.asarray(u, dtype=float)
        if l is not None or u is not None:
            lo, hi = self._stacked()
            kw["blower"], kw["bupper"] = lo, hi
        if kw:
            self.model.update(**kw)

    def update_matrices(self, *, p=None, a=None) -> None:
        """
        Replace ``P`` and/or ``A`` (same shapes; the rows that were plain
        bounds must stay plain bounds).

        Raises
        ------
        ValueError
            A shape that differs from the one at set-up, or plain bound rows
            that changed.

        """
        if p is not None:
            if p.shape != self._shape_p:
                raise ValueError(f"P must keep its shape {self._shape_p}, got {p.shape}")
            self._p = np.ascontiguousarray(sparse.csc_matrix(p).toarray(), dtype=float)
        if a is not None:
            if a.shape != self._shape_a or not np.array_equal(simple_bound_rows(a),
                                                              self._simple):
                raise ValueError(f"A must keep its shape {self._shape_a} and its plain bound "
                                 f"rows, got shape {a.shape}")
            self._a = np.ascontiguousarray(sparse.csr_matrix(a)[self._general].toarray(),
                                           dtype=float)
        if p is not None or a is not None:
            self.model = self._new_model(self._settings)

    def warm_start(self, x: np.ndarray) -> None:
        """
        DAQP starts from the last working set; a given ``x`` seeds a new
        working set (the constraints nearly active at ``x``).
        """
        lo, hi = self._stacked()
        self.model.setup(self._p, self._q, self._a, hi, lo,
                         primal_start=np.asarray(x, dtype=float))

    def solve(self) -> QPResult:
        t0 = time.perf_counter()
        x, fval, flag, info = self.model.solve()
        status = STATUS.get(int(flag), QPStatus.UNSOLVED)
        x = None if x is None or not status.usable else np.asarray(x, dtype=float)
        return QPResult(x=x, status=status, status_val=int(flag),
                        iterations=int(info.get("iterations", 0)),
                        solve_time_s=time.perf_counter() - t0,
                        objective=float(fval) if x is not None else float("nan"),
                        polished=status.usable, refined=False)
