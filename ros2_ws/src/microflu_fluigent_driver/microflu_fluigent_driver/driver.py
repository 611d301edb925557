"""
The driver's logic without ROS: commands through the safety envelope, the
set-point / read-back round of each tick, the USB link (loss, safe hold,
reconnect with back-off), live tuning and the safe shutdown (rclpy-free).

``fluigent_node`` only turns messages and parameters into calls of
:class:`FluigentDriver` and its :class:`Sample` s into ``flow_rates``; the
tests drive the same object through the fake SDK with a clock of their own.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping

import numpy as np

from .config import DriverConfig, with_tuning
from .readback import ReadBack, SdkErrors
from .safety import Backoff, EnvelopeLimits, SafetyEnvelope
from .sdk_adapter import OK, USB_ERROR, FluigentAdapter
from .session import SdkSession, SessionError
from .status import DriverStatus

#: ``log(level, text)``, level ``'info'``, ``'warning'`` or ``'error'``
Log = Callable[[str, str], None]
#: a repeated warning of one kind is logged at most once per this many s
THROTTLE_S = 1.0


def _no_log(level: str, text: str) -> None:
    """The default :data:`Log`: say nothing."""


def _to_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


@dataclass(frozen=True)
class Sample:
    """
    One round of readings to publish: flows (m^3/s) and regulator pressures
    (Pa gauge; empty when one is missing), stamped by the caller's ``stamp()``
    between the flow and the pressure reads, and the set points the
    instruments held over the interval that ends with these readings (the
    previous round's, after the envelope; empty after a (re)start, not known).
    """

    stamp: Any
    flows_m3_s: np.ndarray
    pressures_pa: np.ndarray | tuple
    applied_pa: np.ndarray | tuple = ()


@dataclass
class Link:
    """The USB link: up, or down and waiting for the next reconnect attempt."""

    backoff: Backoff
    connected: bool = True
    usb_losses: int = 0
    reconnect_attempts: int = 0
    last_error: str = ""
    next_reconnect_s: float = 0.0

    def lost(self, now_s: float) -> float:
        """The link went down; return the wait before the first attempt (s)."""
        self.connected = False
        self.usb_losses += 1
        return self._wait(now_s)

    def failed(self, now_s: float, error: str) -> float:
        """A reconnect attempt failed; return the wait before the next (s)."""
        self.last_error = error
        return self._wait(now_s)

    def restored(self) -> None:
        self.backoff.reset()
        self.connected = True
        self.last_error = ""

    def due(self, now_s: float) -> bool:
        return not self.connected and now_s >= self.next_reconnect_s

    def _wait(self, now_s: float) -> float:
        delay = self.backoff.next_delay()
        self.next_reconnect_s = now_s + delay
        return delay


class FluigentDriver:
    """
    The hardware bench: open the SDK session, then run the loop.

    Parameters
    ----------
    adapter : FluigentAdapter
        The SDK, in SI units.
    config : DriverConfig
    clock : callable, optional
        Monotonic time in s (default ``time.monotonic``).
    log : Log, optional
    report : callable, optional
        Receives the one-line shutdown report (default: stderr; it must work
        after ROS is gone).

    Raises
    ------
    SessionError
        The session cannot be opened; it was closed safely first.

    """

    def __init__(self, adapter: FluigentAdapter, config: DriverConfig, *,
                 clock: Callable[[], float] = time.monotonic, log: Log = _no_log,
                 report: Callable[[str], None] = _to_stderr):
        self.config, self.clock, self.log, self._report = config, clock, log, report
        self.adapter = adapter
        self.session = SdkSession(adapter, config)
        self.errors = SdkErrors(adapter.error_name)
        self.link = Link(config.backoff())
        self.rejected_commands = 0
        self._held: np.ndarray | None = None      # the last round's set points
        self._closed = False
        self._status = DriverStatus()
        self._last_warning: dict[str, float] = {}
        try:
            limits = self.session.open(config.limits)
        except BaseException:
            self.shutdown("start-up failed")
            raise
        now = clock()
        self.readback = ReadBack(config.n_lines, now)
        self.envelope = SafetyEnvelope(config.n_lines, limits, now)

    # ------------------------------------------------------------ commands
    def command(self, values) -> np.ndarray:
        """
        Take a valid command, in Pa gauge, one per line, into the envelope; return
        it clamped to the bounds (a clamp is counted and logged).
        """
        values = np.asarray(values, dtype=float)
        clamped = self.envelope.command(values, self.clock())
        if np.any(clamped != values):
            self._warn("clamped", f"pressure command {values.tolist()} Pa outside the envelope: "
                       f"clamped to {clamped.tolist()} "
                       f"({self.envelope.counters.clamped_commands} so far)")
        return clamped

    def reject(self, reason: str) -> None:
        """A malformed command was dropped (``reason`` says why)."""
        self.rejected_commands += 1
        self._warn("dropped", f"dropped pressure command ({reason}); {self.rejected_commands} "
                   f"dropped so far")

    # ------------------------------------------------------------ tuning
    def check_tuning(self, changes: Mapping) -> EnvelopeLimits:
        """
        The envelope limits with the live-settable ``changes``; ValueError
        if the envelope refuses them (nothing changes).
        """
        return with_tuning(self.envelope.limits, changes, self.envelope.n)

    def apply_tuning(self, changes: Mapping) -> None:
        """Apply ``changes`` now and to every later session (reconnects)."""
        self.envelope.set_limits(self.check_tuning(changes))
        lim = self.envelope.limits
        self.config = replace(self.config, limits=replace(
            self.config.limits, rate_max_pa_s=lim.rate_max_pa_s,
            watchdog_timeout_s=lim.watchdog_timeout_s))

    # ------------------------------------------------------------ the loop
    def tick(self, stamp: Callable[[], Any] = lambda: None) -> Sample | None:
        """
        One round: the envelope's set points out, flows and pressures in.
        Returns the sample to publish, or None (link down, a flow missing).
        """
        now = self.clock()
        if not self.link.connected:
            if self.link.due(now):
                self._reconnect(now)
            return None
        out = self.envelope.step(now)
        held, self._held = self._held, np.array(out, dtype=float)
        lost = False
        for k, idx in enumerate(self.config.pressure_channels):
            lost |= self._note(self.adapter.set_pressure_pa(idx, out[k]), "fgt_set_pressure",
                               idx, now)
        if not lost:
            flows, pressures, t, lost = self._read(now, stamp)
            if not lost:
                taken = self.readback.take(flows, pressures)
                return None if taken is None else Sample(t, *taken, () if held is None else held)
        self._connection_lost(now)
        return None

    def _read(self, now: float, stamp: Callable[[], Any]):
        n, a, lost = self.config.n_lines, self.adapter, False
        flows, pressures = np.full(n, np.nan), np.full(n, np.nan)
        for k, idx in enumerate(self.config.sensor_channels):
            r = a.read_flow_m3_s(idx)
            lost |= self._note(r.code, "fgt_get_sensorValue", idx, now)
            flows[k] = r.value
            if r.code == OK:
                self.readback.counter(k, r.counter_ms, now)
        t = stamp()
        for k, idx in enumerate(self.config.pressure_channels):
            r = a.read_pressure_pa(idx)
            lost |= self._note(r.code, "fgt_get_pressure", idx, now)
            pressures[k] = r.value
        return flows, pressures, t, lost

    def _note(self, code: int, function: str, index: int, now: float) -> bool:
        """Record a non-OK SDK code; True if it means the USB link is gone."""
        name = self.errors.note(code, function, index, now)
        if name is not None:
            self._warn("sdk_error", f"{function}({index}): {name} (code {code})")
        return code == USB_ERROR

    # ------------------------------------------------------------ the link
    def _connection_lost(self, now: float) -> None:
        delay = self.link.lost(now)
        self.envelope.hold_safe(now)
        self.session.hold_safe()
        self.log("error", f"USB connection lost: holding the safe pressure "
                 f"{self.config.safe_pressure_pa:g} Pa; reconnecting in {delay:g} s")

    def _reconnect(self, now: float) -> None:
        self.link.reconnect_attempts += 1
        try:
            limits = self.session.reopen(self.config.limits)
        except SessionError as exc:
            delay = self.link.failed(now, str(exc))
            self.log("warning", f"reconnect attempt {self.link.reconnect_attempts} failed "
                     f"({exc}); next in {delay:g} s")
            return
        self.readback.restart(now)
        self._held = None            # what the instruments hold after a reconnect: unknown
        self.envelope.set_limits(limits)
        self.envelope.hold_safe(now)
        self.link.restored()
        self.log("info", f"reconnected after {self.link.reconnect_attempts} attempt(s); "
                 f"holding the safe pressure until the next command")

    def _warn(self, kind: str, text: str) -> None:
        """A warning of ``kind``, at most once per ``THROTTLE_S``."""
        now = self.clock()
        last = self._last_warning.get(kind)
        if last is None or now - last >= THROTTLE_S:
            self._last_warning[kind] = now
            self.log("warning", text)

    # ------------------------------------------------------------ status, shutdown
    def status(self) -> tuple[int, str, dict]:
        """
        ``(level, message, values)`` for ``/diagnostics``; level 0 OK,
        1 WARN, 2 ERROR (see :mod:`.status`).
        """
        return self._status.report(self, self.clock())

    @property
    def closed(self) -> bool:
        """True once :meth:`shutdown` ran (nothing is sent to the SDK any more)."""
        return self._closed

    def shutdown(self, reason: str) -> None:
        """
        Safe pressure on every channel, then ``fgt_close``; report it.
        Idempotent; needs no ROS.
        """
        if self._closed:
            return
        self._closed = True
        self._report(f"[fluigent] {reason}: {self.session.close_safely()}")
