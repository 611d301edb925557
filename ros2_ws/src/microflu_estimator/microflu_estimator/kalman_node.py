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

One filter step per measurement: predict with the command applied over the
last interval (the latest command stamped before the measurement, i.e.
``u(k-1)``), update with the measurement.  A NaN, infinite, wrong-length or
wrongly named measurement is skipped (predict only) and counted; missing
samples (a stamp more than one period after the last one) are bridged by
predictions, each with its own command; a stamp going backwards (bag replay
restart, simulation reset) resets the filter to its prior.  The first
measurement after a start or reset is an update only: the prior ``x0 = 0``
(at rest, zero gauge pressure) with covariance ``P0`` is taken at its time.

In lockstep simulation the plant's next sample can reach this node before the
controller's command that produced it.  So once a controller has answered
every sample, a measurement that finds no command stamped at or after the
previous measurement waits up to ``command_wait_s`` (wall) for it, then goes
on with the held command (counted as ``late_commands``).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

from .kalman import (DEFAULT_INITIAL_FLOW_VARIANCE_M6_S2, DEFAULT_INITIAL_PRESSURE_VARIANCE,
                     PAPER_BETA, PAPER_R_M6_S2, KalmanFilter, initial_covariance,
                     paper_measurement_noise, paper_process_noise)

#: longest run of missing samples bridged by predictions (the covariance has
#: long reached its open-loop size by then)
MAX_BRIDGED_SAMPLES = 1000
#: commands kept while waiting for the measurement they precede
#: measurements that may wait for their command at once
PENDING_MAX = 50
COMMAND_HISTORY = 100

TUNING_PARAMETERS = ("beta", "r_diag_m6_s2", "q_flow_diag_m6_s2", "q_pressure_diag",
                     "initial_flow_variance_m6_s2", "initial_pressure_variance",
                     "measurement_timeout_warn_s", "measurement_timeout_error_s",
                     "initial_command_pa")


def _array(value, name: str) -> list[float]:
    """A list-valued parameter as floats (None / empty = not given)."""
    if value is None:
        return []
    if isinstance(value, (str, bytes, bool, int, float)):
        raise ValueError(f"{name} must be a list of numbers, got {value!r}")
    out = list(value)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in out):
        raise ValueError(f"{name} must be a list of numbers, got {out}")
    return [float(v) for v in out]


class KalmanNode(Node):
    def __init__(self, **kwargs):
        super().__init__("kalman", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names = bench.line_names
        self.model = SimplifiedModel(bench)
        m = self.model
        tuning = bench.controller
        p = self.declare_parameter
        self.sample_time_s = p("sample_time_s",
                               tuning.sample_time_s if tuning else 0.1, rc.describe(
            "Filter sample time (s); must equal the flow-meter period of flow_rates. "
            "Default: the bench's controller.sample_time; structural",
            read_only=True, float_range=(1.0e-4, 100.0))).value
        p("beta", tuning.kalman_beta if tuning else PAPER_BETA, rc.describe(
            "Dimensionless process-noise factor of the paper: Q_Q = beta*diag(1,..,1,N^2)"
            "*1e-18 (m^3/s)^2, Q_P = beta*1e8; > 0; not applied to a block given "
            "explicitly", float_range=(0.0, 1.0e6)))
        n_lines, n_flow, n_press = bench.n_lines, len(m.flow_indices), len(m.pressure_indices)
        p("r_diag_m6_s2", [tuning.kalman_r if tuning else PAPER_R_M6_S2] * n_lines, rc.describe(
            f"R_KF diagonal: flow-meter noise variances ((m^3/s)^2), {n_lines} values > 0 "
            f"in line order {self.line_names}"))
        pressure_names = [m.state_names[i] for i in m.pressure_indices]
        p("q_flow_diag_m6_s2", [], ParameterDescriptor(
            dynamic_typing=True,
            description=f"Explicit Q_KF flow-block diagonal ((m^3/s)^2), {n_flow} values "
                        f">= 0 for {[m.state_names[i] for i in m.flow_indices]}; empty = "
                        "the paper's beta form (paper real rig: [50, 1, 10, 100]*1e-20)"))
        p("q_pressure_diag", [], ParameterDescriptor(
            dynamic_typing=True,
            description=f"Explicit Q_KF pressure-block diagonal, {n_press} values >= 0 "
                        f"(Pa^2 for pressures, (Pa/s^k)^2 for k-th derivatives) for "
                        f"{pressure_names}; empty = the paper's beta form (paper real rig: "
                        "[10, 10, 10, 10, 1, 1, 1, 1, 1]*1e5)"))
        p("initial_flow_variance_m6_s2", DEFAULT_INITIAL_FLOW_VARIANCE_M6_S2, rc.describe(
            "Initial covariance P0 of each flow state ((m^3/s)^2, > 0); used at start "
            "and at every reset"))
        p("initial_pressure_variance", DEFAULT_INITIAL_PRESSURE_VARIANCE, rc.describe(
            "Initial covariance P0 of each pressure state (Pa^2, (Pa/s^k)^2 for "
            "derivatives; > 0); used at start and at every reset"))
        p("measurement_timeout_warn_s", 0.5, rc.describe(
            "Wall seconds without a measurement before diagnostics go WARN (> 0)",
            float_range=(1.0e-3, 3600.0)))
        p("measurement_timeout_error_s", 2.0, rc.describe(
            "Wall seconds without a measurement before diagnostics go ERROR "
            "(>= measurement_timeout_warn_s)", float_range=(1.0e-3, 3600.0)))
        self.command_wait_s = p("command_wait_s", 0.05, rc.describe(
            "Wall seconds a measurement may wait for the command answering the previous "
            "one when a controller has answered every sample (lockstep simulation: the "
            "plant's next sample can overtake it); then the previous command is held. "
            "0 = never wait; structural", read_only=True, float_range=(0.0, 10.0))).value
        p("initial_command_pa", [0.0] * n_lines, rc.describe(
            f"Pressure references (Pa gauge, {n_lines} values) assumed applied before the "
            "first pressure_commands message (and after a reset)"))

        cfg = self._config({})           # raises ValueError on a bad params file
        self.kf = KalmanFilter(m.discretize(self.sample_time_s), cfg["q"], cfg["r"],
                               p0=cfg["p0"])
        self._apply_config(cfg)
        self.period_ns = int(round(self.sample_time_s * 1e9))
        self._flow_idx = m.flow_indices[:n_lines]
        self._reg_idx = m.regulator_pressure_indices

        # counters and timing
        self.measurements = 0
        self.skipped_measurements = 0
        self.duplicate_measurements = 0
        self.missing_samples = 0
        self.resets = 0
        self.rejected_commands = 0
        self.commands_received = 0
        self.command_waits = 0
        self.late_commands = 0
        #: measurements waiting (in order) for the command that answers the one
        #: before them; bounded, the oldest goes on late when it overflows
        self._pending: deque[JointState] = deque()
        self.last_skip_reason = ""
        self._skips_at_report = 0
        self._nis_window: list[float] = []
        self._command_ages: list[float] = []
        self._start_wall = time.monotonic()
        self._last_receipt_wall: float | None = None
        self._last_log = 0.0
        self._reset_timeline()

        self.add_on_set_parameters_callback(self._validate_parameters)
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
            f"Kalman filter on {n_lines} lines {self.line_names}: {m.n_states} states, "
            f"T = {self.sample_time_s:g} s, beta = {self.get_parameter('beta').value:g}")

    # ------------------------------------------------------------ parameters
    def _config(self, changes: dict) -> dict:
        """Build Q, R, P0 and the rest from the current parameters overridden by
        ``changes``; raises ValueError with a reason if anything is invalid."""
        def value(name):
            return changes[name] if name in changes else self.get_parameter(name).value

        beta = float(value("beta"))
        if not (math.isfinite(beta) and beta > 0):
            raise ValueError(f"beta must be finite and > 0, got {beta}")
        q = paper_process_noise(self.model, beta,
                                _array(value("q_flow_diag_m6_s2"), "q_flow_diag_m6_s2"),
                                _array(value("q_pressure_diag"), "q_pressure_diag"))
        r = paper_measurement_noise(self.model, _array(value("r_diag_m6_s2"), "r_diag_m6_s2"))
        p0 = initial_covariance(self.model, float(value("initial_flow_variance_m6_s2")),
                                float(value("initial_pressure_variance")))
        warn = float(value("measurement_timeout_warn_s"))
        error = float(value("measurement_timeout_error_s"))
        if not (warn > 0 and error >= warn):
            raise ValueError(f"need 0 < measurement_timeout_warn_s ({warn}) <= "
                             f"measurement_timeout_error_s ({error})")
        u0 = np.asarray(_array(value("initial_command_pa"), "initial_command_pa"))
        if u0.shape != (len(self.line_names),) or not np.all(np.isfinite(u0)):
            raise ValueError(f"initial_command_pa must be {len(self.line_names)} finite "
                             f"pressures (Pa gauge), one per line {self.line_names}, "
                             f"got {u0.tolist()}")
        return {"q": q, "r": r, "p0": p0, "warn": warn, "error": error, "u0": u0}

    def _apply_config(self, cfg: dict) -> None:
        self.p0 = cfg["p0"]
        self.timeout_warn_s, self.timeout_error_s = cfg["warn"], cfg["error"]
        self.initial_command = cfg["u0"]

    def _validate_parameters(self, params) -> SetParametersResult:
        changes = {prm.name: prm.value for prm in params if prm.name in TUNING_PARAMETERS}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            self._config(changes)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        if not any(prm.name in TUNING_PARAMETERS for prm in params):
            return
        cfg = self._config({})
        self.kf.set_noise(cfg["q"], cfg["r"])     # used from the next step on
        self._apply_config(cfg)
        self.get_logger().info("tuning updated: " + ", ".join(
            f"{prm.name}={prm.value}" for prm in params))

    # ------------------------------------------------------------ inputs
    def _reset_timeline(self) -> None:
        self.last_stamp_ns: int | None = None
        self._commands: deque[tuple[int, np.ndarray]] = deque()
        self._command_base = self.initial_command.copy()
        self._command_base_ns: int | None = None      # None: the initial command
        self._newest_command_ns: int | None = None
        self._expect_answer = False

    def _on_command(self, msg: JointState) -> None:
        try:
            u = rc.joint_state_field(msg, "effort", self.line_names)
        except ValueError as exc:
            self.rejected_commands += 1
            self._log_throttled(f"dropped pressure command ({exc}); "
                                f"{self.rejected_commands} dropped so far")
            return
        stamp_ns = rc.stamp_to_ns(msg.header.stamp)
        self.commands_received += 1
        if len(self._commands) >= COMMAND_HISTORY:
            self._command_base_ns, self._command_base = self._commands.popleft()
        self._commands.append((stamp_ns, u))
        if self._newest_command_ns is None or stamp_ns > self._newest_command_ns:
            self._newest_command_ns = stamp_ns
        self._drain_pending()

    def _command_before(self, stamp_ns: int) -> np.ndarray:
        """The latest command stamped before ``stamp_ns`` (the one the plant held
        over the interval that ends at the measurement)."""
        while self._commands and self._commands[0][0] < stamp_ns:
            self._command_base_ns, self._command_base = self._commands.popleft()
        return self._command_base

    def _waiting_for_answer(self, msg: JointState) -> bool:
        """Whether ``msg`` still lacks the command answering the previous
        measurement although a controller answered every sample so far (in
        lockstep simulation the next measurement can overtake that command)."""
        if not self._expect_answer or self.last_stamp_ns is None:
            return False
        if rc.stamp_to_ns(msg.header.stamp) <= self.last_stamp_ns:
            return False          # duplicate or reset: nothing to wait for
        return self._newest_command_ns is None or self._newest_command_ns < self.last_stamp_ns

    def _on_measurement(self, msg: JointState) -> None:
        self._last_receipt_wall = time.monotonic()
        if self._pending or (self.command_wait_s > 0 and self._waiting_for_answer(msg)):
            # keep the order: a newer sample waits behind the one that waits
            if not self._pending:
                self.command_waits += 1
                self._wait_timer.reset()
            self._pending.append(msg)
            if len(self._pending) > PENDING_MAX:
                self._process_late()
            return
        self._process(msg)

    def _drain_pending(self) -> None:
        """Process the waiting measurements whose commands are in."""
        while self._pending and not self._waiting_for_answer(self._pending[0]):
            self._process(self._pending.popleft())
        if self._pending:
            self.command_waits += 1
            self._wait_timer.reset()
        else:
            self._wait_timer.cancel()

    def _process_late(self) -> None:
        pending = self._pending.popleft()
        self.late_commands += 1
        self._log_throttled(f"no command answered the measurement at "
                            f"{self.last_stamp_ns * 1e-9:.3f} s within {self.command_wait_s} "
                            f"s: holding the previous one ({self.late_commands} so far)")
        self._process(pending)
        self._drain_pending()

    def _on_wait_timeout(self) -> None:
        self._wait_timer.cancel()
        if self._pending:
            self._process_late()

    def _process(self, msg: JointState) -> None:
        stamp_ns = rc.stamp_to_ns(msg.header.stamp)
        if self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            self.resets += 1
            self.get_logger().warning(
                f"measurement stamp went back from {self.last_stamp_ns * 1e-9:.3f} s to "
                f"{stamp_ns * 1e-9:.3f} s: filter reset to its prior ({self.resets} resets)")
            self.kf.reset(p0=self.p0)
            self._reset_timeline()
        if self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns:
            self.duplicate_measurements += 1
            return
        try:
            y = rc.joint_state_field(msg, "velocity", self.line_names)
        except ValueError as exc:
            y = None
            self.skipped_measurements += 1
            self.last_skip_reason = str(exc)
            self._log_throttled(f"measurement at {stamp_ns * 1e-9:.3f} s skipped (predict "
                                f"only): {exc}")
        self.measurements += 1
        if self.last_stamp_ns is None:
            self._command_before(stamp_ns)
            if y is not None:
                self.kf.update(y)
        else:
            n = max(1, int(round((stamp_ns - self.last_stamp_ns) / self.period_ns)))
            if n > 1:            # missing samples: predict each with its own command
                self.missing_samples += n - 1
                first = max(1, n - MAX_BRIDGED_SAMPLES)
                for j in range(first, n):
                    self.kf.predict(self._command_before(self.last_stamp_ns
                                                         + j * self.period_ns))
            self.kf.step(self._command_before(stamp_ns), y)
        if y is not None:
            self._nis_window.append(self.kf.last_nis)
        if self._command_base_ns is not None:
            # one sample period with a controller in lockstep; more = a late or
            # missing command (or an open-loop hold)
            self._command_ages.append((stamp_ns - self._command_base_ns) * 1e-9)
        # a controller answered the previous measurement: expect it to answer this one
        self._expect_answer = (self.last_stamp_ns is not None
                               and self._command_base_ns is not None
                               and self._command_base_ns >= self.last_stamp_ns)
        self.last_stamp_ns = stamp_ns
        self._publish(msg.header.stamp)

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

    def _diagnostic_status(self):
        gap = self.measurement_gap_s()
        level, message = rc.OK, "estimating"
        if self.last_stamp_ns is None and self.measurements == 0:
            level, message = rc.OK, "waiting for flow_rates"
        new_skips = self.skipped_measurements - self._skips_at_report
        self._skips_at_report = self.skipped_measurements
        if new_skips:
            level = rc.WARN
            message = f"{new_skips} measurements skipped (predict only): {self.last_skip_reason}"
        if gap > self.timeout_error_s:
            level, message = rc.ERROR, f"no measurement for {gap:.1f} s"
        elif gap > self.timeout_warn_s:
            level, message = rc.WARN, f"no measurement for {gap:.1f} s"
        nis, ages = self._nis_window, self._command_ages
        self._nis_window, self._command_ages = [], []
        age = float("nan")
        if self.last_stamp_ns is not None:
            age = (self.get_clock().now().nanoseconds - self.last_stamp_ns) * 1e-9
        return level, message, {
            "nis_last": self.kf.last_nis if math.isfinite(self.kf.last_nis) else
            (nis[-1] if nis else float("nan")),
            "nis_mean": float(np.mean(nis)) if nis else float("nan"),
            "nis_expected": self.kf.n_outputs,
            "trace_p": float(np.trace(self.kf.p)),
            "flow_std_m3_s": self.kf.std()[self._flow_idx].tolist(),
            "measurement_age_s": age,
            "command_age_max_s": max(ages) if ages else float("nan"),
            "measurement_gap_wall_s": gap,
            "measurements": self.measurements,
            "skipped_measurements": self.skipped_measurements,
            "duplicate_measurements": self.duplicate_measurements,
            "missing_samples": self.missing_samples,
            "resets": self.resets,
            "commands": self.commands_received,
            "rejected_commands": self.rejected_commands,
            "command_waits": self.command_waits,
            "late_commands": self.late_commands,
        }


def main(args=None):
    raise SystemExit(rc.run_node(KalmanNode, args))


if __name__ == "__main__":
    main()
