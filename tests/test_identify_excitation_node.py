"""excitation_node over DDS: in lockstep it answers each flow_rates sample
stamped t with the command for t, stamped t, once; on its timer (the rig) it
plays the schedule from its first tick; it reports done and the safe
pressure; the installed executable exits 0 by itself at the end."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from microflu_common import ros_edge as rc
from microflu_experiments.excitation import design_schedule
from microflu_experiments.excitation_node import ExcitationNode
from microflu_experiments.excitation_params import TABLE, design_from_values
from microflu_plant.bench import load_bench
from ros_harness import CONFIG, RosHarness, start_node, stop_node
from sensor_msgs.msg import JointState

BENCH_FILE = str(CONFIG / "bench.yaml")
LINES = ["line_1", "line_2", "line_3"]
T_NS = 100_000_000
#: a short schedule: two levels, one PRBS segment, the end (about 6 s simulated)
SHORT = {"step_levels_pa": [0.0, 20000.0], "step_cycles": 1, "hold_s": 0.5,
         "operating_points_pa": [10000.0], "prbs_amplitude_pa": 5000.0,
         "prbs_duration_s": 1.0, "seed": 3}


def _schedule(**params):
    bench = load_bench(BENCH_FILE)
    values = TABLE.defaults(bench)
    values.update(params)
    return design_schedule(design_from_values(TABLE.check(values, 3), 3))


class Loop:
    """The plant's side: publishes flow_rates samples, collects the commands."""

    def __init__(self, harness):
        self.node = harness.node("fake_plant")
        self.pub = self.node.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        self.commands: list[tuple[int, list[float]]] = []
        self.diagnostics: list = []
        self.command_sub = self.node.create_subscription(
            JointState, rc.PRESSURE_COMMANDS, self._on_command, rc.COMMAND_QOS)
        self.node.create_subscription(DiagnosticArray, rc.DIAGNOSTICS,
                                      lambda m: self.diagnostics.extend(m.status), 10)

    def _on_command(self, msg):
        self.commands.append((rc.stamp_to_ns(msg.header.stamp), list(msg.effort)))

    def sample(self, k: int) -> None:
        self.pub.publish(rc.joint_state(rc.ns_to_stamp(k * T_NS), LINES,
                                        velocity=[1e-9] * 3, effort=[0.0] * 3))


@pytest.fixture
def harness():
    with RosHarness() as h:
        yield h


def _connected(harness, loop, node):
    harness.spin_until(lambda: loop.pub.get_subscription_count() > 0
                       and node.command_pub.get_subscription_count() > 0, 10.0, "discovery")


def test_lockstep_answers_every_sample_with_its_command_once(harness):
    node = harness.add(ExcitationNode, parameters={"bench_file": BENCH_FILE, "lockstep": True,
                                                   "exit_when_done": False, **SHORT})
    loop = Loop(harness)
    _connected(harness, loop, node)
    expected = _schedule(**SHORT).commands_pa
    for k in range(len(expected)):
        loop.sample(k)
        harness.spin_until(lambda: len(loop.commands) == k + 1, 5.0, f"the command for {k}")
        if k == 3:
            loop.sample(3)           # a duplicate and an old sample answer nothing
            loop.sample(2)
    harness.spin_for(0.2)
    assert [s for s, _ in loop.commands] == [k * T_NS for k in range(len(expected))]
    np.testing.assert_array_equal([u for _, u in loop.commands], expected)
    # bounds and rate limit of the bench, and the safe pressure at the end
    u = np.array([u for _, u in loop.commands])
    assert u.min() >= 0.0 and u.max() <= 150.0e3
    assert np.abs(np.diff(u, axis=0)).max() <= 100.0e3 * 0.1 * (1 + 1e-12)
    np.testing.assert_array_equal(u[-1], 0.0)
    assert node.done and node.clamped == 0
    loop.sample(len(expected))                # after the end: nothing more
    harness.spin_until(lambda: any(s.message.startswith("done") for s in loop.diagnostics),
                       5.0, "the done diagnostics")
    assert len(loop.commands) == len(expected)


def test_on_its_timer_it_plays_the_schedule_from_the_first_tick(harness):
    node = harness.add(ExcitationNode, parameters={"bench_file": BENCH_FILE, "lockstep": False,
                                                   "exit_when_done": False})
    loop = Loop(harness)
    harness.spin_until(lambda: node.command_pub.get_subscription_count() > 0, 10.0,
                       "discovery")
    harness.spin_until(lambda: len(loop.commands) >= 8, 10.0, "timer commands")
    expected = _schedule().commands_pa
    stamps = np.array([s for s, _ in loop.commands])
    assert np.all(np.diff(stamps) > 0)
    for stamp, u in loop.commands:
        k = int(round((stamp - node.t0_ns) * 1e-9 / 0.1))
        # the clamp uses the real tick interval: at most one rate-limited move off the plan
        assert np.abs(np.asarray(u) - expected[k]).max() <= 10.0e3 + 1e-6
    assert not node.done


def test_a_bad_design_stops_the_node_with_the_reason(harness):
    with pytest.raises(ValueError, match=r"step_levels_pa \[200000.0\] lie outside the "
                                         r"pressure bounds"):
        harness.add(ExcitationNode, parameters={"bench_file": BENCH_FILE,
                                                "step_levels_pa": [0.0, 200000.0]})


def test_the_executable_exits_0_by_itself_once_the_schedule_is_played(harness, tmp_path):
    params = [f"{k}:={v}" for k, v in SHORT.items()]
    args = ["-p", f"bench_file:={BENCH_FILE}", "-p", "lockstep:=true"]
    for p in params:
        args += ["-p", p.replace(" ", "")]
    log = tmp_path / "excitation.log"
    proc = start_node("microflu_experiments", "excitation", *args, log=log)
    try:
        loop = Loop(harness)
        # both directions: a command published before our reader matched is lost
        harness.spin_until(lambda: loop.pub.get_subscription_count() > 0
                           and loop.command_sub.get_publisher_count() > 0, 20.0, "the node")
        harness.spin_for(0.5)
        n = _schedule(**SHORT).n_samples
        for k in range(n):
            loop.sample(k)
            harness.spin_until(lambda: len(loop.commands) >= k + 1, 5.0, f"command {k}")
        deadline = time.monotonic() + 10.0
        while proc.poll() is None and time.monotonic() < deadline:
            harness.spin_for(0.1)
        assert proc.poll() == 0, log.read_text()
        assert "excitation done" in log.read_text()
    finally:
        stop_node(proc)


def test_stopped_before_the_end_it_commands_the_safe_pressure(harness):
    node = harness.add(ExcitationNode, parameters={"bench_file": BENCH_FILE, "lockstep": True,
                                                   "safe_pressure_pa": 1000.0, **SHORT})
    loop = Loop(harness)
    _connected(harness, loop, node)
    loop.sample(0)
    harness.spin_until(lambda: len(loop.commands) == 1, 5.0, "the first command")
    node.on_shutdown()
    harness.spin_until(lambda: len(loop.commands) == 2, 5.0, "the safe command")
    assert loop.commands[-1][1] == [1000.0] * 3
