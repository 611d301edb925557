"""
The filter's command/measurement timeline: which command each measurement
is predicted with, and when (a pure core, no rclpy, no filter).

``kalman_node`` feeds :class:`FilterTimeline` the stamped commands
(``pressure_commands``) and measurements (``flow_rates``) as they arrive; the
timeline answers with the :class:`Event` s the node carries out in order:
what the filter does (reset, predict, update, step), which estimate to
publish, what to log and when to (re)start or stop the command-wait timer.
Stamps are integer nanoseconds.

Rules
-----
* One filter step per measurement stamped ``t``: predict with the command
  applied over the last interval, i.e. the latest command stamped *before*
  ``t`` (``u(k-1)``), then update with the measurement.  Before any command
  the node's ``initial_command`` holds.  A measurement that says which set
  points the regulators held over that interval (``flow_rates.position``,
  :attr:`Measurement.applied`: the plant and the driver report them) is
  predicted with those instead: a restarted plant or driver holds 0 Pa until
  its subscription to the commands is matched (after a kill -9 of the plant,
  1.5 s with Fast DDS's default discovery), an envelope clamps or rate-limits,
  and the filter must not believe the commands it sees were applied.
* The first measurement after a start or a reset is an update only: the
  prior (``x0 = 0``, ``P0``) is taken at its time.
* A measurement the node could not read (NaN, infinite, wrong length or
  names: ``y is None``) is a predict-only step, counted in
  ``skipped_measurements`` with its reason.
* A stamp equal to the last one is a duplicate: ignored and counted.
* A stamp ``n > 1`` periods after the last one bridges the ``n - 1`` missing
  samples with predictions, each with the command that was applied then (at
  most :data:`MAX_BRIDGED_SAMPLES` of them), counted in ``missing_samples``.
* A stamp going backwards (bag replay restart, simulation reset) resets the
  filter to its prior and forgets the commands (``resets``).
* Commands overtaken by measurements (lockstep simulation, see
  :mod:`microflu_common.lockstep`, step 2): once a controller has answered
  every measurement, a measurement that finds no command stamped at or after
  the previous measurement waits for it; later measurements wait behind it,
  in order.  A command that arrives releases every measurement whose command
  is in; the wait timer (``command_wait_s``, run by the node) or more than
  :data:`PENDING_MAX` waiting measurements release the oldest one with the
  held command (``late_commands``).

"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from microflu_common.units import ns_to_s

#: longest run of missing samples bridged by predictions (the covariance has
#: long reached its open-loop size by then)
MAX_BRIDGED_SAMPLES = 1000
#: measurements that may wait for their command at once
PENDING_MAX = 50
#: commands kept while waiting for the measurement they precede
COMMAND_HISTORY = 100

# Event kinds, in the order the node must carry them out
RESET = "reset"            #: filter back to its prior; ``text`` is the warning to log
PREDICT = "predict"        #: ``kf.predict(u)`` (a bridged missing sample)
UPDATE = "update"          #: ``kf.update(y)`` (first measurement: update only)
STEP = "step"              #: ``kf.step(u, y)``, ``y`` None = predict only
ESTIMATE = "estimate"      #: publish the estimate for ``tag``; ``y`` None = not updated;
#                             ``u``: the set points the measurement said were held (or None)
WARN = "warn"              #: log ``text`` (throttled)
WAIT = "wait"              #: (re)start the command-wait timer
STOP_WAIT = "stop_wait"    #: cancel the command-wait timer


@dataclass(frozen=True, eq=False)
class Measurement:
    """
    One ``flow_rates`` sample as the timeline sees it.

    Attributes
    ----------
    stamp_ns : int
        Measurement time (ns).
    y : (p,) ndarray or None
        Measured flows (m^3/s); None if the message could not be read.
    reason : str
        Why ``y`` is None ('' otherwise).
    tag : object
        Handed back on the :data:`ESTIMATE` event (the node's message stamp).
    applied : (n,) ndarray or None
        The set points the regulators held over the interval that ends at
        ``stamp_ns`` (Pa gauge), as the actuator reports them
        (:func:`microflu_common.topics.applied_setpoints`); None: not
        reported, the commands tell.

    """

    stamp_ns: int
    y: np.ndarray | None
    reason: str = ""
    tag: Any = None
    applied: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Event:
    """Something the node must do; ``kind`` is one of the constants above."""

    kind: str
    u: np.ndarray | None = None
    y: np.ndarray | None = None
    tag: Any = None
    text: str = ""


class FilterTimeline:
    """
    Orders commands and measurements into filter operations.

    Parameters
    ----------
    period_ns : int
        Filter sample time (ns): the flow-meter period.
    initial_command : (m,) ndarray
        Pressure references (Pa gauge) assumed before the first command and
        after a reset; the attribute may be replaced (live retuning) and is
        used from the next reset on.
    command_wait_s : float
        Longest wait (wall s) of a measurement for its command; 0 = never
        wait.  The node runs the timer; this only decides whether to wait.

    Attributes
    ----------
    last_stamp_ns : int or None
        Stamp of the last processed measurement (None: none since the start
        or the last reset).
    pending : deque of Measurement
        Measurements waiting, in order, for their command.
    measurements, skipped_measurements, duplicate_measurements,
    missing_samples, resets, commands_received, command_waits, late_commands : int
        Counters for the diagnostics.
    last_skip_reason : str
        Why the last skipped measurement was skipped.
    command_ages_s : list of float
        Age of the command each measurement was predicted with (s), since the
        diagnostics last took them (:meth:`take_command_ages`).

    """

    def __init__(self, period_ns: int, initial_command: np.ndarray, command_wait_s: float):
        if not (isinstance(period_ns, int) and period_ns > 0):
            raise ValueError(f"period_ns must be a positive integer (ns), got {period_ns!r}")
        if not command_wait_s >= 0:
            raise ValueError(f"command_wait_s must be >= 0 (s), got {command_wait_s!r}")
        self.period_ns = period_ns
        self.initial_command = initial_command
        self.command_wait_s = command_wait_s
        self.measurements = 0
        self.skipped_measurements = 0
        self.duplicate_measurements = 0
        self.missing_samples = 0
        self.resets = 0
        self.commands_received = 0
        self.command_waits = 0
        self.late_commands = 0
        self.last_skip_reason = ""
        self.command_ages_s: list[float] = []
        #: bounded: the oldest goes on late when it overflows
        self.pending: deque[Measurement] = deque()
        self._reset()

    def _reset(self) -> None:
        self.last_stamp_ns: int | None = None
        self._commands: deque[tuple[int, np.ndarray]] = deque()
        self._command_base = self.initial_command.copy()
        self._command_base_ns: int | None = None      # None: the initial command
        self._newest_command_ns: int | None = None
        self._expect_answer = False

    def values(self) -> dict:
        """The counters for the diagnostics' key/values."""
        names = ("measurements", "skipped_measurements", "duplicate_measurements",
                 "missing_samples", "resets", "command_waits", "late_commands")
        return {**{n: getattr(self, n) for n in names}, "commands": self.commands_received}

    def take_command_ages(self) -> list[float]:
        """The command ages (s) since the last call, and forget them."""
        ages, self.command_ages_s = self.command_ages_s, []
        return ages

    # ------------------------------------------------------------ inputs
    def command(self, stamp_ns: int, u: np.ndarray) -> list[Event]:
        """
        Take a pressure command, in Pa gauge, stamped ``stamp_ns``; releases the
        measurements that were waiting for it.
        """
        self.commands_received += 1
        if len(self._commands) >= COMMAND_HISTORY:
            self._command_base_ns, self._command_base = self._commands.popleft()
        self._commands.append((stamp_ns, u))
        if self._newest_command_ns is None or stamp_ns > self._newest_command_ns:
            self._newest_command_ns = stamp_ns
        events: list[Event] = []
        self._drain(events)
        return events

    def measurement(self, m: Measurement) -> list[Event]:
        """A measurement: processed now, or queued behind its missing command."""
        events: list[Event] = []
        if self.pending or (self.command_wait_s > 0 and self._waiting_for_answer(m)):
            # keep the order: a newer sample waits behind the one that waits
            if not self.pending:
                self.command_waits += 1
                events.append(Event(WAIT))
            self.pending.append(m)
            if len(self.pending) > PENDING_MAX:
                self._process_late(events)
            return events
        self._process(m, events)
        return events

    def wait_timeout(self) -> list[Event]:
        """
        The command-wait timer fired: the oldest waiting measurement goes
        on with the held command.
        """
        events = [Event(STOP_WAIT)]
        if self.pending:
            self._process_late(events)
        return events

    # ------------------------------------------------------------ rules
    def _command_before(self, stamp_ns: int) -> np.ndarray:
        """
        The latest command stamped before ``stamp_ns`` (the one the plant held
        over the interval that ends at the measurement).
        """
        while self._commands and self._commands[0][0] < stamp_ns:
            self._command_base_ns, self._command_base = self._commands.popleft()
        return self._command_base

    def _waiting_for_answer(self, m: Measurement) -> bool:
        """
        Whether ``m`` still lacks the command answering the previous
        measurement although a controller answered every sample so far.
        """
        if not self._expect_answer or self.last_stamp_ns is None:
            return False
        if m.stamp_ns <= self.last_stamp_ns:
            return False          # duplicate or reset: nothing to wait for
        return self._newest_command_ns is None or self._newest_command_ns < self.last_stamp_ns

    def _drain(self, events: list[Event]) -> None:
        """Process the waiting measurements whose commands are in."""
        while self.pending and not self._waiting_for_answer(self.pending[0]):
            self._process(self.pending.popleft(), events)
        if self.pending:
            self.command_waits += 1
            events.append(Event(WAIT))
        else:
            events.append(Event(STOP_WAIT))

    def _process_late(self, events: list[Event]) -> None:
        m = self.pending.popleft()
        self.late_commands += 1
        events.append(Event(WARN, text=(
            f"no command answered the measurement at {ns_to_s(self.last_stamp_ns):.3f} s "
            f"within {self.command_wait_s} s: holding the previous one "
            f"({self.late_commands} so far)")))
        self._process(m, events)
        self._drain(events)

    def _process(self, m: Measurement, events: list[Event]) -> None:
        stamp_ns = m.stamp_ns
        if self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            self.resets += 1
            events.append(Event(RESET, text=(
                f"measurement stamp went back from {ns_to_s(self.last_stamp_ns):.3f} s to "
                f"{ns_to_s(stamp_ns):.3f} s: filter reset to its prior ({self.resets} resets)")))
            self._reset()
        if self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns:
            self.duplicate_measurements += 1
            return
        if m.y is None:
            self.skipped_measurements += 1
            self.last_skip_reason = m.reason
            events.append(Event(WARN, text=f"measurement at {ns_to_s(stamp_ns):.3f} s skipped "
                                           f"(predict only): {m.reason}"))
        self.measurements += 1
        if self.last_stamp_ns is None:
            self._command_before(stamp_ns)
            if m.y is not None:
                events.append(Event(UPDATE, y=m.y))
        else:
            self._bridge(stamp_ns, events)
            u = self._command_before(stamp_ns)
            events.append(Event(STEP, u=u if m.applied is None else m.applied, y=m.y))
        if self._command_base_ns is not None:
            # one sample period with a controller in lockstep; more = a late or
            # missing command (or an open-loop hold)
            self.command_ages_s.append(ns_to_s(stamp_ns - self._command_base_ns))
        # a controller answered the previous measurement: expect it to answer this one
        self._expect_answer = (self.last_stamp_ns is not None
                               and self._command_base_ns is not None
                               and self._command_base_ns >= self.last_stamp_ns)
        self.last_stamp_ns = stamp_ns
        events.append(Event(ESTIMATE, u=m.applied, y=m.y, tag=m.tag))

    def _bridge(self, stamp_ns: int, events: list[Event]) -> None:
        """
        Predictions for the samples missing before ``stamp_ns``, each with
        its own command.
        """
        n = max(1, int(round((stamp_ns - self.last_stamp_ns) / self.period_ns)))
        if n > 1:
            self.missing_samples += n - 1
            first = max(1, n - MAX_BRIDGED_SAMPLES)
            for j in range(first, n):
                events.append(Event(PREDICT, u=self._command_before(self.last_stamp_ns
                                                                    + j * self.period_ns)))
