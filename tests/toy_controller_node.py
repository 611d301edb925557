"""A toy controller, to show that adding a controller is one module, one entry
point (here ``python -m toy_controller_node``) and one graph entry
(:data:`ENTRY`): static feedforward through the inverse DC gain of the
simplified model, ``u = G^-1 r``, with the one command clamp.  No feedback:
it tracks exactly only on the nominal bench.

It speaks the controllers' contract: subscribes ``flow_rates``, and for each
measurement stamped t publishes ``pressure_commands`` and ``flow_setpoints``
stamped t (so the plant's lockstep and the reference player advance); its
setpoints and limits are parameters (``flow_setpoints_ul_s``, ``pressure_*``)
declared from one parameter table, so the reference sets them and the
analysis reads the limits from the recorded parameter events.
"""

from __future__ import annotations

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_common.clamp import clamp_command
from microflu_common.graph import NodeEntry
from microflu_common.params import FromBench, Param, ParamTable, PerLine
from microflu_common.topics import FLOW_RATES, FLOW_SETPOINTS, PRESSURE_COMMANDS
from microflu_common.units import ul_s_to_m3_s
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

NAME = "toy"
TABLE = ParamTable(NAME, "Toy feedforward controller (tests only).", [
    Param("flow_setpoints_ul_s", "floats", PerLine(0.0), "uL/s", "Flow setpoint per line",
          per_line=True, range=(0.0, 1.0e3)),
    Param("pressure_min_pa", "float", FromBench(lambda b: b.limits.pressure_min_pa,
                                                "limits.pressure_min"), "Pa",
          "Lowest pressure command"),
    Param("pressure_max_pa", "float", FromBench(lambda b: b.limits.pressure_max_pa,
                                                "limits.pressure_max"), "Pa",
          "Highest pressure command"),
    Param("pressure_rate_max_pa_s", "float", FromBench(lambda b: b.limits.pressure_rate_max_pa_s,
                                                       "limits.pressure_rate_max"), "Pa/s",
          "Fastest pressure change", read_only=True),
])
#: the toy's graph entry: a controller on the measured flows, no filter
ENTRY = NodeEntry(NAME, "controller", None, None, None, "toy_controller_node:TABLE",
                  subscribes=(FLOW_RATES,),
                  publishes=(PRESSURE_COMMANDS, FLOW_SETPOINTS), module="toy_controller_node")


class ToyController(Node):
    def __init__(self, **kwargs):
        super().__init__(NAME, **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.lines = bench.line_names
        self.values = rc.declare_table(self, TABLE, bench=bench, n_lines=bench.n_lines)
        self.add_on_set_parameters_callback(self._on_set)
        self.gain_inv = np.linalg.inv(SimplifiedModel(bench).dc_gain())
        self.last_u = np.full(bench.n_lines, self.values["pressure_min_pa"])
        self.last_t: float | None = None
        self.cmd_pub = self.create_publisher(JointState, PRESSURE_COMMANDS, rc.COMMAND_QOS)
        self.sp_pub = self.create_publisher(JointState, FLOW_SETPOINTS, rc.COMMAND_QOS)
        self.create_subscription(JointState, FLOW_RATES, self._on_flow, rc.SENSOR_QOS)

    def _on_set(self, changes) -> SetParametersResult:
        try:
            self.values = rc.table_values(self, TABLE, changes, len(self.lines))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_flow(self, msg: JointState) -> None:
        t = rc.stamp_to_seconds(msg.header.stamp)
        r = ul_s_to_m3_s(np.asarray(self.values["flow_setpoints_ul_s"], dtype=float))
        dt = 0.0 if self.last_t is None else max(t - self.last_t, 0.0)
        u = clamp_command(self.gain_inv @ r, self.last_u,
                          u_min_pa=self.values["pressure_min_pa"],
                          u_max_pa=self.values["pressure_max_pa"],
                          du_max_pa=self.values["pressure_rate_max_pa_s"] * dt)
        self.last_u, self.last_t = u, t
        self.cmd_pub.publish(rc.joint_state(msg.header.stamp, self.lines, effort=u))
        self.sp_pub.publish(rc.joint_state(msg.header.stamp, self.lines, velocity=r))


def main(args=None) -> int:
    return rc.run_node(ToyController, args)


if __name__ == "__main__":
    raise SystemExit(main())
