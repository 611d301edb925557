"""
``mpc_node`` (node name ``mpc``): the paper's MPC on the ROS graph.

Subscribes ``state_estimate`` (JointState from ``kalman_node``: ``name`` =
the simplified model's state names, ``position`` = ``x_hat`` in SI;
COMMAND_QOS) and, on each new estimate as soon as it arrives, solves the QP
of :class:`microflu_mpc.mpc.MPCController` and publishes ``pressure_commands``
and ``flow_setpoints``.  Timing, staleness, the shared parameters and the
final safety clamp are those of :mod:`microflu_mpc.controller_node`.

Own parameters (:data:`microflu_mpc.mpc_params.TABLE`): ``horizon`` (steps),
``alpha`` (move weight with the error in uL/s and moves in Pa: the paper's
1e-7), ``flow_bound_penalty`` (exact penalty of the soft flow bounds, per uL/s
of violation per step) and ``offset_filter_time_s`` (s, ``.inf`` = off): the
time constant of the output-disturbance filter that compares the measured
flows on ``flow_rates`` (sensor-data QoS, matched to the estimate by stamp:
:mod:`microflu_mpc.matching`) with the estimate and makes tracking
offset-free on a mismatched model (see :class:`microflu_mpc.mpc.MPCSettings`);
``qp_solver`` (read-only): the QP back-end, ``daqp`` (default) or ``osqp``
(:mod:`microflu_mpc.qp`).
Changing ``horizon``, ``alpha``, ``flow_bound_penalty`` or ``sample_time_s``
rebuilds the prediction matrices and the QP; the other parameters
only change the bounds and the reference of the next step.

Diagnostics add: ``solver_status``, ``iterations``, ``solve_time_ms`` (the last solve),
``solve_time_{mean,p50,p95,p99,max}_ms`` and ``solve_time_count`` (every solve of the last
``SOLVE_WINDOW``), ``qp_solver``, ``fallbacks`` (steps that held the last command because the
QP was not solved),
``inaccurate`` (solved-inaccurate steps used), ``refinements`` (steps that
needed the second, tight solver pass), ``active_constraints`` (counts
over the horizon by kind), ``active_now`` (those on the applied move),
``slack_max_ul_s`` and ``rebuilds``.

Loop monitor (:mod:`microflu_mpc.loop_monitor`, parameters
``loop_monitor_*`` and ``fallback_*``): each step's setpoints, measured flows,
estimate and command are watched for sustained oscillation, a growing error
with no constraint active and an innovation far above the flow-meter noise;
its verdict raises the node's diagnostics to WARN/ERROR with the reason
(``loop_monitor``, ``loop_monitor_reason``, ``control_mode``,
``mode_switches``), every change is logged, and with ``fallback_enabled`` an
ERROR switches bumplessly to the PI law on the same lines, back after the
operator's ``ros2 param set <node> loop_monitor_reset true`` (set it back to
false to arm the next one) and ``fallback_hold_s`` of clean loop.
"""

from __future__ import annotations

import math
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.logging import LoggingSeverity
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from microflu_common import ros_edge as rc
from microflu_common.diagnostics import QuantileWindow, solve_time_values
from microflu_common.topics import applied_setpoints
from microflu_common.units import ns_to_s
from microflu_plant.simplified_model import SimplifiedModel

from . import mpc_params
from .controller_config import ControllerConfig
from .controller_node import ControllerNode
from .matching import WAIT_S as MEASUREMENT_WAIT_S  # noqa: F401 (re-export)
from .matching import EstimateMatcher
from .mpc import MPCController, MPCSettings
from .mpc_settings import guard_from_values, settings_from_values
from .preview import horizon_rows, parse


#: solves kept for the solve-time quantiles (10 min at 10 Hz)
SOLVE_WINDOW = 6000


class MPCNode(ControllerNode):
    TABLE = mpc_params.TABLE

    def __init__(self, node_name: str = "mpc", **kwargs):
        self.controller: MPCController | None = None
        self.guard = None
        self.matcher = EstimateMatcher()
        self._estimate_stamp_ns: int | None = None
        self.solve_times = QuantileWindow(SOLVE_WINDOW)   # every solve, not 1 Hz snapshots
        super().__init__(node_name, input_topic=rc.STATE_ESTIMATE, input_qos=rc.COMMAND_QOS,
                         **kwargs)
        self.create_subscription(JointState, rc.FLOW_RATES, self._on_measurement,
                                 rc.SENSOR_QOS)
        self.preview = None         # (times s, setpoints m^3/s) of setpoint_preview
        self.create_subscription(Float64MultiArray, rc.SETPOINT_PREVIEW, self._on_preview,
                                 rc.COMMAND_QOS)
        self.create_timer(0.01, self._release_deferred,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        s = self.controller.settings
        self.get_logger().info(
            f"MPC on {self.n_lines} lines {self.line_names}, {self.controller.n_states} "
            f"states, N={s.horizon}, alpha={s.alpha:g}, T={self.config.sample_time_s:g} s, "
            f"u in [{self.config.pressure_min_pa:g}, {self.config.pressure_max_pa:g}] Pa, "
            f"rate {self.config.pressure_rate_max_pa_s:g} Pa/s")

    @property
    def unmatched_estimates(self) -> int:
        return self.matcher.unmatched

    # ------------------------------------------------------------ parameters
    def _settings(self, config: ControllerConfig, values: dict) -> MPCSettings:
        base = self.controller.settings if self.controller is not None else None
        return settings_from_values(base, config, values)

    def check_parameters(self, config: ControllerConfig, values: dict) -> None:
        self._settings(config, values)       # MPCSettings validates N, alpha, penalty
        guard_from_values(values, config, self.bench)

    def apply_parameters(self, config: ControllerConfig, values: dict, changed: set) -> None:
        self.guard = guard_from_values(values, config, self.bench, self.guard)
        if "loop_monitor_reset" in changed and values["loop_monitor_reset"]:
            self.guard.reset()
            self.get_logger().info(f"loop monitor reset by the operator; control mode "
                                   f"{self.guard.switch.mode}")
        self.use_preview = bool(values["use_preview"])
        settings = self._settings(config, values)
        if self.controller is None:
            self.model = SimplifiedModel(self.bench)
            self.controller = MPCController(self.model.discretize(config.sample_time_s),
                                            settings)
            return
        model = None
        if "sample_time_s" in changed and config.sample_time_s != self.controller.model.dt:
            model = self.model.discretize(config.sample_time_s)
        if self.controller.update_settings(settings, model=model):
            self.get_logger().info(
                f"MPC matrices rebuilt: N={settings.horizon}, alpha={settings.alpha:g}, "
                f"T={self.controller.model.dt:g} s")

    # ------------------------------------------------------------ control
    def _on_input(self, msg) -> None:
        """
        Estimates go through the matcher (held back until their measurement
        is in while the offset filter is on and something publishes them).
        """
        hold = (math.isfinite(self.controller.settings.offset_filter_time_s)
                and self.count_publishers(rc.FLOW_RATES) > 0)
        self._forward(self.matcher.on_estimate(rc.stamp_to_ns(msg.header.stamp), msg,
                                               time.monotonic(), hold))

    def _forward(self, estimates) -> None:
        for msg in estimates:
            super()._on_input(msg)

    def _release_deferred(self) -> None:
        self._forward(self.matcher.release_due(time.monotonic()))

    def _on_measurement(self, msg: JointState) -> None:
        try:
            q = rc.joint_state_field(msg, "velocity", self.line_names)
        except ValueError:
            return      # the estimator skips and counts bad measurements; so do we
        self._forward(self.matcher.on_measurement(rc.stamp_to_ns(msg.header.stamp), q,
                                                  time.monotonic()))

    def _on_preview(self, msg: Float64MultiArray) -> None:
        try:
            self.preview = parse(*rc.multiarray_parts(msg), self.line_names)
        except ValueError as exc:
            self.get_logger().warning(f"{rc.SETPOINT_PREVIEW} ignored: {exc}",
                                      throttle_duration_sec=5.0)

    def parse_input(self, msg) -> np.ndarray:
        x_hat = rc.joint_state_field(msg, "position", self.model.state_names)
        # the filter passes on what its sample said the regulators held (effort)
        self.supervisor.note_held(applied_setpoints(msg.effort, self.n_lines))
        self._estimate_stamp_ns = rc.stamp_to_ns(msg.header.stamp)
        return x_hat

    def compute_command(self, inp: np.ndarray, config: ControllerConfig,
                        u_prev: np.ndarray) -> np.ndarray:
        y_meas = self.matcher.measurement(self._estimate_stamp_ns)
        y_ref = config.setpoints_m3_s
        if self.use_preview and self.preview is not None:   # the coming setpoints
            y_ref = horizon_rows(*self.preview, ns_to_s(self._estimate_stamp_ns),
                                 config.sample_time_s, self.controller.horizon, y_ref)
        u = self.controller.step(inp, y_ref, u_prev, y_meas=y_meas)
        st = self.controller.last_status
        self.solve_times.add(st.solve_time_s * 1e3)
        log = self.get_logger()
        if log.is_enabled_for(LoggingSeverity.DEBUG):
            log.debug(f"step at {self._estimate_stamp_ns} ns: setpoints "
                      f"{(config.setpoints_m3_s * rc.UL_S_PER_M3_S).round(3).tolist()} uL/s, "
                      f"u {np.round(u, 1).tolist()} Pa (was {np.round(u_prev, 1).tolist()}), "
                      f"{st.status} in {st.solve_time_s * 1e3:.3f} ms, {st.iterations} "
                      f"iterations, active {st.active_now or 'none'}")
        return self.guarded(u, inp, y_meas, config, u_prev)

    def guarded(self, u, x_hat, y_meas, config, u_prev) -> np.ndarray:
        """The loop monitor and the fallback on the proposal ``u``; logs events."""
        y = None if y_meas is None else np.asarray(y_meas, float)
        u, event = self.guard.step(self._now_ns() * 1e-9, u, u_prev, y, config,
                                   self.controller.model.h_ctrl @ x_hat)
        if event:
            self.get_logger().warning(event)
        return u

    def reset_controller(self) -> None:
        self.controller.reset()
        self.matcher.clear()

    def controller_diagnostics(self):
        st, ctrl = self.controller.last_status, self.controller
        level, message = rc.OK, ""
        if st.steps and not st.used:
            level, message = rc.WARN, f"solver {st.status}: last command held"
        if st.fallbacks:
            message = (message + "; " if message else "") + f"{st.fallbacks} solver fallbacks"
        disturbance = ctrl.output_disturbance
        health = self.guard.monitor.health
        if self.guard.enabled and health.level > rc.OK[0]:
            level = max(level, bytes([health.level]))
            message = (message + "; " if message else "") + health.message
        return level, message, {
            **self.guard.diagnostics(),
            "qp_solver": ctrl.settings.solver,
            "solver_status": st.status,
            "iterations": st.iterations,
            # no figure before the first solve, so statistics see real solves only
            "solve_time_ms": st.solve_time_s * 1e3 if st.steps else "",
            **solve_time_values(self.solve_times),
            "fallbacks": st.fallbacks,
            "inaccurate": st.inaccurate,
            "refinements": st.refinements,
            "active_constraints": ", ".join(f"{k}={v}" for k, v in st.active.items()),
            "active_now": ", ".join(st.active_now),
            "slack_max_ul_s": st.slack_max_ul_s,
            "horizon": ctrl.horizon,
            "alpha": ctrl.settings.alpha,
            "rebuilds": ctrl.rebuilds,
            "output_disturbance_ul_s": ([] if disturbance is None else
                                        (disturbance * rc.UL_S_PER_M3_S).tolist()),
            "unmatched_estimates": self.matcher.unmatched,
        }


def main(args=None):
    raise SystemExit(rc.run_node(MPCNode, args))


if __name__ == "__main__":
    main()
