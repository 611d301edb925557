"""Measurement -> command latency at the bench pace (issue 14, part 1).

The plant samples on the wall clock at 10 Hz; the controller (PI on
``flow_rates``, or the Kalman filter + MPC on ``state_estimate``) is started at
an adversarial phase of its own timer relative to the samples, and the
executor then stalls once for 2.5 periods (as a long callback or a GC pause
would): the samples of the stall arrive as a burst, which is what tipped the
old controller onto its timer for good.  The latency of each command after
the stall is its stamp minus the stamp of the latest measurement before it
(both ROS time of this one process).  An event-driven controller answers in a
few ms whatever the phase; one locked onto its timer answers about ``phase x
T`` late (50 ms at phase 0.5, 90 ms at 0.9), which the bound below (median
under 20 ms: generous, the machine is shared; no tail bound, a loaded machine
delays single samples) fails clearly."""

import time

import numpy as np
import pytest
from microflu_common import ros_edge as rc
from microflu_estimator.kalman_node import KalmanNode
from microflu_plant.plant_node import PlantNode
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import CONFIG, RosHarness
from sensor_msgs.msg import JointState

from microflu_mpc.mpc_node import MPCNode
from microflu_mpc.pi_node import PINode
from microflu_mpc.pi_params import PAPER_GAINS

BENCH_FILE = str(CONFIG / "bench.yaml")
T_S = 0.1
SAMPLES = 40
#: the probe keeps every sample, also those that come in a burst after the stall
PROBE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


def latencies_s(flows: list[int], commands: list[int]) -> np.ndarray:
    """For each command stamp, seconds since the latest measurement stamp at
    or before it (commands before the first measurement are left out)."""
    f = np.sort(np.array(flows))
    c = np.array(commands)
    idx = np.searchsorted(f, c, side="right") - 1
    return (c[idx >= 0] - f[idx[idx >= 0]]) * 1e-9


def test_latencies_pair_each_command_with_the_measurement_before_it():
    ms = 1_000_000
    got = latencies_s([0, 100 * ms, 200 * ms], [-5 * ms, 3 * ms, 150 * ms, 204 * ms])
    np.testing.assert_allclose(got, [0.003, 0.050, 0.004])


def _run(controller: str, phase: float) -> np.ndarray:
    with RosHarness() as h:
        h.add(PlantNode, parameters={"bench_file": BENCH_FILE, "clock_mode": "wall",
                                     "sensor_rate_hz": 1.0 / T_S})
        probe = h.node("latency_probe")
        flows, commands = [], []
        probe.create_subscription(JointState, rc.FLOW_RATES,
                                  lambda m: flows.append(rc.stamp_to_ns(m.header.stamp)),
                                  PROBE_QOS)
        probe.create_subscription(JointState, rc.PRESSURE_COMMANDS,
                                  lambda m: commands.append(rc.stamp_to_ns(m.header.stamp)),
                                  rc.COMMAND_QOS)
        h.spin_until(lambda: len(flows) >= 2, timeout_s=20, what="plant samples")
        n = len(flows)
        h.spin_until(lambda: len(flows) > n, timeout_s=5, what="a fresh sample")
        time.sleep(phase * T_S)                   # the controller's timer starts here
        params = {"bench_file": BENCH_FILE, "flow_setpoints_ul_s": [1.0, 2.0, 3.0]}
        if controller == "pi":
            h.add(PINode, parameters=dict(params, **PAPER_GAINS))
        else:
            h.add(KalmanNode, parameters={"bench_file": BENCH_FILE})
            h.add(MPCNode, parameters=params)
        h.spin_until(lambda: len(commands) >= 10, timeout_s=30, what="10 commands")
        time.sleep(2.5 * T_S)                     # the stall: nothing is spun
        h.spin_for(0.05)
        after = len(commands) + 2
        h.spin_until(lambda: len(commands) >= after + SAMPLES,
                     timeout_s=SAMPLES * T_S + 30, what=f"{SAMPLES} commands")
        flows_now, commands_now = list(flows), list(commands)
    lat = latencies_s(flows_now, commands_now[after:])
    assert len(lat) >= SAMPLES
    return lat


@pytest.mark.parametrize("controller, phase", [("pi", 0.5), ("pi", 0.9), ("mpc", 0.5)])
def test_commands_answer_each_measurement_at_once_whatever_the_timer_phase(controller,
                                                                           phase):
    lat = _run(controller, phase)
    assert np.median(lat) < 0.020, (controller, phase, np.round(lat * 1e3, 1).tolist())
