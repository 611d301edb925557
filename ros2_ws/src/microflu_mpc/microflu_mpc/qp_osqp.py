"""
OSQP as a :class:`~microflu_mpc.qp.QPBackend`.

Set up once (``P`` upper triangle, ``A``, warm starting on, polish with 10
refinement iterations); each :meth:`OSQPBackend.solve` first solves to the
loose ``eps_abs``/``eps_rel`` and polishes: a successful polish solves the KKT
system of the identified active set exactly.  If polishing fails (or is off),
ADMM continues from that iterate (warm start) to ``eps_refine`` and polishes
again; then the loose tolerances are restored for the next step.  Infinite
bounds become OSQP's ``1e30``.
"""

from __future__ import annotations

import time

import numpy as np
import osqp
from scipy import sparse

from .qp import QPBackend, QPResult, QPSettings, QPStatus

#: OSQP's infinity (OSQP_INFTY)
OSQP_INF = 1.0e30
_S = osqp.SolverStatus
#: OSQP status code -> the one vocabulary
STATUS = {
    _S.OSQP_SOLVED: QPStatus.SOLVED,
    _S.OSQP_SOLVED_INACCURATE: QPStatus.SOLVED_INACCURATE,
    _S.OSQP_PRIMAL_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
    _S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: QPStatus.PRIMAL_INFEASIBLE_INACCURATE,
    _S.OSQP_DUAL_INFEASIBLE: QPStatus.DUAL_INFEASIBLE,
    _S.OSQP_DUAL_INFEASIBLE_INACCURATE: QPStatus.DUAL_INFEASIBLE_INACCURATE,
    _S.OSQP_MAX_ITER_REACHED: QPStatus.MAX_ITER,
    _S.OSQP_TIME_LIMIT_REACHED: QPStatus.TIME_LIMIT,
    _S.OSQP_NON_CVX: QPStatus.NON_CONVEX,
    _S.OSQP_SIGINT: QPStatus.INTERRUPTED,
    _S.OSQP_UNSOLVED: QPStatus.UNSOLVED,
}
_SOLVED = (_S.OSQP_SOLVED, _S.OSQP_SOLVED_INACCURATE)


def _bounded(v: np.ndarray) -> np.ndarray:
    return np.clip(v, -OSQP_INF, OSQP_INF)


class OSQPBackend(QPBackend):
    """
    OSQP, loose solve + polish, tight second pass when the polish fails.

    Attributes
    ----------
    solver : osqp.OSQP or None
        The OSQP object (``None`` before :meth:`setup`).

    """

    def __init__(self):
        self.solver: osqp.OSQP | None = None
        self._settings: QPSettings | None = None
        self._p_pattern = self._a_pattern = None

    def setup(self, p, q, a, l, u, settings: QPSettings) -> None:  # noqa: E741 (OSQP's l)
        p_triu = sparse.triu(p, format="csc")
        a = sparse.csc_matrix(a)
        extra = {"time_limit": float(settings.time_limit_s)} if settings.time_limit_s > 0 else {}
        solver = osqp.OSQP()
        solver.setup(p_triu, q, a, _bounded(l), _bounded(u),
                     verbose=False, eps_abs=settings.eps_abs, eps_rel=settings.eps_rel,
                     max_iter=int(settings.max_iter), polishing=bool(settings.polish),
                     warm_starting=True, polish_refine_iter=10, **extra)
        self.solver, self._settings = solver, settings
        self._p_pattern = (p_triu.shape, p_triu.indices.copy(), p_triu.indptr.copy())
        self._a_pattern = (a.shape, a.indices.copy(), a.indptr.copy())

    def update(self, *, q=None, l=None, u=None) -> None:  # noqa: E741 (OSQP's l)
        self.solver.update(q=q, l=None if l is None else _bounded(l),
                           u=None if u is None else _bounded(u))

    def update_matrices(self, *, p=None, a=None) -> None:
        """
        Replace the values of ``P`` and/or ``A``.

        Raises
        ------
        ValueError
            A matrix whose sparsity (of ``P``: its upper triangle) differs
            from the one at set-up.

        """
        kw = {}
        if p is not None:
            kw["Px"] = self._same_pattern(sparse.triu(p, format="csc"), self._p_pattern, "P")
        if a is not None:
            kw["Ax"] = self._same_pattern(sparse.csc_matrix(a), self._a_pattern, "A")
        if kw:
            self.solver.update(**kw)

    @staticmethod
    def _same_pattern(mat, pattern, name: str) -> np.ndarray:
        shape, indices, indptr = pattern
        if (mat.shape != shape or not np.array_equal(mat.indices, indices)
                or not np.array_equal(mat.indptr, indptr)):
            raise ValueError(f"{name} must keep the sparsity it was set up with "
                             f"(shape {shape}, {len(indices)} entries), got shape {mat.shape} "
                             f"with {mat.nnz} entries")
        return np.asarray(mat.data, dtype=float)

    def warm_start(self, x: np.ndarray) -> None:
        self.solver.warm_start(x=np.asarray(x, dtype=float))

    def solve(self) -> QPResult:
        t0 = time.perf_counter()
        res = self.solver.solve(raise_error=False)
        iterations = int(res.info.iter)
        refined = False
        if res.info.status_val in _SOLVED and res.info.status_polish != 1:
            # polishing did not confirm an active set: go on from this iterate
            # (warm start) to the tight tolerance, then polish again
            s = self._settings
            self.solver.update_settings(eps_abs=s.eps_refine, eps_rel=s.eps_refine)
            res = self.solver.solve(raise_error=False)
            self.solver.update_settings(eps_abs=s.eps_abs, eps_rel=s.eps_rel)
            iterations += int(res.info.iter)
            refined = True
        info = res.info
        status = STATUS.get(info.status_val, QPStatus.UNSOLVED)
        return QPResult(
            x=None if res.x is None else np.array(res.x, dtype=float),
            status=status, status_val=int(info.status_val), iterations=iterations,
            solve_time_s=time.perf_counter() - t0, objective=float(info.obj_val),
            polished=int(info.status_polish) == 1, refined=refined)
