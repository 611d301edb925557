"""
Loop monitor and safe-mode switch: notices when the closed loop is not doing
what it should, and falls back to the PI law (pure, no ROS).

(:mod:`microflu_mpc.supervisor` is something else: input timing, staleness and
the safety clamp of every controller node.)

:class:`LoopMonitor` looks at each control step's setpoints, measured flows,
the filter's flow estimate and the command, and reports

* **oscillation** (ERROR): on a line, the tracking error ``e = y - r`` crossed
  from above ``+A`` to below ``-A`` (or back) at least ``crossings`` times
  within ``window_s`` (a hysteresis band, so noise inside ``+-A`` does not
  count; a step response with a few per cent of overshoot crosses it at most
  once), or the command's moves changed sign with a swing above
  ``command_swing_pa`` at least ``crossings`` times within the window;
* **tracking error growing** (ERROR): at least ``settle_s`` after the last
  setpoint change, with no command at a pressure or rate limit over the
  window, the mean ``|e|`` of the window's second half is ``growth_ratio``
  times that of its first half and above ``A``;
* **innovation** (WARN): the mean of ``((y - y_hat) / sigma)^2`` over the
  window (``y_hat`` the filter's flow estimate, ``sigma`` the flow-meter noise)
  is above ``innovation_ratio`` (about 1 or less when the filter's model
  fits).

:class:`SafeModeSwitch` (enabled by a parameter) switches to the PI law of
:mod:`microflu_mpc.pi` on the same lines when the monitor reports an ERROR,
bumplessly: the PI starts from the command in force (its integral set so that
its first output, with the current error, is that command), and back to the
primary controller (which keeps running, so its move form and its filters are
current) when :meth:`SafeModeSwitch.allow_return` was called (after a
re-identified model, or by the operator) and the monitor has been clean for
``hold_s``.  Every switch is returned as an event for the node to log and
report.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from .pi import PIController

OK, WARN, ERROR = 0, 1, 2


@dataclass(frozen=True)
class MonitorSettings:
    """Thresholds of :class:`LoopMonitor` (module doc); flows in m^3/s."""

    window_s: float = 4.0
    amplitude_m3_s: float = 0.3e-9
    crossings: int = 6
    command_swing_pa: float = 3000.0
    growth_ratio: float = 3.0
    settle_s: float = 3.0
    innovation_ratio: float = 25.0
    flow_noise_std_m3_s: float = 1.0e-10

    def __post_init__(self):
        for name in ("window_s", "amplitude_m3_s", "command_swing_pa", "growth_ratio",
                     "innovation_ratio", "flow_noise_std_m3_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"loop monitor setting {name} must be finite and > 0, "
                                 f"got {v!r}")
        if not (isinstance(self.crossings, int) and self.crossings >= 2):
            raise ValueError(f"loop monitor crossings must be an integer >= 2, "
                             f"got {self.crossings!r}")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise ValueError(f"loop monitor settle_s must be finite and >= 0, "
                             f"got {self.settle_s!r}")


@dataclass
class Health:
    """What the monitor found at the last step."""

    level: int = OK
    reasons: tuple[str, ...] = ()
    innovation_ratio: float = 0.0

    @property
    def message(self) -> str:
        return "; ".join(self.reasons)


class _Crossings:
    """Times a signal crossed a hysteresis band ``[-a, a]`` (per line)."""

    def __init__(self, n: int):
        self.side = [0] * n
        self.times = [collections.deque() for _ in range(n)]

    def update(self, t: float, value: np.ndarray, a: float) -> None:
        """``value`` (one per line) at ``t`` (s) against the band's half-width ``a``."""
        side = self.side
        for i, v in enumerate(value.tolist()):     # a few lines: plain floats are faster
            s = 1 if v > a else (-1 if v < -a else 0)
            if s != 0:
                if s == -side[i]:
                    self.times[i].append(t)
                side[i] = s

    def counts(self, t_from: float) -> list[int]:
        for q in self.times:
            while q and q[0] < t_from:
                q.popleft()
        return [len(q) for q in self.times]

    def clear(self) -> None:
        self.side = [0] * len(self.side)
        for q in self.times:
            q.clear()


def _mean(a: np.ndarray) -> float:
    """
    ``float(np.mean(a))`` of a 1-D float array: the same arithmetic (one
    ``add.reduce``, then the division by the size) without its Python layers.
    """
    return float(np.add.reduce(a)) / a.size


def _mean_rows(a: np.ndarray) -> np.ndarray:
    """``np.mean(a, axis=0)`` of a (k, n) float array, the same arithmetic."""
    return np.add.reduce(a, axis=0) / len(a)


class _Rows:
    """
    The rows (one value per line) of a sliding window, oldest first, always
    one contiguous (k, n) array: each row is stored twice in a buffer of two
    halves, so the window is one slice (``np.mean`` over it is that of the
    same rows stacked afresh).
    """

    def __init__(self, n: int, capacity: int = 64):
        self._buf = np.empty((2 * capacity, n))
        self._cap, self._start, self._len = capacity, 0, 0

    def __len__(self) -> int:
        return self._len

    def append(self, row: np.ndarray) -> None:
        if self._len == self._cap:
            # full: twice the room, the window at 0 (its second copies are written
            # as the window wraps, before they are read)
            rows = self.view().copy()
            self.__init__(rows.shape[1], 2 * self._cap)
            self._buf[:len(rows)] = rows
            self._len = len(rows)
        i = (self._start + self._len) % self._cap
        self._buf[i] = self._buf[i + self._cap] = row
        self._len += 1

    def popleft(self) -> None:
        self._start = (self._start + 1) % self._cap
        self._len -= 1

    def view(self) -> np.ndarray:
        """The window's rows, oldest first (a view: valid until the next change)."""
        return self._buf[self._start:self._start + self._len]


class LoopMonitor:
    """Watches the loop of ``n_lines`` lines (module doc)."""

    def __init__(self, n_lines: int, settings: MonitorSettings | None = None):
        self.n = int(n_lines)
        self.settings = settings or MonitorSettings()
        self.health = Health()
        self.reset()

    def reset(self) -> None:
        """Forget the history (operator reset, new run)."""
        self._err = _Crossings(self.n)
        self._moves = _Crossings(self.n)
        self._hist = collections.deque()        # (t, limited, innovation^2)
        self._abs_e = _Rows(self.n)             # |e| of the same steps, m^3/s
        # kept with the window as it slides, so a step need not scan it: how
        # many of its steps were limited, and its finite innovations in order
        self._n_limited = 0
        self._innov = collections.deque()
        self._r_last: np.ndarray | None = None
        self._u_last: np.ndarray | None = None
        self._t_change = -math.inf
        self.health = Health()

    def update(self, t_s: float, setpoints: np.ndarray, flows: np.ndarray | None,
               command: np.ndarray, limited: bool, flow_estimate: np.ndarray | None = None
               ) -> Health:
        """
        One control step at ``t_s`` (s): setpoints and measured flows (m^3/s;
        ``None`` if not known), the command (Pa), whether it is at a limit, and
        the filter's flow estimate of the same instant (m^3/s, optional).
        """
        s = self.settings
        r = np.asarray(setpoints, float)
        last = self._r_last                     # np.array_equal's test, inlined
        if last is None or r.shape != last.shape or not (r == last).all():
            self._t_change = t_s
        self._r_last = r.copy()
        u = np.asarray(command, float)
        if self._u_last is not None:
            self._moves.update(t_s, u - self._u_last, s.command_swing_pa / 2.0)
        self._u_last = u.copy()
        if flows is not None:
            e = np.asarray(flows, float) - r
            self._err.update(t_s, e, s.amplitude_m3_s)
            innov = (np.nan if flow_estimate is None else
                     _mean(((flows - flow_estimate) / s.flow_noise_std_m3_s) ** 2))
            self._push(t_s, np.abs(e), bool(limited), innov)
        self._slide(t_s - s.window_s)
        self.health = self._judge(t_s)
        return self.health

    def _push(self, t: float, abs_e: np.ndarray, limited: bool, innov: float) -> None:
        """
        Append one step to the window: ``t`` (s), ``|e|`` (m^3/s), at a limit,
        the innovation's mean square over its noise variance (NaN: unknown).
        """
        self._hist.append((t, limited, innov))
        self._abs_e.append(abs_e)
        self._n_limited += limited
        if math.isfinite(innov):
            self._innov.append(innov)

    def _slide(self, t_from: float) -> None:
        """Drop the steps before ``t_from`` (s) from the front of the window."""
        hist = self._hist
        while hist and hist[0][0] < t_from:
            _, limited, innov = hist.popleft()
            self._abs_e.popleft()
            self._n_limited -= limited
            if math.isfinite(innov):
                self._innov.popleft()     # the same entry: the finite ones, in order

    def _judge(self, t: float) -> Health:
        s = self.settings
        reasons, level = [], OK
        t0 = t - s.window_s
        for kind, counts in (("flow", self._err.counts(t0)), ("command", self._moves.counts(t0))):
            worst = counts.index(max(counts))         # the first of the largest
            if counts[worst] >= s.crossings:
                level = ERROR
                reasons.append(f"sustained oscillation of the {kind} on line {worst + 1}: "
                               f"{counts[worst]} swings in {s.window_s:g} s")
        growing = self._growing(t)
        if growing is not None:
            level = ERROR
            reasons.append(growing)
        innov = self._innov         # the window's finite innovations, oldest first
        ratio = _mean(np.fromiter(innov, float, len(innov))) if innov else 0.0
        if len(innov) >= 5 and ratio > s.innovation_ratio:
            level = max(level, WARN)
            reasons.append(f"flow innovation {ratio:.3g} times its noise variance "
                           f"(limit {s.innovation_ratio:g})")
        return Health(level, tuple(reasons), ratio)

    def _growing(self, t: float) -> str | None:
        s = self.settings
        if (t - self._t_change < s.settle_s + s.window_s or len(self._hist) < 10
                or self._n_limited):
            return None
        abs_e = self._abs_e.view()
        half = len(abs_e) // 2
        first, second = _mean_rows(abs_e[:half]), _mean_rows(abs_e[half:])
        bad = (second > s.growth_ratio * first) & (second > s.amplitude_m3_s)
        if not bad.any():
            return None
        i = int(np.argmax(np.where(bad, second, 0.0)))
        return (f"tracking error growing on line {i + 1} ({first[i] * 1e9:.2f} -> "
                f"{second[i] * 1e9:.2f} uL/s) with no constraint active")


class SafeModeSwitch:
    """
    Primary controller or the PI fallback, switched bumplessly (module doc).

    Parameters
    ----------
    pi : PIController
        The fallback law (gains and limits set by the caller).
    hold_s : float
        Clean time before returning (after :meth:`allow_return`).

    Attributes
    ----------
    fallback : bool
        The PI is in control.
    switches : int

    """

    def __init__(self, pi: PIController, hold_s: float = 10.0):
        self.pi = pi
        self.hold_s = float(hold_s)
        self.fallback = False
        self.switches = 0
        self._may_return = False
        self._clean_since = math.inf

    @property
    def mode(self) -> str:
        return "fallback (PI)" if self.fallback else "primary"

    def allow_return(self) -> None:
        """
        The model was re-identified, or the operator reset the loop: return
        once the monitor has been clean for ``hold_s``.
        """
        self._may_return = True

    def step(self, t_s: float, health: Health, u_primary: np.ndarray, u_prev: np.ndarray,
             flows: np.ndarray | None, setpoints: np.ndarray) -> tuple[np.ndarray, str | None]:
        """
        The command of this step and a switch event (a sentence) or None.

        ``health`` is the monitor's verdict on the steps so far, ``u_primary``
        the primary controller's proposal, ``u_prev`` the command in force.
        """
        event = None
        if not self.fallback and health.level >= ERROR:
            self._enter(u_prev, flows, setpoints)
            event = f"loop monitor: {health.message}; switched to the PI fallback"
        elif self.fallback:
            self._clean_since = (min(self._clean_since, t_s) if health.level < ERROR
                                 else math.inf)
            if self._may_return and t_s - self._clean_since >= self.hold_s:
                self.fallback = False
                self.switches += 1
                event = (f"loop clean for {self.hold_s:g} s after re-identification or "
                         "reset; switched back to the primary controller")
        if not self.fallback:
            return np.asarray(u_primary, float), event
        if flows is None:
            return np.asarray(u_prev, float).copy(), event
        self.pi.last_command = np.asarray(u_prev, float).copy()
        return self.pi.step(flows, setpoints), event

    def _enter(self, u_prev, flows, setpoints) -> None:
        """
        Bumpless start: the PI's first output with the current error is
        ``u_prev`` (plus the integral's own step ``ki T e``).
        """
        pi = self.pi
        pi.reset(np.clip(u_prev, pi.u_min, pi.u_max))
        if flows is not None:
            e = np.asarray(setpoints, float) - np.asarray(flows, float)
            pi.integral = np.clip(np.asarray(u_prev, float) - pi.kp * e, pi.u_min, pi.u_max)
        self.fallback = True
        self.switches += 1
        self._may_return = False
        self._clean_since = math.inf


class LoopGuard:
    """
    :class:`LoopMonitor` and :class:`SafeModeSwitch` as a controller step
    uses them: one call per step, after the primary controller's proposal.

    Parameters
    ----------
    n_lines : int
    settings : MonitorSettings
    pi : PIController
        The fallback law.
    enabled, fallback_enabled : bool
    hold_s : float

    Attributes
    ----------
    monitor : LoopMonitor
    switch : SafeModeSwitch
    events : list of str
        Every switch and change of the monitor's level, in order (the node
        logs them as they come).

    """

    def __init__(self, n_lines: int, settings: MonitorSettings, pi: PIController,
                 enabled: bool = True, fallback_enabled: bool = False, hold_s: float = 10.0):
        self.monitor = LoopMonitor(n_lines, settings)
        self.switch = SafeModeSwitch(pi, hold_s)
        self.enabled, self.fallback_enabled = bool(enabled), bool(fallback_enabled)
        self.events: list[str] = []
        self.first_alarm_s: float | None = None
        self._level = OK
        self._u_before: np.ndarray | None = None

    def limited(self, u_prev: np.ndarray, config) -> bool:
        """
        The command in force is at a pressure or rate limit, or a setpoint
        lies outside its flow bounds (the loop cannot track it).
        """
        u = np.asarray(u_prev, float)
        tol = 1.0      # Pa; ndarray.any, not np.any: the same, without its Python layers
        if (u <= config.pressure_min_pa + tol).any() or (u >= config.pressure_max_pa - tol).any():
            return True
        if (self._u_before is not None
                and (np.abs(u - self._u_before) >= config.du_max_pa - tol).any()):
            return True
        r = config.setpoints_m3_s
        return bool((r < config.flow_min_m3_s).any() or (r > config.flow_max_m3_s).any())

    def step(self, t_s: float, u_primary: np.ndarray, u_prev: np.ndarray,
             flows: np.ndarray | None, config, flow_estimate: np.ndarray | None = None
             ) -> tuple[np.ndarray, str | None]:
        """The command of this step and the event it produced (or None)."""
        if not self.enabled:
            return np.asarray(u_primary, float), None
        r = config.setpoints_m3_s
        health = self.monitor.update(t_s, r, flows, u_prev, self.limited(u_prev, config),
                                     flow_estimate)
        self._u_before = np.asarray(u_prev, float).copy()
        event = None
        if health.level != self._level:
            names = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
            event = (f"loop monitor {names[self._level]} -> {names[health.level]}"
                     + (f": {health.message}" if health.message else ""))
            if health.level >= ERROR and self.first_alarm_s is None:
                self.first_alarm_s = t_s
            self._level = health.level
        u = np.asarray(u_primary, float)
        if self.fallback_enabled:
            u, switched = self.switch.step(t_s, health, u_primary, u_prev, flows,
                                           np.clip(r, config.flow_min_m3_s, config.flow_max_m3_s))
            if switched:
                event = f"{event}; {switched}" if event else switched
        if event:
            self.events.append(f"t={t_s:.1f} s: {event}")
        return u, event

    def reset(self) -> None:
        """Operator reset: forget the history; the fallback may return."""
        self.monitor.reset()
        self._level = OK
        self.switch.allow_return()

    def diagnostics(self) -> dict:
        h = self.monitor.health
        return {"loop_monitor": ("off" if not self.enabled else
                                 {OK: "OK", WARN: "WARN", ERROR: "ERROR"}[h.level]),
                "loop_monitor_reason": h.message,
                "loop_innovation_ratio": round(h.innovation_ratio, 3),
                "control_mode": self.switch.mode,
                "mode_switches": self.switch.switches}
