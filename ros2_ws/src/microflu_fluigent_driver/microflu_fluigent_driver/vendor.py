"""The vendor baseline (``regulation:=vendor_flow``, rig only): the
instruments' own flow loop instead of the graph's controller, so a lab can
compare the MPC and the PI with Fluigent's regulation on the same bench and
profile (rclpy-free).

Each line's pressure channel ``pressure_channels[k]`` is regulated by the
firmware so that its flow unit ``sensor_channels[k]`` reads the line's flow
setpoint: ``fgt_set_sensorRegulation(sensor, pressure, setpoint ul/min)``,
called again when a setpoint changes.  The driver takes the setpoints from
``flow_setpoints`` (m^3/s per line) instead of ``pressure_commands`` and
publishes ``flow_rates`` exactly as in pressure mode (flows and the
regulator read-back), so the recorder, the analysis and the live view see
the same topics.  The envelope stays:

* **pressure bounds**: the firmware keeps to the ``fgt_set_pressureLimit``
  programmed at start-up (``pressure_min_pa``, ``pressure_max_pa``, narrowed
  to each channel's range), which it applies during regulation;
* **setpoints** are checked (one finite flow per line) and clamped to each
  flow unit's ``fgt_get_sensorRange`` (counted);
* **watchdog**: no setpoint for ``watchdog_timeout_s`` (its source died) stops
  the regulation -- ``fgt_set_pressure`` on every channel -- and ramps the
  set points from the last regulator pressures to ``safe_pressure_pa`` at
  ``pressure_rate_max_pa_s`` (the one command clamp); a new setpoint
  resumes the regulation;
* **USB loss, shutdown**: as in pressure mode (safe pressure, which also
  stops the firmware loop; reconnect with back-off; the regulation resumes
  with the next setpoint).

The rate limit cannot apply to the firmware's own moves: that is the
vendor's loop being compared.  Before the first setpoint the envelope holds
the safe pressure, as in pressure mode.
"""

from __future__ import annotations

import numpy as np

from microflu_common.checks import finite_vector
from microflu_common.clamp import clamp_command

from .driver import FluigentDriver, Sample
from .session import SessionError


class VendorDriver(FluigentDriver):
    """:class:`.driver.FluigentDriver` with the instruments' flow loop (see
    the module docstring); same arguments.

    Raises
    ------
    SessionError
        The session cannot be opened, or a flow unit's range cannot be read;
        the session was closed safely first.
    """

    def __init__(self, adapter, config, **kwargs):
        super().__init__(adapter, config, **kwargs)
        self.setpoints_m3_s: np.ndarray | None = None
        self.setpoint_time: float | None = None
        self.regulating = False
        self.ramp_pa: np.ndarray | None = None       # set points after the watchdog
        self._last_ramp_s = 0.0
        self.counts = {"setpoints": 0, "clamped_setpoints": 0, "regulation_starts": 0,
                       "setpoint_watchdog_trips": 0}
        try:
            self.flow_min_m3_s, self.flow_max_m3_s = self._flow_ranges()
        except BaseException:
            self.shutdown("start-up failed")
            raise

    def _flow_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = [], []
        for name, idx in zip(self.config.line_names, self.config.sensor_channels):
            code, q_lo, q_hi = self.adapter.sensor_range_m3_s(idx)
            if code != 0 or not q_lo < q_hi:
                raise SessionError(f"fgt_get_sensorRange({idx}) for {name}: "
                                   f"{self.adapter.error_name(code)} ({q_lo}, {q_hi})")
            lo.append(q_lo)
            hi.append(q_hi)
        return np.array(lo), np.array(hi)

    # ------------------------------------------------------------ inputs
    def command(self, values):
        raise ValueError("regulation is vendor_flow: the driver follows flow_setpoints, "
                         "not pressure commands")

    def setpoint(self, values) -> np.ndarray:
        """A flow setpoint (m^3/s, one per line): clamped to the flow units'
        ranges, and into the firmware loop now (if the link is up); returned
        as applied.

        Raises
        ------
        ValueError
            Wrong length or a non-finite value; nothing changes.
        """
        q = finite_vector(values, self.config.n_lines, "flow setpoint",
                          "one flow per line, m^3/s")
        clamped = np.clip(q, self.flow_min_m3_s, self.flow_max_m3_s)
        self.counts["setpoints"] += 1
        if np.any(clamped != q):
            self.counts["clamped_setpoints"] += 1
            self._warn("clamped_setpoint", f"flow setpoint {q.tolist()} m^3/s outside the flow "
                       f"units' ranges: clamped to {clamped.tolist()}")
        now = self.clock()
        changed = self.setpoints_m3_s is None or np.any(clamped != self.setpoints_m3_s)
        self.setpoints_m3_s, self.setpoint_time = clamped, now
        if self.link.connected and (changed or not self.regulating):
            self._regulate(now)
        return clamped.copy()

    def _regulate(self, now: float) -> None:
        lost = False
        for k, (si, pi) in enumerate(zip(self.config.sensor_channels,
                                         self.config.pressure_channels)):
            lost |= self._note(self.adapter.set_flow_regulation_m3_s(
                si, pi, self.setpoints_m3_s[k]), "fgt_set_sensorRegulation", si, now)
        if lost:
            self.regulating = False
            self._connection_lost(now)
            return
        if not self.regulating:
            self.counts["regulation_starts"] += 1
            self.log("info", "the instruments' flow loop regulates every line "
                     "(fgt_set_sensorRegulation)")
        self.regulating, self.ramp_pa = True, None

    # ------------------------------------------------------------ the loop
    def tick(self, stamp=lambda: None) -> Sample | None:
        """One round: watchdog, the ramp after it if any, then the read-back."""
        now = self.clock()
        if not self.link.connected or (not self.regulating and self.ramp_pa is None):
            self.regulating = self.regulating and self.link.connected
            return super().tick(stamp)        # no setpoint yet, or the link is down
        if self.regulating and now - self.setpoint_time > self.envelope.limits.watchdog_timeout_s:
            self._trip(now)
        if self.ramp_pa is not None and self._ramp(now):
            return None
        flows, pressures, t, lost = self._read(now, stamp)
        if lost:
            self.regulating, self.ramp_pa = False, None
            self._connection_lost(now)
            return None
        taken = self.readback.take(flows, pressures)
        return None if taken is None else Sample(t, *taken)

    def _trip(self, now: float) -> None:
        """No setpoint for too long: stop the firmware loop, ramp to safe from
        the last regulator pressures."""
        self.regulating = False
        self.counts["setpoint_watchdog_trips"] += 1
        last = self.readback.last_pressures
        self.ramp_pa = np.where(np.isfinite(last), last, self.envelope.output)
        self._last_ramp_s = now
        self.log("error", f"no flow setpoint for {now - self.setpoint_time:.2f} s (> "
                 f"{self.envelope.limits.watchdog_timeout_s:g} s): the flow loop is stopped, "
                 f"ramping to the safe pressure {self.config.safe_pressure_pa:g} Pa")

    def _ramp(self, now: float) -> bool:
        """One step of the ramp to the safe pressure; True if the link was lost."""
        lim = self.envelope.limits
        dt = min(max(now - self._last_ramp_s, 0.0), lim.max_step_s)
        self._last_ramp_s = now
        self.ramp_pa = clamp_command(np.full(self.config.n_lines, lim.safe_pressure_pa),
                                     self.ramp_pa, u_min_pa=lim.pressure_min_pa,
                                     u_max_pa=lim.pressure_max_pa,
                                     du_max_pa=lim.rate_max_pa_s * dt)
        lost = False
        for k, idx in enumerate(self.config.pressure_channels):
            lost |= self._note(self.adapter.set_pressure_pa(idx, self.ramp_pa[k]),
                               "fgt_set_pressure", idx, now)
        if lost:
            self.ramp_pa = None
            self._connection_lost(now)
        return lost

    # ------------------------------------------------------------ status
    def status(self) -> tuple[int, str, dict]:
        level, message, values = super().status()
        now = self.clock()
        if self.ramp_pa is not None:
            level, message = 2, (f"watchdog: no flow setpoint for "
                                 f"{now - self.setpoint_time:.2f} s, ramping to the safe "
                                 f"pressure")
        elif self.regulating and level < 2:
            level, message = 0, "vendor flow regulation running"
        elif self.setpoints_m3_s is None and self.link.connected and level < 2:
            level, message = 1, "waiting for the first flow setpoint, holding the safe pressure"
        values.update({"regulation": "vendor_flow", "regulating": self.regulating,
                       "flow_setpoint_m3_s": ([] if self.setpoints_m3_s is None
                                              else self.setpoints_m3_s.tolist()),
                       "flow_setpoint_age_s": (float("inf") if self.setpoint_time is None
                                               else now - self.setpoint_time),
                       **self.counts})
        return level, message, values
