"""
A fast, accurate integrator for the full model, and the simulated bench.

The full model is a causal chain: regulators (linear, driven by ``u``) ->
air ducts (nonlinear, driven by ``P_reg``) -> liquid network (linear, driven by
``P_res``).  The air only ever lags the regulator by a few pascal, so the
integrator writes ``P_res = P_reg + d`` and treats the lag ``d`` as an input:

* regulators + liquid: one linear system in ``[u, d]``, discretised **exactly**
  (zero-order hold in ``u``, which is what a pressure command is, and first-
  order hold in ``d``) from one matrix exponential per step length;
* air: backward Euler on ``Pres' = RT/V mdot(P_reg, Pres)`` with Newton on the
  analytic derivative (L-stable, so the microsecond air modes cost nothing).

Each sub-step is a few small matrix-vector products, so a 0.1 s sample costs
well under a millisecond; ``scripts/bench_plant.py`` compares it with scipy's
Radau on the same right-hand side.  The liquid network is integrated without
any truncation error; the only approximations are the hold on the lag ``d``
(a few Pa) and backward Euler on the air (tested against Radau to 1e-4).
"""

from __future__ import annotations

import math

import numpy as np

from .full_model import FullModel
from .linear import foh_discretize

DEFAULT_MAX_SUBSTEP_S = 0.02
_NEWTON_ITERATIONS = 30
_NEWTON_TOL_PA = 1.0e-7


def _solve_air_step(air, h_gain: float, p_reg: float, p_old: float, lag_old: float) -> float:
    """
    Backward-Euler air step of one line: solve ``p - p_old = h RT/V mdot(p_reg, p)``.

    The residual is increasing in ``p`` and changes sign between ``p_old`` and
    ``p_reg``, so Newton is safeguarded by bisection on that bracket (plain
    Newton oscillates on the square-root law far from the root).  The first
    guess keeps the previous lag, which is right to a fraction of a pascal in
    a ramp.  Scalar code: for a handful of lines it is several times faster
    than numpy on length-3 arrays.
    """
    lo, hi = (p_old, p_reg) if p_old <= p_reg else (p_reg, p_old)
    p = min(max(p_reg + lag_old, lo), hi)
    for _ in range(_NEWTON_ITERATIONS):
        mdot, _, dres = air.line_mass_flow(p_reg, p)
        resid = p - p_old - h_gain * mdot
        if resid < 0.0:
            lo = p
        elif resid > 0.0:
            hi = p
        else:
            return p
        p_new = p - resid / (1.0 - h_gain * dres)
        if not lo < p_new < hi:
            p_new = 0.5 * (lo + hi)
        if abs(p_new - p) < _NEWTON_TOL_PA:
            return p_new
        p = p_new
    return p


class FullModelIntegrator:
    """
    Advances the full model's state under piecewise-constant references.

    Parameters
    ----------
    model : FullModel
    max_substep_s : float
        Longest sub-step; an interval is split into equal sub-steps no longer
        than this.

    Notes
    -----
    The discretisations are cached per sub-step length, so a node that
    always advances by its sample period computes them once.

    """

    def __init__(self, model: FullModel, max_substep_s: float = DEFAULT_MAX_SUBSTEP_S):
        if not max_substep_s > 0:
            raise ValueError(f"max_substep_s must be > 0, got {max_substep_s}")
        self.model = model
        self.max_substep_s = float(max_substep_s)
        n = model.n_states
        res = model.idx_p_res
        self._keep = np.setdiff1d(np.arange(n), res)
        keep = self._keep
        pos = {s: k for k, s in enumerate(keep)}
        self._reg_in_keep = np.array([pos[s] for s in model.idx_p_reg])
        a = model.a_linear
        # P_res = P_reg + d substituted into the rows that read P_res
        self._a = a[np.ix_(keep, keep)].copy()
        coupling = a[np.ix_(keep, res)]
        for i, col in enumerate(self._reg_in_keep):
            self._a[:, col] += coupling[:, i]
        self._b_u = model.b[keep]
        self._b_d = coupling
        self._cache: dict[float, tuple[np.ndarray, ...]] = {}
        self.x = np.zeros(n)

    def _discretisation(self, h: float) -> tuple[np.ndarray, ...]:
        key = round(h, 12)
        if key not in self._cache:
            self._cache[key] = foh_discretize(self._a, self._b_u, self._b_d, h)
        return self._cache[key]

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Set the state (default: at rest with zero gauge pressure everywhere)."""
        if x0 is None:
            self.x = np.zeros(self.model.n_states)
            return
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.model.n_states,):
            raise ValueError(f"x0 must have shape ({self.model.n_states},), got {x0.shape}")
        self.x = x0.copy()

    def advance(self, u: np.ndarray, duration: float) -> np.ndarray:
        """Hold references ``u`` (Pa gauge) for ``duration`` s; return the state."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.model.n_inputs,):
            raise ValueError(f"u must have shape ({self.model.n_inputs},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"u must be finite, got {u}")
        if duration < 0:
            raise ValueError(f"duration must be >= 0, got {duration}")
        if duration == 0:
            return self.x.copy()
        steps = max(1, math.ceil(duration / self.max_substep_s - 1e-9))
        h = duration / steps
        f, g_u, g_d0, g_d1 = self._discretisation(h)
        model = self.model
        keep, res, reg = self._keep, model.idx_p_res, self._reg_in_keep
        air, gain = model.air, model.air_gain
        y = self.x[keep]
        p_res = self.x[res]
        d = p_res - y[reg]
        forced = g_u @ u
        g_d_held = g_d0 - g_d1
        h_gain = (h * gain).tolist()
        for _ in range(steps):
            y_known = f @ y + forced + g_d_held @ d
            p_reg = y_known[reg]
            p_res = np.array([_solve_air_step(air, hg, pr, po, lag) for hg, pr, po, lag
                              in zip(h_gain, p_reg.tolist(), p_res.tolist(), d.tolist())])
            d = p_res - p_reg
            y = y_known + g_d1 @ d
        self.x[keep] = y
        self.x[res] = p_res
        return self.x.copy()


class SimulatedBench:
    """
    The full plant plus noisy flow meters: what the regulators and sensors
    of the real rig would give.

    Parameters
    ----------
    model : FullModel
    noise_std_m3_s : float
        Standard deviation of the additive Gaussian flow-meter noise.
    seed : int
        Seed of the noise generator; a given seed and command sequence always
        give the same measurements.
    max_substep_s : float
        See :class:`FullModelIntegrator`.
    pressure_noise_std_pa : float
        Standard deviation (Pa) of the additive Gaussian noise on the
        regulator pressure read-back; drawn from a generator of its own
        (seeded ``(seed, 1)``), so the flow-noise draws are the same whatever
        this value, and 0 leaves the pressures exact.

    """

    def __init__(self, model: FullModel, noise_std_m3_s: float, seed: int = 0,
                 max_substep_s: float = DEFAULT_MAX_SUBSTEP_S, *,
                 pressure_noise_std_pa: float = 0.0):
        if noise_std_m3_s < 0:
            raise ValueError(f"noise_std_m3_s must be >= 0, got {noise_std_m3_s}")
        if not pressure_noise_std_pa >= 0:
            raise ValueError(f"pressure_noise_std_pa must be >= 0, got {pressure_noise_std_pa}")
        self.model = model
        self.integrator = FullModelIntegrator(model, max_substep_s)
        self.noise_std = float(noise_std_m3_s)
        self.pressure_noise_std = float(pressure_noise_std_pa)
        self.seed = int(seed)
        self.time_s = 0.0
        self._seed_generators(self.seed)

    def _seed_generators(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.pressure_rng = np.random.default_rng((seed, 1))

    def reset(self, seed: int | None = None) -> None:
        self.integrator.reset()
        self._seed_generators(self.seed if seed is None else seed)
        self.time_s = 0.0

    @property
    def state(self) -> np.ndarray:
        return self.integrator.x.copy()

    def advance(self, u: np.ndarray, duration: float) -> np.ndarray:
        """Hold ``u`` for ``duration`` s and return the true state."""
        x = self.integrator.advance(u, duration)
        self.time_s += duration
        return x

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Noisy line flows (m^3/s) and the regulator pressures (Pa gauge)."""
        x = self.integrator.x
        q = self.model.measured_flows(x)
        noise = self.rng.normal(0.0, self.noise_std, q.shape) if self.noise_std > 0 else 0.0
        p = self.model.regulator_pressures(x).copy()
        if self.pressure_noise_std > 0:
            p += self.pressure_rng.normal(0.0, self.pressure_noise_std, p.shape)
        return q + noise, p


class RealTimePacer:
    """
    Caps a simulation at ``factor`` simulated seconds per wall second.

    The sample at simulated time ``t`` is due at wall time

    .. math:: w(t) = w_0 + (t - t_0) / f

    where ``(t_0, w_0)`` is the anchor: the start, a change of ``f``, or the
    last time the simulation fell behind.  A step that comes due more than one
    sample period (in wall time) late re-anchors at the present, so a slow
    step is never followed by a burst of catch-up steps: ``f`` is a cap on
    the pace, not an average to make up.  ``f = 0`` means no pacing (every
    step is due at once), which is what a lockstep experiment wants.

    Parameters
    ----------
    factor : float
        Simulated seconds per wall second, ``>= 0``; 1 = real time.
    period_s : float
        Sample period of the simulation (s), ``> 0``.

    """

    def __init__(self, factor: float, period_s: float):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a finite number > 0, got {period_s}")
        self.period_s = float(period_s)
        self.factor = self._checked(factor)
        self.anchor_sim_s = 0.0
        self.anchor_wall_s: float | None = None
        self.reanchors = 0

    @staticmethod
    def _checked(factor: float) -> float:
        if not (math.isfinite(factor) and factor >= 0):
            raise ValueError("real-time factor must be a finite number >= 0 (0 = as fast as "
                             f"possible, 1 = real time), got {factor}")
        return float(factor)

    def start(self, sim_s: float, wall_s: float) -> None:
        """Anchor the schedule: simulated time ``sim_s`` is now (``wall_s``)."""
        self.anchor_sim_s, self.anchor_wall_s = float(sim_s), float(wall_s)

    def set_factor(self, factor: float, sim_s: float, wall_s: float) -> None:
        """Change the pace from now on (re-anchors at ``sim_s``, ``wall_s``)."""
        self.factor = self._checked(factor)
        self.start(sim_s, wall_s)

    def _due_at(self, sim_s: float, caller: str) -> float:
        if self.anchor_wall_s is None:
            raise ValueError(f"RealTimePacer.start() must be called before {caller}()")
        return self.anchor_wall_s + (sim_s - self.anchor_sim_s) / self.factor

    def seconds_until(self, sim_s: float, wall_s: float) -> float:
        """
        Wall seconds from ``wall_s`` until the sample at ``sim_s`` is due
        (0 if it is due now or unpaced).
        """
        if self.factor == 0.0:
            return 0.0
        return max(0.0, self._due_at(sim_s, "seconds_until") - wall_s)

    def due(self, sim_s: float, wall_s: float) -> bool:
        """
        Whether the sample at simulated time ``sim_s`` may be taken at
        wall time ``wall_s``; re-anchors when it is over a period late.
        """
        if self.factor == 0.0:
            return True
        due_at = self._due_at(sim_s, "due")
        if wall_s < due_at:
            return False
        if wall_s - due_at > self.period_s / self.factor:
            self.reanchors += 1
            self.start(sim_s, wall_s)
        return True
