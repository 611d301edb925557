"""The pure logic of ``plant_node`` in sim mode: the simulated-time schedule
(sample period, pacing, end of the run) and the texts the node reports.

The lockstep answers and the start-up gate are
:class:`microflu_common.lockstep.PlantLockstep` and
:class:`~microflu_common.lockstep.StartGate`; the pacing is
:class:`microflu_plant.simulator.RealTimePacer`.  rclpy-free.
"""

from __future__ import annotations

from microflu_common.units import NS_PER_S, ns_to_s

from .simulator import RealTimePacer

#: a lockstep timeout is logged the first time and then every this many
TIMEOUT_LOG_EVERY = 100


class SimSchedule:
    """Simulated time of a sim-mode plant: sample ``k`` is at ``k T``.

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
        """0 if the next sample is due at ``wall_s`` (step now), else the
        wall seconds until it is."""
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


def plant_status(clock_mode: str, t_s: float | None, command: list[float], rejected: int,
                 timeouts: int) -> tuple[str, str, dict]:
    """The plant's diagnostic: level name (``OK`` / ``WARN``), message, values.

    ``t_s`` is the simulated time (None in wall mode).
    """
    level, message = "OK", "running"
    if rejected:
        level, message = "WARN", f"{rejected} malformed commands dropped"
    if timeouts:
        level = "WARN"
        message += f"; {timeouts} lockstep timeouts"
    return level, message, {
        "clock_mode": clock_mode,
        "sim_time_s": "" if t_s is None else t_s,
        "command_pa": command,
        "rejected_commands": rejected,
        "lockstep_timeouts": timeouts,
    }
