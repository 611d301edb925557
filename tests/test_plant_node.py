"""plant_node against the topic contract: a constant command gives the
model's DC flows; bad commands are dropped with the last one kept."""

import numpy as np
import pytest
from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.plant_node import PlantNode
from microflu_plant.simplified_model import SimplifiedModel
from ros_harness import CONFIG, RosHarness
from sensor_msgs.msg import JointState

BENCH = load_bench(CONFIG / "bench.yaml")


@pytest.fixture
def harness():
    with RosHarness() as h:
        yield h


def _plant(harness, **params):
    base = {"bench_file": str(CONFIG / "bench.yaml"), "clock_mode": "sim",
            "lockstep": False, "noise_std_m3_s": 0.0}
    base.update(params)
    return harness.add(PlantNode, parameters=base)


def test_constant_command_reaches_dc_gain(harness):
    u = np.array([10000.0, 8000.0, 6000.0])
    plant = _plant(harness)
    probe = harness.node("probe")
    cmd_pub = probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
    flows = []
    probe.create_subscription(JointState, rc.FLOW_RATES,
                              lambda m: flows.append((rc.stamp_to_seconds(m.header.stamp),
                                                      np.array(m.velocity))), rc.SENSOR_QOS)
    harness.spin_until(lambda: cmd_pub.get_subscription_count() > 0, what="plant subscription")
    cmd_pub.publish(rc.joint_state(probe.get_clock().now().to_msg(), BENCH.line_names,
                                   effort=u))
    harness.spin_until(lambda: np.allclose(plant.command, u), what="command applied")
    t_applied = plant.sim_time_ns * 1e-9
    harness.spin_until(lambda: flows and flows[-1][0] > t_applied + 4.0, timeout_s=60,
                       what="4 s of simulated flows")
    expected = SimplifiedModel(BENCH).dc_gain() @ u
    np.testing.assert_allclose(flows[-1][1], expected, rtol=0.01)


def test_bad_commands_are_dropped_and_last_kept(harness):
    plant = _plant(harness, initial_command_pa=[1000.0, 2000.0, 3000.0])
    probe = harness.node("probe")
    cmd_pub = probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
    harness.spin_until(lambda: cmd_pub.get_subscription_count() > 0, what="plant subscription")
    stamp = probe.get_clock().now().to_msg()
    cmd_pub.publish(rc.joint_state(stamp, BENCH.line_names, effort=[1.0, 2.0]))
    cmd_pub.publish(rc.joint_state(stamp, BENCH.line_names, effort=[1.0, float("nan"), 2.0]))
    cmd_pub.publish(rc.joint_state(stamp, ["a", "b", "c"], effort=[1.0, 2.0, 3.0]))
    harness.spin_until(lambda: plant.rejected_commands == 3, what="three rejections")
    np.testing.assert_array_equal(plant.command, [1000.0, 2000.0, 3000.0])


def test_names_in_any_order_are_mapped(harness):
    plant = _plant(harness)
    probe = harness.node("probe")
    cmd_pub = probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
    harness.spin_until(lambda: cmd_pub.get_subscription_count() > 0, what="plant subscription")
    names = list(reversed(BENCH.line_names))
    cmd_pub.publish(rc.joint_state(probe.get_clock().now().to_msg(), names,
                                   effort=[3.0, 2.0, 1.0]))
    harness.spin_until(lambda: plant.command[0] == 1.0, what="command applied")
    np.testing.assert_array_equal(plant.command, [1.0, 2.0, 3.0])


def test_invalid_parameter_is_rejected_and_old_value_kept(harness):
    plant = _plant(harness)
    from rclpy.parameter import Parameter
    result = plant.set_parameters([Parameter("initial_command_pa", value=[1.0, 2.0])])[0]
    assert not result.successful
    assert result.reason == ("'initial_command_pa' has 2 values, expected 3 (one per line, "
                             "Pa gauge)")
    assert list(plant.get_parameter("initial_command_pa").value) == [0.0, 0.0, 0.0]


def test_bad_bench_file_stops_before_anything_starts(harness, tmp_path):
    bad = tmp_path / "bench.yaml"
    bad.write_text((CONFIG / "bench.yaml").read_text().replace("radius: 2.5e-4", "radius: -1.0", 1))
    with pytest.raises(ValueError, match=r"lines\[0\]\.radius' must be > 0"):
        _plant(harness, bench_file=str(bad))


def _lockstep_run(n_samples: int, seed: int) -> list:
    """Plant in sim lockstep with a test controller that answers each
    measurement with a command computed from it (a crude P loop)."""
    with RosHarness() as h:
        _plant(h, lockstep=True, noise_std_m3_s=1.0e-10, seed=seed, start_wait_s=0.2)
        probe = h.node("controller")
        pub = probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        seen = []

        def answer(msg):
            q = np.array(msg.velocity)
            seen.append((rc.stamp_to_ns(msg.header.stamp), q))
            u = np.clip(1.0e4 + 1.0e12 * (2.0e-9 - q), 0.0, 5.0e4)
            pub.publish(rc.joint_state(msg.header.stamp, BENCH.line_names, effort=u))

        probe.create_subscription(JointState, rc.FLOW_RATES, answer, rc.SENSOR_QOS)
        h.spin_until(lambda: len(seen) >= n_samples, timeout_s=60, what="lockstep samples")
        return seen[:n_samples]


def test_sim_lockstep_is_deterministic_for_a_seed():
    a = _lockstep_run(40, seed=5)
    b = _lockstep_run(40, seed=5)
    assert [t for t, _ in a] == [k * 100_000_000 for k in range(40)]
    for (ta, qa), (tb, qb) in zip(a, b):
        assert ta == tb
        np.testing.assert_array_equal(qa, qb)
    c = _lockstep_run(10, seed=6)
    assert not np.array_equal(a[5][1], c[5][1])


def test_real_time_factor_caps_the_sim_pace_and_can_change_live(harness):
    import time
    from rclpy.parameter import Parameter
    plant = _plant(harness, real_time_factor=4.0)
    probe = harness.node("probe")
    got = []
    probe.create_subscription(
        JointState, rc.FLOW_RATES,
        lambda m: got.append((rc.stamp_to_seconds(m.header.stamp), time.monotonic())),
        rc.SENSOR_QOS)
    harness.spin_until(lambda: len(got) >= 2, timeout_s=20, what="first paced samples")
    harness.spin_until(lambda: got[-1][0] >= got[0][0] + 1.0, timeout_s=20,
                       what="1 s simulated at 4x")
    (t0, w0), (t1, w1) = got[0], got[-1]
    # a cap: the machine may be slower, never faster (1 s simulated >= 0.25 s wall,
    # less one period of slack for where the first sample fell in its period)
    assert w1 - w0 >= (t1 - t0) / 4.0 - 0.025 - 0.01
    result = plant.set_parameters([Parameter("real_time_factor", value=-1.0)])[0]
    assert not result.successful
    assert plant.pacer.factor == 4.0
    assert plant.set_parameters([Parameter("real_time_factor", value=0.0)])[0].successful
    assert plant.pacer.factor == 0.0


def test_wall_clock_mode_publishes_at_the_sensor_rate(harness):
    _plant(harness, clock_mode="wall", sensor_rate_hz=20.0)
    probe = harness.node("probe")
    got = []
    probe.create_subscription(JointState, rc.FLOW_RATES, lambda m: got.append(m), rc.SENSOR_QOS)
    harness.spin_until(lambda: len(got) >= 5, timeout_s=10, what="5 wall-clock samples")
    assert got[0].name == BENCH.line_names and len(got[0].velocity) == 3
    assert len(got[0].effort) == 3
    assert len(got[0].position) == 3        # the set points applied (initial_command: 0 Pa)


def test_lockstep_waits_for_every_ack_topic_and_times_out_without_it(harness):
    """With lockstep_ack_topics the command alone does not advance time: the
    plant waits for the ack, and without one goes on after the timeout."""
    from std_msgs.msg import Header
    plant = _plant(harness, lockstep=True, start_wait_s=0.0, lockstep_timeout_s=0.3,
                   lockstep_ack_topics=[rc.REFERENCE_ACK])
    probe = harness.node("controller")
    cmd_pub = probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
    ack_pub = probe.create_publisher(Header, rc.REFERENCE_ACK, rc.COMMAND_QOS)
    stamps = []
    probe.create_subscription(JointState, rc.FLOW_RATES,
                              lambda m: stamps.append(rc.stamp_to_ns(m.header.stamp)),
                              rc.SENSOR_QOS)
    harness.spin_until(lambda: stamps == [0], what="sample 0")
    cmd_pub.publish(rc.joint_state(rc.ns_to_stamp(0), BENCH.line_names, effort=[1.0] * 3))
    harness.spin_for(0.15)
    assert stamps == [0] and plant.lockstep_timeouts == 0
    ack_pub.publish(Header(stamp=rc.ns_to_stamp(0)))
    harness.spin_until(lambda: len(stamps) == 2, what="sample 1 after the ack")
    assert stamps == [0, 100_000_000] and plant.lockstep_timeouts == 0
    harness.spin_until(lambda: plant.lockstep_timeouts == 1, timeout_s=5, what="a timeout")
    harness.spin_until(lambda: len(stamps) == 3, what="sample 2 after the timeout")
    assert plant.answers.missing() == [rc.PRESSURE_COMMANDS, rc.REFERENCE_ACK]


def _plant_statuses(probe) -> list:
    from diagnostic_msgs.msg import DiagnosticArray
    seen = []
    probe.create_subscription(DiagnosticArray, rc.DIAGNOSTICS, lambda m: seen.extend(
        (int.from_bytes(s.level, "little"), s.message) for s in m.status
        if s.name == "plant: simulated bench"), 10)
    return seen


def test_the_plant_warns_when_the_commands_stop_or_a_listener_leaves(harness):
    _plant(harness, clock_mode="wall", command_timeout_s=1.0)
    probe = harness.node("probe")
    seen = _plant_statuses(probe)
    cmd_pub = probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
    harness.spin_until(lambda: cmd_pub.get_subscription_count() > 0, what="plant subscription")
    harness.spin_for(1.5)
    assert seen and all(level == 0 for level, _ in seen)     # no command yet: nothing missed

    def send():
        cmd_pub.publish(rc.joint_state(probe.get_clock().now().to_msg(), BENCH.line_names,
                                       effort=np.full(3, 5000.0)))
    send()                                   # one command, then the controller "dies"
    harness.spin_until(lambda: any("no pressure_commands for" in m for _, m in seen),
                       timeout_s=10, what="the plant's WARN on the stopped commands")
    assert [lv for lv, m in seen if "no pressure_commands" in m][0] == 1
    del seen[:]
    for _ in range(30):                      # the controller is back at 10 Hz
        send()
        harness.spin_for(0.1)
    assert seen and seen[-1] == (0, "running")
    listener = harness.node("listener")
    listener.create_subscription(JointState, rc.PLANT_STATE, lambda m: None, rc.COMMAND_QOS)
    harness.spin_for(1.0)
    harness.nodes.remove(listener)
    harness.executor.remove_node(listener)
    listener.destroy_node()
    harness.spin_until(lambda: any("listener(s) of plant_state left" in m for _, m in seen),
                       timeout_s=15, what="the plant's WARN on the recorder leaving")
