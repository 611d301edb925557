"""The filter's measurement plausibility gate (a pure core, no rclpy).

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

Examples
--------
>>> g = MeasurementGate(GateSettings(flow_range_m3_s=2e-8, flow_tolerance_m3_s=1e-9,
...                                  nis_max=30.0, stamp_tolerance_ns=10**9, error_run=3))
>>> g.plausible(np.array([1e-9, -5e-9]), 0, 0)
'line 2 reads -5 uL/s, below -1 uL/s (flows only go forward)'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from microflu_common.plausibility import flow_problem, stamp_problem

from microflu_common.topics import REJECTED_FRAME_ID  # noqa: E402,F401 (the contract's marker)

BOUNDS, STAMP, NIS, UNREADABLE = "bounds", "stamp", "nis", "unreadable"
KINDS = (BOUNDS, STAMP, NIS, UNREADABLE)


def nis_threshold(quantile: float, dimension: int) -> float:
    """The chi-square ``quantile`` for ``dimension`` degrees of freedom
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


@dataclass(frozen=True)
class GateSettings:
    """The gate's limits, SI.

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
    """
    flow_range_m3_s: float
    flow_tolerance_m3_s: float
    nis_max: float
    stamp_tolerance_ns: int
    error_run: int

    def __post_init__(self):
        if not (self.flow_range_m3_s > 0 and self.flow_tolerance_m3_s >= 0):
            raise ValueError(f"need flow_range > 0 and flow_tolerance >= 0 (m^3/s), got "
                             f"{self.flow_range_m3_s}, {self.flow_tolerance_m3_s}")
        if not self.nis_max > 0:
            raise ValueError(f"nis_max must be > 0, got {self.nis_max}")
        if not (self.stamp_tolerance_ns > 0 and self.error_run >= 1):
            raise ValueError(f"need stamp_tolerance_ns > 0 and error_run >= 1, got "
                             f"{self.stamp_tolerance_ns}, {self.error_run}")


class MeasurementGate:
    """Decides which samples the filter uses and keeps the counts.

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
    last_reason : str
        Why the last rejected sample was rejected.
    nis_rejected_max : float
        Largest NIS of a sample rejected by the innovation test.
    """

    def __init__(self, settings: GateSettings):
        self.settings = settings
        self.rejected = {kind: 0 for kind in KINDS}
        self.run = 0
        self.longest_run = 0
        self.reacquisitions = 0
        self.last_reason = ""
        self.nis_rejected_max = float("nan")
        self._verdict = ("accept", float("nan"))    # of the last step, for settle
        self.time_base: str | None = None            # "clock" | "stream", None: undecided
        self._ref: tuple[int, int] | None = None    # (stamp, clock) of the last plausible
        self._reported = 0                           # total_rejected at the last health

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
        """'' if ``stamp_ns`` is plausible at node-clock ``now_ns`` (see the
        module: the time bases), else the reason."""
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
        """'' if every flow of ``y`` (m^3/s) is within the meter's range and
        above ``-flow_tolerance``, else the reason naming the first line
        (:func:`microflu_common.plausibility.flow_problem`, the rule the PI
        baseline applies too)."""
        s = self.settings
        return flow_problem(y, flow_range_m3_s=s.flow_range_m3_s,
                            flow_tolerance_m3_s=s.flow_tolerance_m3_s)

    def plausible(self, y: np.ndarray, stamp_ns: int, now_ns: int) -> str:
        """Bounds, then stamp: '' if both pass, else the first reason."""
        return self.bounds_plausible(y) or self.stamp_plausible(stamp_ns, now_ns)

    def nis_verdict(self, nis: float) -> str:
        """For a sample that passed bounds and stamp: ``'accept'``,
        ``'reject'`` (NIS above the threshold) or ``'reacquire'`` (above it,
        but in the ERROR state: use it with a widened covariance)."""
        if not nis > self.settings.nis_max:      # NaN (no prediction) accepts
            return "accept"
        return "reacquire" if self.in_error else "reject"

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
        if kind == NIS and not nis <= self.nis_rejected_max:
            self.nis_rejected_max = float(nis)

    def accept(self, reacquired: bool = False) -> None:
        """Count a used sample (ends a run of rejections)."""
        self.run = 0
        if reacquired:
            self.reacquisitions += 1

    # ------------------------------------------------------------ the node's steps
    def screen(self, y: np.ndarray | None, stamp_ns: int, now_ns: int,
               last_stamp_ns: int | None, period_ns: int) -> tuple:
        """Bounds and stamp of a sample read at node-clock ``now_ns``.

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
        reason, kind = self.bounds_plausible(y), BOUNDS
        if not reason:
            reason, kind = self.stamp_plausible(stamp_ns, now_ns), STAMP
            if reason:
                now = self.expected_stamp(now_ns)
                stamp_ns = now if last_stamp_ns is None else last_stamp_ns + max(
                    1, round((now - last_stamp_ns) / period_ns)) * period_ns
        if not reason:
            return y, stamp_ns, "", ""
        return None, stamp_ns, kind, "implausible: " + reason

    def step(self, kf, u: np.ndarray, y: np.ndarray | None, p_widen: np.ndarray) -> str:
        """One filter step of a sample that passed :meth:`screen`: predict
        with ``u``, then update with ``y`` unless the innovation test
        rejects it; re-acquire (widen by ``p_widen``, then update) in the
        ERROR state.  ``kf`` is a :class:`~microflu_estimator.kalman.KalmanFilter`.
        Returns the verdict (``'accept'`` also for ``y`` None), kept for
        :meth:`settle`."""
        kf.predict(u)
        self._verdict = ("accept", float("nan"))
        if y is not None:
            nis = kf.innovation_nis(y)
            self._verdict = (self.nis_verdict(nis), nis)
            if self._verdict[0] == "reacquire":
                kf.widen(p_widen)
            if self._verdict[0] != "reject":
                kf.update(y)
        return self._verdict[0]

    def settle(self, kind: str, reason: str) -> str:
        """Count the sample whose estimate is due: rejected with ``kind``
        (from :meth:`screen`) or by the verdict of the last :meth:`step`, or
        used.  Returns the final kind ('' = used)."""
        verdict, nis = self._verdict
        self._verdict = ("accept", float("nan"))
        if not kind and verdict == "reject":
            kind, reason = NIS, "implausible: " + self.nis_reason(nis)
        if kind:
            self.reject(kind, reason, nis)
        else:
            self.accept(reacquired=verdict == "reacquire")
        return kind

    def health(self) -> tuple[int, str] | None:
        """``(level, message)`` for the diagnostics (1 = WARN: rejections
        since the last call, 2 = ERROR: a run of ``error_run``), None if
        nothing was rejected since the last call."""
        new = self.total_rejected - self._reported
        self._reported = self.total_rejected
        if self.in_error:
            return 2, (f"{self.run} consecutive measurements rejected, no estimate "
                       f"published: {self.last_reason}")
        if new:
            return 1, f"{new} measurements rejected (predicted over): {self.last_reason}"
        return None

    def values(self) -> dict:
        """The counters for the diagnostics' key/values."""
        return {**{f"rejected_{kind}": n for kind, n in self.rejected.items()},
                "rejection_run": self.run, "rejection_run_longest": self.longest_run,
                "reacquisitions": self.reacquisitions,
                "nis_rejected_max": self.nis_rejected_max, "nis_gate": self.settings.nis_max}
