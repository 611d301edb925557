"""Bags other than the project's MCAP: sqlite3 rosbag2 bags and ROS 1 bags
written by rosbags (the oracle writer) open, analyse to the same metrics as
the MCAP bag they were copied from, describe themselves, and are refused
clearly when rosbags is missing or a type has no ROS 2 equivalent."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from microflu_common.graph import GRAPH
from microflu_experiments import anybag
from microflu_experiments.analysis import analyze_bag
from microflu_experiments.anybag import RosbagsBag, open_bag
from microflu_experiments.bag import BagError, BagReader
from microflu_experiments.inprocess import Loop
from microflu_experiments.replay_core import open_player
from microflu_experiments.replay_params import TABLE as REPLAY
from microflu_experiments.sim_graph import SimRun

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = CONFIG / "bench.yaml"
ROS2 = get_typestore(Stores.ROS2_JAZZY)
ROS1 = get_typestore(Stores.ROS1_NOETIC)


@pytest.fixture(scope="module")
def mcap_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("anybag") / "mcap"
    run = SimRun(bag=path, duration_s=12.0, seed=3, nominal_bench=BENCH, plant_bench=BENCH,
                 profile_file=CONFIG / "profiles.yaml", profile_name="different_steps")
    Loop(GRAPH.sim("pi"), run, lambda e: None if e.params_file is None
         else CONFIG / e.params_file, {}).execute()
    return path


def _sqlite3_copy(src: Path, dst: Path, version: int) -> None:
    """The messages of ``src`` (CDR, log times) rewritten by rosbags' sqlite3 writer."""
    reader = BagReader(src)
    with Writer2(dst, version=version) as w:
        conns = {t.name: w.add_connection(t.name, t.type, typestore=ROS2)
                 for t in reader.topics.values()}
        for m in reader.messages():
            w.write(conns[m.topic], m.log_time_ns, m.data)


def _to_ros1(value):
    msgtype = getattr(value, "__msgtype__", None)
    if msgtype is None:
        return [_to_ros1(v) for v in value] if isinstance(value, list) else value
    cls = ROS1.types[msgtype]
    return cls(**{f: (_to_ros1(getattr(value, f)) if hasattr(value, f) else 7)   # seq
                  for f in cls.__dataclass_fields__ if f != "__msgtype__"})


def _ros1_copy(src: Path, dst: Path) -> None:
    """The JointState topics of ``src`` as a ROS 1 bag (Header.seq = 7)."""
    reader = BagReader(src)
    joint = [t for t in reader.topics.values() if t.type == "sensor_msgs/msg/JointState"]
    with Writer1(dst) as w:
        conns = {t.name: w.add_connection(t.name, t.type, typestore=ROS1) for t in joint}
        for m in reader.messages(list(conns)):
            msg = _to_ros1(ROS2.deserialize_cdr(m.data, "sensor_msgs/msg/JointState"))
            w.write(conns[m.topic], m.log_time_ns,
                    ROS1.serialize_ros1(msg, "sensor_msgs/msg/JointState"))


@pytest.mark.parametrize("version", [8, 9])
def test_a_rosbags_sqlite3_bag_analyses_like_its_mcap_original(mcap_bag, tmp_path, version):
    _sqlite3_copy(mcap_bag, tmp_path / "sq", version)
    reader = open_bag(tmp_path / "sq")
    assert isinstance(reader, RosbagsBag) and not reader.ros1
    assert reader.message_count == BagReader(mcap_bag).message_count
    ours, theirs = analyze_bag(mcap_bag), analyze_bag(tmp_path / "sq")
    assert theirs.rmse_m3_s == ours.rmse_m3_s and len(ours.rmse_m3_s) == 3
    assert theirs.limits.source == ours.limits.source
    assert "from parameter events of /pi" in ours.limits.source
    assert [len(m.steps) for m in theirs.lines.values()] == \
        [len(m.steps) for m in ours.lines.values()]
    assert "a sqlite3 rosbag2 bag, read with rosbags" in reader.describe()


def test_a_ros1_bag_analyses_and_replays_as_ros2_messages(mcap_bag, tmp_path):
    _ros1_copy(mcap_bag, tmp_path / "r1.bag")
    reader = open_bag(tmp_path / "r1.bag")
    assert reader.ros1 and reader.topics["/flow_rates"].offered_qos_profiles[0][
        "durability"] == "volatile"
    ours = analyze_bag(mcap_bag, bench_file=str(BENCH))
    theirs = analyze_bag(tmp_path / "r1.bag", bench_file=str(BENCH))
    assert theirs.rmse_m3_s == ours.rmse_m3_s
    # the data handed to replay are the ROS 2 CDR of the original messages, seq dropped
    original = {(m.topic, m.log_time_ns): m.data for m in BagReader(mcap_bag).messages(
        ["/flow_rates", "/pressure_commands"])}
    player = open_player({**REPLAY.defaults(), "bag_path": str(tmp_path / "r1.bag"),
                          "topics": ["/flow_rates", "/pressure_commands"]})
    got = {(m.topic, m.log_time_ns): m.data for m in player.reader.messages(player.topics)}
    assert got.keys() == original.keys()
    for key, data in got.items():        # the same message (CDR padding may differ)
        a, b = (ROS2.deserialize_cdr(x, "sensor_msgs/msg/JointState") for x in
                (data, original[key]))
        assert (a.header.stamp, a.name) == (b.header.stamp, b.name)
        np.testing.assert_array_equal(a.effort, b.effort)
        np.testing.assert_array_equal(a.velocity, b.velocity)


def test_a_ros1_type_without_ros2_equivalent_is_named(tmp_path):
    store = get_typestore(Stores.ROS1_NOETIC)
    msgtype = "std_msgs/msg/Duration"          # ROS 1 only (ROS 2 has builtin Duration)
    with Writer1(tmp_path / "d.bag") as w:
        c = w.add_connection("/d", msgtype, typestore=store)
        D = store.types["builtin_interfaces/msg/Duration"]
        w.write(c, 1, store.serialize_ros1(store.types[msgtype](data=D(sec=1, nanosec=0)),
                                           msgtype))
    reader = open_bag(tmp_path / "d.bag")
    with pytest.raises(BagError, match=r"ROS 1 type std_msgs/msg/Duration has no ROS 2 "
                                       r"Jazzy equivalent; leave its topic out"):
        list(reader.messages())


def test_without_rosbags_only_mcap_is_read(mcap_bag, tmp_path, monkeypatch):
    _sqlite3_copy(mcap_bag, tmp_path / "sq", 9)
    monkeypatch.setattr(anybag, "_rosbags", lambda: None)
    assert isinstance(open_bag(mcap_bag), BagReader)
    with pytest.raises(BagError, match=r"is a sqlite3 rosbag2 bag: reading it needs the "
                                       r"rosbags package \(pip install rosbags==0\.11\.9\)"):
        open_bag(tmp_path / "sq")


def test_a_missing_or_unreadable_bag_is_refused_by_name(tmp_path):
    with pytest.raises(BagError, match=r"bag '.*nowhere' does not exist"):
        open_bag(tmp_path / "nowhere")
    (tmp_path / "x.bag").write_bytes(b"not a bag")
    with pytest.raises(BagError, match=r"rosbags cannot read '.*x\.bag'"):
        open_bag(tmp_path / "x.bag")
