"""``kalman_node`` (node name ``kalman``): the paper's Kalman filter on the
bench's flow meters.

Subscribes
    ``flow_rates`` (sensor_msgs/JointState, sensor-data QoS): ``velocity`` =
    measured line flows (m^3/s), names = the bench's line names.
    ``pressure_commands`` (sensor_msgs/JointState, reliable): ``effort`` =
    pressure references (Pa gauge).

Publishes (both reliable, stamped with the measurement's stamp)
    ``state_estimate``: ``name`` = the simplified model's state names
    (``<line>.q``, ``q_out``, ``p_junction``, ``<line>.p_reg``,
    ``<line>.dp_reg``, ...), ``position`` = estimate (SI: m^3/s, Pa, Pa/s^k),
    ``velocity`` = its standard deviation ``sqrt(diag P)``.
    ``flow_estimate``: like ``flow_rates``: ``name`` = line names, ``velocity``
    = estimated line flows (m^3/s), ``effort`` = estimated regulator
    pressures (Pa gauge).
    ``/diagnostics`` (~1 Hz, wall clock so that a stalled graph is reported):
    NIS (last and mean since the previous report; expected value = number of
    flow meters), trace(P), measurement age, the largest age of the command
    used (one period with a controller in lockstep), skipped / duplicate /
    missing measurement counts, resets.

One filter step per measurement, predicted with the command applied over the
last interval (``u(k-1)``).  Which command applies to which measurement --
skipped, duplicate and missing samples, stamps going backwards, measurements
waiting for an overtaken command in lockstep (:mod:`microflu_common.lockstep`)
-- is decided by :mod:`microflu_estimator.timeline`; the parameters are
:data:`microflu_estimator.kalman_params.TABLE`.  This node converts messages
and parameters, runs the filter and the command-wait timer, and publishes.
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

from . import timeline as tl
from .kalman import KalmanFilter
from .kalman_params import TABLE, TUNING_PARAMETERS, KalmanTuning, tuning


class KalmanNode(Node):
    def __init__(self, **kwargs):
        super().__init__("kalman", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names = bench.line_names
        self.n_lines = bench.n_lines
        self.model = m = SimplifiedModel(bench)
        values = rc.declare_table(self, TABLE, bench=bench)   # ValueError on a bad file
        self.sample_time_s = values["sample_time_s"]
        self.command_wait_s = values["command_wait_s"]
        cfg = tuning(m, values)
        self.kf = KalmanFilter(m.discretize(self.sample_time_s), cfg.q, cfg.r, p0=cfg.p0)
        self.timeline = tl.FilterTimeline(s_to_ns(self.sample_time_s), cfg.initial_command,
                                          self.command_wait_s)
        self._apply_tuning(cfg)
        self._flow_idx = m.flow_indices[:self.n_lines]
        self._reg_idx = m.regulator_pressure_indices

        self.rejected_commands = 0
        self._skips_at_report = 0
        self._nis_window: list[float] = []
        self._start_wall = time.monotonic()
        self._last_receipt_wall: float | None = None
        self._last_log = 0.0

        self.add_on_set_parameters_callback(rc.parameter_validator(
            self, TABLE, self.n_lines, lambda values, changes: tuning(self.model, values)))
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.state_pub = self.create_publisher(JointState, rc.STATE_ESTIMATE, rc.COMMAND_QOS)
        self.flow_pub = self.create_publisher(JointState, rc.FLOW_ESTIMATE, rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.PRESSURE_COMMANDS, self._on_command,
                                 rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.FLOW_RATES, self._on_measurement,
                                 rc.SENSOR_QOS)
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "kalman filter")
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self.diagnostics.update, clock=wall)
        self._wait_timer = self.create_timer(max(self.command_wait_s, 1.0e-3),
                                             self._on_wait_timeout, clock=wall)
        self._wait_timer.cancel()
        self.get_logger().info(
            f"Kalman filter on {self.n_lines} lines {self.line_names}: {m.n_states} states, "
            f"T = {self.sample_time_s:g} s, beta = {values['beta']:g}")

    # ------------------------------------------------------------ parameters
    def _tuning(self, changes=()) -> KalmanTuning:
        """The tuning of the current parameters with ``changes`` applied;
        ValueError naming the key and the expected value if invalid."""
        return tuning(self.model, rc.table_values(self, TABLE, changes, self.n_lines))

    def _apply_tuning(self, cfg: KalmanTuning) -> None:
        self.p0 = cfg.p0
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

    # ------------------------------------------------------------ inputs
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
        self._last_receipt_wall = time.monotonic()
        try:
            y, reason = rc.joint_state_field(msg, "velocity", self.line_names), ""
        except ValueError as exc:
            y, reason = None, str(exc)
        self._run(self.timeline.measurement(
            tl.Measurement(rc.stamp_to_ns(msg.header.stamp), y, reason, msg.header.stamp)))

    def _on_wait_timeout(self) -> None:
        self._run(self.timeline.wait_timeout())

    def _run(self, events: list[tl.Event]) -> None:
        """Carry out the timeline's events, in order."""
        kf = self.kf
        for ev in events:
            if ev.kind == tl.STEP:
                kf.step(ev.u, ev.y)
            elif ev.kind == tl.PREDICT:
                kf.predict(ev.u)
            elif ev.kind == tl.UPDATE:
                kf.update(ev.y)
            elif ev.kind == tl.ESTIMATE:
                if ev.y is not None:
                    self._nis_window.append(kf.last_nis)
                self._publish(ev.tag)
            elif ev.kind == tl.RESET:
                self.get_logger().warning(ev.text)
                kf.reset(p0=self.p0)
            elif ev.kind == tl.WARN:
                self._log_throttled(ev.text)
            elif ev.kind == tl.WAIT:
                self._wait_timer.reset()
            elif ev.kind == tl.STOP_WAIT:
                self._wait_timer.cancel()
            else:
                raise ValueError(f"unknown timeline event '{ev.kind}'")

    def _publish(self, stamp) -> None:
        x = self.kf.x
        self.state_pub.publish(rc.joint_state(stamp, self.model.state_names, position=x,
                                              velocity=self.kf.std()))
        self.flow_pub.publish(rc.joint_state(stamp, self.line_names,
                                             velocity=x[self._flow_idx],
                                             effort=x[self._reg_idx]))

    def _log_throttled(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_log > 1.0:
            self._last_log = now
            self.get_logger().warning(text)

    # ------------------------------------------------------------ diagnostics
    def measurement_gap_s(self) -> float:
        """Wall seconds since the last measurement (since start if none yet)."""
        since = self._last_receipt_wall if self._last_receipt_wall is not None \
            else self._start_wall
        return time.monotonic() - since

    def _health(self, gap: float) -> tuple[int, str]:
        t = self.timeline
        level, message = rc.OK, "estimating"
        if t.last_stamp_ns is None and t.measurements == 0:
            level, message = rc.OK, "waiting for flow_rates"
        new_skips = t.skipped_measurements - self._skips_at_report
        self._skips_at_report = t.skipped_measurements
        if new_skips:
            level = rc.WARN
            message = f"{new_skips} measurements skipped (predict only): {t.last_skip_reason}"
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
        }


def main(args=None):
    raise SystemExit(rc.run_node(KalmanNode, args))


if __name__ == "__main__":
    main()
