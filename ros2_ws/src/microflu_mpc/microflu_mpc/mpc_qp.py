r"""
The QP of one MPC step: matrices built once, vectors per step.

Cost and scaling
----------------
.. math::

    J = (Y - Y_d)^T W_y (Y - Y_d) + dU^T W_u dU + \rho \, 1^T s + w \, s^T s,
    \qquad W_y = I,\; W_u = \alpha I

**Units of the cost:** the tracking error is in **uL/s** and the moves ``dU``
in **Pa**.  This is the scaling under which the paper's ``alpha = 1e-7`` gives
its responses (with SI flows the same alpha would be 1e18 times too heavy).
So ``alpha`` here is "(uL/s)^2 per Pa^2".  Internally ``dU`` is additionally
expressed in units of ``u_scale`` Pa (the pressure giving ~1 uL/s at DC) to
condition the QP; that is a change of variables and leaves the minimiser
unchanged.

Constraints (``M dU <= gamma`` of the paper)
--------------------------------------------
* hard input bounds ``U_min <= C_1 u(k-1) + C_2 dU <= U_max`` (``C_2`` the
  block lower-triangular matrix of identities, ``C_1`` stacked identities);
* hard move bounds ``-du_max <= du(k+j) <= du_max`` (``du_max`` = rate limit
  x sample time, Pa per step);
* **soft** output bounds ``Y_min - s <= Psi x + Phi dU <= Y_max + s``,
  ``s >= 0``, with an exact (L1) penalty ``rho 1^T s`` (``rho`` =
  ``soft_penalty``, cost per uL/s of violation per output and step) plus a
  small quadratic ``w s^T s`` for the first-order solver's convergence.  Hard
  output bounds would make the QP primal infeasible whenever the estimated flow
  is slightly below ``y_min``: ``u(k)`` barely moves ``y(k+1)`` through the
  regulator lag.  With the slack the QP is feasible for every finite estimate,
  and, as the penalty is exact, its solution equals the hard-bounded one
  whenever that one exists (and rho exceeds its multipliers).

In the solver's problem the slack is split into ``s_lo, s_hi >= 0`` with one
row block ``Y_min <= Psi x + Phi dU + s_lo - s_hi <= Y_max`` (the same optimum:
at most one of them is non-zero), which halves the dense rows of the KKT
system.  The variable is ``z = [v; s_lo; s_hi]``, ``v = dU / u_scale``.
With ``finite=(lo, hi)`` (per output: is ``Y_min`` / ``Y_max`` finite) the
slack of an infinite bound is dropped (it is 0 at the optimum), and so is the
output row of a line with no finite bound: the same minimiser with fewer
variables and rows.  Which bounds are finite is then part of the structure.

Per step only ``u(k-1)``, the free response and the reference change:
:meth:`CondensedQP.set_bounds` tiles the bounds once (when they change) and
:meth:`CondensedQP.step_vectors` fills ``q, l, u`` in place from them.

If the previous command lies outside a bound that was just tightened beyond
one move, the first move's rate bound is widened just enough to reach the
bound (the pressure bounds have priority over the rate limit), so the QP stays
feasible.

"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from microflu_common.units import UL_S_PER_M3_S

from .prediction import Prediction


@dataclass(frozen=True)
class _Tiled:
    """
    What :meth:`CondensedQP.set_bounds` prepares for the steps: the bounds
    ``b``, the tiled bounds, and ``q, l, u`` with views of their per-step
    parts (all 1-D and contiguous: numpy's broadcasting and strided loops
    cost more than the arithmetic on arrays this small).
    """

    b: dict
    q: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    q_v: np.ndarray
    err: np.ndarray
    tile: np.ndarray            # (N m,) line of each input row: np.tile as a take
    lo_u: np.ndarray
    hi_u: np.ndarray
    d_lo: np.ndarray            # (m,) u_min - u(k-1), then / u_scale
    d_hi: np.ndarray            # (m,) u_max - u(k-1), then / u_scale
    lo_du: np.ndarray
    hi_du: np.ndarray
    du_lo: np.ndarray
    du_hi: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    lo_y: np.ndarray
    hi_y: np.ndarray
    rows: np.ndarray | None


def _invertible(a: np.ndarray) -> bool:
    try:
        return np.linalg.cond(a) < 1e12
    except np.linalg.LinAlgError:
        return False


def move_scale(pred: Prediction) -> float:
    """
    ``u_scale`` (Pa): the move giving ~1 uL/s on the most sensitive output
    at DC (the last impulse-response block if ``I - F_m`` is singular).
    """
    fm, gm, hm = pred.fm, pred.gm, pred.hm
    n = fm.shape[0]
    dc = np.abs(hm @ np.linalg.solve(np.eye(n) - fm, gm)) if _invertible(np.eye(n) - fm) \
        else np.abs(pred.markov[-1])
    gain = float(np.max(dc)) if np.max(dc) > 0 else 1.0
    return 1.0 / gain                                   # Pa per ~1 uL/s


class CondensedQP:
    """
    The scaled QP of the MPC on a :class:`Prediction` (module doc).

    Parameters
    ----------
    pred : Prediction
    alpha : float
        Move weight ((uL/s)^2 per Pa^2).
    soft_penalty_quadratic : float
        ``w`` (cost per (uL/s)^2).
    finite : (lo, hi) of (p,) bool arrays, optional
        Which output bounds are finite; the slack (and rows) of infinite ones
        are dropped.  Default: every slack kept.

    Attributes
    ----------
    p_mat, a_mat : scipy.sparse.csc_matrix
        Full symmetric ``P`` and constraint matrix ``A`` (rows: input bounds,
        move bounds, output bounds of the kept rows, slack >= 0).
    u_scale : float
        Pa per unit of ``v``.
    c2 : (N m, N m) ndarray
        ``C_2`` (cumulative sum of the moves).
    n_moves, n_slack : int
        ``N m`` and ``N p`` (the physical slack, one per output and step).
    n_lo, n_hi : int
        Slack variables kept for the lower and the upper bounds.

    """

    def __init__(self, pred: Prediction, alpha: float, soft_penalty_quadratic: float,
                 finite: tuple[np.ndarray, np.ndarray] | None = None):
        big_n, m, p = pred.horizon, pred.n_inputs, pred.n_outputs
        u_scale = move_scale(pred)
        phi_s = pred.phi * u_scale
        nv, ns = big_n * m, big_n * p
        lo_f, hi_f = (np.ones(p, bool), np.ones(p, bool)) if finite is None else finite
        rows = np.flatnonzero(np.tile(np.asarray(lo_f) | np.asarray(hi_f), big_n))
        self.lo_idx = np.flatnonzero(np.tile(np.asarray(lo_f, bool), big_n))
        self.hi_idx = np.flatnonzero(np.tile(np.asarray(hi_f, bool), big_n))
        n_lo, n_hi = len(self.lo_idx), len(self.hi_idx)
        hess = 2.0 * (phi_s.T @ phi_s + alpha * u_scale**2 * np.eye(nv))
        hess = 0.5 * (hess + hess.T)
        # z = [v; s_lo; s_hi]: one dense Phi row block, y + s_lo - s_hi in [y_lo, y_hi]
        self.p_mat = sparse.block_diag([sparse.csc_matrix(hess),
                                        2.0 * soft_penalty_quadratic * sparse.eye(n_lo + n_hi)],
                                       format="csc")
        pick = sparse.eye(ns, format="csr")[rows]
        c2 = np.kron(np.tril(np.ones((big_n, big_n))), np.eye(m))
        self.a_mat = sparse.vstack([
            sparse.hstack([sparse.csc_matrix(c2), sparse.csc_matrix((nv, n_lo + n_hi))]),
            sparse.hstack([sparse.eye(nv), sparse.csc_matrix((nv, n_lo + n_hi))]),
            sparse.hstack([sparse.csc_matrix(phi_s[rows]), pick[:, self.lo_idx],
                           -pick[:, self.hi_idx]]),
            sparse.hstack([sparse.csc_matrix((n_lo + n_hi, nv)), sparse.eye(n_lo + n_hi)]),
        ], format="csc")
        self.pred, self.alpha = pred, alpha
        self.u_scale, self.c2, self.phi_s = u_scale, c2, phi_s
        self.n_moves, self.n_slack, self.n_lo, self.n_hi = nv, ns, n_lo, n_hi
        self._rows = rows
        self._grad = 2.0 * phi_s.T            # q of v = 2 Phi_s^T (free - yd)
        self._tiled: _Tiled | None = None

    @property
    def n_variables(self) -> int:
        """Length of ``z``."""
        return self.n_moves + self.n_lo + self.n_hi

    def bounds(self, free: np.ndarray, yd: np.ndarray, u_prev: np.ndarray,
               b: dict) -> dict:
        """
        The step's bounds in physical units (``dU`` in Pa, flows in uL/s).

        Parameters
        ----------
        free : (N p,) ndarray
            Free response ``Psi x(k)`` (uL/s).
        yd : (N p,) ndarray
            Reference (uL/s).
        u_prev : (m,) ndarray
            ``u(k-1)`` (Pa).
        b : dict
            Per-line ``u_min, u_max, du_max`` (Pa) and ``y_min, y_max``
            (m^3/s), see :func:`microflu_mpc.mpc_settings.resolve_bounds`.

        Returns
        -------
        dict
            ``u_lo, u_hi`` (for ``C_2 dU``), ``du_lo, du_hi``, ``y_lo, y_hi``
            (for ``Phi dU``), ``free_response``, ``tracking_error`` (``free -
            yd``).

        """
        big_n, m = self.pred.horizon, self.pred.n_inputs
        err = free - yd
        du_lo = np.tile(-b["du_max"], big_n)
        du_hi = np.tile(b["du_max"], big_n)
        # pressure bounds before the rate limit: widen the first move just enough
        du_lo[:m] = np.minimum(du_lo[:m], b["u_max"] - u_prev)
        du_hi[:m] = np.maximum(du_hi[:m], b["u_min"] - u_prev)
        return {
            "u_lo": np.tile(b["u_min"], big_n) - np.tile(u_prev, big_n),
            "u_hi": np.tile(b["u_max"], big_n) - np.tile(u_prev, big_n),
            "du_lo": du_lo, "du_hi": du_hi,
            "y_lo": np.tile(b["y_min"] * UL_S_PER_M3_S, big_n) - free,
            "y_hi": np.tile(b["y_max"] * UL_S_PER_M3_S, big_n) - free,
            "free_response": free, "tracking_error": err,
        }

    def vectors(self, prob: dict, soft_penalty: float):
        """``(q, l, u)`` of the scaled QP from :meth:`bounds` (``inf`` where unbounded)."""
        us, nsl, rows = self.u_scale, self.n_lo + self.n_hi, self._rows
        q = np.concatenate([2.0 * self.phi_s.T @ prob["tracking_error"],
                            np.full(nsl, soft_penalty)])
        lo = np.concatenate([prob["u_lo"] / us, prob["du_lo"] / us,
                             prob["y_lo"][rows], np.zeros(nsl)])
        hi = np.concatenate([prob["u_hi"] / us, prob["du_hi"] / us,
                             prob["y_hi"][rows], np.full(nsl, np.inf)])
        return q, lo, hi

    def set_bounds(self, b: dict, soft_penalty: float) -> None:
        """
        Tile the bounds ``b`` (see :meth:`bounds`) and the constant parts of
        ``q, l, u`` once, for :meth:`step_vectors`; also the views of ``q, l,
        u`` that a step fills, so that a step only runs ufuncs into them.
        """
        big_n, nv, nsl, m = self.pred.horizon, self.n_moves, self.n_lo + self.n_hi, \
            self.pred.n_inputs
        ny = len(self._rows)
        q = np.empty(nv + nsl)
        q[nv:] = soft_penalty
        lo, hi = np.empty(2 * nv + ny + nsl), np.empty(2 * nv + ny + nsl)
        lo[2 * nv + ny:], hi[2 * nv + ny:] = 0.0, np.inf
        lo[nv:2 * nv] = np.tile(-b["du_max"], big_n) / self.u_scale
        hi[nv:2 * nv] = np.tile(b["du_max"], big_n) / self.u_scale
        every_row = ny == self.n_slack           # no output row dropped: no gather
        self._tiled = _Tiled(
            b=b, q=q, lo=lo, hi=hi, q_v=q[:nv], err=np.empty(self.n_slack),
            tile=np.tile(np.arange(m), big_n), lo_u=lo[:nv], hi_u=hi[:nv],
            d_lo=np.empty(m), d_hi=np.empty(m), lo_du=lo[nv:nv + m], hi_du=hi[nv:nv + m],
            du_lo=np.tile(-b["du_max"], big_n)[:m], du_hi=np.tile(b["du_max"], big_n)[:m],
            y_min=np.tile(b["y_min"] * UL_S_PER_M3_S, big_n)[self._rows],
            y_max=np.tile(b["y_max"] * UL_S_PER_M3_S, big_n)[self._rows],
            lo_y=lo[2 * nv:2 * nv + ny], hi_y=hi[2 * nv:2 * nv + ny],
            rows=None if every_row else self._rows)

    def step_vectors(self, free: np.ndarray, yd: np.ndarray, u_prev: np.ndarray):
        """
        ``(q, l, u)`` of one step, the same numbers as :meth:`vectors` of
        :meth:`bounds` with the bounds of :meth:`set_bounds`, filled into
        arrays kept between steps (copy them to keep them).
        """
        t, us = self._tiled, self.u_scale
        np.subtract(free, yd, out=t.err)
        np.dot(self._grad, t.err, out=t.q_v)
        np.subtract(t.b["u_min"], u_prev, out=t.d_lo)
        np.subtract(t.b["u_max"], u_prev, out=t.d_hi)
        # pressure bounds before the rate limit: widen the first move just enough
        np.minimum(t.du_lo, t.d_hi, out=t.lo_du)
        np.divide(t.lo_du, us, out=t.lo_du)
        np.maximum(t.du_hi, t.d_lo, out=t.hi_du)
        np.divide(t.hi_du, us, out=t.hi_du)
        # the input bounds: the same m numbers in every step of the horizon
        np.divide(t.d_lo, us, out=t.d_lo)
        t.d_lo.take(t.tile, out=t.lo_u)
        np.divide(t.d_hi, us, out=t.d_hi)
        t.d_hi.take(t.tile, out=t.hi_u)
        kept = free if t.rows is None else free[t.rows]
        np.subtract(t.y_min, kept, out=t.lo_y)
        np.subtract(t.y_max, kept, out=t.hi_y)
        return t.q, t.lo, t.hi

    def split(self, z: np.ndarray):
        """
        ``(dU in Pa (N m,), slack in uL/s (N p,))`` from a solution ``z``
        (0 where a slack was dropped).
        """
        nv, n_lo = self.n_moves, self.n_lo
        du = z[:nv] * self.u_scale
        slack = np.zeros(self.n_slack)
        slack[self.lo_idx] = z[nv:nv + n_lo]
        slack[self.hi_idx] = np.maximum(slack[self.hi_idx], z[nv + n_lo:])   # s_lo, s_hi
        return du, slack

    def physical(self, prob: dict) -> dict:
        """
        ``prob`` plus the unscaled ``hessian`` and ``gradient`` of ``dU`` (Pa),
        ``c2`` and ``phi`` (uL/s per Pa), for independent checks.
        """
        phi = self.pred.phi
        out = dict(prob)
        out["hessian"] = 2.0 * (phi.T @ phi + self.alpha * np.eye(self.n_moves))
        out["gradient"] = 2.0 * phi.T @ prob["tracking_error"]
        out["c2"] = self.c2
        out["phi"] = phi
        return out
