"""The one process launcher: command lines, parameter rendering, overrides,
start/stop of process groups and the command that scripts/run_node.sh execs.
Small Python child processes stand in for nodes (no ROS, no DDS)."""

import signal
import sys
import time

import pytest

from microflu_common.graph import GRAPH, NodeEntry
from microflu_experiments.process_graph import (NodeSpec, ProcessGraph, format_parameter,
                                                main, parse_override, resolve_command,
                                                spawn, stop_process)

#: what the children print once their SIGINT handling is set (computed, so
#: that the command line at the top of the log does not contain it)
UP = "up-4"
#: a child that exits 0 on SIGINT
POLITE = ("import signal, sys, time\n"
          "signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n"
          "print('up-' + str(2 + 2), flush=True)\n"
          "time.sleep(30)\n")
#: a child that ignores SIGINT
STUBBORN = ("import signal, time\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "print('up-' + str(2 + 2), flush=True)\n"
            "time.sleep(30)\n")


def _wait_for_line(path, text, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and text in path.read_text():
            return
        time.sleep(0.01)
    raise AssertionError(f"{text!r} never appeared in {path}")


@pytest.mark.parametrize("value, text", [
    (True, "true"), (3, "3"), (1.0e-7, "1.0e-07"), (0.5, "0.5"), (2.0, "2.0"),
    (5.0e11, "5.0e+11"), (0.0, "0.0"), ([1.0, 2, False], "[1.0, 2, false]"),
    (["reference_ack"], "[reference_ack]"), ("sim", "sim"),
])
def test_parameters_render_as_yaml_that_keeps_their_type(value, text):
    assert format_parameter(value) == text


def test_overrides_are_typed_and_bad_ones_name_the_form():
    assert parse_override("mpc.alpha=1.0e-6") == ("mpc", "alpha", 1.0e-6)
    assert parse_override("plant.seed=3") == ("plant", "seed", 3)
    assert parse_override("kalman.r=[1, 2.5]") == ("kalman", "r", [1, 2.5])
    assert parse_override("plant.lockstep=False") == ("plant", "lockstep", False)
    assert parse_override("reference.profile_name=triangle")[2] == "triangle"
    for bad in ("alpha=1.0", "mpc.alpha", ".alpha=1"):
        with pytest.raises(ValueError, match="must look like node.parameter=value"):
            parse_override(bad)


def test_node_spec_of_an_entry_is_the_ros2_run_command_line(tmp_path):
    spec = NodeSpec.of(GRAPH.node("kalman"), tmp_path / "kalman.yaml",
                       {"bench_file": "b.yaml", "command_wait_s": 1.0, "use_sim_time": True})
    cmd = spec.command()
    assert cmd[0].endswith("kalman_node") or cmd[:4] == ["ros2", "run", "microflu_estimator",
                                                         "kalman_node"]
    assert cmd[cmd.index("--ros-args"):] == [
        "--ros-args", "--params-file", str(tmp_path / "kalman.yaml"), "-p", "bench_file:=b.yaml",
        "-p", "command_wait_s:=1.0", "-p", "use_sim_time:=true"]
    toy = NodeEntry("toy", "controller", None, None, None, None, module="toy_controller_node")
    assert NodeSpec.of(toy, name="toy_1").command() == [sys.executable, "-m",
                                                        "toy_controller_node", "--ros-args"]


def test_graph_starts_logs_and_stops_in_the_given_order(tmp_path):
    graph = ProcessGraph(tmp_path / "logs")
    try:
        for name in ("a", "b"):
            graph.start(NodeSpec(None, None, name, module="this_module_does_not_exist"))
        stopped = NodeSpec(None, None, "c", module="x")
        stopped.base_command = lambda: [sys.executable, "-c", POLITE]
        graph.start(stopped)
        _wait_for_line(tmp_path / "logs" / "c.log", UP)
        assert (tmp_path / "logs" / "c.log").read_text().startswith(f"$ {sys.executable} -c")
        end = time.monotonic() + 10
        while len(graph.failed()) < 2 and time.monotonic() < end:
            time.sleep(0.01)
        assert graph.failed() == {"a": 1, "b": 1}           # no such module: exit 1
        assert "No module named" in graph.log_tail("a")
        assert graph.stop(["c", "a", "missing"]) == {"c": 0, "a": 1}
    finally:
        graph.close()


def test_a_process_that_ignores_sigint_is_killed_after_the_timeout(tmp_path):
    log = tmp_path / "stubborn.log"
    proc = spawn([sys.executable, "-c", STUBBORN], log)
    _wait_for_line(log, UP)
    t0 = time.monotonic()
    assert stop_process(proc, signal.SIGINT, timeout_s=0.3) == -9
    assert 0.3 <= time.monotonic() - t0 < 5.0
    assert stop_process(proc) == -9                          # already gone: its code


def test_run_node_resolves_a_node_or_a_package_executable(capsys):
    used, cmd = resolve_command(["pi", "--ros-args"])
    assert used == 1 and (cmd[0].endswith("/microflu_mpc/pi_node") or cmd[-1] == "pi_node")
    used, cmd = resolve_command(["microflu_experiments", "analyze"])
    assert used == 2 and cmd[-1].endswith("analyze")
    with pytest.raises(ValueError, match="expected a node of the graph"):
        resolve_command(["lqr", ""])
    with pytest.raises(RuntimeError, match="missing or not executable"):
        resolve_command(["microflu_mpc", "lqr_node"])
    assert main(["command", "--", "mpc", "--ros-args"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "1" and out[-1].endswith("mpc_node")
    assert main(["command", "--", "lqr"]) == 2
    assert "run_node: expected a node" in capsys.readouterr().err


@pytest.mark.parametrize("name", GRAPH.names)
def test_every_graph_node_is_installed_and_has_its_table(name):
    from microflu_common.params import ParamTable
    entry = GRAPH.node(name)
    assert resolve_command([name])[1]                   # installed (RuntimeError if not)
    table = entry.load_table()
    assert isinstance(table, ParamTable) and table.node == name
