"""The recorder node on the simulated loop: the bag opens in rosbags and
mcap-ros2-support with every message decoded and the type hashes verified;
kill -9 loses at most one second; SIGINT/SIGTERM finish the file; a full disk
or an unwritable path is reported on /diagnostics and the log."""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.plant_node import PlantNode
from microflu_experiments.bag import BagReader
from microflu_experiments.msgdefs import cdr_stamp_ns
from microflu_experiments.recorder_node import RecorderNode
from ros_harness import CONFIG, RosHarness, executable, start_node, stop_node

from experiment_loop import StepCommander, run_mpc_loop

BENCH = str(CONFIG / "bench.yaml")
PROFILE = [(0.0, [10000.0, 8000.0, 6000.0]), (3.0, [20000.0, 5000.0, 9000.0])]


def installed_hash(msgtype: str) -> str:
    pkg, _, name = msgtype.split("/")
    doc = json.loads((Path(os.environ["VIRTUAL_ENV"]) / "share" / pkg / "msg"
                      / f"{name}.json").read_text())
    return next(h["hash_string"] for h in doc["type_hashes"] if h["type_name"] == msgtype)


@pytest.fixture(scope="module")
def loop_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp("loop") / "mpc_loop"
    with RosHarness() as h:
        run_mpc_loop(h, BENCH, str(bag), 12.0,
                     setpoints=((0.0, [1.0, 2.0, 3.0]), (6.0, [2.0, 1.0, 3.0])))
    return bag


def test_loop_bag_opens_everywhere_and_every_message_decodes(loop_bag):
    meta = yaml.safe_load((loop_bag / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    recorded = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    for name in ("/flow_rates", "/pressure_commands", "/plant_state", "/state_estimate",
                 "/flow_estimate", "/flow_setpoints", "/diagnostics", "/rosout",
                 "/parameter_events"):
        assert recorded[name]["message_count"] > 0, name
    total = info["message_count"]

    # rosbags on the directory: it parses every schema and checks each
    # type_description_hash of metadata.yaml against it (raises on mismatch)
    for path in (loop_bag, loop_bag / f"{loop_bag.name}_0.mcap"):
        with AnyReader([path]) as r:
            n = sum(1 for c, _, raw in r.messages() if r.deserialize(raw, c.msgtype))
        assert n == total, path
    # the hashes are the ones rosidl generated for the installed types
    for name, t in recorded.items():
        tm = t["topic_metadata"]
        assert tm["type_description_hash"] == installed_hash(tm["type"]), name

    with open(loop_bag / f"{loop_bag.name}_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages())
        summary = reader.get_summary()
    assert len(decoded) == total
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(schema.data.decode(), schema.name))
        assert ch.metadata["topic_type_hash"] == store.hash_rihs01(schema.name)


def test_times_and_qos_follow_the_publishers(loop_bag):
    r = BagReader(loop_bag)
    flows = [m for m in r.messages(["/flow_rates"])]
    store = get_typestore(Stores.ROS2_JAZZY)
    for m in flows[:50]:
        st = store.deserialize_cdr(m.data, "sensor_msgs/msg/JointState").header.stamp
        # publish = when sent, on the simulated clock: the plant sends sample t at t
        assert m.publish_time_ns == st.sec * 10**9 + st.nanosec
        assert m.log_time_ns >= m.publish_time_ns                 # log = receipt, sim time
    # /rosout and /diagnostics carry wall-clock header stamps: their publish
    # times stay on the simulated timeline all the same
    for topic in ("/rosout", "/diagnostics"):
        pub = [m.publish_time_ns for m in r.messages([topic])]
        assert pub and r.start_ns <= min(pub) and max(pub) <= r.end_ns, topic
    stamps = np.array([m.publish_time_ns for m in flows]) * 1e-9
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-9)   # none lost, sim time
    qos = {n: t.offered_qos_profiles for n, t in r.topics.items()}
    assert {q["reliability"] for q in qos["/flow_rates"]} == {"best_effort"}
    assert {q["reliability"] for q in qos["/plant_state"]} == {"reliable"}
    assert "transient_local" in {q["durability"] for q in qos["/rosout"]}


def test_subscriptions_follow_the_offers(tmp_path):
    with RosHarness() as h:
        rec = h.add(RecorderNode, parameters={"bag_path": str(tmp_path / "b")})
        probe = h.node("probe")
        probe.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        probe.create_publisher(JointState, rc.FLOW_SETPOINTS, latched)
        h.spin_until(lambda: {"/flow_rates", "/pressure_commands", "/flow_setpoints"}
                     <= set(rec.subs), what="three subscriptions")
        got = {t: sub.qos_profile for t, sub in rec.subs.items()}
        assert got["/flow_rates"].reliability == ReliabilityPolicy.BEST_EFFORT
        assert got["/pressure_commands"].reliability == ReliabilityPolicy.RELIABLE
        assert got["/flow_setpoints"].durability == DurabilityPolicy.TRANSIENT_LOCAL
        # a best-effort publisher joins a reliable topic: re-subscribe best effort
        probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.SENSOR_QOS)
        h.spin_until(lambda: rec.subs["/pressure_commands"].qos_profile.reliability
                     == ReliabilityPolicy.BEST_EFFORT, what="re-subscription")
        rec.close()


def test_wake_topics_must_be_recorded(tmp_path):
    with RosHarness() as h:
        with pytest.raises(ValueError, match=r"'wake_topics' must name recorded topics; "
                           r"\['/pressure_commands'\] is not in 'topics'"):
            h.add(RecorderNode, parameters={"bag_path": str(tmp_path / "b"),
                                            "topics": ["flow_rates"]})


def test_messages_wait_for_a_batch_and_keep_their_reception_time(tmp_path):
    """No command arrives (no controller): the idle timer takes the queued
    samples in batches of several, and each keeps its reception time."""
    import time
    with RosHarness() as h:
        rec = h.add(RecorderNode, parameters={"bag_path": str(tmp_path / "b"),
                                              "idle_drain_period_s": 0.3})
        probe = h.node("probe")
        pub = probe.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        h.spin_until(lambda: "/flow_rates" in rec.subs and
                     pub.get_subscription_count() > 0, what="recorder subscribed")
        batches0 = rec.recording.batches
        for _ in range(30):                               # 30 samples at ~20 Hz
            pub.publish(rc.joint_state(probe.get_clock().now().to_msg(), ["a"],
                                       velocity=[1.0]))
            end = time.monotonic() + 0.05
            while time.monotonic() < end:
                h.executor.spin_once(timeout_sec=0.01)
        h.spin_until(lambda: rec.recording.writer.counts.get("/flow_rates", 0) == 30,
                     what="30 samples recorded")
        assert rec.recording.batches - batches0 < 15              # batches of several, not one each
        rec.close()
    msgs = list(BagReader(tmp_path / "b").messages(["/flow_rates"]))
    delay_s = np.array([m.log_time_ns - m.publish_time_ns for m in msgs]) * 1e-9
    assert np.all(delay_s >= 0)
    # reception, not the batch (which comes up to 0.3 s later)
    assert np.median(delay_s) < 0.05


def test_wall_time_publish_times_are_the_dds_source_timestamps(tmp_path):
    """rosbag2's publish time: the writer's source timestamp, the same for
    every reader of a sample (a second subscriber here sees it in MessageInfo,
    rclpy's two-argument callback), not the header stamp (set 1 h back)."""
    with RosHarness() as h:
        rec = h.add(RecorderNode, parameters={"bag_path": str(tmp_path / "b")})
        probe = h.node("probe")
        pub = probe.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        seen = {}
        probe.create_subscription(
            JointState, rc.PRESSURE_COMMANDS,
            lambda msg, info: seen.__setitem__(msg.effort[0], info["source_timestamp"]),
            rc.COMMAND_QOS)
        h.spin_until(lambda: "/pressure_commands" in rec.subs and
                     pub.get_subscription_count() > 1, what="both subscribed")
        stamp = rc.ns_to_stamp(probe.get_clock().now().nanoseconds - 3600 * 10**9)
        for k in range(5):
            pub.publish(rc.joint_state(stamp, ["a"], effort=[float(k)]))
        h.spin_until(lambda: len(seen) == 5 and
                     rec.recording.writer.counts.get("/pressure_commands", 0) == 5,
                     what="5 commands seen and recorded")
        rec.close()
    store = get_typestore(Stores.ROS2_JAZZY)
    msgs = list(BagReader(tmp_path / "b").messages(["/pressure_commands"]))
    got = {store.deserialize_cdr(m.data, "sensor_msgs/msg/JointState").effort[0]:
           m.publish_time_ns for m in msgs}
    assert got == seen and all(t > 0 for t in seen.values())
    assert all(m.log_time_ns >= m.publish_time_ns for m in msgs)   # received after sent


def test_sim_time_messages_before_the_first_clock_wait_for_it(tmp_path):
    """A recorder joining a running simulation may get a latched message
    before /clock: it is logged at the simulated time then, not at 0."""
    from rosgraph_msgs.msg import Clock as ClockMsg
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with RosHarness() as h:
        probe = h.node("probe")
        pub = probe.create_publisher(JointState, rc.FLOW_SETPOINTS, latched)
        pub.publish(rc.joint_state(rc.ns_to_stamp(42 * 10**9), ["a"], velocity=[1.0]))
        rec = h.add(RecorderNode, parameters={"bag_path": str(tmp_path / "b"),
                                              "use_sim_time": True})
        h.spin_until(lambda: rec.recording.held, what="the latched sample held")
        assert rec.recording.writer.counts["/flow_setpoints"] == 0
        clock = probe.create_publisher(ClockMsg, "/clock", rc.CLOCK_QOS)
        clock.publish(ClockMsg(clock=rc.ns_to_stamp(42 * 10**9)))
        h.spin_until(lambda: rec.recording.writer.counts["/flow_setpoints"] == 1,
                     what="written")
        rec.close()
    (m,) = BagReader(tmp_path / "b").messages(["/flow_setpoints"])
    assert m.log_time_ns == 42 * 10**9


def _wall_loop(h):
    """Plant in wall-clock mode at 10 Hz answered by the step commander."""
    h.add(PlantNode, parameters={"bench_file": BENCH, "clock_mode": "wall"})
    cmd = StepCommander(BENCH, PROFILE, context=h.context)
    h.executor.add_node(cmd)
    h.nodes.append(cmd)
    return cmd


def _recorded(bag: Path, topic: str) -> int:
    """Messages of ``topic`` already flushed into the bag being written."""
    if not any(bag.glob("*.mcap")):
        return 0
    info = BagReader(bag).topics.get(topic)
    return info.message_count if info else 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_finish_the_bag(tmp_path, sig):
    bag = tmp_path / "run"
    proc = start_node("microflu_experiments", "recorder", "-p", f"bag_path:={bag}",
                      log=tmp_path / "recorder.log")
    try:
        with RosHarness() as h:
            _wall_loop(h)
            h.spin_until(lambda: _recorded(bag, "/flow_rates") >= 10, timeout_s=60,
                         what="10 recorded flow samples")
            code = stop_node(proc, sig)
    finally:
        stop_node(proc, signal.SIGKILL)
    assert code == 0, (tmp_path / "recorder.log").read_text()
    r = BagReader(bag)
    assert r.complete and (bag / "metadata.yaml").exists()
    with AnyReader([bag]) as ar:
        assert sum(1 for _ in ar.messages()) == r.message_count


def test_kill_minus_9_loses_at_most_one_second(tmp_path):
    bag = tmp_path / "killed"
    proc = start_node("microflu_experiments", "recorder", "-p", f"bag_path:={bag}",
                      log=tmp_path / "recorder.log")
    sent = []
    try:
        with RosHarness() as h:
            cmd = _wall_loop(h)
            h.spin_until(lambda: _recorded(bag, "/pressure_commands") >= 20, timeout_s=60,
                         what="2 s of recorded commands")
            # a chunk was just flushed: kill just before the next flush is due,
            # when the most data waits in memory (flush_period_s = 0.5 s)
            h.spin_for(0.45)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
            sent = list(cmd.sent)             # everything published up to the kill
    finally:
        stop_node(proc, signal.SIGKILL)
    assert not (bag / "metadata.yaml").exists()      # really killed, nothing finished
    r = BagReader(bag)
    assert not r.complete
    # the commands' header stamps (what the test's commander recorded as sent)
    recovered = [cdr_stamp_ns(m.data) * 1e-9 for m in r.messages(["/pressure_commands"])]
    assert recovered, r.describe()
    lost_s = sent[-1][0] - recovered[-1]
    print(f"kill -9: last command sent t={sent[-1][0]:.2f} s, last recovered "
          f"t={recovered[-1]:.2f} s: {lost_s:.2f} s lost")
    assert lost_s <= 1.0
    # every command from the first recorded one (the subscription needs a
    # discovery round) up to the last recovered one is in the bag
    assert len(recovered) == sum(1 for t, _, _ in sent
                                 if recovered[0] - 1e-6 <= t <= recovered[-1] + 1e-6)
    # and the analysis command reads it
    out = subprocess.run([str(executable("microflu_experiments", "analyze")), str(bag),
                          "--png", str(tmp_path / "killed.png")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "RECOVERED" in out.stdout and "line_1" in out.stdout
    assert (tmp_path / "killed.png").stat().st_size > 10_000


def _listen(h):
    probe = h.node("listener")
    diags, logs = [], []
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: diags.extend(s for s in m.status
                                                     if s.name == "/recorder"), 10)
    probe.create_subscription(Log, "/rosout", lambda m: logs.append(m) if m.name ==
                              "recorder" else None, QoSProfile(
                                  depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return diags, logs


ERROR_LEVEL = 2          # diagnostic_msgs/DiagnosticStatus.ERROR as a number


def _level(status) -> int:
    lv = status.level
    return int.from_bytes(lv, "little") if isinstance(lv, bytes) else int(lv)


def test_full_disk_is_reported_and_never_silent(tmp_path):
    bag = tmp_path / "full"
    with RosHarness() as h:
        rec = h.add(RecorderNode, parameters={"bag_path": str(bag)})
        diags, logs = _listen(h)
        _wall_loop(h)
        r = rec.recording
        h.spin_until(lambda: r.writer is not None and r.writer.flushes >= 2,
                     timeout_s=30, what="two flushed chunks")
        kept = r.writer.message_count - r.writer.unflushed
        dev_full = os.open("/dev/full", os.O_WRONLY)
        os.dup2(dev_full, r.writer._file.fileno())     # the disk fills up
        os.close(dev_full)
        h.spin_until(lambda: r.error is not None, timeout_s=30, what="the write error")
        h.spin_until(lambda: any(_level(s) == ERROR_LEVEL and "No space left on device"
                                 in s.message for s in diags), timeout_s=10,
                     what="ERROR on /diagnostics")
        h.spin_until(lambda: any("No space left on device" in m.msg and m.level >= 40
                                 for m in logs), timeout_s=10, what="ERROR in the log")
        h.spin_until(lambda: r.dropped > 5, timeout_s=10, what="drops counted")
        h.spin_until(lambda: any(_level(s) == ERROR_LEVEL and dict(
            (kv.key, kv.value) for kv in s.values).get("dropped", "0") != "0" for s in diags),
            timeout_s=10, what="drops reported")
    assert BagReader(bag).message_count >= kept        # what was flushed stays readable


@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_unwritable_path_is_reported(tmp_path, where):
    if where == "under_a_file":
        (tmp_path / "a_file").write_text("x")
        path, reason = tmp_path / "a_file" / "bag", "Not a directory"
    else:
        path, reason = Path("/proc/microflu_bag"), "cannot create the bag"
    with RosHarness() as h:
        diags, logs = _listen(h)
        rec = h.add(RecorderNode, parameters={"bag_path": str(path)})
        assert rec.recording.error and reason in rec.recording.error
        h.spin_until(lambda: any(_level(s) == ERROR_LEVEL and reason in s.message
                                 for s in diags), timeout_s=10, what="ERROR on /diagnostics")
        h.spin_until(lambda: any(reason in m.msg for m in logs), timeout_s=10,
                     what="the log line")


# ------------------------------------------------ no silent loss (issue 15)
def _soak_module():
    import importlib.util
    path = Path(__file__).resolve().parents[1] / "scripts" / "soak_recording.py"
    spec = importlib.util.spec_from_file_location("soak_recording", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _parameter_events(bag: Path) -> list:
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.parameter import parameter_value_to_python
    from rclpy.serialization import deserialize_message
    out = []
    for m in BagReader(bag).messages(["/parameter_events"]):
        ev = deserialize_message(m.data, ParameterEvent)
        out.extend((ev.node, p.name, parameter_value_to_python(p.value))
                   for p in list(ev.new_parameters) + list(ev.changed_parameters))
    return out


def test_a_lockstep_run_records_everything_published_and_the_limits(tmp_path):
    """Plant + kalman + mpc + reference + recorder through the runner: every
    loop topic holds exactly the plant's grid (published = recorded), no log
    time is misplaced, the recorder counts no loss, and the MPC's limits (set
    on the command line) are in the bag."""
    soak = _soak_module()
    duration = 20.0
    soak.write_config(tmp_path / "config", duration)
    out = subprocess.run(
        [sys.executable, "-m", "microflu_experiments.run_experiments", "--config-dir",
         str(tmp_path / "config"), "--profiles", soak.PROFILE, "--controllers", "mpc",
         "--results", str(tmp_path / "r"), "--domain-id", "61",
         "--set", "mpc.pressure_max_pa=90000.0"],
        capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    bag = tmp_path / "r" / f"{soak.PROFILE}_mpc" / "bag"
    rows, bad, reader = soak.grid_table(bag, duration, 0.1)
    loop = [r for r in rows if r[1] != "-"]
    assert len(loop) == 6, rows
    assert all(r[1] == r[2] == 201 for r in loop), rows
    assert bad == 0, rows
    assert reader.custom_data["loss_stamp_gaps"] == "none"
    assert reader.custom_data["loss_queue_overflows"] == "none"
    assert reader.custom_data["recorder_dropped"] == "0"
    assert "/flow_rates" in reader.custom_data["loss_periodic_topics"]
    assert ("/mpc", "pressure_max_pa", 90000.0) in _parameter_events(bag)


def test_a_recorder_started_into_a_running_graph_gets_the_declarations(tmp_path):
    """The plant declared its parameters before the recorder existed: they
    reach the bag only through the recorder's snapshot of the node."""
    bag = tmp_path / "late"
    with RosHarness() as h:
        h.add(PlantNode, parameters={"bench_file": BENCH, "clock_mode": "wall",
                                     "noise_std_m3_s": 2.5e-13})
        h.spin_for(1.0)
        proc = start_node("microflu_experiments", "recorder", "-p", f"bag_path:={bag}",
                          log=tmp_path / "recorder.log")
        try:
            h.spin_until(lambda: _recorded(bag, "/flow_rates") >= 20, timeout_s=60,
                         what="2 s of recorded flow samples")
            code = stop_node(proc, signal.SIGINT)
        finally:
            stop_node(proc, signal.SIGKILL)
    assert code == 0, (tmp_path / "recorder.log").read_text()
    events = _parameter_events(bag)
    assert ("/plant", "bench_file", BENCH) in events
    assert ("/plant", "noise_std_m3_s", 2.5e-13) in events
    # the recorder and its helper nodes are not snapshotted
    assert not any(node.startswith(("/recorder", "/_recorder")) for node, _, _ in events)


def test_a_snapshot_event_round_trips_through_rclpy_and_rosbags():
    from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterValue
    from rclpy.parameter import parameter_value_to_python
    from rclpy.serialization import deserialize_message
    from microflu_experiments.parameter_snapshot_node import event_cdr
    values = [ParameterValue(type=3, double_value=1.5e5), ParameterValue(type=2, integer_value=-3),
              ParameterValue(type=4, string_value="bench.yaml"),
              ParameterValue(type=8, double_array_value=[1.0, 2.0]),
              ParameterValue(type=9, string_array_value=["a", ""]),
              ParameterValue(type=6, bool_array_value=[True, False]),
              ParameterValue(type=5, byte_array_value=[b"\x07"]), ParameterValue(type=1,
                                                                               bool_value=True)]
    ev = ParameterEvent(node="/mpc", new_parameters=[Parameter(name=f"p{i}", value=v)
                                                    for i, v in enumerate(values)])
    ev.stamp.sec, ev.stamp.nanosec = 12, 300
    data = event_cdr(ev)
    back = deserialize_message(data, ParameterEvent)
    assert back.node == "/mpc" and (back.stamp.sec, back.stamp.nanosec) == (12, 300)
    assert [parameter_value_to_python(p.value) for p in back.new_parameters] == [
        parameter_value_to_python(v) for v in values]
    strict = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data,
                                                              "rcl_interfaces/msg/ParameterEvent")
    assert [p.name for p in strict.new_parameters] == [f"p{i}" for i in range(len(values))]


def test_an_overflowing_queue_is_counted_and_reported_not_silent(tmp_path):
    """A burst of 200 stamped samples into a 20-deep queue that no batch drains
    meanwhile: keep-last history overwrites most of them.  The recorder counts
    the full queue, and the stamp gaps equal published - recorded exactly;
    /diagnostics warns and the bag's metadata says so."""
    from rclpy.qos import HistoryPolicy
    bag = tmp_path / "burst"
    with RosHarness() as h:
        rec = h.add(RecorderNode, parameters={"bag_path": str(bag), "topics": ["/burst"],
                                              "wake_topics": [""], "qos_depth": 20,
                                              "idle_drain_period_s": 1.0})
        probe = h.node("probe")
        pub = probe.create_publisher(JointState, "/burst", QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1000,
            reliability=ReliabilityPolicy.RELIABLE))
        statuses = []
        probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(
            s for s in m.status if "recorder" in s.name), 50)
        h.spin_until(lambda: "/burst" in rec.subs and pub.get_subscription_count() > 0,
                     what="recorder subscribed")
        for k in range(30):                    # a regular start: the period is known
            pub.publish(rc.joint_state(rc.ns_to_stamp(k * 100_000_000), ["a"],
                                       velocity=[1.0]))
            h.spin_for(0.02)
        h.spin_for(1.2)
        for k in range(30, 230):               # no spinning: nothing drains the queue
            pub.publish(rc.joint_state(rc.ns_to_stamp(k * 100_000_000), ["a"],
                                       velocity=[1.0]))
        pub.publish(rc.joint_state(rc.ns_to_stamp(230 * 100_000_000), ["a"], velocity=[1.0]))
        h.spin_until(lambda: any(s.level == rc.WARN and "possible message loss" in s.message
                                 for s in statuses), timeout_s=10, what="a loss warning")
        rec.close()
    r = BagReader(bag)
    recorded = r.topics["/burst"].message_count
    assert recorded < 231
    lost = dict(kv.split("=") for kv in r.custom_data["loss_stamp_gaps"].split(", "))
    assert int(lost["/burst"]) == 231 - recorded
    assert r.custom_data["loss_queue_overflows"].startswith("/burst=")
