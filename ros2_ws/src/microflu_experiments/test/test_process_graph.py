"""
The one process launcher: command lines, parameter rendering, overrides,
start/stop of process groups and the command that scripts/run_node.sh execs.
Small Python child processes stand in for nodes (no ROS, no DDS).
"""

import os
import signal
import sys
import time

import pytest

from microflu_common.graph import GRAPH, NodeEntry
from microflu_experiments.process_graph import (HostPool, NodeSpec, ProcessGraph, main_target,
                                                format_parameter,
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
    (["seed=0", "command_line=run --profiles a,b --set mpc.alpha=1.0e-6", "x=true", "true"],
     '[seed=0, "command_line=run --profiles a,b --set mpc.alpha=1.0e-6", x=true, "true"]'),
])
def test_parameters_render_as_yaml_that_keeps_their_type(value, text):
    assert format_parameter(value) == text


def test_string_lists_survive_rcls_own_parser():
    # the oracle is the consumer: rcl's libyaml, which refuses a ':' in a plain
    # scalar of a flow sequence that PyYAML reads back
    import rclpy
    from rclpy.context import Context
    value = ["command_line=python -m pytest -q -p no:randomly", "bench_file=/a/b.yaml",
             "note=a: b, [c]", "true", "x=1"]
    ctx = Context()
    rclpy.init(context=ctx, args=["--ros-args", "-p", f"custom_data:={format_parameter(value)}"])
    try:
        node = rclpy.create_node("list_oracle", context=ctx,
                                 automatically_declare_parameters_from_overrides=True)
        assert node.get_parameter("custom_data").value == value
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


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


# ------------------------------------------------------------------ node hosts
HOSTED = '''
import os, signal, sys, time
def main():
    print("argv", sys.argv[1:], "pid", os.getpid(), flush=True)
    if "--crash" in sys.argv:
        raise RuntimeError("boom")
    if "--refuse" in sys.argv:
        raise SystemExit(2)
    try:
        while True:
            time.sleep(0.01)
    except KeyboardInterrupt:
        print("stopped", flush=True)
    return 0
'''


def _hosted(tmp_path, name="n"):
    (tmp_path / "hosted_mod.py").write_text(HOSTED)
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    return HostPool(tmp_path / "hosts", env), NodeSpec(None, None, name, module="hosted_mod")


def _wait_for_text(path, text, timeout_s=30.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and text in path.read_text():
            return
        time.sleep(0.02)
    raise AssertionError(f"'{text}' not in {path}: {path.read_text() if path.exists() else ''}")


def test_a_host_runs_one_node_after_the_other_in_the_same_process(tmp_path):
    pool, spec = _hosted(tmp_path)
    try:
        pids = []
        for run in (1, 2):
            spec.parameters = {"run": run}
            graph = ProcessGraph(tmp_path / f"logs{run}", hosts=pool)
            proc = graph.start(spec)
            log = tmp_path / f"logs{run}" / "n.log"
            _wait_for_text(log, "argv")
            assert proc.poll() is None
            assert graph.stop() == {"n": 0}
            text = log.read_text()
            assert text.startswith(f"$ {sys.executable} -m hosted_mod --ros-args -p run:={run}")
            assert f"argv ['--ros-args', '-p', 'run:={run}']" in text and "stopped" in text
            assert "argv" in text.splitlines()[1]             # the program's output follows
            pids.append(proc.pid)
        assert pids[0] == pids[1] == pool.hosts["n"].proc.pid    # one process, two runs
    finally:
        pool.close()
    assert not pool.hosts


def test_a_hosted_node_that_fails_gives_its_code_and_the_host_goes_on(tmp_path):
    pool, spec = _hosted(tmp_path)
    try:
        for flag, code, text in (("--refuse", 2, "argv"), ("--crash", 1, "RuntimeError: boom")):
            spec.parameters = {}
            spec.base_command = lambda flag=flag: [sys.executable, "-m", "hosted_mod", flag]
            graph = ProcessGraph(tmp_path / flag, hosts=pool)
            proc = graph.start(spec)
            assert proc.wait(30) == code
            assert graph.failed() == {"n": code}
            assert text in graph.log_tail("n", lines=30)
        spec.base_command = lambda: [sys.executable, "-m", "hosted_mod"]
        graph = ProcessGraph(tmp_path / "after", hosts=pool)
        graph.start(spec)
        _wait_for_text(tmp_path / "after" / "n.log", "argv")
        assert graph.stop() == {"n": 0}
    finally:
        pool.close()


def test_a_hosted_node_that_ignores_sigint_loses_its_host_which_is_replaced(tmp_path):
    pool, spec = _hosted(tmp_path)
    try:
        graph = ProcessGraph(tmp_path / "logs", hosts=pool)
        spec.base_command = lambda: [sys.executable, "-m", "hosted_mod"]
        proc = graph.start(spec)
        _wait_for_text(tmp_path / "logs" / "n.log", "argv")
        first = pool.hosts["n"].proc.pid
        signal.signal(signal.SIGINT, signal.SIG_IGN)          # our own SIGINT is not the test
        try:
            os.kill(first, signal.SIGSTOP)                    # a host that cannot answer
            assert stop_process(proc, signal.SIGINT, timeout_s=0.5) == -9
        finally:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        graph = ProcessGraph(tmp_path / "again", hosts=pool)
        graph.start(spec)
        assert pool.hosts["n"].proc.pid != first
        _wait_for_text(tmp_path / "again" / "n.log", "argv")
        assert graph.stop() == {"n": 0}
    finally:
        pool.close()


def test_main_target_is_the_console_script_or_the_module():
    assert main_target(NodeSpec.of(GRAPH.node("plant"))) == "microflu_plant.plant_node:main"
    assert main_target(NodeSpec.of(GRAPH.node("recorder"))) == \
        "microflu_experiments.recorder_node:main"
    assert main_target(NodeSpec(None, None, "t", module="toy_controller_node")) == \
        "toy_controller_node:main"
    assert main_target(NodeSpec("microflu_mpc", "lqr_node", "lqr")) is None


def test_stop_together_signals_all_then_waits_and_kills_the_stubborn(tmp_path):
    graph = ProcessGraph(tmp_path / "logs")
    try:
        for name, code in (("p1", POLITE), ("p2", POLITE), ("s", STUBBORN)):
            spec = NodeSpec(None, None, name, module="x")
            spec.base_command = lambda code=code: [sys.executable, "-c", code]
            graph.start(spec)
            _wait_for_line(tmp_path / "logs" / f"{name}.log", UP)
        t0 = time.monotonic()
        assert graph.stop_together(["p1", "s", "p2", "missing"], timeout_s=0.5) == {
            "p1": 0, "s": -9, "p2": 0}
        assert time.monotonic() - t0 < 5.0          # one timeout for all, not one each
    finally:
        graph.close()


def test_a_simulated_experiment_gets_a_domain_of_its_own_unless_one_is_given():
    from microflu_experiments.process_graph import PRIVATE_DOMAINS, choose_domain_id
    assert choose_domain_id(7, {"ROS_DOMAIN_ID": "3"}) == (7, "--domain-id")
    assert choose_domain_id(None, {"ROS_DOMAIN_ID": " 3 "}) == (3, "ROS_DOMAIN_ID")
    value, why = choose_domain_id(None, {})
    assert value in PRIVATE_DOMAINS and why.startswith("private")
    with pytest.raises(ValueError, match=r"ROS_DOMAIN_ID must be an integer 0..232, got 'x'"):
        choose_domain_id(None, {"ROS_DOMAIN_ID": "x"})
    with pytest.raises(ValueError, match=r"--domain-id must be 0..232, got 300"):
        choose_domain_id(300, {})
    with pytest.raises(ValueError, match=r"ROS_DOMAIN_ID must be an integer 0..232, got 300"):
        choose_domain_id(None, {"ROS_DOMAIN_ID": "300"})
