"""
A simulated run's processes from the graph description: the same nodes,
parameters and order as the runner wrote by hand before the graph existed
(the literal command lines below are that runner's), for any controller.
"""

from pathlib import Path

import pytest

from microflu_common import topics
from microflu_common.graph import GRAPH, NodeEntry
from microflu_experiments.sim_graph import (SimRun, loop_listeners, node_specs,
                                            recorded_first, role_parameters)

RUN = SimRun(bag=Path("/r/bag"), duration_s=12, seed=0, nominal_bench=Path("c/bench.yaml"),
             plant_bench=Path("c/bench.yaml"), profile_file=Path("c/profiles.yaml"),
             profile_name="different_steps")


def _args(spec) -> list[str]:
    cmd = spec.command()
    return cmd[cmd.index("--ros-args") + 1:]


def _files(entry):
    return Path("c") / entry.params_file


#: the hand-written runner's command lines (after --ros-args), MPC run
MPC_RUN = {
    "recorder": "--params-file c/recorder.yaml -p bag_path:=/r/bag -p use_sim_time:=true",
    "kalman": "--params-file c/kalman.yaml -p bench_file:=c/bench.yaml -p command_wait_s:=1.0 "
              "-p use_sim_time:=true",
    "mpc": "--params-file c/mpc.yaml -p bench_file:=c/bench.yaml -p use_sim_time:=true",
    "reference": "--params-file c/reference.yaml -p profile_file:=c/profiles.yaml "
                 "-p profile_name:=different_steps -p controller_node:=/mpc -p lockstep:=true "
                 "-p bench_file:=c/bench.yaml -p use_sim_time:=true",
    "plant": "--params-file c/plant.yaml -p bench_file:=c/bench.yaml -p clock_mode:=sim "
             "-p lockstep:=true -p sim_duration_s:=12.0 -p seed:=0 -p start_wait_s:=0.5 "
             "-p min_listeners:=3 -p min_state_listeners:=1 "
             "-p lockstep_ack_topics:=[reference_ack]",
}


def test_mpc_run_is_the_hand_written_one():
    specs = node_specs(GRAPH.sim("mpc"), RUN, _files)
    assert list(specs) == ["recorder", "kalman", "mpc", "reference", "plant"]
    for name, text in MPC_RUN.items():
        assert _args(specs[name]) == text.split(), name


def test_pi_run_drops_the_filter_and_one_listener():
    specs = node_specs(GRAPH.sim("pi"), RUN, _files)
    assert list(specs) == ["recorder", "pi", "reference", "plant"]
    assert "-p controller_node:=/pi" in " ".join(_args(specs["reference"]))
    assert "min_listeners:=2" in _args(specs["plant"])
    assert _args(specs["pi"]) == MPC_RUN["mpc"].replace("mpc.yaml", "pi.yaml").split()


def test_overrides_go_last_and_win():
    overrides = {"mpc": {"alpha": 1.0e-6}, "plant": {"seed": 3}, "pi": {"kp": 1.0}}
    specs = node_specs(GRAPH.sim("mpc"), RUN, _files, overrides)
    assert _args(specs["mpc"])[-2:] == ["-p", "alpha:=1.0e-06"]
    plant = _args(specs["plant"])
    assert "seed:=3" in plant and "seed:=0" not in plant
    assert all("kp:=" not in " ".join(_args(s)) for s in specs.values())


def test_a_perturbed_plant_bench_reaches_the_plant_only():
    run = SimRun(**{**RUN.__dict__, "plant_bench": Path("c/bench_perturbed.yaml")})
    specs = node_specs(GRAPH.sim("mpc"), run, _files)
    assert "bench_file:=c/bench_perturbed.yaml" in _args(specs["plant"])
    assert all("bench_perturbed" not in " ".join(_args(s))
               for n, s in specs.items() if n != "plant")


def test_readiness_follows_the_composition():
    mpc, pi = GRAPH.sim("mpc"), GRAPH.sim("pi")
    assert (loop_listeners(mpc), loop_listeners(pi)) == (2, 1)
    assert sorted(recorded_first(mpc)) == ["/flow_estimate", "/flow_setpoints",
                                           "/pressure_commands", "/state_estimate"]
    assert sorted(recorded_first(pi)) == ["/flow_setpoints", "/pressure_commands"]


def test_a_new_controller_needs_no_runner_change():
    toy = NodeEntry("toy", "controller", None, None, None, None, module="toy_controller_node",
                    subscribes=(topics.FLOW_RATES,),
                    publishes=(topics.PRESSURE_COMMANDS, topics.FLOW_SETPOINTS))
    comp = GRAPH.with_nodes(toy).sim("toy")
    specs = node_specs(comp, RUN, lambda e: _files(e) if e.params_file else None)
    assert _args(specs["toy"]) == "-p bench_file:=c/bench.yaml -p use_sim_time:=true".split()
    assert specs["toy"].command()[1:3] == ["-m", "toy_controller_node"]
    assert "-p controller_node:=/toy" in " ".join(_args(specs["reference"]))
    replay = GRAPH.node("replay")
    with pytest.raises(ValueError, match="role 'replay' has no place in a simulated run"):
        role_parameters(replay, comp, RUN)
