"""
``pi_node`` (node name ``pi``): the PI baseline, one loop per line.

Subscribes ``flow_rates`` (sensor-data QoS; ``velocity`` = measured flows,
m^3/s) and runs :class:`microflu_mpc.pi.PIController` on each new sample.
Everything else -- the setpoint parameter ``flow_setpoints_ul_s``, the
pressure, rate and flow limits, the sample time, staleness handling, the final
safety clamp, publishing ``pressure_commands`` and ``flow_setpoints``,
``/diagnostics`` -- is the shared :class:`ControllerNode` base, so an
experiment swaps ``mpc_node`` for ``pi_node`` without any other change.

Own parameters (:data:`microflu_mpc.pi_params.TABLE`; one value per line,
bench order; ``config/pi.yaml`` has the paper's gains):

* ``kp_pa_s_m3``: proportional gains, Pa/(m^3/s), >= 0;
* ``ki_pa_m3``: integral gains, Pa/m^3, >= 0;
* ``flow_range_ul_s``, ``flow_tolerance_ul_s``, ``stamp_tolerance_s``: the
  plausibility screen of each ``flow_rates`` sample, the Kalman gate's rule
  (:func:`microflu_common.plausibility.sample_problem`): a rejected sample is
  dropped like a missing one (counted, WARN; the supervisor holds and ramps
  down if they go on).

A PI cannot hold a flow bound the way the MPC does; it tracks the setpoint
clipped to ``[flow_min_ul_s, flow_max_ul_s]`` instead (the base reports a
setpoint outside the bounds).
"""

from __future__ import annotations

import numpy as np
from microflu_common import ros_edge as rc
from microflu_common.plausibility import sample_problem
from microflu_common.topics import applied_setpoints
from microflu_common.units import s_to_ns, ul_s_to_m3_s

from . import pi_params
from .controller_config import ControllerConfig
from .controller_node import ControllerNode
from .pi import PIController


class PINode(ControllerNode):
    TABLE = pi_params.TABLE

    def __init__(self, **kwargs):
        self.pi: PIController | None = None
        super().__init__("pi", input_topic=rc.FLOW_RATES, input_qos=rc.SENSOR_QOS, **kwargs)
        self.get_logger().info(
            f"PI baseline on {self.n_lines} lines {self.line_names}: kp "
            f"{self.pi.kp.tolist()} Pa/(m^3/s), ki {self.pi.ki.tolist()} Pa/m^3, "
            f"T = {self.config.sample_time_s:g} s")

    # ------------------------------------------------------------ parameters
    def apply_parameters(self, config: ControllerConfig, values: dict, changed: set) -> None:
        self.plausibility = dict(
            flow_range_m3_s=ul_s_to_m3_s(float(values["flow_range_ul_s"])),
            flow_tolerance_m3_s=ul_s_to_m3_s(float(values["flow_tolerance_ul_s"])),
            stamp_tolerance_ns=s_to_ns(float(values["stamp_tolerance_s"])))
        kp, ki = values["kp_pa_s_m3"], values["ki_pa_m3"]
        if self.pi is None:
            self.pi = PIController(kp, ki, config.sample_time_s, config.pressure_min_pa,
                                   config.pressure_max_pa, config.pressure_rate_max_pa_s)
            return
        self.pi.set_gains(kp, ki)
        self.pi.set_sample_time(config.sample_time_s)
        self.pi.set_limits(config.pressure_min_pa, config.pressure_max_pa,
                           config.pressure_rate_max_pa_s)

    # ------------------------------------------------------------ control
    def parse_input(self, msg) -> np.ndarray:
        self.supervisor.note_held(applied_setpoints(msg.position, self.n_lines))
        y = rc.joint_state_field(msg, "velocity", self.line_names)
        problem = sample_problem(y, rc.stamp_to_ns(msg.header.stamp),
                                 self.get_clock().now().nanoseconds, **self.plausibility)
        if problem:
            raise ValueError(problem)
        return y

    def compute_command(self, inp: np.ndarray, config: ControllerConfig,
                        u_prev: np.ndarray) -> np.ndarray:
        # the base may have held or ramped the command: the rate limit starts there
        self.pi.last_command = np.asarray(u_prev, dtype=float).copy()
        setpoints = np.clip(config.setpoints_m3_s, config.flow_min_m3_s, config.flow_max_m3_s)
        return self.pi.step(inp, setpoints)

    def reset_controller(self) -> None:
        """
        Inputs are back after a stale period: restart bumplessly from the
        command in force.
        """
        self.pi.reset(np.clip(self.last_command, self.config.pressure_min_pa,
                              self.config.pressure_max_pa))

    def controller_diagnostics(self):
        limited = [name for name, lim in zip(self.line_names, self.pi.limited) if lim]
        message = f"clamped on {limited}" if limited else ""
        return rc.OK, message, {
            "kp_pa_s_m3": self.pi.kp.tolist(),
            "ki_pa_m3": self.pi.ki.tolist(),
            "integral_pa": self.pi.integral.tolist(),
            "limited_lines": limited,
        }


def main(args=None):
    raise SystemExit(rc.run_node(PINode, args))


if __name__ == "__main__":
    main()
