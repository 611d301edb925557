"""
diagnostic_updater's conventions and topic checks, rclpy-free.

The rclpy side is :class:`microflu_common.ros_edge.Diagnostics`; this module
holds what it computes, with the semantics, messages and keys of ROS 2
``diagnostic_updater`` (``_update_functions.py``, ``_publisher.py``,
``_diagnostic_status_wrapper.py``, Jazzy), so that ``rqt_robot_monitor``,
``diagnostic_aggregator`` and a lab's own scripts read them as they read any
ROS driver's:

* status names are ``"<node name>: <task>"`` (:func:`status_name`);
* :class:`FrequencyStatus` -- events per second over a sliding window of the
  last ``window_size`` updates, WARN outside ``[min (1 - tolerance),
  max (1 + tolerance)]``, ERROR without events in the window;
* :class:`TimeStampStatus` -- delay ``now - stamp`` of the events since the
  last update, ERROR outside ``[min_acceptable, max_acceptable]`` or on a zero
  stamp, WARN without data;
* :class:`TopicStatus` -- both merged into one ``"<topic> topic status"``
  task (diagnostic_updater's ``TopicDiagnostic`` / ``CompositeDiagnosticTask``
  with ``mergeSummary``);
* :class:`QuantileWindow` -- a quantile over a bounded window of *every*
  sample (e.g. every MPC solve), not of 1 Hz snapshots;
* :func:`startup_status` -- the level of a node still waiting for its first
  input: OK during a start-up grace period, then WARN.

Times are seconds on the clock the node runs on (sim time in a sim run):
the caller passes ``now_s``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

OK, WARN, ERROR, STALE = 0, 1, 2, 3

#: seconds a node may wait for its first input before it says so with WARN
STARTUP_GRACE_S = 10.0


def status_name(node_name: str, task: str) -> str:
    """diagnostic_updater's name: ``"mpc: flow controller"``."""
    return f"{node_name}: {task}"


@dataclass
class Summary:
    """A level, a message and ordered key-values (a DiagnosticStatusWrapper)."""

    level: int = OK
    message: str = ""
    values: dict = field(default_factory=dict)

    def merge(self, level: int, message: str) -> None:
        """
        ``mergeSummary``: the higher level wins; messages of the same kind
        (both OK or both not OK) are joined with ``'; '``.
        """
        if (level > OK) == (self.level > OK):
            self.message = f"{self.message}; {message}" if self.message else message
        elif level > self.level:
            self.message = message
        self.level = max(self.level, level)


class FrequencyStatus:
    """
    diagnostic_updater's FrequencyStatus on ``[min_hz, max_hz]``
    (``max_hz=None``: no upper bound).
    """

    def __init__(self, min_hz: float, max_hz: float | None = None, *, tolerance: float = 0.1,
                 window_size: int = 5, now_s: float = 0.0):
        if window_size < 1:
            raise ValueError(f"window_size must be >= 1, got {window_size}")
        self.min_hz, self.max_hz, self.tolerance = min_hz, max_hz, tolerance
        self.window_size = window_size
        self.clear(now_s)

    def clear(self, now_s: float) -> None:
        """Reset the statistics."""
        self.count = 0
        self._times = [now_s] * self.window_size
        self._seq = [0] * self.window_size
        self._index = 0

    def tick(self) -> None:
        """One event."""
        self.count += 1

    def run(self, now_s: float) -> Summary:
        """The status of the window that ends now (and move the window on)."""
        events = self.count - self._seq[self._index]
        window = now_s - self._times[self._index]
        freq = events / window if window > 0 else (math.inf if events else 0.0)
        self._seq[self._index], self._times[self._index] = self.count, now_s
        self._index = (self._index + 1) % self.window_size
        lo = self.min_hz * (1 - self.tolerance)
        hi = None if self.max_hz is None else self.max_hz * (1 + self.tolerance)
        if events == 0:
            s = Summary(ERROR, "No events recorded.")
        elif freq < lo:
            s = Summary(WARN, "Frequency too low.")
        elif hi is not None and freq > hi:
            s = Summary(WARN, "Frequency too high.")
        else:
            s = Summary(OK, "Desired frequency met")
        v = s.values
        v["Events in window"] = f"{events:d}"
        v["Events since startup"] = f"{self.count:d}"
        v["Duration of window (s)"] = f"{window:f}"
        v["Actual frequency (Hz)"] = f"{freq:f}"
        if self.max_hz is not None and self.min_hz == self.max_hz:
            v["Target frequency (Hz)"] = f"{self.min_hz:f}"
        if self.min_hz > 0:
            v["Minimum acceptable frequency (Hz)"] = f"{lo:f}"
        if hi is not None:
            v["Maximum acceptable frequency (Hz)"] = f"{hi:f}"
        return s


class TimeStampStatus:
    """
    diagnostic_updater's TimeStampStatus: delays ``now - stamp`` in
    ``[min_acceptable, max_acceptable]`` seconds.
    """

    def __init__(self, min_acceptable: float = -1.0, max_acceptable: float = 5.0):
        self.min_acceptable, self.max_acceptable = min_acceptable, max_acceptable
        self.early_count = self.late_count = self.zero_count = 0
        self._reset()

    def _reset(self) -> None:
        self.zero_seen, self.deltas_valid = False, False
        self.min_delta = self.max_delta = 0.0

    def tick(self, stamp_s: float, now_s: float) -> None:
        """One event stamped ``stamp_s``, received at ``now_s``."""
        if stamp_s == 0:
            self.zero_seen = True
            return
        delta = now_s - stamp_s
        if not self.deltas_valid or delta > self.max_delta:
            self.max_delta = delta
        if not self.deltas_valid or delta < self.min_delta:
            self.min_delta = delta
        self.deltas_valid = True

    def run(self) -> Summary:
        """The status of the events since the last run."""
        s = Summary(OK, "Timestamps are reasonable.")
        if not self.deltas_valid:
            s = Summary(WARN, "No data since last update.")
        else:
            if self.min_delta < self.min_acceptable:
                s.level, s.message = ERROR, "Timestamps too far in future seen."
                self.early_count += 1
            if self.max_delta > self.max_acceptable:
                s.level, s.message = ERROR, "Timestamps too far in past seen."
                self.late_count += 1
            if self.zero_seen:
                s.level, s.message = ERROR, "Zero timestamp seen."
                self.zero_count += 1
        v = s.values
        v["Earliest timestamp delay:"] = f"{self.min_delta:f}"
        v["Latest timestamp delay:"] = f"{self.max_delta:f}"
        v["Earliest acceptable timestamp delay:"] = f"{self.min_acceptable:f}"
        v["Latest acceptable timestamp delay:"] = f"{self.max_acceptable:f}"
        v["Late diagnostic update count:"] = f"{self.late_count:d}"
        v["Early diagnostic update count:"] = f"{self.early_count:d}"
        v["Zero seen diagnostic update count:"] = f"{self.zero_count:d}"
        self._reset()
        return s


class TopicStatus:
    """
    diagnostic_updater's TopicDiagnostic (or HeaderlessTopicDiagnostic
    with ``stamped=False``): the task ``"<topic> topic status"``.
    """

    def __init__(self, topic: str, min_hz: float, max_hz: float | None = None, *,
                 stamped: bool = True, tolerance: float = 0.1, window_size: int = 5,
                 min_delay_s: float = -1.0, max_delay_s: float = 5.0, now_s: float = 0.0):
        self.task = f"{topic} topic status"
        self.freq = FrequencyStatus(min_hz, max_hz, tolerance=tolerance,
                                    window_size=window_size, now_s=now_s)
        self.stamp = TimeStampStatus(min_delay_s, max_delay_s) if stamped else None

    def tick(self, now_s: float, stamp_s: float | None = None) -> None:
        """One message (its header stamp, when the topic is stamped)."""
        if self.stamp is not None and stamp_s is not None:
            self.stamp.tick(stamp_s, now_s)
        self.freq.tick()

    def run(self, now_s: float) -> Summary:
        """
        Both checks merged (CompositeDiagnosticTask): highest level, the
        messages joined, the key-values of both.
        """
        parts = [self.freq.run(now_s)] + ([self.stamp.run()] if self.stamp else [])
        out = Summary(OK, "")
        for p in parts:
            out.merge(p.level, p.message)
            out.values.update(p.values)
        return out


class QuantileWindow:
    """
    Quantiles of the last ``size`` samples (every sample, in order).

    >>> w = QuantileWindow(1000)
    >>> for k in range(1, 101): w.add(float(k))
    >>> w.quantile(0.99), w.count, len(w)
    (99.01, 100, 100)
    """

    def __init__(self, size: int = 3000):
        if size < 1:
            raise ValueError(f"size must be >= 1, got {size}")
        self._values: deque[float] = deque(maxlen=size)
        self.count = 0

    def add(self, value: float) -> None:
        self._values.append(float(value))
        self.count += 1

    def __len__(self) -> int:
        return len(self._values)

    def mean(self) -> float:
        """Mean of the window, NaN when empty."""
        return math.fsum(self._values) / len(self._values) if self._values else math.nan

    def quantile(self, q: float) -> float:
        """Linearly interpolated quantile as numpy's default does; NaN when empty."""
        return self.quantiles(q)[0]

    def quantiles(self, *qs: float) -> list[float]:
        """Several quantiles with one sort."""
        if not self._values:
            return [math.nan] * len(qs)
        xs = sorted(self._values)
        out = []
        for q in qs:
            pos = q * (len(xs) - 1)
            lo = int(math.floor(pos))
            hi = min(lo + 1, len(xs) - 1)
            out.append(xs[lo] + (xs[hi] - xs[lo]) * (pos - lo))
        return out


def solve_time_values(window: QuantileWindow, prefix: str = "solve_time") -> dict:
    """
    Diagnostic key-values of a window of durations in ms: ``<prefix>_mean_ms``,
    ``_p50_ms``, ``_p95_ms``, ``_p99_ms``, ``_max_ms`` and ``_count`` (samples
    in the window), empty strings before the first sample.
    """
    n = len(window)
    p50, p95, p99, top = window.quantiles(0.5, 0.95, 0.99, 1.0)
    stats = {"mean": window.mean(), "p50": p50, "p95": p95, "p99": p99, "max": top}
    out = {f"{prefix}_{k}_ms": (v if n else "") for k, v in stats.items()}
    out[f"{prefix}_count"] = n
    return out


def startup_status(waited_s: float, what: str, grace_s: float = STARTUP_GRACE_S
                   ) -> tuple[int, str]:
    """
    A node that has not had its first ``what`` yet: OK during the
    start-up grace period, WARN after it (never ERROR: nothing failed).
    """
    if waited_s <= grace_s:
        return OK, f"waiting for first {what}"
    return WARN, f"waiting for first {what} for {waited_s:.0f} s"
