"""
``kalman_node`` (node name ``kalman``): the paper's Kalman filter on the flow meters.

Subscribes ``flow_rates`` (sensor-data QoS; ``velocity`` = measured line flows, m^3/s) and
``pressure_commands`` (reliable; ``effort`` = pressure references, Pa gauge). Publishes,
reliable, stamped with the measurement's stamp: ``state_estimate`` (``name`` = the
simplified model's state names, ``position`` = estimate in SI, ``velocity`` = ``sqrt(diag
P)``) and ``flow_estimate`` (``name`` = line names, ``velocity`` = estimated flows,
``effort`` = estimated regulator pressures); ``header.frame_id`` is
:data:`~microflu_estimator.gate.REJECTED_FRAME_ID` when the sample was rejected.
``/diagnostics`` (~1 Hz on the wall clock, at once on a new rejection or ERROR): NIS (last,
mean; expected = number of meters), trace(P), measurement and command ages, skipped /
duplicate / missing / rejected counts, resets.

One filter step per measurement, predicted with ``u(k-1)``. Which command applies to which
measurement is decided by :mod:`microflu_estimator.timeline`; which measurements are used by
:mod:`microflu_estimator.gate` (bounds, stamp, NIS; a rejected sample is predicted over;
after ``rejection_error_count`` in a row the node is in ERROR and publishes no estimate, so
the MPC's staleness supervisor holds, then ramps down). Parameters:
:data:`microflu_estimator.kalman_params.TABLE`.
"""

from __future__ import annotations

import math
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_common.units import ns_to_s, s_to_ns
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

from . import gate as gt
from . import timeline as tl
from .kalman import KalmanFilter
from .kalman_params import TABLE, TUNING_PARAMETERS, KalmanTuning, tuning


class KalmanNode(Node):
    def __init__(self, **kwargs):
        super().__init__("kalman", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names, self.n_lines = bench.line_names, bench.n_lines
        self.model = m = SimplifiedModel(bench)
        values = rc.declare_table(self, TABLE, bench=bench)   # ValueError on a bad file
        self.sample_time_s, self.command_wait_s = values["sample_time_s"], values["command_wait_s"]
        cfg = tuning(m, values)
        self.kf = KalmanFilter(m.discretize(self.sample_time_s), cfg.q, cfg.r, p0=cfg.p0)
        self.timeline = tl.FilterTimeline(s_to_ns(self.sample_time_s), cfg.initial_command,
                                          self.command_wait_s)
        self.gate = gt.MeasurementGate(cfg.gate)
        self._apply_tuning(cfg)
        self._flow_idx, self._reg_idx = m.flow_indices[:self.n_lines], m.regulator_pressure_indices
        self.rejected_commands = self._skips_at_report = 0
        self._nis_window: list[float] = []
        self._start_wall, self._last_receipt_wall = time.monotonic(), None
        self.add_on_set_parameters_callback(rc.parameter_validator(
            self, TABLE, self.n_lines, lambda values, changes: tuning(self.model, values)))
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.state_pub = self.create_publisher(JointState, rc.STATE_ESTIMATE, rc.COMMAND_QOS)
        self.flow_pub = self.create_publisher(JointState, rc.FLOW_ESTIMATE, rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.PRESSURE_COMMANDS, self._on_command,
                                 rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.FLOW_RATES, self._on_measurement,
                                 rc.SENSOR_QOS)
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "kalman filter", topics={
            rc.FLOW_RATES: 1.0 / self.sample_time_s, rc.STATE_ESTIMATE: 1.0 / self.sample_time_s})
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self.diagnostics.update, clock=wall)
        self._wait_timer = self.create_timer(max(self.command_wait_s, 1.0e-3),
                                             self._on_wait_timeout, clock=wall, autostart=False)
        self.get_logger().info(
            f"Kalman filter on {self.n_lines} lines {self.line_names}: {m.n_states} states, "
            f"T = {self.sample_time_s:g} s, beta = {values['beta']:g}")

    def _tuning(self, changes=()) -> KalmanTuning:
        """The tuning with ``changes`` applied; ValueError naming key and value if invalid."""
        return tuning(self.model, rc.table_values(self, TABLE, changes, self.n_lines))

    def _apply_tuning(self, cfg: KalmanTuning) -> None:
        self.p0 = cfg.p0
        self.gate.settings = cfg.gate
        self.timeout_warn_s, self.timeout_error_s = cfg.timeout_warn_s, cfg.timeout_error_s
        self.timeline.initial_command = cfg.initial_command    # from the next reset on

    def _apply_parameters(self, params) -> None:
        if not any(prm.name in TUNING_PARAMETERS for prm in params):
            return
        cfg = self._tuning()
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

    def _on_measurement(self, msg: JointState) -> None:
        """Read and screen a sample (``gate.screen``); a rejected one is predicted over."""
        self._last_receipt_wall = time.monotonic()
        try:
            y, reason = rc.joint_state_field(msg, "velocity", self.line_names), ""
        except ValueError as exc:
            y, reason = None, str(exc)
        t = self.timeline
        y, stamp_ns, kind, why = self.gate.screen(
            y, rc.stamp_to_ns(msg.header.stamp), self.get_clock().now().nanoseconds,
            t.last_stamp_ns, t.period_ns)
        stamp = rc.ns_to_stamp(stamp_ns) if kind == gt.STAMP else msg.header.stamp
        why = reason or why
        self._run(t.measurement(tl.Measurement(stamp_ns, y, why, (stamp, kind, why))))

    def _on_wait_timeout(self) -> None:
        self._run(self.timeline.wait_timeout())

    def _run(self, events: list[tl.Event]) -> None:
        """Carry out the timeline's events, in order."""
        kf = self.kf
        for ev in events:
            if ev.kind == tl.STEP:
                self.gate.step(kf, ev.u, ev.y, self.p0)
            elif ev.kind == tl.PREDICT:
                kf.predict(ev.u)
            elif ev.kind == tl.UPDATE:
                kf.update(ev.y)
            elif ev.kind == tl.ESTIMATE:
                self._estimate(ev)
            elif ev.kind == tl.RESET:
                self.get_logger().warning(ev.text)
                kf.reset(p0=self.p0)
                self.gate.forget_time_base()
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
            self._nis_window.append(self.kf.last_nis)
        elif kind == gt.NIS:
            self._log_throttled(f"measurement rejected (predicted over): "
                                f"{self.gate.last_reason}")
        if kind and self.gate.run in (1, self.gate.settings.error_run):
            self.diagnostics.update()      # a new run of rejections, and its ERROR, at once
        if not self.gate.in_error:
            self._publish(stamp, gt.REJECTED_FRAME_ID if kind else "")

    def _publish(self, stamp, frame_id: str) -> None:
        x = self.kf.x
        state = rc.joint_state(stamp, self.model.state_names, position=x,
                               velocity=self.kf.std())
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
        since = self._last_receipt_wall if self._last_receipt_wall is not None \
            else self._start_wall
        return time.monotonic() - since

    def _health(self, gap: float) -> tuple[int, str]:
        t = self.timeline
        if t.last_stamp_ns is None and t.measurements == 0:   # start-up: no ERROR
            return rc.startup_status(gap, f"measurement on {rc.FLOW_RATES}")
        level, message = rc.OK, "estimating"
        new_skips = t.skipped_measurements - self._skips_at_report
        self._skips_at_report = t.skipped_measurements
        if new_skips:
            level = rc.WARN
            message = f"{new_skips} measurements skipped (predict only): {t.last_skip_reason}"
        gated = self.gate.health()
        if gated is not None and (gated[0] == 2 or level == rc.OK):   # skips say why
            level, message = (rc.WARN, rc.ERROR)[gated[0] - 1], gated[1]
        if gap > self.timeout_error_s:
            level, message = rc.ERROR, f"no measurement for {gap:.1f} s"
        elif gap > self.timeout_warn_s:
            level, message = rc.WARN, f"no measurement for {gap:.1f} s"
        return level, message

    def _diagnostic_status(self):
        t, kf = self.timeline, self.kf
        gap = self.measurement_gap_s()
        level, message = self._health(gap)
        nis, self._nis_window = self._nis_window, []
        ages = t.take_command_ages()
        age = float("nan")
        if t.last_stamp_ns is not None:
            age = ns_to_s(self.get_clock().now().nanoseconds - t.last_stamp_ns)
        counters = ("measurements", "skipped_measurements", "duplicate_measurements",
                    "missing_samples", "resets")
        return level, message, {
            "nis_last": kf.last_nis if math.isfinite(kf.last_nis) else
            (nis[-1] if nis else float("nan")),
            "nis_mean": float(np.mean(nis)) if nis else float("nan"),
            "nis_expected": kf.n_outputs,
            "trace_p": float(np.trace(kf.p)),
            "flow_std_m3_s": kf.std()[self._flow_idx].tolist(),
            "measurement_age_s": age,
            "command_age_max_s": max(ages) if ages else float("nan"),
            "measurement_gap_wall_s": gap,
            **{name: getattr(t, name) for name in counters},
            "commands": t.commands_received,
            "rejected_commands": self.rejected_commands,
            "command_waits": t.command_waits,
            "late_commands": t.late_commands,
            **self.gate.values(),
        }


def main(args=None):
    raise SystemExit(rc.run_node(KalmanNode, args))


if __name__ == "__main__":
    main()
