"""
``kalman_node`` (node name ``kalman``): the paper's Kalman filter on the
bench's flow meters and, where read back, the regulators' pressures.

Subscribes ``flow_rates`` (sensor-data QoS; ``velocity`` = line flows, m^3/s;
``effort`` = regulator pressure read-back, Pa gauge, a measurement where
finite while ``use_pressure_measurements``), ``pressure_commands`` (reliable;
``effort`` = references, Pa gauge) and ``regulator_model`` (latched; adopted
while ``adopt_regulator_models``: :mod:`microflu_estimator.adoption`).
Publishes, reliable, with the measurement's stamp: ``state_estimate``
(``name`` = the model's state names, ``position`` = estimate in SI,
``velocity`` = ``sqrt(diag P)``) and ``flow_estimate`` (line names,
``velocity`` = flows, ``effort`` = regulator pressures); ``header.frame_id``
is :data:`~microflu_estimator.gate.REJECTED_FRAME_ID` for a rejected sample.
``/diagnostics`` (~1 Hz wall, at once on a new rejection or ERROR): NIS
(whole, flows, pressures), trace(P), ages, counts, adoptions and refusals.

One filter step per measurement, predicted with ``u(k-1)``: which command
goes with which measurement is :mod:`microflu_estimator.timeline`'s call,
which measurements are used :mod:`microflu_estimator.gate`'s (a rejected
sample is predicted over; after ``rejection_error_count`` in a row the node
is in ERROR and publishes nothing, so the MPC's staleness supervisor holds);
the level :mod:`microflu_estimator.status`'s.  Parameters:
:data:`microflu_estimator.kalman_params.TABLE`.
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from microflu_common import ros_edge as rc
from microflu_common.topics import REGULATOR_MODEL, applied_setpoints
from microflu_common.units import ns_to_s, s_to_ns
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

from . import gate as gt
from . import status as st
from . import timeline as tl
from .adoption import ModelAdopter
from .kalman_params import TABLE, TUNING_PARAMETERS, KalmanTuning, build_filter, tuning


class KalmanNode(Node):
    def __init__(self, **kwargs):
        super().__init__("kalman", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names, self.n_lines = bench.line_names, bench.n_lines
        self.model = m = SimplifiedModel(bench)
        values = rc.declare_table(self, TABLE, bench=bench)   # ValueError on a bad file
        self.sample_time_s, self.command_wait_s = values["sample_time_s"], values["command_wait_s"]
        cfg = tuning(m, values)
        self.pressures, self.kf = cfg.pressures, build_filter(m, cfg, self.sample_time_s)
        self.timeline = tl.FilterTimeline(s_to_ns(self.sample_time_s), cfg.initial_command,
                                          self.command_wait_s)
        self.gate = gt.MeasurementGate(cfg.gate)
        self._apply_tuning(cfg)
        self.adopter = ModelAdopter(bench)
        self.last_pressures = np.full(self.n_lines, np.nan)
        self.rejected_commands = self._skips_at_report = self.pressure_incomplete = 0
        self._nis_window = gt.NisWindow()
        self._start_wall, self._last_receipt_wall, self._last_log = time.monotonic(), None, 0.0
        self.add_on_set_parameters_callback(rc.parameter_validator(
            self, TABLE, self.n_lines, lambda values, changes: tuning(self.model, values)))
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.state_pub = self.create_publisher(JointState, rc.STATE_ESTIMATE, rc.COMMAND_QOS)
        self.flow_pub = self.create_publisher(JointState, rc.FLOW_ESTIMATE, rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.PRESSURE_COMMANDS, self._on_command,
                                 rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.FLOW_RATES, self._on_measurement, rc.SENSOR_QOS)
        self.create_subscription(Float64MultiArray, REGULATOR_MODEL,
                                 self._on_regulator_model, rc.LATCHED_QOS)
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "kalman filter", topics={
            rc.FLOW_RATES: 1.0 / self.sample_time_s, rc.STATE_ESTIMATE: 1.0 / self.sample_time_s})
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self.diagnostics.update, clock=wall)
        self._wait_timer = self.create_timer(max(self.command_wait_s, 1.0e-3),
                                             self._on_wait_timeout, clock=wall, autostart=False)
        self.get_logger().info(
            f"Kalman filter on {self.n_lines} lines {self.line_names}: {m.n_states} states, "
            f"T = {self.sample_time_s:g} s, beta = {values['beta']:g}, pressure read-backs "
            f"{'used' if self.pressures else 'not used'}")

    def _apply_tuning(self, cfg: KalmanTuning) -> None:
        m = self.model
        self._flow_idx, self._reg_idx = m.flow_indices[:self.n_lines], m.regulator_pressure_indices
        self.p0 = cfg.p0
        self.gate.settings = cfg.gate
        self.timeout_warn_s, self.timeout_error_s = cfg.timeout_warn_s, cfg.timeout_error_s
        self.startup_grace_s = cfg.startup_grace_s
        self.timeline.initial_command = cfg.initial_command    # from the next reset on

    def _apply_parameters(self, params) -> None:
        if not any(prm.name in TUNING_PARAMETERS for prm in params):
            return
        cfg = tuning(self.model, rc.table_values(self, TABLE, (), self.n_lines))
        self.kf.set_noise(cfg.q, cfg.r)     # used from the next step on
        self._apply_tuning(cfg)
        self.get_logger().info("tuning updated: " + ", ".join(
            f"{prm.name}={prm.value}" for prm in params))

    def _on_command(self, msg: JointState) -> None:
        try:
            u = rc.joint_state_field(msg, "effort", self.line_names)
        except ValueError as exc:
            self.rejected_commands += 1
            self._log_throttled(f"dropped pressure command ({exc}); "
                                f"{self.rejected_commands} dropped so far")
            return
        self._run(self.timeline.command(rc.stamp_to_ns(msg.header.stamp), u))

    def _on_regulator_model(self, msg: Float64MultiArray) -> None:
        """
        Adopt published regulator models (:class:`ModelAdopter`); a bad
        message is refused with a WARN and the filter keeps its model.
        """
        values = rc.table_values(self, TABLE, (), self.n_lines)
        try:
            a = self.adopter.propose(
                self.kf, self.model, lambda: rc.regulator_model_from_msg(msg, self.line_names),
                values, self.last_pressures, self.timeline.last_stamp_ns is not None)
        except ValueError as exc:
            self.get_logger().warning(
                f"regulator_model refused, the filter keeps its model: {exc}")
            self.diagnostics.update()
            return
        if a is not None:
            self.model, self.kf = a.model, a.kf
            self._apply_tuning(a.tuning)
        self.get_logger().info(self.adopter.last_event)

    def _on_measurement(self, msg: JointState) -> None:
        """Read and screen a sample (``gate.screen``); a rejected one is predicted over."""
        self._last_receipt_wall = time.monotonic()
        try:
            y, reason = rc.joint_state_field(msg, "velocity", self.line_names), ""
        except ValueError as exc:
            y, reason = None, str(exc)
        if self.pressures and y is not None:
            p, bad = gt.read_back(msg.effort, msg.name, self.line_names)
            if bad:
                self.gate.reject_pressures(gt.UNREADABLE, bad)
            self.last_pressures, y = p, np.concatenate((y, p))
            self.pressure_incomplete += int(np.isnan(p).any())
        t = self.timeline
        y, stamp_ns, kind, why = self.gate.screen(
            y, rc.stamp_to_ns(msg.header.stamp), self.get_clock().now().nanoseconds,
            t.last_stamp_ns, t.period_ns)
        stamp = rc.ns_to_stamp(stamp_ns) if kind == gt.STAMP else msg.header.stamp
        why = reason or why
        self._run(t.measurement(tl.Measurement(stamp_ns, y, why, (stamp, kind, why),
                                               applied_setpoints(msg.position, self.n_lines))))

    def _on_wait_timeout(self) -> None:
        self._run(self.timeline.wait_timeout())

    def _run(self, events: list[tl.Event]) -> None:
        """Carry out the timeline's events, in order."""
        for ev in events:
            if ev.kind == tl.RESET:
                self.get_logger().warning(ev.text)
            if self.gate.carry_out(self.kf, ev, self.p0):
                continue
            if ev.kind == tl.ESTIMATE:
                self._estimate(ev)
            elif ev.kind == tl.WARN:
                self._log_throttled(ev.text)
            elif ev.kind == tl.WAIT:
                self._wait_timer.reset()
            elif ev.kind == tl.STOP_WAIT:
                self._wait_timer.cancel()
            else:
                raise ValueError(f"unknown timeline event '{ev.kind}'")

    def _estimate(self, ev: tl.Event) -> None:
        """Count the sample as used or rejected; publish unless in ERROR."""
        stamp, kind, reason = ev.tag
        kind = self.gate.settle(kind, reason)
        flows = (self.kf.x[self._flow_idx] * rc.UL_S_PER_M3_S).round(3)
        self.get_logger().debug(   # --log-level kalman:=debug: every sample
            f"sample {rc.stamp_to_ns(stamp)} ns: {kind or 'used'} {reason or ''} NIS "
            f"{self.kf.last_nis:.3g}, flows {flows.tolist()} uL/s")
        if not kind and ev.y is not None:
            self._nis_window.add(self.kf, self.n_lines)
        elif kind == gt.NIS:
            self._log_throttled(f"measurement rejected (predicted over): "
                                f"{self.gate.last_reason}")
        if kind and self.gate.run in (1, self.gate.settings.error_run):
            self.diagnostics.update()      # a new run of rejections, and its ERROR, at once
        if not self.gate.in_error:
            self._publish(stamp, gt.REJECTED_FRAME_ID if kind else "", ev.u)

    def _publish(self, stamp, frame_id: str, held=None) -> None:   # held: the set points
        x = self.kf.x                                 # the sample said the regulators held
        state = rc.joint_state(stamp, self.model.state_names, position=x,
                               velocity=self.kf.std(), effort=() if held is None else held)
        flow = rc.joint_state(stamp, self.line_names, velocity=x[self._flow_idx],
                              effort=x[self._reg_idx])
        state.header.frame_id = flow.header.frame_id = frame_id
        self.state_pub.publish(state)
        self.flow_pub.publish(flow)

    def _log_throttled(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)

    # ------------------------------------------------------------ diagnostics
    def measurement_gap_s(self) -> float:
        """Wall seconds since the last measurement (since start if none yet)."""
        return time.monotonic() - (self._last_receipt_wall or self._start_wall)

    def _diagnostic_status(self):
        t, kf = self.timeline, self.kf
        gap = self.measurement_gap_s()
        new_skips, self._skips_at_report = (t.skipped_measurements - self._skips_at_report,
                                            t.skipped_measurements)
        level, message = st.health(gap, self._last_receipt_wall is not None, new_skips,
                                   t.last_skip_reason, (self.gate.health(), self.adopter.health()),
                                   self.timeout_warn_s, self.timeout_error_s, self.startup_grace_s)
        ages = t.take_command_ages()
        age = float("nan") if t.last_stamp_ns is None else \
            ns_to_s(self.get_clock().now().nanoseconds - t.last_stamp_ns)
        return (rc.OK, rc.WARN, rc.ERROR)[level], message, {
            "nis_last": kf.last_nis,
            **self._nis_window.take(),
            "pressure_measurements": self.pressures,
            "pressure_incomplete_samples": self.pressure_incomplete,
            **self.adopter.values(),
            "trace_p": float(np.trace(kf.p)),
            "flow_std_m3_s": kf.std()[self._flow_idx].tolist(),
            "measurement_age_s": age,
            "command_age_max_s": max(ages) if ages else float("nan"),
            "measurement_gap_wall_s": gap,
            **t.values(), "rejected_commands": self.rejected_commands,
            **self.gate.values(),
        }


def main(args=None):
    raise SystemExit(rc.run_node(KalmanNode, args))


if __name__ == "__main__":
    main()
