"""Settings and status of :class:`microflu_mpc.mpc.MPCController` (no solver here)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from microflu_common.checks import per_line_array

from .prediction import is_number
from .qp import BACKENDS, QPSettings

#: settings whose change rebuilds the prediction matrices and the QP
STRUCTURAL = ("horizon", "alpha", "soft_penalty", "soft_penalty_quadratic", "eps_abs",
              "eps_rel", "eps_refine", "max_iter", "polish", "time_limit_s", "solver")


@dataclass(frozen=True)
class MPCSettings:
    """
    Tuning and limits of :class:`~microflu_mpc.mpc.MPCController` (SI except where noted).

    Parameters
    ----------
    horizon : int
        ``N``, prediction = control horizon (steps), >= 1.
    alpha : float
        Move weight ``W_u = alpha I`` with the error in uL/s and moves in Pa
        (the paper's 1e-7).  > 0.
    u_min, u_max : float or (p,) array
        Pressure reference bounds (Pa gauge), hard.  ``u_min < u_max``.
    du_max : float or (p,) array
        Largest move per step (Pa), hard: the rate limit (Pa/s) times the
        sample time.  > 0.
    y_min, y_max : float or (p,) array
        Flow bounds (m^3/s), soft; ``-inf``/``inf`` for none.  ``y_min < y_max``.
    soft_penalty : float
        Exact-penalty weight ``rho`` of the output-bound slack (cost per uL/s
        of violation, per output and step).  Must exceed the bound multipliers
        for the penalty to be exact: on the reference bench they stay below ~50
        even for a 12 uL/s setpoint against a 1 uL/s cap, so 1e3 leaves a 20x
        margin while keeping OSQP well conditioned.
    soft_penalty_quadratic : float
        An added ``w s^T s`` on the slack (cost per (uL/s)^2).  It does not
        change the solution when the hard-bounded problem is feasible (the L1
        part keeps the penalty exact) but makes OSQP converge in a few hundred
        iterations where the pure L1 penalty stalls; too large a value (1e4)
        stalls it again on large violations.  >= 0.
    offset_filter_time_s : float
        Time constant (s) of the output-disturbance filter that makes the
        loop offset-free against model mismatch
        (:mod:`microflu_mpc.disturbance`): used when the measured flows are
        passed to :meth:`~microflu_mpc.mpc.MPCController.step`; ``inf`` gives
        the paper's ``y(k) = H x_hat(k)`` (offset-free only on a perfect
        model); ``tau = T`` feeds back the raw measurement (Wang's
        formulation, noisiest).  > 0.  Default 1 s: on the reference bench it
        leaves Table 1 within 0.01 uL/s of ``inf`` and removes the 0.23 uL/s
        offset that a +20 % line resistance leaves with ``inf``.
    eps_abs, eps_rel, eps_refine, max_iter, polish, time_limit_s :
        Solver settings (``time_limit_s = 0``: none; ``max_iter`` per attempt),
        see :class:`microflu_mpc.qp.QPSettings`.  With OSQP each step first
        solves to the loose ``eps_abs``/``eps_rel`` and polishes: a successful
        polish solves the KKT system of the identified active set exactly
        (1e-8 relative to an interior-point solution in the tests).  If
        polishing fails, ADMM continues from that iterate to ``eps_refine`` and
        polishes again.  With ``polish=False`` every step takes that second
        pass.
    solver : str
        QP back-end, a key of :data:`microflu_mpc.qp.BACKENDS` (``'osqp'``).

    """

    horizon: int = 10
    alpha: float = 1.0e-7
    u_min: float | np.ndarray = 0.0
    u_max: float | np.ndarray = 150000.0
    du_max: float | np.ndarray = 10000.0
    y_min: float | np.ndarray = 0.0
    y_max: float | np.ndarray = math.inf
    soft_penalty: float = 1.0e3
    soft_penalty_quadratic: float = 1.0e2
    eps_abs: float = 1.0e-4
    eps_rel: float = 1.0e-4
    eps_refine: float = 1.0e-7
    max_iter: int = 4000
    polish: bool = True
    time_limit_s: float = 0.0
    offset_filter_time_s: float = 1.0
    solver: str = "osqp"

    def __post_init__(self):
        if not _is_int(self.horizon) or self.horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1 (steps), got {self.horizon!r}")
        for name in ("alpha", "soft_penalty", "eps_abs", "eps_rel", "eps_refine"):
            v = getattr(self, name)
            if not is_number(v) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        v = self.soft_penalty_quadratic
        if not is_number(v) or not math.isfinite(v) or v < 0:
            raise ValueError(f"soft_penalty_quadratic must be a finite number >= 0, got {v!r}")
        v = self.offset_filter_time_s
        if not is_number(v) or math.isnan(v) or v <= 0:
            raise ValueError(f"offset_filter_time_s must be > 0 (s; inf = off), got {v!r}")
        if not is_number(self.time_limit_s) or not self.time_limit_s >= 0:
            raise ValueError(f"time_limit_s must be >= 0 (0 = none), got {self.time_limit_s!r}")
        if not _is_int(self.max_iter) or self.max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        if self.solver not in BACKENDS:
            raise ValueError(f"solver must be one of {sorted(BACKENDS)}, got {self.solver!r}")

    def replace(self, **changes) -> "MPCSettings":
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)

    def qp_settings(self) -> QPSettings:
        """The solver part, for the QP back-end."""
        return QPSettings(eps_abs=self.eps_abs, eps_rel=self.eps_rel, eps_refine=self.eps_refine,
                          max_iter=int(self.max_iter), polish=bool(self.polish),
                          time_limit_s=self.time_limit_s)


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def resolve_bounds(s: MPCSettings, m: int, p: int) -> dict:
    """
    Per-line bounds of ``s``: ``u_min, u_max, du_max`` ((m,), Pa) and
    ``y_min, y_max`` ((p,), m^3/s).

    Raises
    ------
    ValueError
        A bound of the wrong length, non-finite (flows may be infinite), or
        ``min >= max`` on a line, or ``du_max <= 0``.

    """
    b = {
        "u_min": per_line_array(s.u_min, m, "u_min", unit="Pa"),
        "u_max": per_line_array(s.u_max, m, "u_max", unit="Pa"),
        "du_max": per_line_array(s.du_max, m, "du_max", unit="Pa per step"),
        "y_min": per_line_array(s.y_min, p, "y_min", unit="m^3/s", allow_inf=True),
        "y_max": per_line_array(s.y_max, p, "y_max", unit="m^3/s", allow_inf=True),
    }
    if np.any(b["u_min"] >= b["u_max"]):
        raise ValueError(f"u_min {b['u_min'].tolist()} must be below u_max "
                         f"{b['u_max'].tolist()} (Pa) on every line")
    if np.any(b["du_max"] <= 0):
        raise ValueError(f"du_max must be > 0 (Pa per step), got {b['du_max'].tolist()}")
    if np.any(b["y_min"] >= b["y_max"]) or np.any(b["y_min"] == math.inf) \
            or np.any(b["y_max"] == -math.inf):
        raise ValueError(f"y_min {b['y_min'].tolist()} must be below y_max "
                         f"{b['y_max'].tolist()} (m^3/s) on every line")
    return b


@dataclass
class MPCStatus:
    """
    What the last :meth:`~microflu_mpc.mpc.MPCController.step` did (for diagnostics).

    ``status`` is the QP status (:class:`microflu_mpc.qp.QPStatus` text, or
    ``'not run'``), ``status_val`` the back-end's own code; ``used`` tells
    whether the solution was applied (``False``: the previous command was
    held); ``polished`` whether the active set was confirmed (OSQP's polish
    succeeded), ``refined`` whether the step needed the second, tight pass
    (``refinements`` counts them).  ``active`` counts active constraints over
    the horizon by kind (``u_min``, ``u_max``, ``du_min``, ``du_max``,
    ``y_min``, ``y_max``; an output bound counts when the predicted flow is at
    or beyond it); ``active_now`` lists those acting on the applied move, e.g.
    ``'u_max[1]'``.
    """

    status: str = "not run"
    status_val: int = 0
    used: bool = False
    iterations: int = 0
    solve_time_s: float = 0.0
    fallbacks: int = 0
    inaccurate: int = 0
    polished: bool = False
    refined: bool = False
    refinements: int = 0
    steps: int = 0
    objective: float = math.nan
    clamp_pair: tuple | None = field(default=None, repr=False, compare=False)
    _diagnose: object = field(default=None, repr=False, compare=False)
    _diagnosis: tuple | None = field(default=None, repr=False, compare=False)

    def on_demand(self, diagnose) -> None:
        """
        Set how :attr:`active`, :attr:`active_now` and :attr:`slack_max_ul_s`
        are computed for the last step (a callable returning the three; ``None``:
        no solution), so the per-step cost is only paid when diagnostics ask.
        """
        self._diagnose, self._diagnosis = diagnose, None

    def _diagnosed(self) -> tuple:
        if self._diagnosis is None:
            self._diagnosis = self._diagnose() if self._diagnose is not None else ({}, (), 0.0)
        return self._diagnosis

    @property
    def clamped(self) -> bool:
        """
        The safety clamp changed the last command (beyond 1e-6 relative), or
        it was not finite; from ``clamp_pair`` = (proposed, clamped).
        """
        if self.clamp_pair is None:
            return False
        u, safe = self.clamp_pair
        if not np.isfinite(u).all():
            return True
        return bool(np.max(np.abs(safe - u)) > 1e-6 * (1.0 + np.max(np.abs(u))))

    @property
    def active(self) -> dict:
        """Active constraints over the horizon by kind (class doc)."""
        return self._diagnosed()[0]

    @property
    def active_now(self) -> tuple:
        """The active constraints acting on the applied move."""
        return self._diagnosed()[1]

    @property
    def slack_max_ul_s(self) -> float:
        """Largest output-bound violation planned over the horizon (uL/s)."""
        return self._diagnosed()[2]


def settings_from_values(base: "MPCSettings | None", config, values: dict) -> "MPCSettings":
    """
    The MPC settings of ``mpc_node``'s parameters: ``base`` (the settings in
    force, or the defaults) with the node's own values (``horizon``,
    ``alpha``, ``flow_bound_penalty``, ``offset_filter_time_s``,
    ``qp_solver``) and the shared limits of ``config`` (a
    :class:`~microflu_mpc.controller_config.ControllerConfig`).  One place
    for the node and the in-process loop.

    Raises
    ------
    ValueError
        A value MPCSettings refuses (its message names it).

    """
    return (base if base is not None else MPCSettings()).replace(
        horizon=int(values["horizon"]), alpha=float(values["alpha"]),
        soft_penalty=float(values["flow_bound_penalty"]),
        offset_filter_time_s=float(values["offset_filter_time_s"]),
        solver=str(values["qp_solver"]),
        u_min=config.pressure_min_pa, u_max=config.pressure_max_pa,
        du_max=config.du_max_pa, y_min=config.flow_min_m3_s.copy(),
        y_max=config.flow_max_m3_s.copy())


def guard_from_values(values: dict, config, bench, guard=None):
    """
    The :class:`~microflu_mpc.loop_monitor.LoopGuard` of the MPC nodes'
    monitor and fallback parameters (``guard`` given: reconfigured in place,
    its history kept).  One place for the nodes and the in-process loop.

    Raises
    ------
    ValueError
        A value the monitor or the PI refuses (the message names it).

    """
    from .loop_monitor import LoopGuard
    from .mpc_params import monitor_settings
    from .pi import PIController
    settings = monitor_settings(values, bench)
    kp, ki = values["fallback_kp_pa_s_m3"], values["fallback_ki_pa_m3"]
    if guard is None:
        pi = PIController(kp, ki, config.sample_time_s, config.pressure_min_pa,
                          config.pressure_max_pa, config.pressure_rate_max_pa_s)
        guard = LoopGuard(bench.n_lines, settings, pi)
    else:
        pi = guard.switch.pi
        pi.set_gains(kp, ki)
        pi.set_sample_time(config.sample_time_s)
        pi.set_limits(config.pressure_min_pa, config.pressure_max_pa,
                      config.pressure_rate_max_pa_s)
        guard.monitor.settings = settings
    guard.enabled = bool(values["loop_monitor_enabled"])
    guard.fallback_enabled = bool(values["fallback_enabled"])
    guard.switch.hold_s = float(values["fallback_hold_s"])
    return guard
