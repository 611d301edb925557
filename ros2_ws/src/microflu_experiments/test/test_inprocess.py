"""
The in-process lockstep loop (no DDS): its bags, its parameters, its
determinism.  That it gives the node graph's flows to the last bit is
tests/test_inprocess_graph.py (a graph test).
"""

from pathlib import Path

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from microflu_common.graph import GRAPH, NodeEntry
from microflu_common.topics import FLOW_SETPOINTS, FLOW_RATES, PRESSURE_COMMANDS
from microflu_common.units import M3_S_PER_UL_S
from microflu_experiments.analysis import analyze_bag
from microflu_experiments.bag import BagReader
from microflu_experiments.bagdata import load_bag
from microflu_experiments.inprocess import Loop, node_values, params_file_values
from microflu_experiments.inprocess_bag import (JOINT_STATE, JointStateEncoder, _encoder,
                                                parameter_value)
from microflu_experiments.msgdefs import full_definition
from microflu_experiments.sim_graph import SimRun
from microflu_mpc.profiles import load_profile
from microflu_plant.bench import load_bench

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = CONFIG / "bench.yaml"


def _files(entry):
    return None if entry.params_file is None else CONFIG / entry.params_file


def _run(tmp_path, controller="mpc", profile="different_steps", duration=12.0, seed=0,
         overrides=None, name="bag", plant_bench=BENCH):
    run = SimRun(bag=tmp_path / name, duration_s=duration, seed=seed, nominal_bench=BENCH,
                 plant_bench=plant_bench, profile_file=CONFIG / "profiles.yaml",
                 profile_name=profile)
    loop = Loop(GRAPH.sim(controller), run, _files, overrides or {})
    return loop, loop.execute()


# ------------------------------------------------------------------ encoding
@pytest.mark.parametrize("names", [[], ["line_1"], ["line_1", "line_2", "line_3"],
                                   ["line_1.q", "q_out", "p_junction", "a" * 9]])
def test_joint_state_bytes_are_those_of_the_dynamic_encoder(names):
    rng = np.random.default_rng(3)
    oracle = _encoder(JOINT_STATE)        # mcap-ros2-support, from the .msg definitions
    ours = JointStateEncoder()
    n = len(names)
    for t_ns, frame in ((0, ""), (5, "measurement_rejected"), (123_456_789_012, "ab")):
        for fields in ((rng.normal(size=n), (), ()), ((), rng.normal(size=n), ()),
                       ((), (), rng.normal(size=n)), (rng.normal(size=n),) * 3, ((), (), ())):
            expected = oracle({"header": {"stamp": {"sec": t_ns // 10**9,
                                                    "nanosec": t_ns % 10**9},
                                          "frame_id": frame},
                               "name": names, "position": list(map(float, fields[0])),
                               "velocity": list(map(float, fields[1])),
                               "effort": list(map(float, fields[2]))})
            assert ours.encode(t_ns, names, *fields, frame_id=frame) == expected


def test_joint_state_decodes_with_the_bag_schema():
    data = JointStateEncoder().encode(1_500_000_000, ["a", "bc"], velocity=[1.0e-9, -2.5],
                                      effort=[np.nan, 3.0])
    decoder = DecoderFactory().decoder_for("cdr", _schema(JOINT_STATE))
    msg = decoder(data)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    assert list(msg.name) == ["a", "bc"] and list(msg.position) == []
    assert list(msg.velocity) == [1.0e-9, -2.5]
    assert np.isnan(msg.effort[0]) and msg.effort[1] == 3.0


def _schema(msgtype):
    return Schema(id=1, name=msgtype, encoding="ros2msg", data=full_definition(msgtype).encode())


def test_parameter_values_of_every_type_and_a_refusal():
    assert parameter_value(True) == {"type": 1, "bool_value": True}
    assert parameter_value(3) == {"type": 2, "integer_value": 3}
    assert parameter_value(2.5) == {"type": 3, "double_value": 2.5}
    assert parameter_value("x") == {"type": 4, "string_value": "x"}
    assert parameter_value([1, 2.5]) == {"type": 8, "double_array_value": [1.0, 2.5]}
    with pytest.raises(TypeError, match="expected a bool, int, float, str or a list"):
        parameter_value({"a": 1})


# ------------------------------------------------------------------ parameters
def test_node_values_layer_defaults_file_role_and_overrides():
    comp = GRAPH.sim("mpc")
    run = SimRun(Path("/r/bag"), 12.0, 4, BENCH, BENCH, CONFIG / "profiles.yaml", "triangle")
    bench = load_bench(BENCH)
    kalman = node_values(comp.node("kalman"), comp, run, CONFIG / "kalman.yaml",
                         {"kalman": {"beta": 2.0e-4}}, bench)
    assert kalman["beta"] == 2.0e-4                       # override wins over the file
    assert kalman["command_wait_s"] == 1.0               # role parameter wins over the file
    plant = node_values(comp.node("plant"), comp, run, CONFIG / "plant.yaml", {}, bench)
    assert (plant["seed"], plant["sim_duration_s"]) == (4, 12.0)
    assert plant["noise_std_m3_s"] == bench.flowmeter_noise_std_m3_s


def test_unknown_override_and_bad_value_are_refused():
    comp = GRAPH.sim("mpc")
    run = SimRun(Path("/r/bag"), 12.0, 0, BENCH, BENCH, CONFIG / "profiles.yaml", "triangle")
    bench = load_bench(BENCH)
    with pytest.raises(ValueError, match=r"--set mpc.alpah: unknown parameter 'alpah' for mpc"):
        node_values(comp.node("mpc"), comp, run, None, {"mpc": {"alpah": 1.0}}, bench)
    with pytest.raises(ValueError, match="'horizon'"):
        node_values(comp.node("mpc"), comp, run, None, {"mpc": {"horizon": "ten"}}, bench)


def test_params_file_sections(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    a: 1\n    b: 2\n"
                    "mpc:\n  ros__parameters:\n    b: 3\n")
    assert params_file_values(path, "mpc") == {"a": 1, "b": 3}
    assert params_file_values(path, "pi") == {"a": 1, "b": 2}
    assert params_file_values(None, "mpc") == {}
    path.write_text("mpc:\n  ros__parameters: 5\n")
    with pytest.raises(ValueError, match="section 'mpc' must hold 'ros__parameters:'"):
        params_file_values(path, "mpc")
    path.write_text("- 1\n")
    with pytest.raises(ValueError, match="expected a ROS params file"):
        params_file_values(path, "mpc")


def test_a_controller_without_a_core_here_is_refused():
    toy = NodeEntry("toy", "controller", None, None, None, None,
                    subscribes=(FLOW_RATES,), publishes=(PRESSURE_COMMANDS, FLOW_SETPOINTS),
                    module="toy_module")
    comp = GRAPH.with_nodes(toy).sim("toy")
    run = SimRun(Path("/r/bag"), 1.0, 0, BENCH, BENCH, CONFIG / "profiles.yaml", "triangle")
    with pytest.raises(ValueError, match=r"--in-process has cores for the controllers "
                                         r"\['adaptive', 'mpc', 'pi'\], not 'toy'"):
        Loop(comp, run, _files)


# ------------------------------------------------------------------ runs
@pytest.mark.parametrize("controller", ["mpc", "pi"])
def test_run_writes_the_graph_topics_sample_by_sample(tmp_path, controller):
    _, done = _run(tmp_path, controller, duration=3.0)
    assert done.samples == 31 and done.counters["steps"] == 31
    data = load_bag(tmp_path / "bag")
    expected = {"flow_rates", "plant_state", "pressure_commands", "flow_setpoints"}
    if controller == "mpc":
        expected |= {"state_estimate", "flow_estimate"}
    assert {k for k, v in data.joint.items() if v is not None} == expected
    for name in expected:
        series = data.series(name)
        np.testing.assert_array_equal(np.rint(series.t * 1e9), np.arange(31) * 100_000_000)
    # the profile's first setpoints are in force from the first step on
    profile = load_profile(CONFIG / "profiles.yaml", "different_steps")
    sp = data.series("flow_setpoints").velocity
    np.testing.assert_array_equal(sp[0], profile.setpoints_ul_s(0.0) * M3_S_PER_UL_S)


def test_same_seed_same_bag_other_seed_other_noise(tmp_path):
    _run(tmp_path, duration=2.0, name="a")
    _run(tmp_path, duration=2.0, name="b")
    _run(tmp_path, duration=2.0, name="c", seed=1)
    flows = {k: load_bag(tmp_path / k).series("flow_rates").velocity for k in "abc"}
    np.testing.assert_array_equal(flows["a"], flows["b"])
    assert not np.array_equal(flows["a"], flows["c"])
    commands = {k: load_bag(tmp_path / k).series("pressure_commands").effort for k in "ab"}
    np.testing.assert_array_equal(commands["a"], commands["b"])


def test_profile_pressure_cap_reaches_the_controller_and_the_analysis(tmp_path):
    # triangle caps the pressure at 60 kPa (the paper's experiment)
    loop, _ = _run(tmp_path, profile="triangle", duration=20.0)
    assert loop.controller.config.pressure_max_pa == 60000.0
    data = load_bag(tmp_path / "bag")
    events = [(p.name, p.value) for p in data.parameters if p.node == "/mpc"]
    assert ("pressure_max_pa", 150000.0) in events and events[-1] == ("pressure_max_pa",
                                                                      60000.0)
    a = analyze_bag(tmp_path / "bag", source="plant_state", limits_node="mpc",
                    bench_file=str(BENCH))
    assert "from parameter events of /mpc" in a.limits.source
    assert a.limits.pressure_max_pa[1][-1] == 60000.0
    assert sum(m.violations.total for m in a.lines.values()) == 0
    assert np.max(load_bag(tmp_path / "bag").series("pressure_commands").effort) <= 60000.0


def test_bag_layout_is_the_recorders(tmp_path):
    _run(tmp_path, duration=1.0)
    reader = BagReader(tmp_path / "bag")
    assert reader.complete
    assert reader.topics["/flow_rates"].offered_qos_profiles[0]["reliability"] == "best_effort"
    assert reader.topics["/pressure_commands"].offered_qos_profiles[0]["reliability"] == \
        "reliable"
    assert reader.topics["/flow_rates"].definition == full_definition(JOINT_STATE)
    assert {m.log_time_ns for m in reader.messages(["/flow_rates"])} == \
        {k * 100_000_000 for k in range(11)}


def test_refused_parameters_stop_the_run_with_the_reason(tmp_path):
    # the profile's pressure cap below pressure_min_pa is refused by the controller's rules
    with pytest.raises(ValueError, match="pressure_min_pa .* must be below pressure_max_pa"):
        _run(tmp_path, profile="triangle", duration=1.0,
             overrides={"mpc": {"pressure_min_pa": 70000.0}})


def test_rejected_measurements_are_flagged_and_a_run_of_them_stops_the_loop(tmp_path):
    # a meter range below line_1's 3 uL/s setpoint: the filter's gate rejects those
    # samples (predicted over, estimate flagged), as kalman_node does
    loop, _ = _run(tmp_path, duration=6.0, name="a",
                   overrides={"kalman": {"flow_range_ul_s": 2.5,
                                         "rejection_error_count": 100000}})
    assert loop.estimator.gate.total_rejected > 10
    decoder = DecoderFactory().decoder_for("cdr", _schema(JOINT_STATE))
    frames = [decoder(m.data).header.frame_id
              for m in BagReader(tmp_path / "a").messages(["/state_estimate"])]
    assert frames.count("measurement_rejected") == loop.estimator.gate.total_rejected
    assert frames[0] == ""                       # at rest at t = 0: a plausible reading
    with pytest.raises(RuntimeError, match="gate is in ERROR"):
        _run(tmp_path, duration=6.0, name="b",
             overrides={"kalman": {"flow_range_ul_s": 2.5, "rejection_error_count": 5,
                                   "nis_resync_count": 3}})
