"""``mpc_node`` (node name ``mpc``): the paper's MPC on the ROS graph.

Subscribes ``state_estimate`` (JointState from ``kalman_node``: ``name`` =
the simplified model's state names, ``position`` = ``x_hat`` in SI;
COMMAND_QOS) and, once per ``sample_time_s`` on the node clock, solves the QP
of :class:`microflu_mpc.mpc.MPCController` and publishes ``pressure_commands``
and ``flow_setpoints``.  Timing, staleness, the shared parameters and the
final safety clamp are those of :mod:`microflu_mpc.controller_node`.

Own parameters: ``horizon`` (steps), ``alpha`` (move weight with the error in
uL/s and moves in Pa: the paper's 1e-7), ``flow_bound_penalty`` (exact
penalty of the soft flow bounds, per uL/s of violation per step) and
``offset_filter_time_s`` (s, ``.inf`` = off): the time constant of the
output-disturbance filter that compares the measured flows on ``flow_rates``
(sensor-data QoS, matched to the estimate by stamp) with the estimate and
makes tracking offset-free on a mismatched model (see
:class:`microflu_mpc.mpc.MPCSettings`).  Changing
``horizon``, ``alpha``, ``flow_bound_penalty`` or ``sample_time_s`` rebuilds the
prediction matrices and the OSQP problem; the other parameters only change the
bounds and the reference of the next step.

Diagnostics add: ``solver_status``, ``iterations``, ``solve_time_ms``,
``fallbacks`` (steps that held the last command because OSQP did not solve),
``inaccurate`` (solved-inaccurate steps used), ``refinements`` (steps that
needed the second, tight solver pass), ``active_constraints`` (counts
over the horizon by kind), ``active_now`` (those on the applied move),
``slack_max_ul_s`` and ``rebuilds``.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.simplified_model import SimplifiedModel

from .controller_node import ControllerConfig, ControllerNode
from .mpc import MPCController, MPCSettings

_MPC_STRUCTURAL = {"horizon", "alpha", "flow_bound_penalty", "sample_time_s"}
#: measurements kept to match estimates by stamp
_MEASUREMENT_CACHE = 50
#: wall seconds an estimate waits for the measurement of its stamp (the
#: executor may hand us the estimate first); then the step goes on without it
MEASUREMENT_WAIT_S = 0.5


class MPCNode(ControllerNode):
    def __init__(self, **kwargs):
        self.controller: MPCController | None = None
        self._measurements: OrderedDict[int, np.ndarray] = OrderedDict()
        self._estimate_stamp_ns: int | None = None
        self._deferred = None               # (estimate msg, wall time) awaiting its measurement
        self.unmatched_estimates = 0
        super().__init__("mpc", input_topic=rc.STATE_ESTIMATE, input_qos=rc.COMMAND_QOS,
                         **kwargs)
        self.create_subscription(JointState, rc.FLOW_RATES, self._on_measurement,
                                 rc.SENSOR_QOS)
        self.create_timer(0.01, self._release_deferred,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        s = self.controller.settings
        self.get_logger().info(
            f"MPC on {self.n_lines} lines {self.line_names}, {self.controller.n_states} "
            f"states, N={s.horizon}, alpha={s.alpha:g}, T={self.config.sample_time_s:g} s, "
            f"u in [{self.config.pressure_min_pa:g}, {self.config.pressure_max_pa:g}] Pa, "
            f"rate {self.config.pressure_rate_max_pa_s:g} Pa/s")

    # ------------------------------------------------------------ parameters
    def declare_controller_parameters(self) -> None:
        tune = self.bench.controller
        self.declare_parameter("horizon", tune.horizon if tune else 10, rc.describe(
            "Prediction = control horizon N (steps); a change rebuilds the QP",
            int_range=(1, 200)))
        self.declare_parameter("alpha", tune.alpha if tune else 1.0e-7, rc.describe(
            "Move weight W_u = alpha I, with the tracking error in uL/s and the moves "
            "in Pa ((uL/s)^2/Pa^2; the paper's 1e-7); a change rebuilds the QP",
            float_range=(1.0e-15, 1.0e6)))
        self.declare_parameter("flow_bound_penalty", MPCSettings.soft_penalty, rc.describe(
            "Exact penalty of the soft flow bounds (cost per uL/s of violation per "
            "line and step); must exceed the bound multipliers",
            float_range=(1.0e-3, 1.0e9)))
        self.declare_parameter("offset_filter_time_s", MPCSettings.offset_filter_time_s,
                               rc.describe(
            "Time constant (s) of the output-disturbance filter on the measured flows "
            "that removes steady-state offset from model mismatch; .inf = off (the "
            "paper's y(k) = H x_hat)", float_range=(1.0e-3, float("inf"))))
        self.model = SimplifiedModel(self.bench)

    def _settings(self, config: ControllerConfig, values: dict) -> MPCSettings:
        base = self.controller.settings if self.controller is not None else MPCSettings()
        return base.replace(
            horizon=int(values["horizon"]), alpha=float(values["alpha"]),
            soft_penalty=float(values["flow_bound_penalty"]),
            offset_filter_time_s=float(values["offset_filter_time_s"]),
            u_min=config.pressure_min_pa, u_max=config.pressure_max_pa,
            du_max=config.du_max_pa, y_min=config.flow_min_m3_s.copy(),
            y_max=config.flow_max_m3_s.copy())

    def check_parameters(self, config: ControllerConfig, values: dict) -> None:
        self._settings(config, values)       # MPCSettings validates N, alpha, penalty

    def apply_parameters(self, config: ControllerConfig, values: dict, changed: set) -> None:
        settings = self._settings(config, values)
        if self.controller is None:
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
        """Hold an estimate back until the measurement of the same stamp is in
        (when the offset filter is on and something publishes them), so the
        output-disturbance filter sees every sample whatever order the
        executor delivers them in."""
        stamp = rc.stamp_to_ns(msg.header.stamp)
        if (math.isfinite(self.controller.settings.offset_filter_time_s)
                and stamp not in self._measurements
                and self.count_publishers(rc.FLOW_RATES) > 0):
            if self._deferred is not None:
                super()._on_input(self._deferred[0])
            self._deferred = (msg, time.monotonic())
            return
        super()._on_input(msg)

    def _release_deferred(self) -> None:
        if self._deferred is not None and \
                time.monotonic() - self._deferred[1] > MEASUREMENT_WAIT_S:
            msg, self._deferred = self._deferred[0], None
            super()._on_input(msg)

    def _on_measurement(self, msg: JointState) -> None:
        try:
            q = rc.joint_state_field(msg, "velocity", self.line_names)
        except ValueError:
            return      # the estimator skips and counts bad measurements; so do we
        stamp = rc.stamp_to_ns(msg.header.stamp)
        self._measurements[stamp] = q
        while len(self._measurements) > _MEASUREMENT_CACHE:
            self._measurements.popitem(last=False)
        if self._deferred is not None and rc.stamp_to_ns(
                self._deferred[0].header.stamp) == stamp:
            deferred, self._deferred = self._deferred[0], None
            super()._on_input(deferred)

    def parse_input(self, msg) -> np.ndarray:
        x_hat = rc.joint_state_field(msg, "position", self.model.state_names)
        self._estimate_stamp_ns = rc.stamp_to_ns(msg.header.stamp)
        return x_hat

    def compute_command(self, inp: np.ndarray, config: ControllerConfig,
                        u_prev: np.ndarray) -> np.ndarray:
        y_meas = self._measurements.get(self._estimate_stamp_ns)
        if y_meas is None and self._measurements:
            self.unmatched_estimates += 1
        return self.controller.step(inp, config.setpoints_m3_s, u_prev, y_meas=y_meas)

    def reset_controller(self) -> None:
        self.controller.reset()
        self._measurements.clear()

    def controller_diagnostics(self):
        st = self.controller.last_status
        level, message = rc.OK, ""
        if st.steps and not st.used:
            level, message = rc.WARN, f"solver {st.status}: last command held"
        if st.fallbacks:
            message = (message + "; " if message else "") + f"{st.fallbacks} solver fallbacks"
        return level, message, {
            "solver_status": st.status,
            "iterations": st.iterations,
            # no figure before the first solve, so statistics see real solves only
            "solve_time_ms": st.solve_time_s * 1e3 if st.steps else "",
            "fallbacks": st.fallbacks,
            "inaccurate": st.inaccurate,
            "refinements": st.refinements,
            "active_constraints": ", ".join(f"{k}={v}" for k, v in st.active.items()),
            "active_now": ", ".join(st.active_now),
            "slack_max_ul_s": st.slack_max_ul_s,
            "horizon": self.controller.horizon,
            "alpha": self.controller.settings.alpha,
            "rebuilds": self.controller.rebuilds,
            "output_disturbance_ul_s": ([] if self.controller.output_disturbance is None
                                        else (self.controller.output_disturbance
                                              * 1e9).tolist()),
            "unmatched_estimates": self.unmatched_estimates,
        }


def main(args=None):
    raise SystemExit(rc.run_node(MPCNode, args))


if __name__ == "__main__":
    main()
