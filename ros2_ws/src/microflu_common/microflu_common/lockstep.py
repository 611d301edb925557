"""
The lockstep protocol of simulated experiments, described once, and the
plant's side of it as a small state machine.

Lockstep is the plant's ``clock_mode:=sim lockstep:=true``; every other node
runs with ``use_sim_time:=true``.  Time then only moves when the whole loop has
answered the current sample, so an experiment runs as fast as the graph can
compute it, however loaded the machine, and a seed always gives the same run.
The other nodes' docstrings refer here instead of restating it.

Who publishes what, stamped how
-------------------------------
Sample ``k`` is at simulated time ``t = k T`` with ``T = 1 / sensor_rate_hz``
(integer nanoseconds, ``round(1e9 / sensor_rate_hz)``).  Stamps are compared
as integer nanoseconds.

1. **plant** (``plant_node``) publishes, in this order, ``/clock = t``,
   ``flow_rates`` stamped ``t`` (the noisy measurement of the state at ``t``;
   one noise draw per published sample) and ``plant_state`` stamped ``t``,
   then waits (below).
2. **estimator** (``kalman_node``, MPC loop only) answers ``flow_rates``
   stamped ``t`` with ``state_estimate`` and ``flow_estimate`` stamped ``t``.
   Its prediction needs the command stamped ``t - T`` (the one the plant held
   over ``(t - T, t]``), which may arrive *after* the measurement it produced
   (different publishers, different DDS paths).  So a measurement that finds
   no command stamped at or after the previous measurement waits up to
   ``command_wait_s`` (wall; the experiment runner sets 1 s), then goes on
   with the held command (counted as ``late_commands``).
3. **controller** (``mpc_node`` on ``state_estimate``, ``pi_node`` on
   ``flow_rates``) steps as soon as its input for ``t`` arrives (event-driven;
   its timer at ``sample_time_s`` on the simulated clock only watches for
   stale input), and publishes ``pressure_commands`` and ``flow_setpoints``
   stamped with its clock, which reads ``t`` at that step: the **command for
   t**.  Its staleness limits count simulated periods, which do not pass while
   the plant waits.
4. **reference** (``reference_node`` with ``lockstep:=true``) answers the
   controller's ``flow_setpoints`` stamped ``t``: it sets the setpoints due at
   the controller's next step ``t + sample_time_s`` through the controller's
   ``set_parameters`` service and, once the service has answered (or refused,
   or ``response_timeout_s`` has passed; a lost answer must not stall the
   plant), publishes ``reference_ack`` (``std_msgs/Header`` stamped ``t``).
   With nothing due it acknowledges at once.
5. **plant** integrates from ``t`` to ``t + T`` holding the last command
   received (zero-order hold), once it has

   * a command stamped ``>= t`` on ``pressure_commands``, and
   * a ``std_msgs/Header`` stamped ``>= t`` on every topic of its
     ``lockstep_ack_topics`` (the runner passes ``[reference_ack]``),

   then publishes sample ``t + T`` and waits again.

A stamp later than ``t`` answers too (a node that got ahead); a stamp before
``t`` is stale and answers nothing; duplicates change nothing; an answer that
arrives while the plant is still pacing (below) or before the sample it
answers is kept, since only the largest stamp per topic counts.

Timeouts
--------
If the answer for ``t`` is not complete within ``lockstep_timeout_s`` wall
seconds of publishing ``t``, the plant counts a *lockstep timeout*, logs which
topics are late (the first time and every 100th), and integrates on with the
last command at once.  A lockstep run with timeouts is no longer
reproducible; ``/diagnostics`` reports their number (WARN).

Pacing and the end
------------------
``real_time_factor > 0`` caps the pace: an answered step also waits until its
wall time (:class:`microflu_plant.simulator.RealTimePacer`); the default 0
steps as soon as the answer is in.  A timeout does not wait for the pace.
With ``sim_duration_s > 0`` the plant stops stepping at that simulated time
(its last sample stays on ``/clock``, which is latched); the runner watches
``/clock`` and then stops the graph.

Start-up
--------
The plant publishes ``/clock = 0`` when it is built and holds sample 0 until
the loop listens: at least one publisher on ``pressure_commands``,
``min_listeners`` subscribers on ``flow_rates`` and ``min_state_listeners`` on
``plant_state``, all seen continuously for ``start_wait_s`` (wall) so that
discovery settles (a subscription seen in the graph may not be matched by
the plant's publisher yet, and a sample sent then would be lost).  It then
publishes sample 0.  The experiment runner starts the plant last, once the
recorder subscribes to the loop's topics and the controller holds the
profile's first setpoints.  Without lockstep (free-running sim) time starts
at once and never waits.

This module is rclpy-free: :class:`PlantLockstep` decides when the plant may
advance and when a timeout occurred, and keeps the counters;
:class:`StartGate` decides when time starts.  ``plant_node`` feeds them
events and wall times.

"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping

from .topics import FLOW_RATES, PLANT_STATE, PRESSURE_COMMANDS

#: stamp of "nothing received yet": below every sample time (t >= 0)
NEVER = -1


@dataclass
class LockstepCounters:
    """
    What the plant side has seen (for ``/diagnostics`` and tests).

    Attributes
    ----------
    commands : int
        Command stamps received.
    acks : int
        Acknowledgements received (all ack topics).
    stale : int
        Command or ack stamps older than the sample being waited for.
    duplicates : int
        Command or ack stamps equal to the latest one received on that topic.
    timeouts : int
        Samples given up on after ``timeout_s``.

    """

    commands: int = 0
    acks: int = 0
    stale: int = 0
    duplicates: int = 0
    timeouts: int = 0


class PlantLockstep:
    """
    The plant's side of the lockstep protocol.

    Feed it the events -- :meth:`published` (sample ``t`` is out),
    :meth:`command` and :meth:`ack` (an answer with its stamp) -- and ask
    :meth:`answered` (may the plant advance?) and :meth:`timed_out` (give up
    on this sample?).  Times are wall seconds (``time.monotonic()``); stamps
    are integer nanoseconds.

    Parameters
    ----------
    ack_topics : iterable of str
        Topics (``std_msgs/Header``) whose acknowledgement the plant also
        waits for, e.g. ``["reference_ack"]``; empty names are ignored.
    timeout_s : float
        Wall seconds after :meth:`published` before :meth:`timed_out` says
        yes; ``> 0``.

    Examples
    --------
    >>> ls = PlantLockstep(["reference_ack"], timeout_s=2.0)
    >>> ls.published(0, now_s=10.0)
    >>> ls.command(0)
    False
    >>> ls.missing()
    ['reference_ack']
    >>> ls.ack("reference_ack", 0)
    True
    >>> ls.published(100_000_000, now_s=10.1)
    >>> ls.answered(), ls.timed_out(now_s=12.2), ls.counters.timeouts
    (False, True, 1)

    """

    def __init__(self, ack_topics: Iterable[str] = (), timeout_s: float = 2.0):
        self.ack_topics = [t for t in (ack_topics or []) if t]
        dup = sorted({t for t in self.ack_topics if self.ack_topics.count(t) > 1})
        if dup or PRESSURE_COMMANDS in self.ack_topics:
            raise ValueError(f"'lockstep_ack_topics' must name distinct topics other than "
                             f"'{PRESSURE_COMMANDS}', got {self.ack_topics}")
        self.timeout_s = self._checked_timeout(timeout_s)
        #: the sample being waited for (ns); NEVER before the first one
        self.sample_ns = NEVER
        self.command_stamp_ns = NEVER
        self.ack_stamp_ns: dict[str, int] = {t: NEVER for t in self.ack_topics}
        self.waiting_since_s: float | None = None
        self.counters = LockstepCounters()

    @staticmethod
    def _checked_timeout(timeout_s: float) -> float:
        if not (isinstance(timeout_s, (int, float)) and timeout_s > 0
                and timeout_s != float("inf")):
            raise ValueError(f"'lockstep_timeout_s' must be a finite number of wall seconds "
                             f"> 0, got {timeout_s!r}")
        return float(timeout_s)

    def set_timeout(self, timeout_s: float) -> None:
        """Change the timeout; it applies to the sample being waited for too."""
        self.timeout_s = self._checked_timeout(timeout_s)

    # ------------------------------------------------------------ events
    def published(self, t_ns: int, now_s: float) -> None:
        """Sample ``t_ns`` was published at wall time ``now_s``: wait for its answer."""
        if t_ns < self.sample_ns:
            raise ValueError(f"sample times must not go back: published t={t_ns} ns after "
                             f"t={self.sample_ns} ns")
        self.sample_ns = int(t_ns)
        self.waiting_since_s = float(now_s)

    def command(self, stamp_ns: int) -> bool:
        """A command stamped ``stamp_ns`` arrived; whether the sample is now answered."""
        self.counters.commands += 1
        self.command_stamp_ns = self._received(self.command_stamp_ns, stamp_ns)
        return self.answered()

    def ack(self, topic: str, stamp_ns: int) -> bool:
        """
        An acknowledgement stamped ``stamp_ns`` arrived on ``topic``;
        whether the sample is now answered.

        Raises
        ------
        KeyError
            ``topic`` is not one of ``ack_topics``.

        """
        if topic not in self.ack_stamp_ns:
            raise KeyError(f"'{topic}' is not a lockstep ack topic; expected one of "
                           f"{self.ack_topics}")
        self.counters.acks += 1
        self.ack_stamp_ns[topic] = self._received(self.ack_stamp_ns[topic], stamp_ns)
        return self.answered()

    def _received(self, latest: int, stamp_ns: int) -> int:
        if stamp_ns < self.sample_ns:
            self.counters.stale += 1
        elif stamp_ns == latest:
            self.counters.duplicates += 1
        return max(latest, int(stamp_ns))

    # ------------------------------------------------------------ questions
    def missing(self) -> list[str]:
        """
        The topics whose answer for the current sample is not in yet
        (``pressure_commands`` first, then the ack topics in order).
        """
        t = self.sample_ns
        late = [topic for topic, stamp in self.ack_stamp_ns.items() if stamp < t]
        if self.command_stamp_ns < t:
            late.insert(0, PRESSURE_COMMANDS)
        return late

    def answered(self) -> bool:
        """The command and every acknowledgement for the current sample are in."""
        t = self.sample_ns
        return self.command_stamp_ns >= t and all(
            stamp >= t for stamp in self.ack_stamp_ns.values())

    def timed_out(self, now_s: float) -> bool:
        """
        Whether, at wall time ``now_s``, the current sample has waited
        longer than ``timeout_s`` without its answer.  A yes is counted once
        and restarts the wait, so an unanswered plant that cannot step (its
        simulated time is over) counts one timeout per ``timeout_s``.
        """
        if self.waiting_since_s is None or self.answered():
            return False
        if now_s - self.waiting_since_s > self.timeout_s:
            self.counters.timeouts += 1
            self.waiting_since_s = float(now_s)
            return True
        return False


class StartGate:
    """
    When a lockstep plant may publish its first sample.

    Time starts once the loop listens -- at least one command publisher,
    ``min_listeners`` ``flow_rates`` subscribers and ``min_state_listeners``
    ``plant_state`` subscribers -- and has done so without a break for
    ``start_wait_s`` wall seconds.

    Parameters
    ----------
    min_listeners : int
        ``>= 1``.
    min_state_listeners : int
        ``>= 0``.
    start_wait_s : float
        ``>= 0``.

    Examples
    --------
    >>> from microflu_common.topics import FLOW_RATES, PLANT_STATE, PRESSURE_COMMANDS
    >>> gate = StartGate(min_listeners=2, min_state_listeners=0, start_wait_s=0.5)
    >>> counts = {PRESSURE_COMMANDS: 1, FLOW_RATES: 2, PLANT_STATE: 0}
    >>> gate.ready(counts, now_s=1.0), gate.ready(counts, now_s=1.5)
    (False, True)

    """

    def __init__(self, min_listeners: int = 1, min_state_listeners: int = 0,
                 start_wait_s: float = 0.5):
        if min_listeners < 1:
            raise ValueError(f"'min_listeners' must be an integer >= 1, got {min_listeners!r}")
        if min_state_listeners < 0:
            raise ValueError(f"'min_state_listeners' must be an integer >= 0, got "
                             f"{min_state_listeners!r}")
        if not start_wait_s >= 0:
            raise ValueError(f"'start_wait_s' must be a number of wall seconds >= 0, got "
                             f"{start_wait_s!r}")
        self.min_listeners = int(min_listeners)
        self.min_state_listeners = int(min_state_listeners)
        self.start_wait_s = float(start_wait_s)
        self.seen_since_s: float | None = None

    def graph_ready(self, counts: Mapping[str, int]) -> bool:
        """
        Whether ``counts`` -- publishers of ``pressure_commands``,
        subscribers of ``flow_rates`` and of ``plant_state``, keyed by those
        topic names -- meet the minimums.
        """
        return (counts[PRESSURE_COMMANDS] > 0
                and counts[FLOW_RATES] >= self.min_listeners
                and counts[PLANT_STATE] >= self.min_state_listeners)

    def ready(self, counts: Mapping[str, int], now_s: float) -> bool:
        """
        Whether time may start at wall time ``now_s`` given the graph
        ``counts`` (see :meth:`graph_ready`); a count below its minimum
        restarts the settling wait.
        """
        if not self.graph_ready(counts):
            self.seen_since_s = None
            return False
        if self.seen_since_s is None:
            self.seen_since_s = float(now_s)
        return now_s - self.seen_since_s >= self.start_wait_s
