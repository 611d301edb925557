"""pi_node on the graph: in the plant's lockstep simulated time the loop
through the ROS nodes is exactly the core-level loop (same seed, noise on);
gains are parameters (defaults from pi_params.TABLE, the paper's per-line gains
in config/pi.yaml) validated through the parameter services."""

import re

import numpy as np
import pytest
import yaml
from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.plant_node import PlantNode
from microflu_plant.simulator import SimulatedBench
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from ros_harness import CONFIG, RosHarness
from sensor_msgs.msg import JointState

from microflu_mpc.pi import PIController
from microflu_mpc.pi_node import PINode
from microflu_mpc.pi_params import PAPER_GAINS

BENCH_FILE = str(CONFIG / "bench.yaml")
BENCH = load_bench(BENCH_FILE)


@pytest.fixture
def harness():
    with RosHarness() as h:
        yield h


def _core_loop(setpoints_ul_s, steps: int, noise: float, seed: int) -> np.ndarray:
    """The same experiment without ROS: measure, PI step, hold for T."""
    sim = SimulatedBench(FullModel(BENCH), noise, seed)
    pi = PIController.from_bench(BENCH, **PAPER_GAINS)
    r = np.asarray(setpoints_ul_s) * rc.M3_S_PER_UL_S
    out = []
    for _ in range(steps):
        y, _ = sim.measure()
        u = pi.step(y, r)
        out.append(u)
        sim.advance(u, 0.1)
    return np.array(out)


def _record(probe, topic, field, qos):
    log = {}
    probe.create_subscription(
        JointState, topic,
        lambda m: log.setdefault(rc.stamp_to_ns(m.header.stamp), np.array(getattr(m, field))),
        qos)
    return log


@pytest.mark.parametrize("setpoints", [[1.0, 2.0, 3.0], [2.0, 2.0, 2.0]])
def test_loop_through_the_nodes_is_the_core_loop(harness, setpoints):
    seed, steps = 7, 80
    noise = BENCH.flowmeter_noise_std_m3_s
    plant = harness.add(PlantNode, parameters={
        "bench_file": BENCH_FILE, "clock_mode": "sim", "seed": seed, "noise_std_m3_s": noise,
        "sim_duration_s": steps * 0.1, "start_wait_s": 0.2})
    pi = harness.add(PINode, parameters={"bench_file": BENCH_FILE, "use_sim_time": True,
                                         "flow_setpoints_ul_s": setpoints, **PAPER_GAINS})
    probe = harness.node("probe")
    commands = _record(probe, rc.PRESSURE_COMMANDS, "effort", rc.COMMAND_QOS)
    published_setpoints = _record(probe, rc.FLOW_SETPOINTS, "velocity", rc.COMMAND_QOS)
    harness.spin_until(lambda: len(commands) >= steps, timeout_s=60,
                       what=f"{steps} commands in lockstep")
    assert plant.lockstep_timeouts == 0
    got = np.array([commands[k] for k in sorted(commands)][:steps])
    assert sorted(commands)[:steps] == [k * 100_000_000 for k in range(steps)]
    np.testing.assert_allclose(got, _core_loop(setpoints, steps, noise, seed), rtol=1e-9)
    np.testing.assert_allclose(next(iter(published_setpoints.values())),
                               np.array(setpoints) * rc.M3_S_PER_UL_S)
    assert pi.steps >= steps and pi.rejected_inputs == 0


def _set(harness, client_node, params):
    client = client_node.create_client(SetParameters, "/pi/set_parameters")
    harness.spin_until(client.service_is_ready, what="/pi/set_parameters")
    future = client.call_async(SetParameters.Request(
        parameters=[p.to_parameter_msg() for p in params]))
    harness.spin_until(future.done, what="set_parameters answer")
    return future.result().results


def test_gains_are_parameters_with_the_table_defaults(harness):
    pi = harness.add(PINode, parameters={"bench_file": BENCH_FILE})
    assert list(pi.get_parameter("kp_pa_s_m3").value) == [5.0e11] * 3
    assert list(pi.get_parameter("ki_pa_m3").value) == [2.5e12] * 3
    descriptor = pi.describe_parameter("kp_pa_s_m3")
    assert "Pa/(m^3/s)" in descriptor.description


def test_params_file_has_the_papers_per_line_gains():
    values = yaml.safe_load((CONFIG / "pi.yaml").read_text())["/**"]["ros__parameters"]
    assert {k: values[k] for k in PAPER_GAINS} == PAPER_GAINS
    assert PAPER_GAINS == {"kp_pa_s_m3": [5.0e11, 8.5e10, 5.0e11],
                           "ki_pa_m3": [2.5e12, 1.5e12, 2.5e12]}


def test_gain_and_limit_changes_through_the_service(harness):
    pi = harness.add(PINode, parameters={"bench_file": BENCH_FILE})
    client = harness.node("client")
    results = _set(harness, client, [
        Parameter("kp_pa_s_m3", Parameter.Type.DOUBLE_ARRAY, [1.0e11, 2.0e11, 3.0e11]),
        Parameter("pressure_max_pa", Parameter.Type.DOUBLE, 9500.0)])
    assert all(r.successful for r in results), [r.reason for r in results]
    np.testing.assert_array_equal(pi.pi.kp, [1.0e11, 2.0e11, 3.0e11])
    np.testing.assert_array_equal(pi.pi.u_max, [9500.0] * 3)


@pytest.mark.parametrize("name, value, match", [
    ("kp_pa_s_m3", [1.0e11, 2.0e11], r"'kp_pa_s_m3' has 2 values, expected 3"),
    ("ki_pa_m3", [1.0e12, -1.0, 1.0e12],
     r"'ki_pa_m3' entry must be a number in Pa/m\^3 in \[0.0, .inf\], got -1.0"),
    ("ki_pa_m3", [1.0e12, float("inf"), 1.0e12], r"'ki_pa_m3' entry must be .* got inf"),
])
def test_invalid_gains_are_refused_with_the_reason(harness, name, value, match):
    pi = harness.add(PINode, parameters={"bench_file": BENCH_FILE})
    before = (pi.pi.kp.copy(), pi.pi.ki.copy())
    [result] = _set(harness, harness.node("client"),
                    [Parameter(name, Parameter.Type.DOUBLE_ARRAY, value)])
    assert not result.successful
    assert re.search(match, result.reason), result.reason
    np.testing.assert_array_equal(pi.pi.kp, before[0])
    np.testing.assert_array_equal(pi.pi.ki, before[1])
    assert list(pi.get_parameter(name).value) != value


def test_bad_gains_at_start_stop_the_node(harness):
    with pytest.raises(ValueError, match=r"'kp_pa_s_m3' has 1 values, expected 3"):
        harness.add(PINode, parameters={"bench_file": BENCH_FILE, "kp_pa_s_m3": [1.0]})


def test_setpoint_outside_the_flow_bounds_tracks_the_bound(harness):
    pi = harness.add(PINode, parameters={"bench_file": BENCH_FILE,
                                         "flow_setpoints_ul_s": [5.0, 1.0, 1.0],
                                         "flow_max_ul_s": [2.0, float("inf"), float("inf")]})
    u = pi.compute_command(np.zeros(3), pi.config, np.zeros(3))
    reference = PIController.from_bench(BENCH)
    np.testing.assert_allclose(u, reference.step(np.zeros(3), np.array([2.0, 1.0, 1.0]) * 1e-9))
