"""
What the driver reports on ``/diagnostics`` (rclpy-free): the level, one
message and the key-values, from the state of a
:class:`~microflu_fluigent_driver.driver.FluigentDriver`.

ERROR: the USB link is down, the watchdog holds the safe pressure, or the SDK
returned an error code in the last ``ERROR_MEMORY_S``.  WARN: no command yet,
readings skipped, commands clamped or dropped since the last report, or a flow
unit that stopped refreshing.  The node maps the levels onto
``diagnostic_msgs/DiagnosticStatus``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .driver import FluigentDriver

OK, WARN, ERROR = 0, 1, 2


class DriverStatus:
    """
    Builds the reports; remembers the counts of the previous one, so that a
    warning says what happened since then.
    """

    def __init__(self):
        self._prev_counts = (0, 0, 0)

    def report(self, d: "FluigentDriver", now_s: float) -> tuple[int, str, dict]:
        """``(level, message, values)`` at time ``now_s``."""
        errors, warnings = self._errors(d, now_s), self._warnings(d, now_s)
        if errors:
            level, message = ERROR, "; ".join(errors + warnings)
        elif warnings:
            level, message = WARN, "; ".join(warnings)
        else:
            level, message = OK, "running"
        return level, message, self.values(d, now_s)

    @staticmethod
    def _errors(d: "FluigentDriver", now_s: float) -> list[str]:
        out = []
        link, env = d.link, d.envelope
        if not link.connected:
            out.append(f"USB connection lost, holding the safe pressure; reconnect attempt "
                       f"{link.reconnect_attempts + 1} in "
                       f"{max(link.next_reconnect_s - now_s, 0.0):.1f} s"
                       + (f" ({link.last_error})" if link.last_error else ""))
        if env.tripped:
            out.append(f"watchdog: no valid pressure command for {env.command_age_s(now_s):.2f} "
                       f"s (> {env.limits.watchdog_timeout_s:g} s), ramping to the safe "
                       f"pressure")
        recent = d.errors.recent(now_s)
        if recent:
            out.append("SDK errors: " + ", ".join(f"{name} from {fn}({idx})"
                                                  for fn, idx, name in recent))
        return out

    def _warnings(self, d: "FluigentDriver", now_s: float) -> list[str]:
        out = []
        if d.link.connected and not d.envelope.has_command:
            out.append("waiting for the first pressure command, holding the safe pressure")
        counts = (d.readback.nan_total, d.envelope.counters.clamped_commands,
                  d.rejected_commands)
        new = [b - a for a, b in zip(self._prev_counts, counts)]
        self._prev_counts = counts
        for count, what in zip(new, ("NaN/invalid readings skipped",
                                     "commands clamped to the envelope",
                                     "malformed commands dropped")):
            if count:
                out.append(f"{count} {what}")
        if d.link.connected:
            stale = [d.config.line_names[k] for k in d.readback.stale(now_s)]
            if stale:
                out.append(f"flow units not refreshing: {stale}")
        return out

    @staticmethod
    def values(d: "FluigentDriver", now_s: float) -> dict:
        """The key-values: state, envelope counters, readings, link, clocks."""
        env, c, rb = d.envelope, d.envelope.counters, d.readback
        return {
            "connected": d.link.connected,
            "channels": d.session.channel_text,
            "set_point_pa": env.output.tolist(),
            "target_pa": env.target.tolist(),
            "command_age_s": env.command_age_s(now_s),
            "flow_m3_s": rb.last_flows.tolist(),
            "pressure_pa": rb.last_pressures.tolist(),
            "pressure_min_pa": env.limits.pressure_min_pa.tolist(),
            "pressure_max_pa": env.limits.pressure_max_pa.tolist(),
            "commands": c.commands,
            "clamped_commands": c.clamped_commands,
            "clamped_values": c.clamped_values,
            "rate_limited_steps": c.rate_limited_steps,
            "watchdog_trips": c.watchdog_trips,
            "safe_holds": c.safe_holds,
            "rejected_commands": d.rejected_commands,
            "published": rb.published,
            "skipped_samples": rb.skipped,
            "nan_flow_readings": rb.nan_flow.tolist(),
            "nan_pressure_readings": rb.nan_pressure.tolist(),
            "sdk_errors": d.errors.summary(),
            "usb_losses": d.link.usb_losses,
            "reconnect_attempts": d.link.reconnect_attempts,
            "hardware_time_s": [(u.value or 0) / 1000.0 for u in rb.clocks],
            "hardware_counter_wraps": [u.wraps for u in rb.clocks],
            "repeated_samples": [u.repeats for u in rb.clocks],
        }
