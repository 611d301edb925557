"""The paper's model predictive flow controller (section "MPC controller"),
solved with OSQP.  Pure numpy/scipy/osqp: no ROS here.

Model
-----
The discrete simplified model ``x_m(k+1) = F_m x_m(k) + G_m u(k)``,
``y(k) = H_m x_m(k)`` is augmented with the output so that the input is the
move ``du(k) = u(k) - u(k-1)`` (Wang 2009):

.. math::

    x(k) = \\begin{bmatrix} x_m(k) - x_m(k-1) \\\\ y(k) \\end{bmatrix},\\quad
    F = \\begin{bmatrix} F_m & 0 \\\\ H_m F_m & I_p \\end{bmatrix},\\quad
    G = \\begin{bmatrix} G_m \\\\ H_m G_m \\end{bmatrix},\\quad
    H = [0 \\;\\; I_p]

With prediction = control horizon ``N``:
``Y = Psi x(k) + Phi dU``, ``Psi = [HF; HF^2; ...; HF^N]``,
``Phi[i, j] = H F^(i-j) G`` (``i >= j``, block lower triangular).

The controller keeps the previous estimate, so a call with the estimate
``x_hat(k)`` builds ``x(k) = [x_hat(k) - x_hat(k-1); H_m x_hat(k)]`` (the very
first call, and the first after :meth:`MPCController.reset`, takes
``x_hat(k-1) = x_hat(k)``: at rest).

Cost and scaling
----------------
.. math::

    J = (Y - Y_d)^T W_y (Y - Y_d) + dU^T W_u dU + \\rho \\, 1^T s + w \\, s^T s,
    \\qquad W_y = I,\\; W_u = \\alpha I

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
  small quadratic ``w s^T s`` for OSQP's convergence.  Hard
  output bounds would make the QP primal infeasible whenever the estimated flow
  is slightly below ``y_min``: ``u(k)`` barely moves ``y(k+1)`` through the
  regulator lag.  With the slack the QP is feasible for every finite estimate,
  and, as the penalty is exact, its solution equals the hard-bounded one
  whenever that one exists (and rho exceeds its multipliers).

In the OSQP problem the slack is split into ``s_lo, s_hi >= 0`` with one row
block ``Y_min <= Psi x + Phi dU + s_lo - s_hi <= Y_max`` (the same optimum:
at most one of them is non-zero), which halves the dense rows of the KKT
system.

If the previous command lies outside a bound that was just tightened beyond
one move, the first move's rate bound is widened just enough to reach the
bound (the pressure bounds have priority over the rate limit), so the QP stays
feasible.

Solver
------
OSQP is set up once per structure (``N``, ``alpha``, model, penalty, solver
settings); each step only updates ``q``, ``l`` and ``u`` and warm-starts from
the previous solution, solving to a loose tolerance and polishing (a second,
tight pass when the polish fails, see :class:`MPCSettings`).  ``solve(raise_error=False)`` and an explicit status
check: *solved* is used; *solved inaccurate* is used (and counted) if finite;
anything else holds the previous command and counts a fallback.  Whatever the
solver returns, the command passes a final safety clamp: finite, within the
move bound of ``u(k-1)`` and within ``[u_min, u_max]``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import osqp
from scipy import sparse

from microflu_common.checks import per_line_array
from microflu_plant.simplified_model import DiscreteModel

#: flows inside the cost are in uL/s (see module doc)
from microflu_common.units import UL_S_PER_M3_S  # noqa: E402
_OSQP_INF = 1.0e30
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


@dataclass(frozen=True)
class MPCSettings:
    """Tuning and limits of :class:`MPCController` (SI except where noted).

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
        loop offset-free against model mismatch.  When the measured flows are
        passed to :meth:`MPCController.step`, ``d(k) = d(k-1) + l (y_meas(k) -
        H x_hat(k) - d(k-1))`` with ``l = 1 - exp(-T / tau)`` and the
        augmented state uses ``y(k) = H x_hat(k) + d(k)`` (``d`` held over
        the horizon: an output disturbance).  In steady state ``y(k)`` is the
        measurement, so the integral action of the dU formulation removes any
        offset; ``inf`` gives the paper's ``y(k) = H x_hat(k)`` (offset-free
        only on a perfect model); ``tau = T`` feeds back the raw measurement
        (Wang's formulation, noisiest).  > 0.  Default 1 s: on the reference
        bench it leaves Table 1 within 0.01 uL/s of ``inf`` and removes the
        0.23 uL/s offset that a +20 % line resistance leaves with ``inf``.
    eps_abs, eps_rel, eps_refine, max_iter, polish, time_limit_s :
        OSQP settings (``time_limit_s = 0``: none; ``max_iter`` per attempt).
        Each step first solves to the loose ``eps_abs``/``eps_rel`` and
        polishes: a successful polish solves the KKT system of the identified
        active set exactly (1e-8 relative to an interior-point solution in
        the tests).  If polishing fails, ADMM continues from that iterate to
        ``eps_refine`` and polishes again.  With ``polish=False`` every step
        takes that second pass.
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

    def __post_init__(self):
        if (isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer))
                or self.horizon < 1):
            raise ValueError(f"horizon must be an integer >= 1 (steps), got {self.horizon!r}")
        for name in ("alpha", "soft_penalty", "eps_abs", "eps_rel", "eps_refine"):
            v = getattr(self, name)
            if not _is_number(v) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        v = self.soft_penalty_quadratic
        if not _is_number(v) or not math.isfinite(v) or v < 0:
            raise ValueError(f"soft_penalty_quadratic must be a finite number >= 0, got {v!r}")
        v = self.offset_filter_time_s
        if not _is_number(v) or math.isnan(v) or v <= 0:
            raise ValueError(f"offset_filter_time_s must be > 0 (s; inf = off), got {v!r}")
        if not _is_number(self.time_limit_s) or not self.time_limit_s >= 0:
            raise ValueError(f"time_limit_s must be >= 0 (0 = none), got {self.time_limit_s!r}")
        if (isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer))
                or self.max_iter < 1):
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")

    def replace(self, **changes) -> "MPCSettings":
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass
class MPCStatus:
    """What the last :meth:`MPCController.step` did (for diagnostics).

    ``status`` is OSQP's status string (or ``'not run'``); ``used`` tells
    whether the solution was applied (``False``: the previous command was
    held); ``polished`` whether OSQP's polish succeeded, ``refined``
    whether the step needed the second, tight pass (``refinements`` counts
    them).  ``active`` counts active constraints over the horizon by kind
    (``u_min``, ``u_max``, ``du_min``, ``du_max``, ``y_min``, ``y_max``; an
    output bound counts when the predicted flow is at or beyond it);
    ``active_now`` lists those acting on the applied move, e.g.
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
    slack_max_ul_s: float = 0.0
    active: dict = field(default_factory=dict)
    active_now: tuple = ()
    clamped: bool = False


class MPCController:
    """Offset-free MPC of the paper on a :class:`DiscreteModel` (see module doc).

    Parameters
    ----------
    model : DiscreteModel
        ``F_m (n, n)``, ``G_m (n, p)``, ``H_m (p, n)`` at sample time ``dt``;
        inputs are pressure references (Pa), outputs flows (m^3/s).  As many
        inputs as outputs (one regulator per line) is not required.
    settings : MPCSettings

    Examples
    --------
    >>> ctrl = MPCController(SimplifiedModel(bench).discretize(0.1), MPCSettings())
    >>> u = ctrl.step(x_hat, np.array([1e-9, 2e-9, 3e-9]))        # doctest: +SKIP
    """

    def __init__(self, model: DiscreteModel, settings: MPCSettings | None = None):
        self._model: DiscreteModel | None = None
        self._settings: MPCSettings | None = None
        self.last_status = MPCStatus()
        self._x_prev: np.ndarray | None = None
        self._u_last: np.ndarray | None = None
        #: output-disturbance estimate d(k) (m^3/s), see MPCSettings.offset_filter_time_s
        self.output_disturbance: np.ndarray | None = None
        #: the whole optimal move sequence of the last step (N m,), Pa; None on a fallback
        self.last_du: np.ndarray | None = None
        self.rebuilds = 0
        self.update_settings(settings or MPCSettings(), model=model)

    # ------------------------------------------------------------ properties
    @property
    def model(self) -> DiscreteModel:
        return self._model

    @property
    def settings(self) -> MPCSettings:
        return self._settings

    @property
    def n_states(self) -> int:
        return self._model.f.shape[0]

    @property
    def n_inputs(self) -> int:
        return self._model.g.shape[1]

    @property
    def n_outputs(self) -> int:
        return self._model.h_ctrl.shape[0]

    @property
    def horizon(self) -> int:
        return self._settings.horizon

    @property
    def psi(self) -> np.ndarray:
        """``Psi`` (N p, n + p), outputs in uL/s per SI state / per uL/s."""
        return self._psi

    @property
    def phi(self) -> np.ndarray:
        """``Phi`` (N p, N m) in uL/s per Pa."""
        return self._phi_pa

    # ------------------------------------------------------------ set-up
    @staticmethod
    def _check_model(model: DiscreteModel) -> tuple[int, int, int]:
        f, g, h = (np.asarray(model.f, float), np.asarray(model.g, float),
                   np.asarray(model.h_ctrl, float))
        if f.ndim != 2 or f.shape[0] != f.shape[1]:
            raise ValueError(f"model F must be square (n, n), got shape {f.shape}")
        n = f.shape[0]
        if g.ndim != 2 or g.shape[0] != n:
            raise ValueError(f"model G must have shape ({n}, m) to match F, got {g.shape}")
        if h.ndim != 2 or h.shape[1] != n:
            raise ValueError(f"model H must have shape (p, {n}) to match F, got {h.shape}")
        for name, a in (("F", f), ("G", g), ("H", h)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"model {name} has non-finite entries")
        if not (_is_number(model.dt) and model.dt > 0):
            raise ValueError(f"model dt must be > 0 (s), got {model.dt!r}")
        return n, g.shape[1], h.shape[0]

    def _resolve_bounds(self, s: MPCSettings, m: int, p: int) -> dict:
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

    def update_settings(self, settings: MPCSettings | None = None, *,
                        model: DiscreteModel | None = None, **changes) -> bool:
        """Apply new settings and/or a new model; validated before anything changes.

        ``changes`` are :class:`MPCSettings` fields applied on top of
        ``settings`` (or the current settings).  The prediction matrices and the
        OSQP problem are rebuilt only when ``N``, ``alpha``, the soft penalty,
        the OSQP settings, the sample time or the model change; bounds only
        change the per-step vectors.

        Returns
        -------
        bool
            True if the matrices were rebuilt.

        Raises
        ------
        ValueError
            Invalid settings or model; the controller is left unchanged.
        """
        new = settings if settings is not None else self._settings
        if new is None:
            raise ValueError("no settings given")
        if not isinstance(new, MPCSettings):
            raise ValueError(f"settings must be an MPCSettings, got {type(new).__name__}")
        if changes:
            try:
                new = dataclasses.replace(new, **changes)
            except TypeError as exc:
                raise ValueError(f"unknown MPC setting: {exc}") from None
        new_model = model if model is not None else self._model
        n, m, p = self._check_model(new_model)
        bounds = self._resolve_bounds(new, m, p)

        old_s, old_m = self._settings, self._model
        structural = ("horizon", "alpha", "soft_penalty", "soft_penalty_quadratic", "eps_abs",
                      "eps_rel", "eps_refine", "max_iter", "polish", "time_limit_s")
        rebuild = (old_s is None or old_m is None or model is not None and (
            model is not old_m and not _same_model(model, old_m))
            or any(getattr(new, k) != getattr(old_s, k) for k in structural))
        if rebuild:
            self._build(new_model, new, n, m, p)
            self.rebuilds += 1
            if old_m is not None and (old_m.f.shape != new_model.f.shape
                                      or old_m.g.shape != new_model.g.shape):
                self.reset()
        self._model, self._settings, self._bounds = new_model, new, bounds
        return rebuild

    def _build(self, model: DiscreteModel, s: MPCSettings, n: int, m: int, p: int) -> None:
        fm, gm = np.asarray(model.f, float), np.asarray(model.g, float)
        hm = np.asarray(model.h_ctrl, float) * UL_S_PER_M3_S      # outputs in uL/s
        na = n + p
        fa = np.zeros((na, na))
        fa[:n, :n] = fm
        fa[n:, :n] = hm @ fm
        fa[n:, n:] = np.eye(p)
        ga = np.vstack([gm, hm @ gm])
        ha = np.hstack([np.zeros((p, n)), np.eye(p)])
        big_n = s.horizon
        # Psi and the impulse-response blocks H F^k G
        psi = np.zeros((big_n * p, na))
        markov = []
        fk = np.eye(na)
        for k in range(big_n):
            markov.append(ha @ fk @ ga)                      # H F^k G
            fk = fk @ fa
            psi[k * p:(k + 1) * p] = ha @ fk                 # H F^(k+1)
        phi = np.zeros((big_n * p, big_n * m))
        for i in range(big_n):
            for j in range(i + 1):
                phi[i * p:(i + 1) * p, j * m:(j + 1) * m] = markov[i - j]
        dc = np.abs(hm @ np.linalg.solve(np.eye(n) - fm, gm)) if _invertible(np.eye(n) - fm) \
            else np.abs(markov[-1])
        gain = float(np.max(dc)) if np.max(dc) > 0 else 1.0
        u_scale = 1.0 / gain                                   # Pa per ~1 uL/s
        phi_s = phi * u_scale

        nv, ns = big_n * m, big_n * p
        hess = 2.0 * (phi_s.T @ phi_s + s.alpha * u_scale**2 * np.eye(nv))
        hess = 0.5 * (hess + hess.T)
        # z = [v; s_lo; s_hi]: one dense Phi row block, y + s_lo - s_hi in [y_lo, y_hi]
        p_mat = sparse.block_diag([sparse.csc_matrix(hess),
                                   2.0 * s.soft_penalty_quadratic * sparse.eye(2 * ns)],
                                  format="csc")
        c2 = np.kron(np.tril(np.ones((big_n, big_n))), np.eye(m))
        a_mat = sparse.vstack([
            sparse.hstack([sparse.csc_matrix(c2), sparse.csc_matrix((nv, 2 * ns))]),
            sparse.hstack([sparse.eye(nv), sparse.csc_matrix((nv, 2 * ns))]),
            sparse.hstack([sparse.csc_matrix(phi_s), sparse.eye(ns), -sparse.eye(ns)]),
            sparse.hstack([sparse.csc_matrix((2 * ns, nv)), sparse.eye(2 * ns)]),
        ], format="csc")
        solver = osqp.OSQP()
        nz = nv + 2 * ns
        extra = {"time_limit": float(s.time_limit_s)} if s.time_limit_s > 0 else {}
        solver.setup(sparse.triu(p_mat, format="csc"), np.zeros(nz), a_mat,
                     np.full(a_mat.shape[0], -_OSQP_INF), np.full(a_mat.shape[0], _OSQP_INF),
                     verbose=False, eps_abs=s.eps_abs, eps_rel=s.eps_rel, max_iter=int(s.max_iter),
                     polishing=bool(s.polish), warm_starting=True, polish_refine_iter=10,
                     **extra)
        self._solver = solver
        self._psi, self._phi_pa, self._phi_s = psi, phi, phi_s
        self._c2 = c2
        self._u_scale = u_scale
        self._hm = hm
        self._nv, self._ns = nv, ns
        self._n, self._m, self._p = n, m, p

    # ------------------------------------------------------------ running
    def reset(self) -> None:
        """Forget the previous estimate, command and output disturbance (next
        step starts at rest)."""
        self._x_prev = None
        self._u_last = None
        self.output_disturbance = None

    def augmented_state(self, x_hat: np.ndarray, x_prev: np.ndarray | None = None,
                        disturbance: np.ndarray | None = None) -> np.ndarray:
        """``x(k) = [x_hat - x_prev; H_m x_hat + d]`` with the output in uL/s
        (``d`` in m^3/s, default 0)."""
        dx = np.zeros(self._n) if x_prev is None else x_hat - x_prev
        y = self._hm @ x_hat
        if disturbance is not None:
            y = y + disturbance * UL_S_PER_M3_S
        return np.concatenate([dx, y])

    def _update_disturbance(self, x_hat: np.ndarray, y_meas) -> np.ndarray | None:
        tau = self._settings.offset_filter_time_s
        if y_meas is None or not math.isfinite(tau):
            return self.output_disturbance
        y_meas = np.asarray(y_meas, dtype=float)
        if y_meas.shape != (self._p,) or not np.all(np.isfinite(y_meas)):
            raise ValueError(f"y_meas must be {self._p} finite measured flows (m^3/s), got "
                             f"{y_meas.tolist()}")
        residual = y_meas - self._model.h_ctrl @ x_hat
        if self.output_disturbance is None:
            self.output_disturbance = np.zeros(self._p)
        gain = 1.0 - math.exp(-self._model.dt / tau)
        self.output_disturbance = self.output_disturbance + gain * (
            residual - self.output_disturbance)
        return self.output_disturbance

    def _reference(self, y_ref) -> np.ndarray:
        r = np.asarray(y_ref, dtype=float)
        big_n, p = self.horizon, self._p
        if r.shape == (p,):
            r = np.tile(r, (big_n, 1))
        elif r.shape != (big_n, p):
            raise ValueError(f"y_ref must have shape ({p},) (setpoint held over the horizon) "
                             f"or ({big_n}, {p}) (one row per step k+1..k+N), m^3/s; got "
                             f"{r.shape}")
        if not np.all(np.isfinite(r)):
            raise ValueError(f"y_ref must be finite (m^3/s), got {r.tolist()}")
        return r.reshape(-1) * UL_S_PER_M3_S

    def problem(self, x_hat: np.ndarray, y_ref, u_prev: np.ndarray,
                x_prev: np.ndarray | None = None) -> dict:
        """The QP of one step in physical units, for independent checks.

        Minimise ``dU^T H dU / 2 + f^T dU + rho 1^T s + w s^T s`` subject to the
        bounds below, ``dU`` in Pa, ``s`` in uL/s::

            u_lo <= C2 dU <= u_hi          du_lo <= dU <= du_hi
            Phi dU - s <= y_hi             Phi dU + s >= y_lo        s >= 0

        Returns a dict with ``hessian, gradient, rho, c2, u_lo, u_hi, du_lo,
        du_hi, phi, y_lo, y_hi, rho, w``.
        """
        x_hat, u_prev = self._check_inputs(x_hat, u_prev)
        prob = self._problem(self.augmented_state(x_hat, x_prev), self._reference(y_ref),
                             u_prev)
        prob["hessian"] = 2.0 * (self._phi_pa.T @ self._phi_pa
                                 + self._settings.alpha * np.eye(self._nv))
        prob["gradient"] = 2.0 * self._phi_pa.T @ prob["tracking_error"]
        prob["rho"] = self._settings.soft_penalty
        prob["w"] = self._settings.soft_penalty_quadratic
        prob["c2"] = self._c2
        prob["phi"] = self._phi_pa
        return prob

    def _problem(self, xa: np.ndarray, yd: np.ndarray, u_prev: np.ndarray) -> dict:
        b, big_n = self._bounds, self.horizon
        free = self._psi @ xa                                 # uL/s, dU = 0
        err = free - yd
        du_lo = np.tile(-b["du_max"], big_n)
        du_hi = np.tile(b["du_max"], big_n)
        # pressure bounds before the rate limit: widen the first move just enough
        m = self._m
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

    def _check_inputs(self, x_hat, u_prev) -> tuple[np.ndarray, np.ndarray]:
        x_hat = np.asarray(x_hat, dtype=float)
        if x_hat.shape != (self._n,):
            raise ValueError(f"x_hat must have shape ({self._n},) (the simplified-model "
                             f"state {list(self._model.state_names)}), got {x_hat.shape}")
        if not np.all(np.isfinite(x_hat)):
            raise ValueError(f"x_hat must be finite, got {x_hat.tolist()}")
        if u_prev is None:
            u_prev = self._u_last if self._u_last is not None else np.clip(
                np.zeros(self._m), self._bounds["u_min"], self._bounds["u_max"])
        u_prev = np.asarray(u_prev, dtype=float)
        if u_prev.shape != (self._m,):
            raise ValueError(f"u_prev must have shape ({self._m},) (last pressure "
                             f"references, Pa), got {u_prev.shape}")
        if not np.all(np.isfinite(u_prev)):
            raise ValueError(f"u_prev must be finite (Pa), got {u_prev.tolist()}")
        return x_hat, u_prev

    def step(self, x_hat: np.ndarray, y_ref, u_prev: np.ndarray | None = None,
             y_meas: np.ndarray | None = None) -> np.ndarray:
        """One control step: estimate in, clamped pressure references out.

        Parameters
        ----------
        x_hat : (n,) ndarray
            State estimate ``x_hat(k)`` (SI, order of ``model.state_names``).
        y_ref : (p,) or (N, p) ndarray
            Flow setpoints (m^3/s): held over the horizon, or one row per
            predicted step ``k+1 .. k+N`` (a preview of a known profile).
        u_prev : (m,) ndarray, optional
            The command actually applied at ``k-1`` (Pa); default: this
            controller's last output (``u_min`` clipped zero before the first).
        y_meas : (p,) ndarray, optional
            The measured flows of the same instant (m^3/s), for the
            offset-free output-disturbance filter
            (``MPCSettings.offset_filter_time_s``); ignored when it is inf.

        Returns
        -------
        (m,) ndarray
            ``u(k) = u(k-1) + du(k)`` (Pa gauge), finite, within the move bound
            and ``[u_min, u_max]``.  On a solver failure: ``u(k-1)`` (clamped).
        """
        x_hat, u_prev = self._check_inputs(x_hat, u_prev)
        yd = self._reference(y_ref)
        xa = self.augmented_state(x_hat, self._x_prev,
                                  self._update_disturbance(x_hat, y_meas))
        self._x_prev = x_hat.copy()
        prob = self._problem(xa, yd, u_prev)
        us = self._u_scale
        nv, ns, m = self._nv, self._ns, self._m
        q = np.concatenate([2.0 * self._phi_s.T @ prob["tracking_error"],
                            np.full(2 * ns, self._settings.soft_penalty)])
        lo = np.concatenate([prob["u_lo"] / us, prob["du_lo"] / us,
                             prob["y_lo"], np.zeros(2 * ns)])
        hi = np.concatenate([prob["u_hi"] / us, prob["du_hi"] / us,
                             prob["y_hi"], np.full(2 * ns, _OSQP_INF)])
        lo = np.clip(lo, -_OSQP_INF, _OSQP_INF)
        hi = np.clip(hi, -_OSQP_INF, _OSQP_INF)
        st = self.last_status
        st.steps += 1
        t0 = time.perf_counter()
        self._solver.update(q=q, l=lo, u=hi)
        res = self._solver.solve(raise_error=False)
        iterations = int(res.info.iter)
        st.refined = False
        if res.info.status_val in _SOLVED and res.info.status_polish != 1:
            # polishing did not confirm an active set: go on from this iterate
            # (warm start) to the tight tolerance, then polish again
            sset = self._settings
            self._solver.update_settings(eps_abs=sset.eps_refine, eps_rel=sset.eps_refine)
            res = self._solver.solve(raise_error=False)
            self._solver.update_settings(eps_abs=sset.eps_abs, eps_rel=sset.eps_rel)
            iterations += int(res.info.iter)
            st.refined = True
            st.refinements += 1
        st.solve_time_s = time.perf_counter() - t0
        info = res.info
        st.status, st.status_val, st.iterations = str(info.status), int(info.status_val), \
            iterations
        st.polished = int(info.status_polish) == 1
        ok = info.status_val in _SOLVED
        x = None if res.x is None else np.asarray(res.x, dtype=float)
        if ok and (x is None or x.shape != (nv + 2 * ns,) or not np.all(np.isfinite(x))):
            ok = False
            st.status = f"{st.status} (non-finite solution)"
        if ok:
            if info.status_val == osqp.SolverStatus.OSQP_SOLVED_INACCURATE:
                st.inaccurate += 1
            du = x[:nv] * us
            slack = np.maximum(x[nv:nv + ns], x[nv + ns:])     # s_lo, s_hi
            u = u_prev + du[:m]
            st.objective = float(info.obj_val)
            st.slack_max_ul_s = float(max(0.0, np.max(slack))) if ns else 0.0
            self._record_active(du, u_prev, prob, slack)
            self.last_du = du
        else:
            self.last_du = None
            st.fallbacks += 1
            u = u_prev.copy()
            st.objective = math.nan
            st.active, st.active_now = {}, ()
        st.used = ok
        safe = self.safety_clamp(u, u_prev)
        st.clamped = bool(np.max(np.abs(safe - u)) > 1e-6 * (1.0 + np.max(np.abs(u)))) \
            if np.all(np.isfinite(u)) else True
        self._u_last = safe.copy()
        return safe

    def safety_clamp(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Finite, within ``du_max`` of ``u_prev``, then within ``[u_min, u_max]``
        (the pressure bounds win if they moved past ``u_prev``); a non-finite
        entry holds ``u_prev`` on that line."""
        b = self._bounds
        u = np.where(np.isfinite(u), u, u_prev)
        u = np.clip(u, u_prev - b["du_max"], u_prev + b["du_max"])
        return np.clip(u, b["u_min"], b["u_max"])

    def _record_active(self, du: np.ndarray, u_prev: np.ndarray, prob: dict,
                       slack: np.ndarray) -> None:
        b, m, p, big_n = self._bounds, self._m, self._p, self.horizon
        u_traj = (np.tile(u_prev, big_n) + self._c2 @ du).reshape(big_n, m)
        du_t = du.reshape(big_n, m)
        y_pred = (prob["free_response"] + self._phi_pa @ du).reshape(big_n, p)
        tol_u = 1e-6 * np.maximum(1.0, b["u_max"] - b["u_min"])
        tol_du = 1e-6 * b["du_max"]
        tol_y = 1e-6
        y_lo = b["y_min"] * UL_S_PER_M3_S
        y_hi = b["y_max"] * UL_S_PER_M3_S
        masks = {
            "u_min": u_traj <= b["u_min"] + tol_u,
            "u_max": u_traj >= b["u_max"] - tol_u,
            "du_min": du_t <= -b["du_max"] + tol_du,
            "du_max": du_t >= b["du_max"] - tol_du,
            "y_min": y_pred <= y_lo + tol_y,
            "y_max": y_pred >= y_hi - tol_y,
        }
        st = self.last_status
        st.active = {k: int(np.count_nonzero(v)) for k, v in masks.items()}
        now = []
        for k in ("u_min", "u_max", "du_min", "du_max"):
            now += [f"{k}[{i}]" for i in np.flatnonzero(masks[k][0])]
        for k in ("y_min", "y_max"):
            now += [f"{k}[{i}]" for i in np.flatnonzero(masks[k][0])]
        st.active_now = tuple(now)


def _invertible(a: np.ndarray) -> bool:
    try:
        return np.linalg.cond(a) < 1e12
    except np.linalg.LinAlgError:
        return False


def _same_model(a: DiscreteModel, b: DiscreteModel) -> bool:
    return (a.dt == b.dt and np.shape(a.f) == np.shape(b.f) and np.shape(a.g) == np.shape(b.g)
            and np.shape(a.h_ctrl) == np.shape(b.h_ctrl) and np.array_equal(a.f, b.f)
            and np.array_equal(a.g, b.g) and np.array_equal(a.h_ctrl, b.h_ctrl)
            and np.array_equal(a.h_meas, b.h_meas))
