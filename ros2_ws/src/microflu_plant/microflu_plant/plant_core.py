"""
The pure logic of ``plant_node``: in sim mode the simulated-time schedule
(sample period, pacing, end of the run) and the texts the node reports; in
wall mode (and for the Fluigent driver's polling) the sampling on absolute
wall-clock deadlines (:class:`DeadlineClock`, :class:`DeadlineLoop`).

The lockstep answers and the start-up gate are
:class:`microflu_common.lockstep.PlantLockstep` and
:class:`~microflu_common.lockstep.StartGate`; the pacing is
:class:`microflu_plant.simulator.RealTimePacer`.  rclpy-free.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

from microflu_common.units import NS_PER_S, ns_to_s

from .simulator import RealTimePacer

#: a lockstep timeout is logged the first time and then every this many
TIMEOUT_LOG_EVERY = 100


class SimSchedule:
    """
    Simulated time of a sim-mode plant: sample ``k`` is at ``k T``.

    Parameters
    ----------
    sensor_rate_hz : float
        Sample rate; the period ``T`` is ``round(1e9 / sensor_rate_hz)`` ns.
    real_time_factor : float
        Pace cap, see :class:`RealTimePacer` (0 = no cap).
    duration_s : float
        Simulated time after which the plant stops stepping; 0 = never.

    Attributes
    ----------
    t_ns : int
        Time of the last published sample (ns).
    period_ns : int
    pacer : RealTimePacer

    """

    def __init__(self, sensor_rate_hz: float, real_time_factor: float = 0.0,
                 duration_s: float = 0.0):
        if not sensor_rate_hz > 0:
            raise ValueError(f"'sensor_rate_hz' must be a number of Hz > 0, got "
                             f"{sensor_rate_hz!r}")
        self.period_ns = int(round(NS_PER_S / sensor_rate_hz))
        self.period_s = ns_to_s(self.period_ns)
        self.pacer = RealTimePacer(real_time_factor, self.period_s)
        self.duration_s = float(duration_s)
        self.t_ns = 0

    @property
    def t_s(self) -> float:
        return ns_to_s(self.t_ns)

    def next_s(self) -> float:
        """Simulated time (s) of the next sample."""
        return ns_to_s(self.t_ns + self.period_ns)

    def finished(self) -> bool:
        """Whether simulated time reached ``duration_s`` (never if 0)."""
        return self.duration_s > 0 and self.t_ns >= self.duration_s * NS_PER_S - 1

    def start(self, wall_s: float) -> None:
        """Time starts (sample 0) at wall time ``wall_s``."""
        self.pacer.start(0.0, wall_s)

    def set_factor(self, factor: float, wall_s: float) -> None:
        """Change the pace cap from the current sample on."""
        self.pacer.set_factor(factor, ns_to_s(self.t_ns), wall_s)

    def wait_s(self, wall_s: float) -> float:
        """
        0 if the next sample is due at ``wall_s`` (step now), else the
        wall seconds until it is.
        """
        nxt = self.next_s()
        if self.pacer.due(nxt, wall_s):
            return 0.0
        return self.pacer.seconds_until(nxt, wall_s)

    def advance(self) -> int:
        """Move to the next sample; its time (ns)."""
        self.t_ns += self.period_ns
        return self.t_ns


def timeout_to_log(count: int) -> bool:
    """Whether the ``count``-th lockstep timeout is logged (first, every 100th)."""
    return count == 1 or count % TIMEOUT_LOG_EVERY == 0


def timeout_message(late: list[str], t_ns: int, timeout_s: float, count: int) -> str:
    return (f"no answer on {late} for t={ns_to_s(t_ns):.3f} s within {timeout_s} s; going on "
            f"with the last one ({count} times so far)")


class LoopWatch:
    """
    What the plant notices of the loop around it, on the wall clock: the
    commands stopping (the controller died or hangs: the simulated
    regulators hold the last command, as the instruments do) and listeners
    of its topics leaving (a filter or recorder gone; DDS tells when the
    dead participant's lease ends, 5 s with the experiments' discovery
    profile, 20 s by default).

    Parameters
    ----------
    command_timeout_s : float
        Wall seconds without a command, after the first one, that count as
        the commands having stopped (> 0).

    Examples
    --------
    >>> w = LoopWatch(0.5)
    >>> w.command(10.0); w.check(10.4, {"plant_state": 1})
    False
    >>> w.check(10.6, {"plant_state": 0})
    True
    >>> w.problems(10.6)
    ['no pressure_commands for 0.6 s (timeout 0.5 s): holding the last command; is the \
controller running?', '1 listener(s) of plant_state left (1 -> 0)']

    """

    def __init__(self, command_timeout_s: float):
        if not command_timeout_s > 0:
            raise ValueError(f"command_timeout_s must be > 0 (s), got {command_timeout_s}")
        self.command_timeout_s = float(command_timeout_s)
        self.last_command_s: float | None = None
        self.silent = False
        self.command_stops = 0                  # times the commands stopped
        self.listeners: dict[str, int] = {}
        self.listeners_left = 0
        self._news: list[str] = []              # listeners left since the last status
        self.graph_period_s = 1.0
        self._graph_s: float | None = None

    def command(self, now_s: float) -> None:
        """A command arrived at wall ``now_s``."""
        self.last_command_s, self.silent = now_s, False

    def graph_due(self, now_s: float) -> bool:
        """
        True at most once per :attr:`graph_period_s`: time to count the
        listeners again (a graph query costs the sampling thread jitter).
        """
        if self._graph_s is not None and 0 <= now_s - self._graph_s < self.graph_period_s:
            return False
        self._graph_s = now_s
        return True

    def check(self, now_s: float, listeners: dict) -> bool:
        """
        Look at wall ``now_s`` with the current ``{topic: subscribers}``;
        True when something new is wrong (report it now, not at the next tick).
        """
        new = False
        age = math.inf if self.last_command_s is None else now_s - self.last_command_s
        if not self.silent and self.command_timeout_s < age < math.inf:
            self.silent, new = True, True
            self.command_stops += 1
        for topic, n in listeners.items():
            before = self.listeners.get(topic, n)
            if n < before:
                self.listeners_left += before - n
                self._news.append(f"{before - n} listener(s) of {topic} left ({before} -> {n})")
                new = True
            self.listeners[topic] = n
        return new

    def problems(self, now_s: float) -> list[str]:
        """What is wrong now; a listener leaving is told once."""
        out = []
        if self.silent:
            out.append(f"no pressure_commands for {now_s - self.last_command_s:.1f} s (timeout "
                       f"{self.command_timeout_s:g} s): holding the last command; is the "
                       "controller running?")
        out, self._news = out + self._news, []
        return out

    def values(self) -> dict:
        return {"command_stops": self.command_stops, "listeners_left": self.listeners_left}


def plant_status(clock_mode: str, t_s: float | None, command: list[float], rejected: int,
                 timeouts: int, clamped: int = 0, last_clamp: str = "",
                 watched: tuple[list[str], dict] = ((), {})) -> tuple[str, str, dict]:
    """
    The plant's diagnostic: level name (``OK`` / ``WARN``), message, values.

    ``t_s`` is the simulated time (None in wall mode); ``clamped``: commands
    clamped to the regulators' range so far, ``last_clamp`` the last one
    (:class:`microflu_plant.envelope.CommandEnvelope`); ``watched``: the
    problems and values of a :class:`LoopWatch`.
    """
    problems = list(watched[0])
    if rejected:
        problems.append(f"{rejected} malformed commands dropped")
    if clamped:
        problems.append(f"{clamped} commands clamped to the regulators' range "
                        f"(last: {last_clamp})")
    level, message = ("WARN", "; ".join(problems)) if problems else ("OK", "running")
    if timeouts:
        level = "WARN"
        message += f"; {timeouts} lockstep timeouts"
    return level, message, {
        "clock_mode": clock_mode,
        "sim_time_s": "" if t_s is None else t_s,
        "command_pa": command,
        "rejected_commands": rejected,
        "lockstep_timeouts": timeouts,
        "clamped_commands": clamped,
        **watched[1],
    }


class DeadlineClock:
    """
    Sample deadlines on a fixed grid ``t_0 + k T`` of a monotonic clock.

    A loop that sleeps a period after each sample drifts by the time the
    sample took, and a plain timer re-armed late adds its lateness to the next
    interval; against absolute deadlines the lateness of one sample does not
    move the next one, so the rate stays ``1/T`` on average and each interval
    is ``T`` within the wake-up jitter.  A loop more than a whole period late
    skips the deadlines it missed (counted in :attr:`missed`) rather than
    firing a burst, and stays on the grid.

    Parameters
    ----------
    period_s : float
        ``T`` (s), finite and > 0.
    start_s : float
        ``t_0``: the first deadline (s, on the loop's monotonic clock).

    Attributes
    ----------
    next_s : float
        The next deadline.
    missed : int
        Deadlines skipped because the loop was over a period late.

    Examples
    --------
    >>> c = DeadlineClock(0.1, start_s=10.0)
    >>> c.seconds_until(9.95)
    0.05
    >>> c.fired(10.003)            # fired 3 ms late: the next deadline is still 10.1
    0
    >>> round(c.next_s, 9), c.fired(10.35), round(c.next_s, 9)    # 2 deadlines missed
    (10.1, 2, 10.4)

    """

    def __init__(self, period_s: float, start_s: float):
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s)
                and period_s > 0):
            raise ValueError(f"period_s must be a finite number > 0 (s), got {period_s!r}")
        self.period_s = float(period_s)
        self.start_s = float(start_s)
        self._k = 0
        self.missed = 0

    @property
    def next_s(self) -> float:
        return self.start_s + self._k * self.period_s

    def seconds_until(self, now_s: float) -> float:
        """Seconds from ``now_s`` to the next deadline (0 if it has passed)."""
        return max(0.0, round(self.next_s - now_s, 12))

    def fired(self, now_s: float) -> int:
        """
        The sample due at :attr:`next_s` was taken at ``now_s``: move to the
        next deadline after ``now_s`` on the grid; returns how many were skipped.
        """
        k_now = math.floor((now_s - self.start_s) / self.period_s)
        skipped = max(0, k_now - self._k)
        self._k = max(self._k, k_now) + 1
        self.missed += skipped
        return skipped


class DeadlineLoop:
    """
    Calls ``step()`` at each deadline of a :class:`DeadlineClock`, from a
    daemon thread of its own (so an executor busy with callbacks cannot delay a
    sample), sleeping in between.

    Parameters
    ----------
    period_s : float
        Sample period (s).
    step : callable
        Called once per deadline; an exception stops the loop and is kept in
        :attr:`error` (and passed to ``on_error`` if given).
    name : str
        Thread name.
    clock, sleep : callables
        ``time.monotonic`` and ``time.sleep`` unless given (tests).
    on_error : callable, optional
        Called with the exception that stopped the loop.

    Attributes
    ----------
    samples : int
        Steps done.
    error : BaseException or None

    """

    def __init__(self, period_s: float, step: Callable[[], None], name: str = "deadline-loop",
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 on_error: Callable[[BaseException], None] | None = None):
        self.deadlines = DeadlineClock(period_s, clock() + period_s)
        self._step, self._clock, self._sleep, self._on_error = step, clock, sleep, on_error
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.run, name=name, daemon=True)
        self.samples = 0
        self.error: BaseException | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop after the current step (waits up to ``timeout_s`` for the thread)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    @property
    def running(self) -> bool:
        return not self._stop.is_set()

    def run(self) -> None:
        """The loop (the thread's target; tests call it with a fake clock)."""
        while not self._stop.is_set():
            wait = self.deadlines.seconds_until(self._clock())
            if wait > 0:
                self._sleep(wait)
                continue
            try:
                self._step()
            except BaseException as exc:      # noqa: BLE001 -- kept and reported
                self.error = exc
                self._stop.set()
                if self._on_error is not None:
                    self._on_error(exc)
                return
            self.samples += 1
            self.deadlines.fired(self._clock())
