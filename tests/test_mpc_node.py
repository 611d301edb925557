"""mpc_node (and the shared ControllerNode base) against its contract, with
the test driving ``/clock`` and ``state_estimate`` itself, so every tick and
every input is placed exactly:

* one step per new estimate: a tick without one waits, and the step is done
  as soon as it arrives; commands are stamped with the node clock;
* staleness: hold (WARN) after ``stale_periods_warn`` periods, ramp down at
  the rate limit (ERROR) after ``stale_periods_error``, resume afterwards;
* bad estimates are dropped and counted; bad start-up parameters stop the node
  with the reason; ``flow_setpoints`` and ``/diagnostics`` carry what the
  issue asks;
* the installed executable, started by ``scripts/mpc.sh`` with its params
  file, runs and serves its parameters (``.inf`` flow bounds included).
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from microflu_common import ros_edge as rc
from microflu_plant.bench import BenchError, load_bench
from microflu_plant.simplified_model import SimplifiedModel
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from ros_harness import CONFIG, ROOT, RosHarness, stop_node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from microflu_mpc.supervisor import HOLDING, RAMPING, RUNNING
from microflu_mpc.mpc_node import MPCNode

BENCH_FILE = str(CONFIG / "bench.yaml")
BENCH = load_bench(BENCH_FILE)
SM = SimplifiedModel(BENCH)
T = 0.1
NS = 1_000_000_000


class Rig:
    """mpc_node with a probe that owns the clock and the estimates."""

    def __init__(self, harness: RosHarness, **params):
        self.h = harness
        base = {"bench_file": BENCH_FILE, "use_sim_time": True,
                "flow_setpoints_ul_s": [1.0, 2.0, 3.0]}
        base.update(params)
        self.probe = harness.node("probe")
        self.clock_pub = self.probe.create_publisher(ClockMsg, "/clock", 10)
        self.est_pub = self.probe.create_publisher(JointState, rc.STATE_ESTIMATE,
                                                   rc.COMMAND_QOS)
        self.commands, self.setpoints, self.diagnostics = [], [], []
        self.probe.create_subscription(JointState, rc.PRESSURE_COMMANDS, lambda m: (
            self.commands.append((rc.stamp_to_ns(m.header.stamp), np.array(m.effort),
                                  list(m.name)))), rc.COMMAND_QOS)
        self.probe.create_subscription(JointState, rc.FLOW_SETPOINTS, lambda m: (
            self.setpoints.append((rc.stamp_to_ns(m.header.stamp), np.array(m.velocity),
                                   list(m.name)))), rc.COMMAND_QOS)
        self.probe.create_subscription(DiagnosticArray, rc.DIAGNOSTICS, lambda m: (
            self.diagnostics.extend(s for s in m.status if s.name == "mpc: flow controller")), 10)
        self.clock_pub.publish(ClockMsg(clock=rc.ns_to_stamp(0)))
        self.mpc = harness.add(MPCNode, parameters=base)
        harness.spin_until(lambda: self.est_pub.get_subscription_count() > 0
                           and self.mpc.count_publishers("/clock") > 0, what="discovery")
        self.t_ns = 0
        self.x = SM.steady_state(np.zeros(3))

    def now_ns(self) -> int:
        return self.mpc.get_clock().now().nanoseconds

    def clock(self, t_ns: int) -> None:
        self.t_ns = t_ns
        self.h.spin_until(lambda: (self.clock_pub.publish(ClockMsg(clock=rc.ns_to_stamp(t_ns)))
                                   or self.now_ns() >= t_ns), what=f"mpc clock at {t_ns}")
        self.h.spin_for(0.05)                 # let the timer fire

    def estimate(self, x=None, names=None) -> None:
        x = self.x if x is None else x
        names = SM.state_names if names is None else names
        self.est_pub.publish(rc.joint_state(rc.ns_to_stamp(self.t_ns), names, position=x))

    def wait_commands(self, n: int) -> None:
        self.h.spin_until(lambda: len(self.commands) >= n, what=f"{n} commands")


@pytest.fixture
def rig():
    with RosHarness() as h:
        yield Rig(h)


def test_each_step_uses_a_new_estimate_and_waits_for_it(rig):
    rig.estimate()                                        # first estimate: step at once
    rig.wait_commands(1)
    assert rig.commands[0][0] == 0 and rig.commands[0][2] == BENCH.line_names
    rig.clock(1 * NS // 10)                               # tick, no new estimate: wait
    rig.h.spin_for(0.2)
    assert len(rig.commands) == 1 and rig.mpc.state == "waiting for input"
    rig.estimate()                                        # arrives late: step now
    rig.wait_commands(2)
    assert rig.commands[1][0] == 1 * NS // 10
    rig.estimate()                                        # arrives before the tick
    rig.h.spin_for(0.2)
    assert len(rig.commands) == 2                         # ... used at the tick
    rig.clock(2 * NS // 10)
    rig.wait_commands(3)
    assert rig.commands[2][0] == 2 * NS // 10
    assert rig.mpc.steps == 3


def test_flow_setpoints_share_the_command_stamp_in_m3_s(rig):
    rig.estimate()
    rig.wait_commands(1)
    rig.h.spin_until(lambda: rig.setpoints, what="flow_setpoints")
    stamp, values, names = rig.setpoints[0]
    assert stamp == rig.commands[0][0] and names == BENCH.line_names
    np.testing.assert_allclose(values, [1.0e-9, 2.0e-9, 3.0e-9])


def test_stale_estimate_holds_then_ramps_down_then_resumes():
    with RosHarness() as h:
        rig = Rig(h, pressure_rate_max_pa_s=5000.0)       # 500 Pa per step
        du = 500.0
        for k in range(3):                                # three normal steps
            rig.clock(k * NS // 10)
            rig.estimate()
            rig.wait_commands(k + 1)
        last = rig.commands[-1][1]
        np.testing.assert_allclose(last, [1500.0, 1500.0, 1500.0])   # rate-limited climb
        n = len(rig.commands)
        # no more estimates; the clock goes on
        seen = {}
        for k in range(3, 25):
            rig.clock(k * NS // 10)
            seen[k] = (len(rig.commands), rig.mpc.state)
        # last input at k = 2: ages 1..3 periods wait, > 3 hold, > 10 ramp
        assert seen[5] == (n, "waiting for input")
        assert seen[6][1] == HOLDING and seen[12][1] == HOLDING
        assert seen[13][1] == RAMPING
        held = [c for c in rig.commands if 6 * NS // 10 <= c[0] <= 12 * NS // 10]
        assert len(held) == 7 and all(np.array_equal(c[1], last) for c in held)
        ramp = [c[1] for c in rig.commands if c[0] >= 13 * NS // 10]
        expected = [np.maximum(last - du * (i + 1), 0.0) for i in range(len(ramp))]
        np.testing.assert_allclose(ramp, expected)
        assert np.all(ramp[-1] == 0.0)                    # reached pressure_min_pa
        assert rig.mpc.holds == 7 and rig.mpc.ramps == len(ramp)
        level, message, values = rig.mpc._diagnostic_status()
        assert level == rc.ERROR and message.startswith(RAMPING)
        # estimates come back half a period after the last ramp command (one
        # sooner would be early: no burst): control resumes from the last
        # command, at rest, moving the rate limit times the time since it
        n = len(rig.commands)
        rig.clock(24 * NS // 10 + NS // 20)
        rig.estimate()
        rig.wait_commands(n + 1)
        assert rig.mpc.state == RUNNING
        assert rig.mpc.controller.last_status.used
        np.testing.assert_allclose(rig.commands[-1][1], [du / 2] * 3)


def test_hold_is_reported_as_warn():
    with RosHarness() as h:
        rig = Rig(h, stale_periods_warn=1.0, stale_periods_error=50.0)
        rig.estimate()
        rig.wait_commands(1)
        rig.clock(1 * NS // 10)
        rig.clock(2 * NS // 10)
        assert rig.mpc.state == HOLDING
        h.spin_until(lambda: any(d.level == rc.WARN for d in rig.diagnostics), 5,
                     "a WARN on /diagnostics")


@pytest.mark.parametrize("names, x, what", [
    (None, np.zeros(12), "wrong length"),
    (None, np.full(13, np.nan), "NaN"),
    (["a"] * 13, np.zeros(13), "unknown names"),
])
def test_bad_estimates_are_dropped_and_counted(rig, names, x, what):
    rig.estimate(x=x, names=names)
    rig.h.spin_until(lambda: rig.mpc.rejected_inputs == 1, what=f"rejection of {what}")
    rig.h.spin_for(0.1)
    assert rig.commands == []
    rig.estimate()                                        # a good one still works
    rig.wait_commands(1)


def test_estimate_names_in_any_order_are_mapped(rig):
    names = list(reversed(SM.state_names))
    x = SM.steady_state(np.array([3000.0, 6000.0, 5000.0]))
    rig.estimate(x=x[::-1], names=names)
    rig.wait_commands(1)
    # the controller saw x in model order: its free response is x's flows at rest
    np.testing.assert_allclose(rig.mpc.controller._x_prev, x)


def test_diagnostics_report_the_solver(rig):
    rig.estimate()
    rig.wait_commands(1)
    rig.h.spin_until(lambda: any(any(kv.key == "solve_time_ms" for kv in d.values)
                                 for d in rig.diagnostics), 5, "diagnostics after a step")
    d = [d for d in rig.diagnostics if any(kv.key == "steps" and kv.value == "1"
                                           for kv in d.values)][-1]
    values = {kv.key: kv.value for kv in d.values}
    for key in ("solver_status", "iterations", "solve_time_ms", "fallbacks",
                "active_constraints", "active_now", "state", "input_age_s", "command_pa"):
        assert key in values, key
    assert values["solver_status"] == "solved" and values["fallbacks"] == "0"
    assert float(values["solve_time_ms"]) > 0 and int(values["iterations"]) > 0
    assert d.level == rc.OK


def test_setpoint_outside_the_flow_bounds_is_accepted_and_reported(rig):
    result = rig.mpc.set_parameters([Parameter("flow_max_ul_s", value=[2.0, 2.0, 2.0])])[0]
    assert result.successful
    level, message, _ = rig.mpc._diagnostic_status()
    assert level == rc.WARN and "line_3: setpoint 3 uL/s above flow_max 2 uL/s" in message


def test_sample_time_change_rediscretises_and_retimes(rig):
    rebuilds = rig.mpc.controller.rebuilds
    assert rig.mpc.set_parameters([Parameter("sample_time_s", value=0.2)])[0].successful
    assert rig.mpc.controller.model.dt == 0.2 and rig.mpc.controller.rebuilds == rebuilds + 1
    assert rig.mpc.controller.settings.du_max == pytest.approx(100000.0 * 0.2)
    assert rig.mpc._timer.timer_period_ns == 200_000_000


@pytest.mark.parametrize("params, exc, match", [
    ({"flow_setpoints_ul_s": [1.0, 2.0]}, ValueError, "'flow_setpoints_ul_s' has 2 values"),
    ({"pressure_min_pa": 5000.0, "pressure_max_pa": 4000.0}, ValueError,
     r"pressure_min_pa \(5000\) must be below pressure_max_pa \(4000\)"),
    ({"stale_periods_warn": 5.0, "stale_periods_error": 5.0}, ValueError,
     r"stale_periods_warn \(5\) < stale_periods_error \(5\)"),
    ({"flow_min_ul_s": [0.0, 0.0, math.inf]}, ValueError, "flow_min_ul_s .* must be below"),
    ({"bench_file": "/nonexistent/bench.yaml"}, BenchError, "cannot read bench file"),
    ({"horizon": 0}, ValueError, "Parameter horizon out of range"),
])
def test_bad_start_up_parameters_stop_the_node_with_the_reason(params, exc, match):
    with RosHarness() as h:
        base = {"bench_file": BENCH_FILE}
        base.update(params)
        with pytest.raises(exc, match=match):
            h.add(MPCNode, parameters=base)


def test_installed_executable_via_script_runs_and_serves_parameters(tmp_path):
    extra = tmp_path / "mpc_extra.yaml"
    extra.write_text("/**:\n  ros__parameters:\n    flow_max_ul_s: [.inf, 2.0, .inf]\n"
                     "    horizon: 12\n")
    log = tmp_path / "mpc.log"
    names = ["flow_max_ul_s", "horizon", "alpha", "pressure_max_pa"]
    proc = subprocess.Popen([str(ROOT / "scripts" / "mpc.sh"), "--params-file", str(extra)],
                            stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        with RosHarness() as h:
            client = AsyncParameterClient(h.node("client"), "mpc")
            h.spin_until(client.services_are_ready, 30, "mpc parameter services")
            future = client.get_parameters(names)
            h.spin_until(future.done, 10, "get_parameters")
            values = [parameter_value_to_python(v) for v in future.result().values]
    finally:
        code = stop_node(proc)
    assert list(values[0]) == [math.inf, 2.0, math.inf]
    assert values[1:] == [12, 1.0e-7, 150000.0]
    assert code == 0, log.read_text()
    assert "MPC on 3 lines" in log.read_text()


@pytest.mark.parametrize("name, value, ok", [
    ("pressure_max_pa", 9500, True),                       # an integer, as typed by hand
    ("flow_setpoints_ul_s", [1, 2, 3], True),
    # YAML 1.1 reads 9.5e3 as a string (ros2 param set): a number for a number parameter
    ("pressure_max_pa", "9.5e3", True),
    ("pressure_max_pa", "high", False),
    ("flow_setpoints_ul_s", [True, False, True], False),
    ("pressure_rate_max_pa_s", -5.0, False),
])
def test_parameter_types_through_the_service(rig, name, value, ok):
    client = AsyncParameterClient(rig.probe, "mpc")
    rig.h.spin_until(client.services_are_ready, 10, "services")
    before = rig.mpc.config
    future = client.set_parameters([Parameter(name, value=value)])
    rig.h.spin_until(future.done, 10, "set_parameters")
    result = future.result().results[0]
    assert result.successful == ok, result.reason
    if ok:
        got = getattr(rig.mpc.config, name if name != "flow_setpoints_ul_s" else "setpoints_m3_s")
        expected = np.asarray(value, float) * (1e-9 if name == "flow_setpoints_ul_s" else 1)
        assert rig.mpc.get_parameter(name).type_ in (Parameter.Type.DOUBLE,
                                                     Parameter.Type.DOUBLE_ARRAY)
        np.testing.assert_allclose(got, expected)
    else:
        assert result.reason and rig.mpc.config is before


def test_debug_logging_shows_each_step(rig, capfd):
    """``--log-level mpc:=debug`` (here: the same logger level) logs every step."""
    import rclpy.logging
    rig.mpc.get_logger().set_level(rclpy.logging.LoggingSeverity.DEBUG)
    try:
        rig.estimate()                     # at t = 0: no applied pressure to wait for
        rig.wait_commands(1)
    finally:
        rig.mpc.get_logger().set_level(rclpy.logging.LoggingSeverity.INFO)
    err = capfd.readouterr().err
    steps = [ln for ln in err.splitlines() if "[DEBUG]" in ln and "[mpc]: step at" in ln]
    assert steps, err
    assert "uL/s" in steps[0] and " Pa (was " in steps[0] and " ms, " in steps[0]
