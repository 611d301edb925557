"""reference_node against a real controller (pi_node, the same base as
mpc_node): the test owns /clock, steps it, and checks that the controller's
flow_setpoints_ul_s (and pressure_max_pa) change exactly at the profile's
times, set through the controller's set_parameters service, with every
refusal logged, counted and reported on /diagnostics."""

from __future__ import annotations

import yaml
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from microflu_common import ros_edge as rc
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import qos_profile_parameter_events
from ros_harness import CONFIG, RosHarness
from rosgraph_msgs.msg import Clock as ClockMsg

from microflu_mpc.mpc_node import MPCNode
from microflu_mpc.pi_node import PINode
from microflu_mpc.profiles import ProfileError
from microflu_mpc.reference_node import ReferenceNode

BENCH_FILE = str(CONFIG / "bench.yaml")
STEPS = {"kind": "steps", "duration": 2.0, "pressure_max": 9500.0,
         "lines": [[[0.0, 1.0], [0.5, 3.0], [1.2, 2.0]],
                   [[0.0, 2.0], [1.2, 1.0]],
                   [[0.0, 3.0], [0.5, 2.0]]]}
RAMP = {"kind": "ramp", "duration": 1.0,
        "lines": [[[0.0, 0.0], [1.0, 2.0]], [[0.0, 1.0], [1.0, 1.0]],
                  [[0.0, 2.0], [0.5, 0.0], [1.0, 0.0]]]}


@pytest.fixture
def harness():
    with RosHarness() as h:
        yield h


@pytest.fixture
def profile_file(tmp_path):
    path = tmp_path / "profiles.yaml"
    path.write_text(yaml.safe_dump({"steps": STEPS, "ramp": RAMP}))
    return str(path)


class Clock:
    """The test's /clock: every node runs with use_sim_time."""

    def __init__(self, harness):
        self.node = harness.node("clock")
        self.pub = self.node.create_publisher(ClockMsg, "/clock", 10)
        self.ns = 0

    def set(self, ns: int) -> None:
        self.ns = ns
        self.pub.publish(ClockMsg(clock=rc.ns_to_stamp(ns)))


def _controller(harness, node_class=PINode, **params):
    base = {"bench_file": BENCH_FILE, "use_sim_time": True,
            "flow_setpoints_ul_s": [9.0, 9.0, 9.0]}
    base.update(params)
    return harness.add(node_class, parameters=base)


def _reference(harness, path, name, **params):
    base = {"bench_file": BENCH_FILE, "use_sim_time": True, "profile_file": path,
            "profile_name": name, "controller_node": "/pi"}
    base.update(params)
    return harness.add(ReferenceNode, parameters=base)


def _step_clock(harness, clock, reference, ns: int) -> None:
    """Publish clock ns and spin until the reference has checked its schedule
    at that time and every request it sent has been answered."""
    clock.set(ns)
    harness.spin_until(lambda: reference.state != "playing" or (
        reference.last_play_time_s is not None
        and reference.last_play_time_s >= ns * 1e-9 - 1e-12),
        what=f"reference playing at t={ns * 1e-9:.1f}")
    harness.spin_until(lambda: reference.pending == 0, what="controller answers")


def _timeline(harness, clock, reference, controller, ticks, dt_ns=100_000_000):
    """Controller parameter values after each clock tick."""
    out = []
    for k in ticks:
        _step_clock(harness, clock, reference, k * dt_ns)
        out.append((k * dt_ns * 1e-9,
                    list(controller.get_parameter("flow_setpoints_ul_s").value),
                    controller.get_parameter("pressure_max_pa").value))
    return out


def _parameter_events(harness, node_name="/pi"):
    probe = harness.node("probe")
    events = []

    def on_event(msg):
        if msg.node == node_name:
            for p in msg.changed_parameters:
                if p.name == "flow_setpoints_ul_s":
                    events.append(list(p.value.double_array_value))
    probe.create_subscription(ParameterEvent, "/parameter_events", on_event,
                              qos_profile_parameter_events)
    return events


@pytest.mark.parametrize("node_class, name", [(PINode, "/pi"), (MPCNode, "/mpc")])
def test_steps_change_the_controller_setpoints_at_the_profile_times(harness, profile_file,
                                                                   node_class, name):
    events = _parameter_events(harness, name)
    clock = Clock(harness)
    controller = _controller(harness, node_class)
    reference = _reference(harness, profile_file, "steps", controller_node=name)
    harness.spin_until(lambda: reference.state == "playing", what="service found")
    harness.spin_until(lambda: reference.pending == 0, what="first answers")
    assert reference.t0_s == 0.0
    timeline = _timeline(harness, clock, reference, controller, range(0, 22))
    for t, setpoints, pmax in timeline:
        expected = ([1.0, 2.0, 3.0] if t < 0.5 - 1e-9 else
                    [3.0, 2.0, 2.0] if t < 1.2 - 1e-9 else [2.0, 1.0, 2.0])
        assert setpoints == expected, (t, setpoints)
        assert pmax == 9500.0                # set before profile time 0
    assert reference.state == "finished"
    assert reference.failures == 0
    # 1 pressure cap + 3 setpoint changes, nothing else
    assert reference.requests_sent == 4
    harness.spin_until(lambda: len(events) >= 3, what="parameter events")
    assert events == [[1.0, 2.0, 3.0], [3.0, 2.0, 2.0], [2.0, 1.0, 2.0]]
    # the controller tracks what it was given (its core uses the new setpoints)
    np.testing.assert_allclose(controller.config.setpoints_m3_s, np.array([2.0, 1.0, 2.0]) * 1e-9)


@pytest.mark.parametrize("period, update_times", [
    (0.1, [0.1 * k for k in range(11)]),
    (0.2, [0.0, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0]),      # 0.5: line 3's corner
])
def test_ramp_updates_every_period_and_at_corners(harness, profile_file, period, update_times):
    clock = Clock(harness)
    controller = _controller(harness)
    reference = _reference(harness, profile_file, "ramp", ramp_update_period_s=period)
    harness.spin_until(lambda: reference.state == "playing", what="service found")
    harness.spin_until(lambda: reference.pending == 0, what="first answer")
    timeline = _timeline(harness, clock, reference, controller, range(0, 12))
    profile = reference.profile
    for t, setpoints, pmax in timeline:
        last_update = max(u for u in update_times if u <= t + 1e-9)
        np.testing.assert_allclose(setpoints, profile.setpoints_ul_s(last_update), atol=1e-12,
                                   err_msg=f"t={t}")
        assert pmax == 150000.0              # no cap in this profile: untouched
    assert reference.requests_sent == len(update_times)
    assert reference.failures == 0 and reference.state == "finished"


def test_waits_for_the_service_then_starts_the_profile(harness, profile_file):
    clock = Clock(harness)
    reference = _reference(harness, profile_file, "steps")
    diagnostics = []
    harness.node("diag").create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: diagnostics.extend(s for s in m.status if s.name == "reference: setpoint profile"), 10)
    for k in range(4):                       # 0.3 s of simulated time, no controller
        clock.set(k * 100_000_000)
        harness.spin_for(0.05)
    assert reference.state == "waiting" and reference.requests_sent == 0
    harness.spin_until(lambda: diagnostics, timeout_s=5, what="diagnostics")
    assert diagnostics[-1].level == rc.WARN and "waiting for /pi/set_parameters" in \
        diagnostics[-1].message
    controller = _controller(harness)
    harness.spin_until(lambda: reference.state == "playing", what="service found")
    harness.spin_until(lambda: reference.pending == 0, what="first answers")
    assert reference.t0_s == pytest.approx(0.3)
    timeline = _timeline(harness, clock, reference, controller, range(3, 10))
    changed_at = [t for (t, sp, _), (_, prev, _) in zip(timeline[1:], timeline) if sp != prev]
    assert changed_at == [pytest.approx(0.8)]           # 0.3 + 0.5
    assert timeline[0][1] == [1.0, 2.0, 3.0]


def test_start_time_delays_profile_time_zero(harness, profile_file):
    clock = Clock(harness)
    controller = _controller(harness)
    reference = _reference(harness, profile_file, "steps", start_time_s=0.4)
    harness.spin_until(lambda: reference.state == "playing", what="service found")
    assert reference.t0_s == pytest.approx(0.4)
    timeline = _timeline(harness, clock, reference, controller, range(0, 10))
    first = [t for t, sp, _ in timeline if sp == [1.0, 2.0, 3.0]]
    second = [t for t, sp, _ in timeline if sp == [3.0, 2.0, 2.0]]
    assert first[0] == pytest.approx(0.4) and second[0] == pytest.approx(0.9)
    assert all(sp == [9.0, 9.0, 9.0] for t, sp, _ in timeline if t < 0.4 - 1e-9)


def _two_line_bench(tmp_path) -> str:
    data = yaml.safe_load((CONFIG / "bench.yaml").read_text())
    for key in ("lines", "regulators", "pi_baseline"):   # pi_baseline: while bench files have it
        if key in data:
            data[key] = data[key][:2]
    data["chip"]["inlets"] = data["chip"]["inlets"][:2]
    path = tmp_path / "bench2.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_refusals_are_logged_counted_and_on_diagnostics(harness, profile_file, tmp_path):
    """A controller on a 2-line bench refuses 3 setpoints; an out-of-range
    pressure cap is refused by the descriptor.  Every refusal is counted with
    the controller's reason."""
    data = yaml.safe_load(open(profile_file))
    data["steps"]["pressure_max"] = 5.0e7
    open(profile_file, "w").write(yaml.safe_dump(data))
    clock = Clock(harness)
    controller = _controller(harness, bench_file=_two_line_bench(tmp_path),
                             flow_setpoints_ul_s=[9.0, 9.0])
    reference = _reference(harness, profile_file, "steps")
    diagnostics = []
    harness.node("diag").create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: diagnostics.extend(s for s in m.status if s.name == "reference: setpoint profile"), 10)
    harness.spin_until(lambda: reference.state == "playing", what="service found")
    harness.spin_until(lambda: reference.pending == 0, what="answers")
    assert reference.failures == 2           # the cap and the t = 0 setpoints
    _timeline(harness, clock, reference, controller, range(0, 6))
    assert reference.failures == 3
    assert "'flow_setpoints_ul_s' has 3 values, expected 2" in reference.last_failure
    assert list(controller.get_parameter("flow_setpoints_ul_s").value) == [9.0, 9.0]
    assert controller.get_parameter("pressure_max_pa").value == 150000.0
    harness.spin_until(lambda: diagnostics and diagnostics[-1].level == rc.ERROR, timeout_s=5,
                       what="ERROR diagnostics")
    values = {kv.key: kv.value for kv in diagnostics[-1].values}
    assert values["failures"] == "3"
    assert "3 requests failed" in diagnostics[-1].message


def test_a_vanished_controller_is_a_failure(harness, profile_file):
    clock = Clock(harness)
    controller = _controller(harness)
    reference = _reference(harness, profile_file, "steps")
    harness.spin_until(lambda: reference.state == "playing", what="service found")
    harness.spin_until(lambda: reference.pending == 0, what="answers")
    harness.executor.remove_node(controller)
    harness.nodes.remove(controller)
    controller.destroy_node()
    harness.spin_until(lambda: not reference.client.service_is_ready(), what="service gone")
    _step_clock(harness, clock, reference, 500_000_000)
    assert reference.failures == 1
    assert "is not available" in reference.last_failure


@pytest.mark.parametrize("params, match", [
    ({"profile_name": "nope"}, r"no profile named 'nope'; the file has \['ramp', 'steps'\]"),
    ({"profile_file": "/nonexistent/profiles.yaml"}, r"cannot read profile file"),
    ({"controller_node": "/"}, r"'controller_node' is empty"),
])
def test_bad_parameters_stop_the_node_with_a_reason(harness, profile_file, params, match):
    with pytest.raises(ValueError, match=match):
        _reference(harness, profile_file, "steps", **params)


def test_profile_must_have_the_benchs_line_count(harness, profile_file, tmp_path):
    with pytest.raises(ProfileError, match=r"'ramp\.lines' has 3 entries but the bench has 2"):
        _reference(harness, profile_file, "steps", bench_file=_two_line_bench(tmp_path))


def test_the_projects_profiles_load_in_the_node(harness):
    reference = harness.add(ReferenceNode, parameters={
        "bench_file": BENCH_FILE, "profile_file": str(CONFIG / "profiles.yaml"),
        "profile_name": "triangle"})
    assert reference.profile.pressure_max_pa == 60000.0
    assert len(reference.schedule) == 401
    assert reference.service_name == "/mpc/set_parameters"


def test_response_timeout_is_checked_by_the_table_and_applied(harness, profile_file):
    from rclpy.parameter import Parameter
    reference = _reference(harness, profile_file, "steps")
    [bad] = reference.set_parameters([Parameter("response_timeout_s", value=0.001)])
    assert not bad.successful and reference.response_timeout_s == 5.0
    [ok] = reference.set_parameters([Parameter("response_timeout_s", value=2)])
    assert ok.successful, ok.reason
    assert reference.response_timeout_s == 2.0


def test_controller_node_is_relative_by_default(harness, profile_file):
    """The default 'mpc' resolves in the node's namespace, so a namespaced
    graph finds its own controller."""
    params = {"bench_file": BENCH_FILE, "profile_file": profile_file, "profile_name": "steps"}
    reference = harness.add(ReferenceNode, parameters=params)
    assert reference.get_parameter("controller_node").value == "mpc"
    assert reference.service_name == "/mpc/set_parameters"
    assert harness.add(ReferenceNode, parameters=params,
                       namespace="/rig_2").service_name == "/rig_2/mpc/set_parameters"
