r"""
The QP back-end interface of the MPC: set up once, update per step.

A back-end solves

.. math::

    \min_z \; \tfrac12 z^T P z + q^T z \quad \text{s.t.} \quad l \le A z \le u

with the sparsity of ``P`` and ``A`` fixed at :meth:`QPBackend.setup`; each
step changes ``q``, ``l``, ``u`` (and, where the problem changes, the values of
``P`` and ``A``) and solves warm-started from the last solution, as in OSQP's
examples.  Infinite bounds are written ``-inf``/``inf``; a back-end maps them
to its own infinity.

Every back-end reports one status vocabulary, :class:`QPStatus` (OSQP's
status texts), so the controller does not depend on the solver.  Adding a
solver is one class (a :class:`QPBackend` subclass) and one entry in
:data:`BACKENDS`; ``MPCSettings(solver=name)`` then selects it.

Examples
--------
>>> from scipy import sparse
>>> qp = make_backend("osqp")
>>> qp.setup(sparse.csc_matrix([[2.0]]), np.array([-2.0]), sparse.csc_matrix([[1.0]]),
...          np.array([-np.inf]), np.array([0.5]),
...          QPSettings(1e-6, 1e-6, 1e-9, max_iter=4000, polish=True, time_limit_s=0.0))
>>> res = qp.solve()
>>> res.status is QPStatus.SOLVED, round(float(res.x[0]), 6)
(True, 0.5)

"""

from __future__ import annotations

import abc
import enum
import importlib
from dataclasses import dataclass

import numpy as np


class QPStatus(str, enum.Enum):
    """Outcome of a solve, the same words for every back-end (OSQP's texts)."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved inaccurate"
    PRIMAL_INFEASIBLE = "primal infeasible"
    PRIMAL_INFEASIBLE_INACCURATE = "primal infeasible inaccurate"
    DUAL_INFEASIBLE = "dual infeasible"
    DUAL_INFEASIBLE_INACCURATE = "dual infeasible inaccurate"
    MAX_ITER = "maximum iterations reached"
    TIME_LIMIT = "run time limit reached"
    NON_CONVEX = "problem non convex"
    INTERRUPTED = "interrupted"
    UNSOLVED = "unsolved"

    @property
    def usable(self) -> bool:
        """True if the solution may be applied (solved, or solved inaccurately)."""
        return self in (QPStatus.SOLVED, QPStatus.SOLVED_INACCURATE)


@dataclass(frozen=True)
class QPSettings:
    """
    Solver settings every back-end understands (it ignores what it lacks).

    The MPC's defaults are those of :class:`microflu_mpc.mpc_settings.MPCSettings`
    (``MPCSettings().qp_settings()``).

    Parameters
    ----------
    eps_abs, eps_rel : float
        Tolerances of a normal solve.
    eps_refine : float
        Tolerance of the second pass when a first-order back-end could not
        confirm the active set (OSQP: polish failed), see
        :meth:`QPBackend.solve`.
    max_iter : int
        Iterations per attempt.
    polish : bool
        Polish (solve the KKT system of the identified active set).
    time_limit_s : float
        Time limit per solve (s), 0 for none.

    """

    eps_abs: float
    eps_rel: float
    eps_refine: float
    max_iter: int
    polish: bool
    time_limit_s: float


@dataclass
class QPResult:
    """
    What :meth:`QPBackend.solve` found.

    Attributes
    ----------
    x : ndarray or None
        The primal solution (``None`` if the back-end has none).
    status : QPStatus
    status_val : int
        The back-end's own status code (for logs only).
    iterations : int
        Iterations of every pass together.
    solve_time_s : float
        Wall time spent in :meth:`QPBackend.solve` (s).
    objective : float
        ``z^T P z / 2 + q^T z`` at ``x`` (NaN if none).
    polished : bool
        The active set was confirmed (OSQP's polish succeeded; always True
        for an exact active-set solver).
    refined : bool
        The solve needed the second, tight pass.

    """

    x: np.ndarray | None
    status: QPStatus
    status_val: int = 0
    iterations: int = 0
    solve_time_s: float = 0.0
    objective: float = float("nan")
    polished: bool = False
    refined: bool = False


class QPBackend(abc.ABC):
    """
    A QP solver set up once and updated per step (module doc).

    Attributes
    ----------
    drop_infinite_slack : bool
        Class attribute: the MPC builds this back-end's QP without the slack
        of infinite flow bounds (:class:`microflu_mpc.mpc_qp.CondensedQP`).
        False for OSQP, whose runs then stay bit-identical to those recorded
        before the reduction; True for DAQP.

    """

    drop_infinite_slack: bool = False

    @abc.abstractmethod
    def setup(self, p, q: np.ndarray, a, l: np.ndarray, u: np.ndarray,  # noqa: E741 (OSQP's l)
              settings: QPSettings) -> None:
        """
        Set up the problem; ``p`` (n, n, full symmetric) and ``a`` (k, n)
        are scipy sparse matrices whose sparsity stays fixed from now on.
        """

    @abc.abstractmethod
    def update(self, *, q: np.ndarray | None = None, l: np.ndarray | None = None,  # noqa: E741
               u: np.ndarray | None = None) -> None:
        """Replace the vectors given (same lengths as at set-up)."""

    @abc.abstractmethod
    def update_matrices(self, *, p=None, a=None) -> None:
        """Replace the values of ``P`` and/or ``A`` (sparse, same sparsity)."""

    @abc.abstractmethod
    def warm_start(self, x: np.ndarray) -> None:
        """Start the next solve from ``x`` (the last solution is the default)."""

    @abc.abstractmethod
    def solve(self) -> QPResult:
        """Solve; never raises on a solver failure (the status says it)."""


#: back-end name -> "module:Class" (imported when first used) or the class itself
BACKENDS: dict[str, str | type[QPBackend]] = {
    "osqp": "microflu_mpc.qp_osqp:OSQPBackend",
    "daqp": "microflu_mpc.qp_daqp:DAQPBackend",
}


def make_backend(name: str) -> QPBackend:
    """
    A new, not yet set up back-end ``name`` (a key of :data:`BACKENDS`).

    Raises
    ------
    ValueError
        Unknown ``name``.

    """
    if name not in BACKENDS:
        raise ValueError(f"solver must be one of {sorted(BACKENDS)}, got {name!r}")
    cls = BACKENDS[name]
    if isinstance(cls, str):
        module, attr = cls.split(":")
        cls = getattr(importlib.import_module(module), attr)
    return cls()
