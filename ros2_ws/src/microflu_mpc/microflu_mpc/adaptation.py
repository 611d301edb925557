"""
Online identification of the regulator models ``u -> P_reg`` (pure, no ROS).

Per line, a recursive prediction-error estimate of the line's regulator in
the bench file's continuous form ``g u = P + c1 P' + ... + cn P^(n)`` (``n``
= the bench file's order, so the filter's and the MPC's state layout stays),
parametrised by the log time scales ``theta_k = ln tau_k``, ``tau_k =
c_k^(1/k)`` (and ``ln g`` when the gain is estimated):

* **predictor**: the pressure ``P_hat(k)`` one step ahead, from the measured
  pressures ``P(k-1..k-n)`` and the commands ``u(k-1..k-n)`` (held over each
  period, as the regulator sees them), by the zero-order-hold discretisation
  of the current estimate (:func:`zoh_arx`), and by the estimate with each
  parameter nudged (the finite-difference gradient ``psi = dP_hat / dtheta``);
* **recursive least squares** (:mod:`microflu_mpc.rls`) on the linearised
  error ``P(k) - P_hat(k) ~ psi^T (theta - theta_hat)`` with forgetting: a
  Gauss-Newton step per excited sample.  With ``n`` structured parameters
  instead of the ``2n`` of a free ARX model it stays well conditioned when a
  regulator is fast at 10 Hz (a free ARX fit's poles are then barely
  determined, and its conversion to the continuous form jumps); a simulated
  (output-error) predictor was tried and, started from a nominal model five
  times too slow, went the wrong way in closed loop.

Guards, in order:

* **excitation**: a sample updates the estimate only if, over the last
  ``window_s``, the command moves had an RMS of at least
  ``min_command_variation_pa`` *and* the mean squared sensitivity
  ``|psi|^2`` (kPa^2) is at least ``min_information`` (a quiet loop moves
  nothing; with forgetting it would otherwise wind the covariance up);
* **how far**: each ``tau_k`` is held within ``[tau_k^file / max_ratio,
  tau_k^file * max_ratio]``, the gain within ``[1 / max_ratio_gain,
  max_ratio_gain]`` (a projection after each update);
* **stability**: an update whose model fails
  :func:`microflu_common.regulator_model.is_stable` (Routh-Hurwitz) is undone;
* **how fast**: the model in force moves towards the estimate by at most
  ``max_rate_per_s * T`` in every ``ln tau_k`` (and ``ln g``) per sample;
* **rebuild**: when the model in force has moved by more than
  ``rebuild_threshold`` (relative, in any time scale or the gain) from the one
  the prediction model was last built with, at most once per
  ``min_rebuild_interval_s`` and only if stable,
  :meth:`RegulatorAdaptation.rebuild_due` says so; the caller rebuilds
  (:func:`adapted_model`) and calls :meth:`RegulatorAdaptation.commit`.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from microflu_common.regulator_model import RegulatorModel, is_stable
from microflu_plant.bench import Bench
from microflu_plant.simplified_model import (SimplifiedModel,  # noqa: F401 (re-export)
                                             adapted_model)

from .rls import RecursiveLeastSquares

#: pressures in kPa inside the estimator
PA_SCALE = 1.0e3
#: samples in the excitation window before the first update
MIN_WINDOW_SAMPLES = 5
#: finite-difference step of the gradient (in ln units)
GRADIENT_STEP = 1.0e-3
#: the predictor is re-linearised when the estimate moved this far (ln units)
RELINEARIZE = 0.02


@dataclass(frozen=True)
class AdaptationSettings:
    """Tuning of :class:`RegulatorAdaptation` (module doc for the meaning)."""

    forgetting: float = 0.99
    prior_covariance: float = 2.0
    window_s: float = 2.0
    min_command_variation_pa: float = 200.0
    min_information: float = 1.0e-3
    max_ratio: float = 10.0
    max_ratio_gain: float = 1.5
    max_rate_per_s: float = 5.0
    rebuild_threshold: float = 0.05
    min_rebuild_interval_s: float = 0.3
    estimate_gain: bool = False

    def __post_init__(self):
        checks = (("forgetting", 0.0 < self.forgetting <= 1.0, "in (0, 1]"),
                  ("prior_covariance", self.prior_covariance > 0, "> 0"),
                  ("window_s", self.window_s > 0, "> 0 s"),
                  ("min_command_variation_pa", self.min_command_variation_pa >= 0, ">= 0 Pa"),
                  ("min_information", self.min_information >= 0, ">= 0 kPa^2"),
                  ("max_ratio", self.max_ratio >= 1, ">= 1"),
                  ("max_ratio_gain", self.max_ratio_gain >= 1, ">= 1"),
                  ("max_rate_per_s", self.max_rate_per_s > 0, "> 0 1/s"),
                  ("rebuild_threshold", self.rebuild_threshold >= 0, ">= 0"),
                  ("min_rebuild_interval_s", self.min_rebuild_interval_s >= 0, ">= 0 s"))
        for name, ok, expected in checks:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
                raise ValueError(f"adaptation setting {name} must be finite and {expected}, "
                                 f"got {value!r}")

    def replace(self, **changes) -> "AdaptationSettings":
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------ conversions
def time_scales(coefficients) -> np.ndarray:
    """``tau_k = c_k^(1/k)`` (s) of ``c1..cn``."""
    c = np.asarray(coefficients, float)
    return c ** (1.0 / np.arange(1, c.size + 1))


def coefficients_of(tau) -> tuple[float, ...]:
    """``c_k = tau_k^k``: the inverse of :func:`time_scales`."""
    t = np.asarray(tau, float)
    return tuple(float(v) for v in t ** np.arange(1, t.size + 1))


def zoh_arx(coefficients, dt: float, gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """
    ``(a, b)`` with ``P(k) = -sum a_i P(k-i) + sum b_i u(k-i)``: the exact
    zero-order-hold discretisation of ``gain / (1 + c1 s + ... + cn s^n)``.

    From the poles ``s_i`` and the step response's residues (a few
    microseconds, against a matrix exponential's hundreds):
    ``A(q) = prod(1 - z_i q)``, ``B(q) = g A(q) + (1 - q) sum r_i prod_{j != i}
    (1 - z_j q)`` with ``z_i = exp(s_i T)``, ``q = z^-1``.  Repeated poles are
    split by a relative 1e-7 (an error far below the pressure noise).
    """
    c = np.asarray(coefficients, float)
    s = np.roots(np.append(c[::-1], 1.0))
    for i in range(1, s.size):              # split repeated poles
        while np.min(np.abs(s[i] - s[:i])) < 1e-7 * abs(s[i]):
            s[i] *= 1.0 + 1e-7 * i
    z = np.exp(s * dt)
    prod_s = np.prod(-s)
    a_poly = np.array([1.0 + 0j])
    for zi in z:                              # ascending powers of q
        a_poly = np.convolve(a_poly, [1.0, -zi])
    num = gain * a_poly
    for i, si in enumerate(s):
        others = np.delete(s, i)
        r = gain * prod_s / (si * np.prod(si - others))
        rest = np.array([1.0 + 0j])
        for zj in np.exp(others * dt):
            rest = np.convolve(rest, [1.0, -zj])
        num = num + np.convolve([1.0, -1.0], r * rest)
    n = c.size
    return np.real(a_poly[1:n + 1]), np.real(num[1:n + 1])


# ------------------------------------------------------------------ one line
class _RunningMean:
    """Mean of the last ``size`` values, in O(1) per value."""

    def __init__(self, size: int):
        self.size = int(size)
        self._values: collections.deque = collections.deque()
        self._sum = 0.0

    def add(self, v: float) -> None:
        self._values.append(v)
        self._sum += v
        if len(self._values) > self.size:
            self._sum -= self._values.popleft()

    @property
    def count(self) -> int:
        return len(self._values)

    @property
    def mean(self) -> float:
        return max(self._sum, 0.0) / len(self._values) if self._values else 0.0


class LineAdaptation:
    """
    Estimator, guards and the model in force of one line (module doc).

    Attributes
    ----------
    model : RegulatorModel
        The model in force (rate-limited, bounded, stable).
    used : RegulatorModel
        The model the prediction model was last built with.
    updates, rejected : int
        Excited samples that updated the estimate; updates undone (unstable).
    excitation_pa, information : float
        The last sample's command-move RMS over the window (Pa) and mean
        squared sensitivity (kPa^2).

    """

    def __init__(self, coefficients, dt: float, settings: AdaptationSettings):
        self.nominal = RegulatorModel(1.0, tuple(float(c) for c in coefficients))
        self.order = self.nominal.order
        self.dt = float(dt)
        self._log_ref = np.log(time_scales(self.nominal.coefficients))
        self.model = self.used = self.nominal
        self.dirty = False                  # the model in force changed since the commit
        self.updates = self.rejected = 0
        self.excitation_pa, self.information = 0.0, 0.0
        self._pending = None                # (psi, err) measure() left for learn()
        self.settings = None
        self.configure(settings)

    def configure(self, settings: AdaptationSettings) -> None:
        """
        New guards; a change of ``estimate_gain`` restarts the estimate from
        the model in force.
        """
        old, self.settings = self.settings, settings
        window = max(int(round(settings.window_s / self.dt)), 2)
        self._win = [_RunningMean(window) for _ in range(3)]    # du^2, |psi|^2, err^2
        if old is None or old.estimate_gain != settings.estimate_gain:
            theta = np.log(time_scales(self.model.coefficients))
            if settings.estimate_gain:
                theta = np.r_[theta, math.log(self.model.gain)]
            self.rls = RecursiveLeastSquares(theta, settings.prior_covariance,
                                             settings.forgetting)
            self._ready, self._pending = False, None    # a pending psi has the old size
            self._discretize()
        self.rls.forgetting, self.rls.p0 = settings.forgetting, settings.prior_covariance

    # ---------------------------------------------------------------- estimate
    def _split(self, theta) -> tuple[float, tuple[float, ...]]:
        n = self.order
        gain = math.exp(theta[n]) if theta.size > n else 1.0
        return gain, coefficients_of(np.exp(theta[:n]))

    def _discretize(self) -> None:
        """
        ARX form ``ab = [a; b]`` of the estimate and its Jacobian
        ``d ab / d theta`` (finite differences), the linearisation point of the
        predictor; redone when the estimate has moved by ``RELINEARIZE`` (in
        ln units) since, so most samples cost a few dot products.
        """
        theta = self.rls.theta.copy()
        thetas = [theta] + [theta + GRADIENT_STEP * e for e in np.eye(theta.size)]
        ab = np.array([np.concatenate(zoh_arx(c, self.dt, g))
                       for g, c in (self._split(t) for t in thetas)])
        self._ab0, self._theta0 = ab[0], theta
        self._jac = ((ab[1:] - ab[0]) / GRADIENT_STEP).T        # (2n, n_params)
        self._jac_cols = self._jac.T.tolist()
        self._ab = self._ab0.tolist()

    def _relinearize(self) -> None:
        """
        ``[a; b]`` of the current estimate, from the linearisation (plain
        floats: the per-sample path uses no numpy, a few microseconds).
        """
        d = self.rls.theta - self._theta0
        if np.max(np.abs(d)) > RELINEARIZE:
            self._discretize()
        else:
            self._ab = (self._ab0 + self._jac @ d).tolist()

    def observe(self, p: float, u_prev: float) -> bool:
        """
        Sample ``k``: measured pressure ``p`` (Pa) and the command applied
        over ``[k-1, k)`` (Pa), :meth:`measure` then :meth:`learn`.  True if
        the estimate was updated.
        """
        self.measure(p, u_prev)
        return self.learn()

    def measure(self, p: float, u_prev: float) -> bool:
        """
        The cheap half of :meth:`observe` (plain floats, a few microseconds):
        the one-step prediction of sample ``k``, its error into the window
        (:attr:`fit_error_pa`), the excitation check.  True if the sample
        excites: :meth:`learn` then updates the estimate with it.
        """
        self._pending = None
        if not (math.isfinite(p) and math.isfinite(u_prev)):
            self._ready = False
            return False
        p, u = p / PA_SCALE, u_prev / PA_SCALE
        if not self._ready:              # start the predictors at rest here
            self._hist_p, self._hist_u = [p] * self.order, [u] * self.order
            self._ready = True
            return False
        du = u - self._hist_u[0]
        self._hist_u = [u] + self._hist_u[:-1]
        reg = [-v for v in self._hist_p] + self._hist_u     # [-P(k-1..), u(k-1..)]
        pred = sum(a * r for a, r in zip(self._ab, reg))
        psi = [sum(j * r for j, r in zip(col, reg)) for col in self._jac_cols]
        self._hist_p = [p] + self._hist_p[:-1]
        err = p - pred
        for w, v in zip(self._win, (du * du, sum(v * v for v in psi), err * err)):
            w.add(v)
        if self._excited():
            self._pending = (psi, err)
        return self._pending is not None

    def learn(self) -> bool:
        """
        The costly half (numpy, and now and then a re-linearisation): the
        Gauss-Newton / RLS update on the sample :meth:`measure` found
        exciting, the guards, the model in force.  True if updated.  It must
        run before the next :meth:`measure` (whose prediction it moves).
        """
        pending, self._pending = self._pending, None
        if pending is None:
            return False
        psi, err = np.asarray(pending[0]), pending[1]
        before = self.rls.theta.copy()
        self.rls.update(psi, err + float(psi @ before))
        self._project()
        if not is_stable(self._split(self.rls.theta)[1]):
            self.rls.theta = before
            self.rejected += 1
            return False
        self.updates += 1
        self._relinearize()
        self._accept()
        return True

    @property
    def fit_error_pa(self) -> float:
        """
        RMS of the one-step pressure prediction error over the window (Pa):
        about the read-back noise when the model fits.
        """
        return math.sqrt(self._win[2].mean) * PA_SCALE

    def _excited(self) -> bool:
        s = self.settings
        self.excitation_pa = math.sqrt(self._win[0].mean) * PA_SCALE
        self.information = self._win[1].mean
        return (self._win[0].count >= min(self._win[0].size, MIN_WINDOW_SAMPLES)
                and self.excitation_pa >= s.min_command_variation_pa
                and self.information >= s.min_information)

    def _project(self) -> None:
        s, n, theta = self.settings, self.order, self.rls.theta
        lim = math.log(s.max_ratio)
        theta[:n] = np.clip(theta[:n], self._log_ref - lim, self._log_ref + lim)
        if theta.size > n:
            theta[n] = float(np.clip(theta[n], -math.log(s.max_ratio_gain),
                                     math.log(s.max_ratio_gain)))

    def candidate(self) -> RegulatorModel:
        """The current estimate (bounded and stable)."""
        gain, c = self._split(self.rls.theta)
        return RegulatorModel(gain, c)

    def _accept(self) -> None:
        cand = self.candidate()
        step = self.settings.max_rate_per_s * self.dt
        now = np.log(np.append(self.model.gain, time_scales(self.model.coefficients)))
        want = np.log(np.append(cand.gain, time_scales(cand.coefficients)))
        new = np.exp(now + np.clip(want - now, -step, step))
        c = coefficients_of(new[1:])
        if is_stable(c):
            self.model = RegulatorModel(float(new[0]), c)
            self.dirty = True

    def commit(self) -> None:
        """The model in force is now in use."""
        self.used = self.model
        self.dirty = False

    def moved(self) -> float:
        """
        Largest relative change of a time scale or the gain of the model in
        force against the one in use.
        """
        a = np.append(self.model.gain, time_scales(self.model.coefficients))
        b = np.append(self.used.gain, time_scales(self.used.coefficients))
        return float(np.max(np.abs(np.log(a / b))))


# ------------------------------------------------------------------ all lines
class RegulatorAdaptation:
    """
    One :class:`LineAdaptation` per line of ``bench`` at sample time ``dt``.

    Attributes
    ----------
    rebuilds : int
        Commits (prediction-model rebuilds) so far.

    """

    def __init__(self, bench: Bench, dt: float, settings: AdaptationSettings | None = None):
        self.bench = bench
        self.dt = float(dt)
        self.settings = settings or AdaptationSettings()
        self.lines = [LineAdaptation(c, dt, self.settings) for c in bench.regulators]
        self.rebuilds = 0
        self._since_rebuild_s = math.inf

    def configure(self, settings: AdaptationSettings) -> None:
        self.settings = settings
        for line in self.lines:
            line.configure(settings)

    def observe(self, p_meas, u_prev) -> None:
        """
        Sample ``k``: measured regulator pressures (Pa; NaN where unknown)
        and the commands applied over ``[k-1, k)`` (Pa): :meth:`measure`,
        then :meth:`learn`.
        """
        self.measure(p_meas, u_prev)
        self.learn()

    def measure(self, p_meas, u_prev) -> None:
        """
        The cheap half of :meth:`observe` on every line
        (:meth:`LineAdaptation.measure`: the fit errors are current after it).
        """
        p, u = np.asarray(p_meas, float), np.asarray(u_prev, float)
        if p.shape != (len(self.lines),) or u.shape != p.shape:
            raise ValueError(f"regulator pressures {p.shape} and commands {u.shape} must "
                             f"have one entry per line ({len(self.lines)},)")
        self._since_rebuild_s += self.dt
        for line, pi, ui in zip(self.lines, p, u):
            line.measure(float(pi), float(ui))

    def learn(self) -> None:
        """The costly half of :meth:`observe` on every line (:meth:`LineAdaptation.learn`)."""
        for line in self.lines:
            line.learn()

    @property
    def models(self) -> list[RegulatorModel]:
        """The models in force."""
        return [line.model for line in self.lines]

    def fits(self, tolerance_pa: float) -> bool:
        """Every line's one-step prediction error is within ``tolerance_pa``."""
        return all(line.fit_error_pa <= tolerance_pa for line in self.lines)

    def rebuild_due(self) -> bool:
        """
        The models in force moved enough from those in use, are stable, and
        the last rebuild is old enough (module doc).
        """
        s = self.settings
        return (self._since_rebuild_s >= s.min_rebuild_interval_s
                and any(line.dirty and line.moved() > math.log1p(s.rebuild_threshold)
                        for line in self.lines)
                and all(is_stable(m.coefficients) for m in self.models))

    def commit(self) -> list[RegulatorModel]:
        """The models in force are now in use (after a rebuild); returns them."""
        for line in self.lines:
            line.commit()
        self.rebuilds += 1
        self._since_rebuild_s = 0.0
        return self.models

    def diagnostics(self) -> dict:
        """Per-line coefficients, excitation and counters (key -> value)."""
        out = {}
        for name, line in zip(self.bench.line_names, self.lines):
            m = line.model
            out[f"{name}.coefficients"] = ", ".join(f"{c:.4g}" for c in m.coefficients)
            out[f"{name}.gain"] = round(m.gain, 4)
            out[f"{name}.excitation_pa"] = round(line.excitation_pa, 1)
            out[f"{name}.information_kpa2"] = f"{line.information:.3g}"
            out[f"{name}.fit_error_pa"] = round(line.fit_error_pa, 1)
            out[f"{name}.updates"] = line.updates
            out[f"{name}.rejected"] = line.rejected
        out["model_rebuilds"] = self.rebuilds
        return out
