"""
Bookkeeping of what the instruments answer (rclpy-free): the latest
readings, NaN counts, skipped samples, the hardware clocks and their
freshness, and the SDK error codes by name.
"""

from __future__ import annotations

from collections import Counter
from typing import Callable

import numpy as np

from .safety import CounterUnwrapper
from .sdk_adapter import OK

#: a channel whose hardware counter did not move for this long (s) is reported
STALE_DATA_S = 1.0
#: an SDK error stays in the diagnostics message for this long (s)
ERROR_MEMORY_S = 2.0


class SdkErrors:
    """
    Non-OK SDK codes: a count per name, and the recent ones per call.

    Parameters
    ----------
    error_name : callable
        Code -> the SDK's name (``'Overpressure'`` ...).
    memory_s : float
        How long (s) an error stays in :meth:`recent`.

    """

    def __init__(self, error_name: Callable[[int], str], memory_s: float = ERROR_MEMORY_S):
        self._name = error_name
        self.memory_s = memory_s
        self.counts: Counter[str] = Counter()
        self._recent: dict[tuple[str, int], tuple[str, float]] = {}

    def note(self, code: int, function: str, index: int, now_s: float) -> str | None:
        """Record ``code`` from ``function(index)``; its name, or None if OK."""
        if code == OK:
            return None
        name = self._name(code)
        self.counts[name] += 1
        self._recent[(function, index)] = (name, now_s)
        return name

    def recent(self, now_s: float) -> list[tuple[str, int, str]]:
        """
        ``(function, index, name)`` of the errors of the last ``memory_s``,
        sorted; older ones are forgotten.
        """
        for key in [k for k, (_, t) in self._recent.items() if now_s - t > self.memory_s]:
            del self._recent[key]
        return [(fn, idx, name) for (fn, idx), (name, _) in sorted(self._recent.items())]

    def summary(self) -> str:
        """``'name: count, ...'`` over the whole run."""
        return ", ".join(f"{k}: {v}" for k, v in sorted(self.counts.items()))


class ReadBack:
    """
    The readings of ``n`` lines and what was wrong with them.

    Parameters
    ----------
    n : int
        Number of lines.
    now_s : float
        Current time (s, monotonic): the hardware clocks count as fresh.

    """

    def __init__(self, n: int, now_s: float):
        self.n = n
        self.nan_flow = np.zeros(n, dtype=int)
        self.nan_pressure = np.zeros(n, dtype=int)
        self.skipped = 0
        self.published = 0
        self.last_flows = np.full(n, np.nan)
        self.last_pressures = np.full(n, np.nan)
        self.clocks = [CounterUnwrapper(16) for _ in range(n)]
        self._last_change = np.full(n, float(now_s))

    def restart(self, now_s: float) -> None:
        """A new session: the hardware counters may have restarted."""
        for clock in self.clocks:
            clock.reset()
        self.mark_fresh(now_s)

    def mark_fresh(self, now_s: float) -> None:
        self._last_change[:] = now_s

    def counter(self, k: int, counter_ms: int, now_s: float) -> None:
        """Line ``k``'s flow unit answered with hardware time ``counter_ms``."""
        before = self.clocks[k].value
        if self.clocks[k].update(counter_ms) != before:
            self._last_change[k] = now_s

    def take(self, flows: np.ndarray, pressures: np.ndarray):
        """
        Keep one round of readings; return ``(flows, effort)`` to publish,
        or None when a flow is missing (the sample is skipped and counted).
        ``effort`` is empty when a pressure is missing, never NaN.
        """
        self.last_flows, self.last_pressures = flows, pressures
        bad_p = ~np.isfinite(pressures)
        self.nan_pressure += bad_p
        bad = ~np.isfinite(flows)
        if bad.any():
            self.nan_flow += bad
            self.skipped += 1
            return None
        self.published += 1
        return flows, (pressures if not bad_p.any() else ())

    @property
    def nan_total(self) -> int:
        return int(self.nan_flow.sum() + self.nan_pressure.sum())

    def stale(self, now_s: float) -> list[int]:
        """Lines whose hardware counter did not move for ``STALE_DATA_S``."""
        return [k for k in range(self.n) if now_s - self._last_change[k] > STALE_DATA_S]
