"""
The filter's measurement plausibility gate (a pure core, no rclpy).

A flow-meter sample is *rejected* -- predicted over, never used to update the
filter, never used downstream -- when

* **bounds**: a line reads above the meter's range (``|q| > flow_range``) or
  below ``-flow_tolerance`` (the bench's flows only go forward; a few noise
  sigmas of zero-flow noise are tolerated);
* **stamp**: its stamp lies more than ``stamp_tolerance`` away from the
  node's clock.  Two time bases, decided by the first sample checked (and
  again after :meth:`MeasurementGate.forget_time_base`, which the node calls
  when the filter resets on a stamp going back): if it is within the
  tolerance of the clock, the stream runs on the node's clock (a live graph,
  a lockstep simulation) and a stamp beyond the tolerance either way is
  rejected; otherwise (a bag replayed into a filter on the wall clock, at any
  rate) the stream has its own time base and only a *jump ahead* is
  rejected: a stamp more than the tolerance ahead of the last plausible
  stamp plus the node-clock time since it (a stamp going back is the
  timeline's reset).  A clock of 0 (simulated time not started) is not
  checked;
* **innovation**: its normalised innovation squared
  ``NIS = nu^T S^-1 nu`` (``nu = y - H x_pred``, ``S = H P_pred H^T + R``) is
  above the chi-square quantile ``nis_quantile`` for the measurement
  dimension (the NIS of a consistent filter is chi-square with ``p`` degrees
  of freedom).

:class:`MeasurementGate` counts rejections by kind and the current run of
consecutive rejections; a run of ``error_run`` or more is the ERROR state
(``kalman_node`` then stops publishing its estimate, so the controllers'
staleness supervisors hold).  In that state a sample that passes bounds and
stamp but fails only the innovation test is *re-acquired* (the filter's
covariance is widened and the sample used): after a long prediction the
filter, not the meter, is the likely culprit, and without this a gate could
lock itself out for good.

*Re-synchronisation.*  A run of ``resync_run`` samples rejected by the
innovation test alone (bounds and stamps plausible) is not a faulty meter
but a model that no longer explains the rig (a drifted or unidentified
regulator, a changed viscosity): every sample of a sustained mismatch fails
the test.  The next such sample is used with the covariance widened, as in
re-acquisition, and counted (:attr:`MeasurementGate.resyncs`); the gate is
then in *mismatch* (WARN in the diagnostics): samples that fail only the
innovation test are used by the plain update, as without the test, until
``error_run`` samples in a row pass it again (and the window below is
consistent).  The filter follows the meters with a WARN instead of
predicting over most samples, reaching ERROR, withholding its estimate and
stopping the loop.  Runs that contain a bounds, stamp or unreadable
rejection still make ERROR.

A model that is only a little off (a 10 % viscosity change: a steady
innovation of two or three noise sigmas) fails the test now and then, never
``resync_run`` times in a row; rejecting just those samples, the tail on
one side, biases the filter and everything downstream of the gate (the
MPC's offset filter reads only used samples): 0.06-0.08 uL/s of steady
offset in the measured case.  So the gate also keeps the flow NIS of the
last ``consistency_window`` tested samples: for a consistent filter their
mean is chi-square with ``n_flows x window`` degrees of freedom over the
window, and a mean above that distribution's ``nis_quantile`` quantile
(:meth:`GateSettings.window_nis_max`) makes the next innovation rejection a
re-synchronisation, and holds the mismatch until the window passes again.

Measured pressures.  With the regulators' read-back among the measurements
(rows after the ``n_flows`` flows, ``NaN`` = not measured) the *pressure
part* of a sample is judged on its own, and only it is dropped (set to NaN:
the sample's flows are still used):

* **bounds**: a read-back outside ``pressure_range_pa`` (the bench's limits
  widened by a margin) is dropped, per line;
* **innovation**: the NIS of the pressure rows alone (the marginal
  ``nu_p^T S_pp^-1 nu_p``, chi-square with as many degrees of freedom as
  read-backs measured this sample) above the ``nis_quantile`` quantile drops
  them all.

The flows' innovation test is then the marginal NIS of the flow rows, with
``n_flows`` degrees of freedom: the same test, on the same prediction, as
a filter without read-backs.  A sample whose flows it rejects still updates
the filter with its read-backs (the flow rows left out): a hydraulic mismatch
that trips the flow test says nothing against the pressure sensors, and
without them the regulator states would be predicted over on the model that
is wrong.  Pressure-part rejections are counted apart
(:attr:`MeasurementGate.pressure_rejected`); they never make a run of
rejected samples (the sample is used).

Examples
--------
>>> g = MeasurementGate(GateSettings(flow_range_m3_s=2e-8, flow_tolerance_m3_s=1e-9,
...                                  nis_max=30.0, stamp_tolerance_ns=10**9, error_run=3))
>>> g.plausible(np.array([1e-9, -5e-9]), 0, 0)
'line 2 reads -5 uL/s, below -1 uL/s (flows only go forward)'

"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from microflu_common.plausibility import flow_problem, stamp_problem

from . import timeline as tl

from microflu_common.topics import REJECTED_FRAME_ID  # noqa: E402,F401 (the contract's marker)

BOUNDS, STAMP, NIS, UNREADABLE = "bounds", "stamp", "nis", "unreadable"
KINDS = (BOUNDS, STAMP, NIS, UNREADABLE)
#: why a sample's pressure part was dropped
PRESSURE_KINDS = (BOUNDS, NIS, UNREADABLE)


@functools.lru_cache(maxsize=64)
def nis_threshold(quantile: float, dimension: int) -> float:
    """
    The chi-square ``quantile`` for ``dimension`` degrees of freedom
    (``inf`` for ``quantile == 1``: the innovation test is off).

    Raises
    ------
    ValueError
        ``quantile`` outside ``(0, 1]`` or ``dimension < 1``.

    """
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"nis_gate_quantile must be in (0, 1] (1 = off), got {quantile}")
    if dimension < 1:
        raise ValueError(f"the measurement dimension must be >= 1, got {dimension}")
    return math.inf if quantile == 1.0 else float(chi2.ppf(quantile, dimension))


def read_back(values, names, expected_names) -> tuple[np.ndarray, str]:
    """
    The pressure read-backs (``flow_rates.effort``, Pa) in the order of
    ``expected_names``, NaN where not finite: ``(p, '')``; all NaN with no
    reason for an empty field (a meter-only sample), all NaN with the reason
    for a wrong length or names (same rules as the flows: empty ``names`` =
    line order).
    """
    n = len(expected_names)
    nan = np.full(n, np.nan)
    if len(values) == 0:
        return nan, ""
    if len(values) != n:
        return nan, (f"pressure read-back 'effort' has {len(values)} values, expected 0 or {n} "
                     f"(one per line: {list(expected_names)})")
    p = np.asarray(values, dtype=float)
    if len(names):
        if len(names) != n or set(names) != set(expected_names):
            return nan, (f"pressure read-back: names {list(names)} do not match the bench lines "
                         f"{list(expected_names)}")
        order = {name: k for k, name in enumerate(names)}
        p = p[[order[name] for name in expected_names]]
    return np.where(np.isfinite(p), p, np.nan), ""


@dataclass(frozen=True)
class GateSettings:
    """
    The gate's limits, SI.

    Attributes
    ----------
    flow_range_m3_s : float
        Largest plausible ``|q|`` of a line (the meter's range), m^3/s.
    flow_tolerance_m3_s : float
        Most negative plausible flow is ``-flow_tolerance_m3_s``.
    nis_max : float
        NIS above which a sample is rejected (``inf`` = no innovation test).
    stamp_tolerance_ns : int
        Largest plausible ``|stamp - now|`` (ns).
    error_run : int
        Consecutive rejections that make the ERROR state (>= 1).
    n_flows : int or None
        Flow rows at the start of a sample; the rows after them are pressure
        read-backs, Pa (None: every row is a flow).
    pressure_range_pa : (float, float)
        Plausible read-backs (Pa gauge), both ends included.
    nis_quantile : float or None
        Chi-square quantile of the pressure part's innovation test, whose
        dimension changes with the sample (None or 1: no test).
    resync_run : int
        Consecutive innovation-only rejections after which the next one is
        used with a widened covariance (0: never; then below ``error_run``).
    consistency_window : int
        Samples whose mean flow NIS is tested (:meth:`window_nis_max`); a
        failed window re-synchronises like ``resync_run`` (0: no window test).

    """

    flow_range_m3_s: float
    flow_tolerance_m3_s: float
    nis_max: float
    stamp_tolerance_ns: int
    error_run: int
    n_flows: int | None = None
    pressure_range_pa: tuple[float, float] = (-math.inf, math.inf)
    nis_quantile: float | None = None
    resync_run: int = 0
    consistency_window: int = 0

    def window_nis_max(self) -> float:
        """
        Mean flow NIS over ``consistency_window`` samples above which the
        filter is inconsistent (``inf``: no window test).
        """
        w = self.consistency_window
        if not w or self.nis_quantile is None or self.n_flows is None:
            return math.inf
        return nis_threshold(self.nis_quantile, w * self.n_flows) / w

    @staticmethod
    def resync_ok(resync_run: int, error_run: int) -> bool:
        """The rule on ``resync_run``: 0 (off) or in ``[1, error_run - 1]``."""
        return resync_run == 0 or 1 <= resync_run < error_run

    def pressure_nis_max(self, dimension: int) -> float:
        """NIS above which the pressure part (``dimension`` read-backs) is dropped."""
        if self.nis_quantile is None:
            return math.inf
        return nis_threshold(self.nis_quantile, dimension)

    def __post_init__(self):
        if not (self.flow_range_m3_s > 0 and self.flow_tolerance_m3_s >= 0):
            raise ValueError(f"need flow_range > 0 and flow_tolerance >= 0 (m^3/s), got "
                             f"{self.flow_range_m3_s}, {self.flow_tolerance_m3_s}")
        if not self.nis_max > 0:
            raise ValueError(f"nis_max must be > 0, got {self.nis_max}")
        if not (self.stamp_tolerance_ns > 0 and self.error_run >= 1):
            raise ValueError(f"need stamp_tolerance_ns > 0 and error_run >= 1, got "
                             f"{self.stamp_tolerance_ns}, {self.error_run}")
        if not self.resync_ok(self.resync_run, self.error_run):
            raise ValueError(f"resync_run must be 0 (off) or in [1, error_run - 1] = "
                             f"[1, {self.error_run - 1}] (a run reaches ERROR at error_run), "
                             f"got {self.resync_run}")
        if self.consistency_window < 0:
            raise ValueError(f"consistency_window must be >= 0 samples (0 = off), got "
                             f"{self.consistency_window}")
        lo, hi = self.pressure_range_pa
        if not lo < hi:
            raise ValueError(f"pressure_range_pa must be (low, high) with low < high (Pa), "
                             f"got {self.pressure_range_pa}")


class MeasurementGate:
    """
    Decides which samples the filter uses and keeps the counts.

    Parameters
    ----------
    settings : GateSettings
        May be replaced (attribute ``settings``) for live retuning.

    Attributes
    ----------
    rejected : dict
        Rejections by kind (:data:`KINDS`), since the start.
    run : int
        Current run of consecutive rejections.
    longest_run : int
        Longest run so far.
    reacquisitions : int
        Samples used although they failed the innovation test (ERROR state).
    nis_run : int
        Innovation-test rejections at the end of the current run.
    resyncs : int
        Samples used with a widened covariance after ``resync_run``
        innovation-only rejections (a model mismatch, not a meter fault).
    mismatch : bool
        After a re-synchronisation, until ``error_run`` samples in a row
        pass the innovation test.
    mismatch_samples : int
        Samples used in mismatch although they failed the innovation test.
    last_reason : str
        Why the last rejected sample was rejected.
    nis_rejected_max : float
        Largest NIS of a sample rejected by the innovation test.
    pressure_rejected : dict
        Samples whose pressure part (or a line of it, for bounds) was
        dropped, by kind (:data:`PRESSURE_KINDS`).
    last_pressure_reason : str
        Why the last pressure part was dropped.

    """

    def __init__(self, settings: GateSettings):
        self.settings = settings
        self.rejected = {kind: 0 for kind in KINDS}
        self.run = 0
        self.longest_run = 0
        self.reacquisitions = 0
        self.nis_run = 0
        self.resyncs = 0
        self.mismatch = False
        self.mismatch_samples = 0
        self._consistent = 0                          # samples in a row passing the NIS test
        self._window: deque = deque()                 # flow NIS of the last samples tested
        self._mismatch_reported = 0
        self.last_reason = ""
        self.nis_rejected_max = float("nan")
        self._verdict = ("accept", float("nan"))    # of the last step, for settle
        self.time_base: str | None = None            # "clock" | "stream", None: undecided
        self._ref: tuple[int, int] | None = None    # (stamp, clock) of the last plausible
        self._reported = 0                           # total_rejected at the last health
        self.pressure_rejected = {kind: 0 for kind in PRESSURE_KINDS}
        self.last_pressure_reason = ""
        self._pressure_reported = 0

    @property
    def in_error(self) -> bool:
        """True while the current run of rejections is ``error_run`` or longer."""
        return self.run >= self.settings.error_run

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())

    def forget_time_base(self) -> None:
        """Decide the stamps' time base again at the next sample."""
        self.time_base, self._ref = None, None

    def expected_stamp(self, now_ns: int) -> int:
        """The node clock ``now_ns`` on the stamps' time base."""
        if self.time_base == "stream" and self._ref is not None:
            return self._ref[0] + now_ns - self._ref[1]
        return now_ns

    def stamp_plausible(self, stamp_ns: int, now_ns: int) -> str:
        """
        '' if ``stamp_ns`` is plausible at node-clock ``now_ns`` (see the
        module: the time bases), else the reason.
        """
        tol = self.settings.stamp_tolerance_ns
        if now_ns == 0:
            return ""
        if self.time_base is None:
            self.time_base = "clock" if abs(stamp_ns - now_ns) <= tol else "stream"
        expected = self.expected_stamp(now_ns)
        what = "the clock" if self.time_base == "clock" else "the stream's time"
        reason = stamp_problem(stamp_ns, expected, tol, what=what,
                               behind_ok=self.time_base == "stream")
        if not reason:
            self._ref = (stamp_ns, now_ns)
        return reason

    def bounds_plausible(self, y: np.ndarray) -> str:
        """
        '' if every flow of ``y`` (m^3/s) is within the meter's range and
        above ``-flow_tolerance``, else the reason naming the first line
        (:func:`microflu_common.plausibility.flow_problem`, the rule the PI
        baseline applies too).
        """
        s = self.settings
        return flow_problem(y, flow_range_m3_s=s.flow_range_m3_s,
                            flow_tolerance_m3_s=s.flow_tolerance_m3_s)

    def flows_of(self, y: np.ndarray) -> np.ndarray:
        """The flow part of a sample."""
        n = self.settings.n_flows
        return y if n is None else y[:n]

    def pressure_rows(self, y: np.ndarray) -> np.ndarray:
        """Indices of the pressure rows of a sample (empty without read-backs)."""
        n = self.settings.n_flows
        return np.arange(len(y))[(len(y) if n is None else n):]

    def reject_pressures(self, kind: str, reason: str) -> None:
        """Count a dropped pressure part (or line) of ``kind`` (:data:`PRESSURE_KINDS`)."""
        if kind not in self.pressure_rejected:
            raise ValueError(f"unknown pressure rejection kind '{kind}', expected one of "
                             f"{PRESSURE_KINDS}")
        self.pressure_rejected[kind] += 1
        self.last_pressure_reason = reason

    def screen_pressures(self, y: np.ndarray) -> np.ndarray:
        """
        ``y`` with the read-backs outside ``pressure_range_pa`` set to NaN
        (counted once per sample, the reason naming the first line).
        """
        rows = self.pressure_rows(y)
        lo, hi = self.settings.pressure_range_pa
        p = y[rows]
        bad = ~np.isnan(p) & ((p < lo) | (p > hi))
        if not bad.any():
            return y
        y = y.copy()
        y[rows[bad]] = np.nan
        i = int(np.flatnonzero(bad)[0])
        self.reject_pressures(BOUNDS, f"line {i + 1} pressure read-back {p[i]:.6g} Pa outside "
                                      f"the plausible [{lo:g}, {hi:g}] Pa")
        return y

    def plausible(self, y: np.ndarray, stamp_ns: int, now_ns: int) -> str:
        """Bounds, then stamp: '' if both pass, else the first reason."""
        return self.bounds_plausible(y) or self.stamp_plausible(stamp_ns, now_ns)

    def nis_verdict(self, nis: float) -> str:
        """
        For a sample that passed bounds and stamp: ``'accept'``,
        ``'reject'`` (NIS above the threshold), ``'reacquire'`` (above it,
        but in the ERROR state), ``'resync'`` (above it after ``resync_run``
        innovation-only rejections; these two use the sample with a widened
        covariance) or ``'mismatch'`` (above it in mismatch: plain update).
        """
        if not nis > self.settings.nis_max:      # NaN (no prediction) accepts
            return "accept"
        if self.in_error:
            return "reacquire"
        if self.mismatch:
            return "mismatch"
        k = self.settings.resync_run
        return "resync" if (k and self.nis_run >= k) or self.window_inconsistent() else "reject"

    def window_inconsistent(self) -> bool:
        """True once the mean flow NIS of a full window is above its quantile."""
        w = self.settings.consistency_window
        return bool(w) and len(self._window) >= w and (
            sum(self._window) / len(self._window) > self.settings.window_nis_max())

    def observe_nis(self, nis: float) -> None:
        """Count the flow NIS of a tested sample into the window (NaN: not tested)."""
        if not math.isfinite(nis):
            return
        self._window.append(nis)
        while len(self._window) > self.settings.consistency_window:
            self._window.popleft()

    def nis_reason(self, nis: float) -> str:
        return f"NIS {nis:.4g} above the gate {self.settings.nis_max:.4g}"

    def reject(self, kind: str, reason: str, nis: float = float("nan")) -> None:
        """Count a rejected sample of ``kind`` (one of :data:`KINDS`)."""
        if kind not in self.rejected:
            raise ValueError(f"unknown rejection kind '{kind}', expected one of {KINDS}")
        self.rejected[kind] += 1
        self.run += 1
        self.longest_run = max(self.longest_run, self.run)
        self.last_reason = reason
        self.nis_run = self.nis_run + 1 if kind == NIS else 0
        if kind == NIS and not nis <= self.nis_rejected_max:
            self.nis_rejected_max = float(nis)

    def accept(self, verdict: str = "accept") -> None:
        """Count a used sample of ``verdict`` (:meth:`nis_verdict`; ends a run of rejections)."""
        self.run = self.nis_run = 0
        self.reacquisitions += int(verdict == "reacquire")
        self.resyncs += int(verdict == "resync")
        self.mismatch_samples += int(verdict == "mismatch")
        self._consistent = self._consistent + 1 if verdict == "accept" else 0
        if verdict == "resync":
            self.mismatch = True
        elif self._consistent >= self.settings.error_run and not self.window_inconsistent():
            self.mismatch = False

    # ------------------------------------------------------------ the node's steps
    def screen(self, y: np.ndarray | None, stamp_ns: int, now_ns: int,
               last_stamp_ns: int | None, period_ns: int) -> tuple:
        """
        Bounds and stamp of a sample read at node-clock ``now_ns``.

        Returns ``(y, stamp_ns, kind, reason)``: ``y`` None and ``kind`` one
        of :data:`KINDS` if rejected (``kind`` '' if plausible).  A sample
        with an implausible stamp is placed on the sample grid: the multiple
        of ``period_ns`` after ``last_stamp_ns`` nearest the expected stamp
        (:meth:`expected_stamp`; at least one period on; the expected stamp
        itself without a last sample).  ``y`` None
        on input (unreadable) is handed back as :data:`UNREADABLE`.
        """
        if y is None:
            return None, stamp_ns, UNREADABLE, ""
        reason, kind = self.bounds_plausible(self.flows_of(y)), BOUNDS
        if not reason:
            reason, kind = self.stamp_plausible(stamp_ns, now_ns), STAMP
            if reason:
                now = self.expected_stamp(now_ns)
                stamp_ns = now if last_stamp_ns is None else last_stamp_ns + max(
                    1, round((now - last_stamp_ns) / period_ns)) * period_ns
        if not reason:
            return self.screen_pressures(y), stamp_ns, "", ""
        return None, stamp_ns, kind, "implausible: " + reason

    def step(self, kf, u: np.ndarray, y: np.ndarray | None, p_widen: np.ndarray) -> str:
        """
        One filter step of a sample that passed :meth:`screen`: predict
        with ``u``, then update with ``y`` unless the innovation test
        rejects it; re-acquire (widen by ``p_widen``, then update) in the
        ERROR state.  ``kf`` is a :class:`~microflu_estimator.kalman.KalmanFilter`.
        Returns the verdict (``'accept'`` also for ``y`` None), kept for
        :meth:`settle`.
        """
        kf.predict(u)
        self._verdict = ("accept", float("nan"))
        if y is not None:
            y = self._pressure_innovation(kf, y)
            nis = kf.innovation_nis(y, np.arange(len(self.flows_of(y))))
            self.observe_nis(nis)
            self._verdict = (self.nis_verdict(nis), nis)
            if self._verdict[0] in ("reacquire", "resync"):
                kf.widen(p_widen)
            if self._verdict[0] != "reject":
                kf.update(y)
            elif self._has_pressures(y):      # the read-backs are still evidence
                y = y.copy()
                y[:len(self.flows_of(y))] = np.nan
                kf.update(y)
        return self._verdict[0]

    def _has_pressures(self, y: np.ndarray) -> bool:
        return bool(np.any(~np.isnan(y[self.pressure_rows(y)])))

    def carry_out(self, kf, ev, p0: np.ndarray) -> bool:
        """
        Carry out a :class:`~microflu_estimator.timeline.Event` that is the
        filter's (step through the gate, predict, update, reset to ``p0``);
        whether it was one (the others are the node's).
        """
        if ev.kind == tl.STEP:
            self.step(kf, ev.u, ev.y, p0)
        elif ev.kind == tl.PREDICT:
            kf.predict(ev.u)
        elif ev.kind == tl.UPDATE:
            kf.update(ev.y)
        elif ev.kind == tl.RESET:
            kf.reset(p0=p0)
            self.forget_time_base()
        else:
            return False
        return True

    def _pressure_innovation(self, kf, y: np.ndarray) -> np.ndarray:
        """
        ``y`` without its pressure part if that part fails its own
        innovation test (dimension = read-backs measured).
        """
        rows = self.pressure_rows(y)
        dim = int(np.count_nonzero(~np.isnan(y[rows])))
        if dim == 0:
            return y
        limit = self.settings.pressure_nis_max(dim)
        if math.isinf(limit):
            return y
        nis = kf.innovation_nis(y, rows)
        if not nis > limit:
            return y
        self.reject_pressures(NIS, f"pressure NIS {nis:.4g} above the gate {limit:.4g} "
                                   f"({dim} read-backs)")
        y = y.copy()
        y[rows] = np.nan
        return y

    def settle(self, kind: str, reason: str) -> str:
        """
        Count the sample whose estimate is due: rejected with ``kind``
        (from :meth:`screen`) or by the verdict of the last :meth:`step`, or
        used.  Returns the final kind ('' = used).
        """
        verdict, nis = self._verdict
        self._verdict = ("accept", float("nan"))
        if not kind and verdict == "reject":
            kind, reason = NIS, "implausible: " + self.nis_reason(nis)
        if kind:
            self.reject(kind, reason, nis)
        else:
            self.accept(verdict)
        return kind

    def health(self) -> tuple[int, str] | None:
        """
        ``(level, message)`` for the diagnostics (1 = WARN: rejections, or
        dropped pressure parts, since the last call, 2 = ERROR: a run of
        ``error_run``), None if nothing was rejected since the last call.
        """
        new = self.total_rejected - self._reported
        self._reported = self.total_rejected
        total_p = sum(self.pressure_rejected.values())
        new_p, self._pressure_reported = total_p - self._pressure_reported, total_p
        used = self.resyncs + self.mismatch_samples
        new_m, self._mismatch_reported = used - self._mismatch_reported, used
        if self.in_error:
            return 2, (f"{self.run} consecutive measurements rejected, no estimate "
                       f"published: {self.last_reason}")
        if new_m or self.mismatch:
            return 1, (f"model mismatch: {new_m} samples used although the model could not "
                       f"explain them (NIS above the gate {self.settings.nis_max:.4g}; "
                       f"re-synchronised {self.resyncs} times after "
                       f"{self.settings.resync_run} in a row; {new} rejected); identify the "
                       "rig or run the adaptive MPC")
        if new:
            return 1, f"{new} measurements rejected (predicted over): {self.last_reason}"
        if new_p:
            return 1, (f"{new_p} pressure read-backs rejected (flows used): "
                       f"{self.last_pressure_reason}")
        return None

    def values(self) -> dict:
        """The counters for the diagnostics' key/values."""
        return {**{f"rejected_{kind}": n for kind, n in self.rejected.items()},
                "rejection_run": self.run, "rejection_run_longest": self.longest_run,
                "reacquisitions": self.reacquisitions, "resyncs": self.resyncs,
                "mismatch": self.mismatch, "mismatch_samples": self.mismatch_samples,
                "nis_rejected_max": self.nis_rejected_max, "nis_gate": self.settings.nis_max,
                **{f"pressure_rejected_{kind}": n for kind, n in self.pressure_rejected.items()}}


class NisWindow:
    """
    The NIS of the samples used since the diagnostics last took them: of
    the whole measurement, of its flow rows and of its pressure rows (each
    chi-square with its own dimension for a consistent filter, so each mean
    should be near its expected value, the mean dimension).
    """

    PARTS = ("", "flow_", "pressure_")

    def __init__(self):
        self._nis: dict[str, list[float]] = {}
        self._dims: dict[str, list[int]] = {}
        self.take()

    def add(self, kf, n_flows: int) -> None:
        """The last update of ``kf`` (flows = its first ``n_flows`` rows)."""
        parts = ((float(kf.last_nis), int(kf.last_rows.size)), kf.nis_of(range(n_flows)),
                 kf.nis_of(range(n_flows, kf.n_outputs)))
        for part, (nis, dim) in zip(self.PARTS, parts):
            if dim:
                self._nis[part].append(nis)
                self._dims[part].append(dim)

    def take(self) -> dict:
        """
        ``nis_mean``, ``nis_expected``, ``nis_flow_mean``, ... since the
        last call (NaN where there was none), and forget them.
        """
        out = {}
        for part in self.PARTS:
            nis, dims = self._nis.get(part, []), self._dims.get(part, [])
            out[f"nis_{part}mean"] = float(np.mean(nis)) if nis else float("nan")
            out[f"nis_{part}expected"] = float(np.mean(dims)) if dims else float("nan")
            out[f"nis_{part}samples"] = len(nis)
        self._nis = {part: [] for part in self.PARTS}
        self._dims = {part: [] for part in self.PARTS}
        return out
