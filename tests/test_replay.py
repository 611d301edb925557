"""Replay: the round trip (record 60 s of the simulated loop, replay flows and
commands at 10x into a fresh kalman_node, the estimates equal the recorded
ones) and the replay options (topic filter, start offset, loop, /clock)."""

import subprocess

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.plant_node import PlantNode
from microflu_estimator.kalman_node import KalmanNode
from microflu_experiments.bag import BagWriter, TopicInfo
from microflu_experiments.bagdata import load_bag
from microflu_experiments.msgdefs import full_definition
from microflu_experiments.recorder_node import RecorderNode
from microflu_experiments.replay import ReplayNode
from ros_harness import CONFIG, RosHarness, executable, start_node, stop_node

from experiment_loop import StepCommander

BENCH = str(CONFIG / "bench.yaml")
JS = "sensor_msgs/msg/JointState"


@pytest.mark.slow
def test_round_trip_through_a_fresh_kalman_node_at_10x(tmp_path):
    bag = tmp_path / "loop60"
    profile = [(0.0, [10000.0, 8000.0, 6000.0]), (20.0, [20000.0, 5000.0, 9000.0]),
               (40.0, [5000.0, 12000.0, 7000.0])]
    with RosHarness() as h:
        rec = h.add(RecorderNode, parameters={"bag_path": str(bag), "use_sim_time": True})
        h.add(KalmanNode, parameters={"bench_file": BENCH, "use_sim_time": True})
        cmd = StepCommander(BENCH, profile, context=h.context)
        h.executor.add_node(cmd)
        h.nodes.append(cmd)
        h.spin_for(0.5)
        plant = h.add(PlantNode, parameters={"bench_file": BENCH, "clock_mode": "sim",
                                             "lockstep": True, "start_wait_s": 0.5,
                                             "min_listeners": 3, "min_state_listeners": 1,
                                             "sim_duration_s": 60.0})
        h.spin_until(lambda: plant.sim_time_ns >= 60e9 - 1, timeout_s=180,
                     what="60 s simulated")
        h.spin_for(0.5)
        rec.close()
    recorded = load_bag(bag)
    for topic in ("state_estimate", "flow_estimate"):
        assert len(recorded.series(topic)) == 601, topic

    # the fresh kalman_node and the replay run as their own processes, as
    # `ros2 bag play` into a running node would; this process only listens
    replayed = {"state_estimate": {}, "flow_estimate": {}}
    kalman = start_node("microflu_estimator", "kalman_node", "-p", f"bench_file:={BENCH}",
                        log=tmp_path / "kalman.log")
    replay = None
    try:
        with RosHarness() as h:
            probe = h.node("probe")
            for topic, store in replayed.items():
                probe.create_subscription(
                    JointState, topic, lambda m, s=store: s.__setitem__(
                        rc.stamp_to_ns(m.header.stamp), m), QoSProfile(depth=1000))
            kalman_diag = {}
            probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: [
                kalman_diag.update({kv.key: kv.value for kv in st.values})
                for st in m.status if st.name == "kalman: kalman filter"], 10)
            h.spin_until(lambda: all(probe.count_publishers(t) for t in replayed),
                         timeout_s=30, what="the fresh kalman_node")
            replay = start_node("microflu_experiments", "replay", "-p", f"bag_path:={bag}",
                                "-p", "rate:=10.0", "-p",
                                "topics:=['/flow_rates', '/pressure_commands']",
                                "-p", "wait_for_topics:=['/flow_rates', '/pressure_commands']",
                                "-p", "start_delay_s:=0.5", log=tmp_path / "replay.log")
            h.spin_until(lambda: replay.poll() is not None, timeout_s=60, what="the replay")
            h.spin_until(lambda: len(replayed["state_estimate"]) >= 601
                         and len(replayed["flow_estimate"]) >= 601, timeout_s=10,
                         what="601 replayed estimates (kalman_node counts "
                              f"{ {k: v for k, v in kalman_diag.items() if 'meas' in k} }, "
                              f"missing {kalman_diag.get('missing_samples')}: a sample lost in "
                              "transport means an overloaded machine)")
    finally:
        stop_node(kalman)
        if replay is not None:
            stop_node(replay)
    replay_log = (tmp_path / "replay.log").read_text()
    assert replay.returncode == 0 and "ERROR" not in replay_log, replay_log
    for topic, fields in (("state_estimate", ("position", "velocity")),
                          ("flow_estimate", ("velocity", "effort"))):
        series = recorded.series(topic)
        stamps = np.round(series.t * 1e9).astype(np.int64)
        assert sorted(replayed[topic]) == sorted(stamps.tolist())
        for f in fields:
            want = series.field(f)
            got = np.vstack([np.asarray(getattr(replayed[topic][int(s)], f)) for s in stamps])
            scale = np.abs(want).max(axis=0)
            rel = np.max(np.abs(got - want) / np.where(scale > 0, scale, 1.0))
            print(f"{topic}.{f}: max relative difference {rel:.3g} over {len(stamps)} messages")
            assert rel <= 1e-9


@pytest.fixture
def small_bag(tmp_path):
    """flow_rates at 10 Hz for 3 s (stamp = log time = k * 0.1 s) and a
    command every second."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    T, H = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]

    def js(t_ns, v):
        m = store.types[JS](header=H(stamp=T(sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                                     frame_id=""), name=["line_1"],
                            position=np.array([]), velocity=np.array([v]),
                            effort=np.array([]))
        return bytes(store.serialize_cdr(m, JS))

    path = tmp_path / "small"
    with BagWriter(path) as w:
        w.add_topic(TopicInfo("/flow_rates", JS, full_definition(JS)))
        w.add_topic(TopicInfo("/pressure_commands", JS, full_definition(JS)))
        for k in range(31):
            t = 5 * 10**9 + k * 10**8
            w.write("/flow_rates", js(t, float(k)), t, t)
            if k % 10 == 0:
                w.write("/pressure_commands", js(t, 1000.0 * k), t, t)
    return path


def collect(h, topics):
    probe = h.node("collector")
    got = {t: [] for t in topics}
    for t in topics:
        if t == "/clock":
            probe.create_subscription(Clock, t, lambda m: got["/clock"].append(
                rc.stamp_to_ns(m.clock)), QoSProfile(depth=1000))
        else:
            probe.create_subscription(JointState, t, lambda m, t=t: got[t].append(
                (rc.stamp_to_ns(m.header.stamp), m.velocity[0])), QoSProfile(depth=1000))
    return got


def test_filter_offset_and_clock(small_bag):
    with RosHarness() as h:
        got = collect(h, ["/flow_rates", "/pressure_commands", "/clock"])
        replay = h.add(ReplayNode, parameters={
            "bag_path": str(small_bag), "rate": 5.0, "start_offset_s": 1.0,
            "topics": ["/flow_rates"], "publish_clock": True, "exit_when_done": False,
            "start_delay_s": 0.3, "wait_for_topics": ["/flow_rates", "/clock"]})
        h.spin_until(lambda: replay.finished, timeout_s=30, what="the replay")
        h.spin_for(0.2)
    flows = got["/flow_rates"]
    assert [v for _, v in flows] == [float(k) for k in range(10, 31)]   # from 1 s on
    assert got["/pressure_commands"] == []                               # filtered out
    clock = got["/clock"]
    assert clock == sorted(clock)                                        # monotonic
    assert {t for t, _ in flows} <= set(clock)       # /clock hit each message's time
    assert clock[-1] == 8 * 10**9 and clock[0] >= 6 * 10**9


def test_loop_plays_again(small_bag):
    with RosHarness() as h:
        got = collect(h, ["/pressure_commands"])
        replay = h.add(ReplayNode, parameters={
            "bag_path": str(small_bag), "rate": 10.0, "loop": True,
            "topics": ["/pressure_commands"], "start_delay_s": 0.3,
            "wait_for_topics": ["/pressure_commands"]})
        h.spin_until(lambda: len(got["/pressure_commands"]) >= 9, timeout_s=30,
                     what="three cycles")
        assert replay.player.cycle >= 2 and not replay.finished
    assert [v for _, v in got["/pressure_commands"][:9]] == [0.0, 10000.0, 20000.0,
                                                             30000.0] * 2 + [0.0]


def test_replay_command_exits_when_done_and_rejects_a_bad_bag(small_bag, tmp_path):
    exe = str(executable("microflu_experiments", "replay"))
    ok = subprocess.run([exe, "--ros-args", "-p", f"bag_path:={small_bag}", "-p", "rate:=2.0",
                         "-p", "start_delay_s:=0.0", "-p", "progress_period_s:=0.2"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert "replay done: 35 messages published" in ok.stdout + ok.stderr
    assert "ERROR" not in ok.stdout + ok.stderr
    assert "% (bag t=" in ok.stdout + ok.stderr                  # progress lines
    bad = subprocess.run([exe, "--ros-args", "-p", f"bag_path:={tmp_path / 'none'}"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "does not exist" in bad.stdout + bad.stderr
    unknown = subprocess.run([exe, "--ros-args", "-p", f"bag_path:={small_bag}", "-p",
                              "topics:=['/nope']"], capture_output=True, text=True, timeout=60)
    assert unknown.returncode == 2 and "are not in the bag" in unknown.stdout + unknown.stderr
