"""Graph-test fixtures shared by the recorder / replay / analysis tests: a
deterministic open-loop commander standing in for a controller, and the
simulated plant configuration they run against.

The commander answers every ``flow_rates`` sample stamped ``t`` with a
pressure command stamped ``t`` (so the plant's lockstep advances) following a
piecewise-constant pressure profile, and publishes as ``flow_setpoints`` the
steady-state flows of that command (``dc_gain @ u``), so that a recorded run
has the shape of a step experiment.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel


class StepCommander(Node):
    """``profile``: list of (t_s, [u_1..u_n] Pa) breakpoints, held from t on."""

    def __init__(self, bench_file: str, profile, *, name: str = "step_commander", **kwargs):
        super().__init__(name, **kwargs)
        bench = load_bench(bench_file)
        self.line_names = bench.line_names
        self.gain = SimplifiedModel(bench).dc_gain()
        self.profile = [(float(t), np.asarray(u, dtype=float)) for t, u in profile]
        self.cmd_pub = self.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        self.sp_pub = self.create_publisher(JointState, rc.FLOW_SETPOINTS, rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.FLOW_RATES, self._on_flow, rc.SENSOR_QOS)
        self.sent: list[tuple[float, np.ndarray, np.ndarray]] = []

    def command_at(self, t: float) -> np.ndarray:
        u = self.profile[0][1]
        for tb, ub in self.profile:
            if t >= tb - 1e-9:
                u = ub
        return u

    def _on_flow(self, msg: JointState) -> None:
        t = rc.stamp_to_seconds(msg.header.stamp)
        u = self.command_at(t)
        r = self.gain @ u
        self.cmd_pub.publish(rc.joint_state(msg.header.stamp, self.line_names, effort=u))
        self.sp_pub.publish(rc.joint_state(msg.header.stamp, self.line_names, velocity=r))
        self.sent.append((t, u, r))


def capture_plant(plant) -> dict:
    """Record, straight from the plant object, every sample it publishes:
    ``truth`` = (t_s, true line flows q_line), ``measured`` = (t_s, noisy
    flows as published).  Call before the plant starts."""
    out = {"truth": [], "measured": []}
    measure = plant.sim.measure

    def wrapped():
        q, p_reg = measure()
        t = plant.sim_time_ns * 1e-9
        out["measured"].append((t, np.array(q, dtype=float)))
        out["truth"].append((t, plant.sim.model.measured_flows(plant.sim.state).copy()))
        return q, p_reg

    plant.sim.measure = wrapped
    return out


def run_mpc_loop(harness, bench_file: str, bag_path: str, sim_s: float,
                 setpoints=((0.0, [1.0, 2.0, 3.0]),), recorder_params=None):
    """The simulated loop (plant lockstep + kalman_node + mpc_node) with the
    recorder, in ``harness``; setpoints (uL/s) changed at the given sim times
    through the MPC's parameter.  Returns (plant, recorder, mpc)."""
    from rclpy.parameter import Parameter

    from microflu_estimator.kalman_node import KalmanNode
    from microflu_mpc.mpc_node import MPCNode
    from microflu_plant.plant_node import PlantNode
    from microflu_experiments.recorder_node import RecorderNode

    rec = harness.add(RecorderNode, parameters={"bag_path": bag_path, "use_sim_time": True,
                                                **(recorder_params or {})})
    harness.spin_for(0.5)
    harness.add(KalmanNode, parameters={"bench_file": bench_file, "use_sim_time": True})
    mpc = harness.add(MPCNode, parameters={"bench_file": bench_file, "use_sim_time": True,
                                           "flow_setpoints_ul_s": list(setpoints[0][1])})
    plant = harness.add(PlantNode, parameters={"bench_file": bench_file, "clock_mode": "sim",
                                               "lockstep": True, "start_wait_s": 0.5,
                                               # the filter and the recorder hear t = 0
                                               "min_listeners": 2, "min_state_listeners": 1,
                                               "sim_duration_s": float(sim_s)})
    for t_change, sp in setpoints[1:]:
        harness.spin_until(lambda: plant.sim_time_ns >= t_change * 1e9, timeout_s=120,
                           what=f"sim time {t_change} s")
        mpc.set_parameters([Parameter("flow_setpoints_ul_s", value=list(sp))])
    harness.spin_until(lambda: plant.sim_time_ns >= sim_s * 1e9 - 1, timeout_s=300,
                       what=f"{sim_s} s of simulated loop")
    harness.spin_for(0.5)
    rec.close()
    return plant, rec, mpc
