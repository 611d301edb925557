"""``fluigent_node``: the Fluigent pressure controllers and flow units in place
of ``plant_node``, behind a safety envelope.

Same topic contract as the simulated bench (see ``microflu_common.topics``):

* publishes ``flow_rates`` (sensor-data QoS) at ``sensor_rate_hz``:
  ``velocity`` = flow of each bench line (m^3/s) from its flow unit,
  ``effort`` = measured regulator pressure (Pa gauge; left empty when a
  pressure reading is missing), host time stamps (the node clock at the read);
* subscribes ``pressure_commands`` (reliable): ``effort`` = pressure
  references (Pa gauge) per line, validated with ``joint_state_field``;
* ``/diagnostics`` at 1 Hz: envelope counters, SDK error codes by name,
  connection state, hardware counters.

Line ``k`` of the bench file is driven by SDK pressure channel
``pressure_channels[k]`` and measured by SDK sensor channel
``sensor_channels[k]`` (indices as listed by ``fgt_get_pressureChannelsInfo`` /
``fgt_get_sensorChannelsInfo``).

Safety, independent of any controller (:mod:`.safety`): every set point is
clamped to ``[pressure_min_pa, pressure_max_pa]`` (read-only; the maximum is
also programmed into the instruments with ``fgt_set_pressureLimit``), slews at
most ``pressure_rate_max_pa_s``, and ramps to ``safe_pressure_pa`` when no
valid command came for ``watchdog_timeout_s``.  A USB loss holds the safe
state and reconnects with exponential back-off.  On shutdown (SIGINT,
SIGTERM, an exception) every channel is set to the safe pressure and
``fgt_close`` is called; this needs no ROS (it runs after rclpy shut down).
"""

from __future__ import annotations

import math
import signal
import sys
import time
import weakref
from collections import Counter
from dataclasses import replace

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench

from .safety import Backoff, CounterUnwrapper, EnvelopeLimits, SafetyEnvelope
from .sdk_adapter import OK, USB_ERROR, FluigentAdapter

#: a channel whose hardware counter did not move for this long is reported
STALE_DATA_S = 1.0
#: an SDK error stays in the diagnostics message for this long
ERROR_MEMORY_S = 2.0
#: nodes holding an SDK session, closed by main() whatever happens
_LIVE: "weakref.WeakSet[FluigentNode]" = weakref.WeakSet()


class SessionError(ValueError):
    """The SDK session cannot be opened as configured; the message says why."""


def parse_simulated_instrument(spec: str) -> tuple[str, int, int, list[int]]:
    """``'TYPE:SERIAL:VERSION:c1,c2,...'`` -> (type name, serial, version, config).

    Raises
    ------
    ValueError
        Naming the malformed part and the expected format.
    """
    parts = str(spec).split(":")
    expected = ("expected 'TYPE:SERIAL:VERSION:c1,c2,...' (TYPE a fgt_INSTRUMENT_TYPE name "
                "such as LineUP or MFCS_EZ, integers elsewhere; config as in the vendor manual)")
    if len(parts) != 4 or not parts[0]:
        raise ValueError(f"simulated instrument '{spec}': {expected}")
    try:
        serial, version = int(parts[1]), int(parts[2])
        config = [int(c) for c in parts[3].split(",") if c.strip()] if parts[3].strip() else []
    except ValueError:
        raise ValueError(f"simulated instrument '{spec}': {expected}") from None
    if not 0 < serial < 65536 or not 0 <= version < 65536:
        raise ValueError(f"simulated instrument '{spec}': serial must be in [1, 65535] and "
                         f"version in [0, 65535]")
    return parts[0], serial, version, config


def _check_indices(name: str, values, n: int, lines) -> list[int]:
    vals = list(values)
    if len(vals) != n:
        raise ValueError(f"parameter '{name}' has {len(vals)} entries, expected {n} "
                         f"(one SDK channel index per line {list(lines)})")
    if any(int(v) < 0 for v in vals):
        raise ValueError(f"parameter '{name}' has negative channel indices {vals}")
    if len(set(vals)) != len(vals):
        raise ValueError(f"parameter '{name}' lists a channel twice: {vals}")
    return [int(v) for v in vals]


class FluigentNode(Node):
    """The hardware bench (see the module docstring).

    Parameters
    ----------
    sdk : module, optional
        A ``Fluigent.SDK``-like module; default: import the vendor's.
    """

    def __init__(self, *, sdk=None, **kwargs):
        super().__init__("fluigent", **kwargs)
        self._closed = True  # nothing to close until the SDK is loaded
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names = bench.line_names
        n = bench.n_lines
        p = self.declare_parameter
        self.pressure_channels = _check_indices("pressure_channels", p(
            "pressure_channels", list(range(n)), rc.describe(
                "SDK pressure channel index (order of fgt_get_pressureChannelsInfo) that "
                "drives each bench line, in line order; structural", read_only=True)).value,
            n, self.line_names)
        self.sensor_channels = _check_indices("sensor_channels", p(
            "sensor_channels", list(range(n)), rc.describe(
                "SDK sensor channel index (order of fgt_get_sensorChannelsInfo) of the flow "
                "unit on each bench line, in line order; structural", read_only=True)).value,
            n, self.line_names)
        self.instrument_serials = [int(s) for s in (p(
            "instrument_serials", Parameter.Type.INTEGER_ARRAY, rc.describe(
                "Serial numbers of the instruments to initialise, in this order "
                "(fgt_init(serials)); unset or empty: every detected instrument",
                read_only=True)).value or [])]
        simulated = list(p("simulated_instruments", Parameter.Type.STRING_ARRAY, rc.describe(
            "Instruments the SDK should simulate (smoke test without hardware), each "
            "'TYPE:SERIAL:VERSION:c1,c2,...' passed to fgt_create_simulated_instr; unset or "
            "empty: real instruments only", read_only=True)).value or [])
        self.simulated = [parse_simulated_instrument(s) for s in simulated]
        self.sensor_rate_hz = p("sensor_rate_hz", 10.0, rc.describe(
            "Read/publish/set-point rate (Hz); the MFCS refreshes its data about every "
            "100 ms", read_only=True, float_range=(0.1, 1000.0))).value
        self.pressure_max_pa = p("pressure_max_pa", 150000.0, rc.describe(
            "Hard maximum of every pressure set point (Pa gauge); commands above are "
            "clamped and counted; also programmed with fgt_set_pressureLimit (glass "
            "reservoirs: 150 kPa)", read_only=True, float_range=(0.0, 1.0e6))).value
        self.pressure_min_pa = p("pressure_min_pa", 0.0, rc.describe(
            "Hard minimum of every pressure set point (Pa gauge)", read_only=True,
            float_range=(-1.0e5, 1.0e6))).value
        rate = p("pressure_rate_max_pa_s", bench.limits.pressure_rate_max_pa_s, rc.describe(
            "Largest set-point slope (Pa/s), also for the watchdog ramp; bench default",
            float_range=(1.0, 1.0e7))).value
        watchdog = p("watchdog_timeout_s", 0.5, rc.describe(
            "No valid pressure command for this long (s) -> ramp to safe_pressure_pa and "
            "report ERROR", float_range=(0.01, 60.0))).value
        self.safe_pressure_pa = p("safe_pressure_pa", 0.0, rc.describe(
            "Pressure (Pa gauge) held before the first command, on watchdog, on a lost "
            "connection and at shutdown", read_only=True, float_range=(-1.0e5, 1.0e6))).value
        backoff0 = p("reconnect_initial_s", 0.5, rc.describe(
            "First wait (s) before reconnecting after a USB loss; doubles each failure",
            read_only=True, float_range=(0.01, 60.0))).value
        backoff1 = p("reconnect_max_s", 10.0, rc.describe(
            "Longest wait (s) between reconnect attempts", read_only=True,
            float_range=(0.01, 3600.0))).value
        if self.pressure_min_pa >= self.pressure_max_pa:
            raise ValueError(f"pressure_min_pa ({self.pressure_min_pa}) must be below "
                             f"pressure_max_pa ({self.pressure_max_pa})")
        if not self.pressure_min_pa <= self.safe_pressure_pa <= self.pressure_max_pa:
            raise ValueError(f"safe_pressure_pa ({self.safe_pressure_pa}) must lie in "
                             f"[pressure_min_pa, pressure_max_pa] = [{self.pressure_min_pa}, "
                             f"{self.pressure_max_pa}]")
        self._requested = EnvelopeLimits(self.pressure_min_pa, self.pressure_max_pa, rate,
                                         self.safe_pressure_pa, watchdog,
                                         max_step_s=max(0.25, 2.5 / self.sensor_rate_hz))
        self.backoff = Backoff(backoff0, max(backoff1, backoff0))

        # counters (diagnostics)
        self.rejected_commands = 0
        self.published = 0
        self.skipped_samples = 0
        self.nan_readings = np.zeros(n, dtype=int)       # per line, flow
        self.nan_pressure_readings = np.zeros(n, dtype=int)
        self.error_counts: Counter[str] = Counter()
        self.recent_errors: dict[tuple[str, int], tuple[str, float]] = {}
        self.usb_losses = 0
        self.reconnect_attempts = 0
        self.last_reconnect_error = ""
        self.last_flows = np.full(n, math.nan)
        self.last_pressures = np.full(n, math.nan)
        self.flow_clocks = [CounterUnwrapper(16) for _ in range(n)]
        self._last_change = np.zeros(n)
        self._prev_counts = (0, 0, 0)

        # the SDK: from here on, anything that fails closes the session safely
        self.adapter = FluigentAdapter(sdk)
        self._closed = False
        self._session_open = False
        self.connected = False
        self.channel_text = ""
        _LIVE.add(self)
        try:
            limits = self._open_session()
            self._start_ros(limits)
        except BaseException:
            self._shutdown_hardware("start-up failed")
            raise

    def _start_ros(self, limits: EnvelopeLimits) -> None:
        n = len(self.line_names)
        now = time.monotonic()
        self.envelope = SafetyEnvelope(n, limits, now)
        self.connected = True
        self._last_change[:] = now
        self._next_reconnect = 0.0
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.flow_pub = self.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        self.create_subscription(JointState, rc.PRESSURE_COMMANDS, self._on_command,
                                 rc.COMMAND_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "Fluigent SDK")
        self.create_timer(1.0, self.diagnostics.update, clock=steady)
        self.create_timer(1.0 / self.sensor_rate_hz, self._tick, clock=steady)
        self.get_logger().info(
            f"Fluigent bench: {n} lines {self.line_names}; {self.channel_text}; envelope "
            f"{limits.pressure_min_pa.tolist()}..{limits.pressure_max_pa.tolist()} Pa, "
            f"{limits.rate_max_pa_s:g} Pa/s, watchdog {limits.watchdog_timeout_s:g} s, safe "
            f"{limits.safe_pressure_pa:g} Pa; {self.sensor_rate_hz:g} Hz")

    # ------------------------------------------------------------ session
    def _open_session(self) -> EnvelopeLimits:
        """(simulated instruments) -> detect -> init -> check channels -> units ->
        limits -> safe pressure."""
        a = self.adapter
        found = a.detect()
        present = {s for s, _ in found}
        created = False
        for type_name, serial, version, config in self.simulated:
            if serial in present:
                continue
            code = a.create_simulated(type_name, serial, version, config)
            if code != OK:
                raise SessionError(f"fgt_create_simulated_instr({type_name}, {serial}, "
                                   f"{version}, {config}) failed: {a.error_name(code)}")
            created = True
        if created:
            found = a.detect()
        if not found:
            raise SessionError(
                "no Fluigent instrument found: check the USB cable and power, and on Linux "
                "the udev rule (see the README); on a PC without hardware, ask the SDK for "
                "simulated instruments with -p simulated_instruments:=\"['TYPE:SERIAL:"
                "VERSION:c1,c2']\"")
        serials = [s for s, _ in found]
        if self.instrument_serials:
            missing = [s for s in self.instrument_serials if s not in serials]
            if missing:
                raise SessionError(f"instruments {missing} of 'instrument_serials' not found; "
                                   f"detected: {found}")
        code = a.init(self.instrument_serials or None)
        self._session_open = True
        if code != OK:
            raise SessionError(f"fgt_init failed: {a.error_name(code)} (detected: {found})")
        code_p, pch = a.pressure_channels()
        code_s, sch = a.sensor_channels()
        for what, code, chans, wanted in (("pressure", code_p, pch, self.pressure_channels),
                                          ("sensor", code_s, sch, self.sensor_channels)):
            if code != OK:
                raise SessionError(f"listing {what} channels failed: {a.error_name(code)}")
            bad = [i for i in wanted if i >= len(chans)]
            if bad:
                raise SessionError(
                    f"{what}_channels {wanted} asks for channel(s) {bad}, but the session has "
                    f"{len(chans)} {what} channel(s): "
                    f"{[c.describe() for c in chans] or 'none'}")
        problems = a.use_edge_units(self.pressure_channels, self.sensor_channels)
        if problems:
            raise SessionError("units: " + "; ".join(problems))
        n = len(self.line_names)
        lo = np.full(n, float(self.pressure_min_pa))
        hi = np.full(n, float(self.pressure_max_pa))
        for k, idx in enumerate(self.pressure_channels):
            code, r_lo, r_hi = a.pressure_range_pa(idx)
            if code != OK:
                raise SessionError(f"fgt_get_pressureRange({idx}) for {self.line_names[k]}: "
                                   f"{a.error_name(code)}")
            if math.isfinite(r_lo):
                lo[k] = max(lo[k], r_lo)
            if math.isfinite(r_hi):
                hi[k] = min(hi[k], r_hi)
        try:
            limits = replace(self._requested, pressure_min_pa=lo,
                             pressure_max_pa=hi).check(n)
        except ValueError as exc:
            raise SessionError(f"the instruments' pressure ranges and the envelope do not "
                               f"fit: {exc}") from None
        for k, idx in enumerate(self.pressure_channels):
            code = a.set_pressure_limit_pa(idx, lo[k], hi[k])
            if code != OK:
                raise SessionError(f"fgt_set_pressureLimit({idx}, {lo[k] / 100:g} mbar, "
                                   f"{hi[k] / 100:g} mbar) for {self.line_names[k]}: "
                                   f"{a.error_name(code)}")
        for idx in self.pressure_channels:
            code = a.set_pressure_pa(idx, limits.safe_pressure_pa)
            if code != OK:
                raise SessionError(f"setting the safe pressure on channel {idx}: "
                                   f"{a.error_name(code)}")
        self.channel_text = ", ".join(
            f"{name}: pressure {pch[pi].describe()} sensor {sch[si].describe()}"
            for name, pi, si in zip(self.line_names, self.pressure_channels,
                                    self.sensor_channels))
        for clock in self.flow_clocks:
            clock.reset()
        return limits

    def _connection_lost(self, now: float) -> None:
        self.connected = False
        self.usb_losses += 1
        self.envelope.hold_safe(now)
        for idx in self.pressure_channels:  # best effort: the bus is probably gone
            self.adapter.set_pressure_pa(idx, self.safe_pressure_pa)
        delay = self.backoff.next_delay()
        self._next_reconnect = now + delay
        self.get_logger().error(
            f"USB connection lost: holding the safe pressure {self.safe_pressure_pa:g} Pa; "
            f"reconnecting in {delay:g} s")

    def _reconnect(self, now: float) -> None:
        self.reconnect_attempts += 1
        try:
            self.adapter.close()
            self._session_open = False
            limits = self._open_session()
        except SessionError as exc:
            self.last_reconnect_error = str(exc)
            delay = self.backoff.next_delay()
            self._next_reconnect = now + delay
            self.get_logger().warning(f"reconnect attempt {self.reconnect_attempts} failed "
                                      f"({exc}); next in {delay:g} s")
            return
        self.envelope.set_limits(limits)
        self.envelope.hold_safe(now)
        self.backoff.reset()
        self.connected = True
        self.last_reconnect_error = ""
        self._last_change[:] = now
        self.get_logger().info(f"reconnected after {self.reconnect_attempts} attempt(s); "
                               f"holding the safe pressure until the next command")

    # ------------------------------------------------------------ parameters
    def _limits_with(self, params) -> EnvelopeLimits:
        lim = self.envelope.limits
        for param in params:
            if param.name == "pressure_rate_max_pa_s":
                lim = replace(lim, rate_max_pa_s=float(param.value))
            elif param.name == "watchdog_timeout_s":
                lim = replace(lim, watchdog_timeout_s=float(param.value))
        return lim.check(self.envelope.n)

    def _validate_parameters(self, params) -> SetParametersResult:
        try:
            self._limits_with(params)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        self.envelope.set_limits(self._limits_with(params))
        self._requested = replace(self._requested,
                                  rate_max_pa_s=self.envelope.limits.rate_max_pa_s,
                                  watchdog_timeout_s=self.envelope.limits.watchdog_timeout_s)

    # ------------------------------------------------------------ commands
    def _on_command(self, msg: JointState) -> None:
        try:
            values = rc.joint_state_field(msg, "effort", self.line_names)
        except ValueError as exc:
            self.rejected_commands += 1
            self.get_logger().warning(
                f"dropped pressure command ({exc}); {self.rejected_commands} dropped so far",
                throttle_duration_sec=1.0)
            return
        clamped = self.envelope.command(values, time.monotonic())
        if np.any(clamped != values):
            self.get_logger().warning(
                f"pressure command {values.tolist()} Pa outside the envelope: clamped to "
                f"{clamped.tolist()} ({self.envelope.counters.clamped_commands} so far)",
                throttle_duration_sec=1.0)

    # ------------------------------------------------------------ the loop
    def _note(self, code: int, function: str, index: int, now: float) -> bool:
        """Record a non-OK SDK code; True if it means the USB link is gone."""
        if code == OK:
            return False
        name = self.adapter.error_name(code)
        self.error_counts[name] += 1
        self.recent_errors[(function, index)] = (name, now)
        self.get_logger().warning(f"{function}({index}): {name} (code {code})",
                                  throttle_duration_sec=1.0)
        return code == USB_ERROR

    def _tick(self) -> None:
        now = time.monotonic()
        if not self.connected:
            if now >= self._next_reconnect:
                self._reconnect(now)
            return
        out = self.envelope.step(now)
        lost = False
        for k, idx in enumerate(self.pressure_channels):
            lost |= self._note(self.adapter.set_pressure_pa(idx, out[k]), "fgt_set_pressure",
                               idx, now)
        if lost:
            self._connection_lost(now)
            return
        n = len(self.line_names)
        flows = np.full(n, math.nan)
        pressures = np.full(n, math.nan)
        for k, idx in enumerate(self.sensor_channels):
            r = self.adapter.read_flow_m3_s(idx)
            lost |= self._note(r.code, "fgt_get_sensorValue", idx, now)
            flows[k] = r.value
            if r.code == OK:
                before = self.flow_clocks[k].value
                if self.flow_clocks[k].update(r.counter_ms) != before:
                    self._last_change[k] = now
        stamp = self.get_clock().now().to_msg()
        for k, idx in enumerate(self.pressure_channels):
            r = self.adapter.read_pressure_pa(idx)
            lost |= self._note(r.code, "fgt_get_pressure", idx, now)
            pressures[k] = r.value
        if lost:
            self._connection_lost(now)
            return
        self.last_flows, self.last_pressures = flows, pressures
        bad_p = ~np.isfinite(pressures)
        self.nan_pressure_readings += bad_p
        bad = ~np.isfinite(flows)
        if bad.any():
            self.nan_readings += bad
            self.skipped_samples += 1
            return
        effort = pressures if not bad_p.any() else ()
        self.flow_pub.publish(rc.joint_state(stamp, self.line_names, velocity=flows,
                                             effort=effort))
        self.published += 1

    # ------------------------------------------------------------ diagnostics
    def _diagnostic_status(self):
        now = time.monotonic()
        env = self.envelope
        c = env.counters
        for key in [k for k, (_, t) in self.recent_errors.items() if now - t > ERROR_MEMORY_S]:
            del self.recent_errors[key]
        errors, warnings = [], []
        if not self.connected:
            errors.append(f"USB connection lost, holding the safe pressure; reconnect attempt "
                          f"{self.reconnect_attempts + 1} in "
                          f"{max(self._next_reconnect - now, 0.0):.1f} s"
                          + (f" ({self.last_reconnect_error})" if self.last_reconnect_error
                             else ""))
        if env.tripped:
            errors.append(f"watchdog: no valid pressure command for "
                          f"{env.command_age_s(now):.2f} s (> "
                          f"{env.limits.watchdog_timeout_s:g} s), ramping to the safe pressure")
        if self.recent_errors:
            errors.append("SDK errors: " + ", ".join(
                f"{name} from {fn}({idx})" for (fn, idx), (name, _) in
                sorted(self.recent_errors.items())))
        if self.connected and not env.has_command:
            warnings.append("waiting for the first pressure command, holding the safe pressure")
        counts = (int(self.nan_readings.sum() + self.nan_pressure_readings.sum()),
                  c.clamped_commands, self.rejected_commands)
        new = [b - a for a, b in zip(self._prev_counts, counts)]
        self._prev_counts = counts
        if new[0]:
            warnings.append(f"{new[0]} NaN/invalid readings skipped")
        if new[1]:
            warnings.append(f"{new[1]} commands clamped to the envelope")
        if new[2]:
            warnings.append(f"{new[2]} malformed commands dropped")
        if self.connected:
            stale = [self.line_names[k] for k in range(len(self.line_names))
                     if now - self._last_change[k] > STALE_DATA_S]
            if stale:
                warnings.append(f"flow units not refreshing: {stale}")
        if errors:
            level, message = rc.ERROR, "; ".join(errors + warnings)
        elif warnings:
            level, message = rc.WARN, "; ".join(warnings)
        else:
            level, message = rc.OK, "running"
        return level, message, {
            "connected": self.connected,
            "channels": self.channel_text,
            "set_point_pa": env.output.tolist(),
            "target_pa": env.target.tolist(),
            "command_age_s": env.command_age_s(now),
            "flow_m3_s": self.last_flows.tolist(),
            "pressure_pa": self.last_pressures.tolist(),
            "pressure_min_pa": env.limits.pressure_min_pa.tolist(),
            "pressure_max_pa": env.limits.pressure_max_pa.tolist(),
            "commands": c.commands,
            "clamped_commands": c.clamped_commands,
            "clamped_values": c.clamped_values,
            "rate_limited_steps": c.rate_limited_steps,
            "watchdog_trips": c.watchdog_trips,
            "safe_holds": c.safe_holds,
            "rejected_commands": self.rejected_commands,
            "published": self.published,
            "skipped_samples": self.skipped_samples,
            "nan_flow_readings": self.nan_readings.tolist(),
            "nan_pressure_readings": self.nan_pressure_readings.tolist(),
            "sdk_errors": ", ".join(f"{k}: {v}" for k, v in sorted(self.error_counts.items())),
            "usb_losses": self.usb_losses,
            "reconnect_attempts": self.reconnect_attempts,
            "hardware_time_s": [(u.value or 0) / 1000.0 for u in self.flow_clocks],
            "hardware_counter_wraps": [u.wraps for u in self.flow_clocks],
            "repeated_samples": [u.repeats for u in self.flow_clocks],
        }

    # ------------------------------------------------------------ shutdown
    def _shutdown_hardware(self, reason: str) -> None:
        """Safe pressure on every channel, then fgt_close.  Idempotent; needs no ROS."""
        if self._closed:
            return
        self._closed = True
        results = []
        if self._session_open:
            for idx in self.pressure_channels:
                try:
                    code = self.adapter.set_pressure_pa(idx, self.safe_pressure_pa)
                    results.append(f"{idx}: {self.adapter.error_name(code)}")
                except Exception as exc:  # noqa: BLE001 - go on to the next channel and close
                    results.append(f"{idx}: {type(exc).__name__}: {exc}")
        try:
            code = self.adapter.close()
            closed = self.adapter.error_name(code)
        except Exception as exc:  # noqa: BLE001
            closed = f"{type(exc).__name__}: {exc}"
        self._session_open = False
        print(f"[fluigent] {reason}: safe pressure {self.safe_pressure_pa:g} Pa set on "
              f"channels {results or 'none (no session)'}; fgt_close: {closed}",
              file=sys.stderr, flush=True)

    def on_shutdown(self) -> None:
        """Called by ``ros_edge.run_node`` on SIGINT, SIGTERM or an exception."""
        self._shutdown_hardware("shutdown")

    def destroy_node(self):
        self._shutdown_hardware("node destroyed")
        return super().destroy_node()


def _on_signal(signum, frame) -> None:
    """SIGINT/SIGTERM: stop spinning, never interrupt the safe-state code.

    rclpy's own handler (installed by ``rclpy.init`` on top of this one) shuts
    the context down, so ``spin`` returns and ``run_node`` calls
    ``on_shutdown``; it then chains to this handler, which must not raise
    KeyboardInterrupt into the middle of that clean-up.  Shutting down here
    too covers a process where rclpy's handler is not installed; it races
    with rclpy's own shutdown, whose "already shut down" error is ignored.
    """
    try:
        rclpy.try_shutdown()
    except Exception:  # noqa: BLE001 - rclpy's handler shut the context down first
        pass


def main(args=None):
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    code = 1
    try:
        code = rc.run_node(FluigentNode, args)
    finally:
        for node in list(_LIVE):  # whatever happened, leave the hardware safe
            node._shutdown_hardware("exit")
    raise SystemExit(code)


if __name__ == "__main__":
    main()
