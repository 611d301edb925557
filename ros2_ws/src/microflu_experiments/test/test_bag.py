"""
The bag writer and reader against independent readers and writers:
rosbags (AnyReader, and its own rosbag2 writer), mcap, mcap-ros2-support.
"""

import io
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
    QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore

from microflu_experiments.bag import (BagError, BagReader, BagWriteError, BagWriter,
                                      Progress, TopicInfo, qos_profile_dict, qos_yaml, safe_yaml,
                                      repair_bag)
from microflu_experiments.msgdefs import full_definition

STORE = get_typestore(Stores.ROS2_JAZZY)
JS = "sensor_msgs/msg/JointState"
LOG = "rcl_interfaces/msg/Log"
BEST_EFFORT = qos_profile_dict(history=3, depth=0, reliability=2, durability=2)
RELIABLE = qos_profile_dict(history=1, depth=10, reliability=1, durability=2)


def joint_bytes(t_ns: int, values) -> bytes:
    T = STORE.types["builtin_interfaces/msg/Time"]
    H = STORE.types["std_msgs/msg/Header"]
    msg = STORE.types[JS](header=H(stamp=T(sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                                   frame_id=""),
                          name=["line_1", "line_2"], position=np.array([]),
                          velocity=np.asarray(values, dtype=float), effort=np.array([]))
    return bytes(STORE.serialize_cdr(msg, JS))


def log_bytes(t_ns: int, text: str) -> bytes:
    T = STORE.types["builtin_interfaces/msg/Time"]
    msg = STORE.types[LOG](stamp=T(sec=t_ns // 10**9, nanosec=t_ns % 10**9), level=20,
                           name="n", msg=text, file="f", function="g", line=1)
    return bytes(STORE.serialize_cdr(msg, LOG))


def topics():
    return [TopicInfo("/flow_rates", JS, full_definition(JS), [BEST_EFFORT],
                      STORE.hash_rihs01(JS)),
            TopicInfo("/rosout", LOG, full_definition(LOG), [RELIABLE, RELIABLE],
                      STORE.hash_rihs01(LOG))]


def write_bag(path, n=300, *, compression="none", chunk_size=4096, **kw):
    """n flow messages at 10 Hz (log = stamp + 1 ms) and a log line every 10."""
    with BagWriter(path, compression=compression, chunk_size_bytes=chunk_size, **kw) as w:
        for info in topics():
            w.add_topic(info)
        for k in range(n):
            t = k * 100_000_000
            w.write("/flow_rates", joint_bytes(t, [k * 1e-9, -k * 1e-9]), t + 1_000_000, t)
            if k % 10 == 0:
                w.write("/rosout", log_bytes(t, f"message {k}"), t + 2_000_000, t)
    return w


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_layout_and_every_reader(tmp_path, compression):
    bag = tmp_path / "run1"
    write_bag(bag, compression=compression)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["run1_0.mcap"] and meta["message_count"] == 330
    flows = next(t for t in meta["topics_with_message_count"]
                 if t["topic_metadata"]["name"] == "/flow_rates")
    assert flows["message_count"] == 300
    assert flows["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert flows["topic_metadata"]["type_description_hash"].startswith("RIHS01_")

    # rosbags: directory (checks the type hashes against the schema text) and lone file
    for path in (bag, bag / "run1_0.mcap"):
        with AnyReader([path]) as r:
            got = [(c.topic, r.deserialize(raw, c.msgtype)) for c, _, raw in r.messages()]
        assert len(got) == 330
        last = [m for t, m in got if t == "/flow_rates"][-1]
        np.testing.assert_array_equal(last.velocity, [299e-9, -299e-9])
    with AnyReader([bag]) as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert qos["/flow_rates"][0].reliability == QosReliability.BEST_EFFORT
    assert len(qos["/rosout"]) == 2

    # mcap-ros2-support decodes every message with the bag's schemas
    with open(bag / "run1_0.mcap", "rb") as f:
        msgs = list(make_reader(f, decoder_factories=[DecoderFactory()])
                    .iter_decoded_messages())
    assert len(msgs) == 330
    flow_msgs = [m for m in msgs if m.channel.topic == "/flow_rates"]
    assert flow_msgs[-1].decoded_message.velocity == [299e-9, -299e-9]
    assert flow_msgs[0].channel.metadata["topic_type_hash"] == STORE.hash_rihs01(JS)
    assert yaml.safe_load(flow_msgs[0].channel.metadata["offered_qos_profiles"]) == \
        [BEST_EFFORT]

    # mcap's summary: profile, schemas, statistics, chunk indexes, rosbag2 record
    with open(bag / "run1_0.mcap", "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        meta_records = list(reader.iter_metadata())
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert summary.statistics.message_count == 330
    assert len(summary.chunk_indexes) > 1
    assert {ci.compression for ci in summary.chunk_indexes} == \
        {"" if compression == "none" else compression}
    rosbag2 = next(m for m in meta_records if m.name == "rosbag2")
    ser = yaml.safe_load(rosbag2.metadata["serialized_metadata"])
    assert ser["version"] == 9 and ser["message_count"] == 330


def test_log_and_publish_times(tmp_path):
    write_bag(tmp_path / "b", n=20)
    with open(tmp_path / "b" / "b_0.mcap", "rb") as f:
        recs = [(ch.topic, m.log_time, m.publish_time, m.sequence)
                for _, ch, m in make_reader(f).iter_messages()]
    flows = [r for r in recs if r[0] == "/flow_rates"]
    assert [r[1] - r[2] for r in flows] == [1_000_000] * 20
    assert [r[3] for r in flows] == list(range(20))


def test_reads_a_bag_written_by_rosbags(tmp_path):
    """An independently written rosbag2 bag (rosbags' writer, mcap storage)."""
    path = tmp_path / "by_rosbags"
    qos = Qos(QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE,
              QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/flow_rates", JS, typestore=STORE, offered_qos_profiles=[qos])
        for k in range(50):
            w.write(conn, 5_000 + k * 100_000_000, joint_bytes(k * 100_000_000, [k, 2 * k]))
    r = BagReader(path)
    assert r.complete and r.topics["/flow_rates"].message_count == 50
    assert r.topics["/flow_rates"].type_description_hash == STORE.hash_rihs01(JS)
    assert r.topics["/flow_rates"].offered_qos_profiles[0]["reliability"] == "best_effort"
    msgs = list(r.messages())
    assert [m.log_time_ns for m in msgs] == [5_000 + k * 100_000_000 for k in range(50)]
    decoded = STORE.deserialize_cdr(msgs[7].data, JS)
    np.testing.assert_array_equal(decoded.velocity, [7.0, 14.0])


def test_messages_come_in_log_time_order_across_overlapping_chunks(tmp_path):
    rng = np.random.default_rng(3)
    times = rng.integers(0, 10**9, size=400)
    with BagWriter(tmp_path / "b", chunk_size_bytes=2000) as w:
        w.add_topic(topics()[0])
        for k, t in enumerate(times):
            w.write("/flow_rates", joint_bytes(int(t), [k, 0]), int(t))
    got = [m.log_time_ns for m in BagReader(tmp_path / "b").messages()]
    assert got == sorted(times.tolist())


def test_filters(tmp_path):
    write_bag(tmp_path / "b", n=100)
    r = BagReader(tmp_path / "b")
    assert {m.topic for m in r.messages(["/rosout"])} == {"/rosout"}
    sel = list(r.messages(start_ns=5_000_000_000, end_ns=6_000_000_000))
    assert all(5e9 <= m.log_time_ns <= 6e9 for m in sel) and len(sel) == 11


def chunk_ends(mcap_file: Path) -> list[tuple[int, int]]:
    """
    (end offset of the chunk and its message indexes, messages up to it),
    from the complete file's summary: the oracle of what a cut file keeps.
    """
    with open(mcap_file, "rb") as f:
        summary = make_reader(f).get_summary()
    out, total = [], 0
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        total += len(_chunk_messages(mcap_file, ci))
        out.append((ci.chunk_start_offset + ci.chunk_length, total))
    return out


def _chunk_messages(mcap_file, ci):
    with open(mcap_file, "rb") as f:
        f.seek(ci.chunk_start_offset + 9)
        chunk = Chunk.read(ReadDataStream(io.BytesIO(f.read(ci.chunk_length - 9))))
    return [r for r in breakup_chunk(chunk) if isinstance(r, Message)]


@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.5, 0.77, 0.999])
def test_cut_file_recovers_every_complete_chunk(tmp_path, fraction):
    write_bag(tmp_path / "full", n=400, compression="zstd")
    src = tmp_path / "full" / "full_0.mcap"
    data = src.read_bytes()
    cut = int(len(data) * fraction)
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    (crashed / "crashed_0.mcap").write_bytes(data[:cut])   # no metadata.yaml: killed
    expected = max([n for end, n in chunk_ends(src) if end <= cut], default=0)
    r = BagReader(crashed)
    assert not r.complete and r.recovery[0].problem
    assert r.message_count == expected == len(list(r.messages()))
    if expected:
        fixed = tmp_path / "fixed"
        repair_bag(crashed, fixed)
        with AnyReader([fixed]) as ar:
            assert sum(1 for _ in ar.messages()) == expected


def test_flush_period_bounds_what_a_crash_loses(tmp_path):
    now = [0.0]
    w = BagWriter(tmp_path / "b", flush_period_s=0.5, chunk_size_bytes=10**9,
                  clock=lambda: now[0])
    w.add_topic(topics()[0])
    f = tmp_path / "b" / "b_0.mcap"
    for k in range(20):                       # 2 s of data at 10 Hz of clock time
        now[0] = k * 0.1
        w.write("/flow_rates", joint_bytes(k * 10**8, [k, k]), k * 10**8)
    # the file (as a killed process leaves it) holds everything up to the last flush
    r = BagReader(f)
    assert not r.complete
    assert 20 - r.message_count <= 5          # at most 0.5 s = 5 samples pending
    assert w.flushes == 3 and w.unflushed == 20 - r.message_count
    w.close()


def test_disk_full_is_a_clear_error_and_the_rest_stays_readable(tmp_path):
    w = BagWriter(tmp_path / "b", flush_period_s=1e9)
    w.add_topic(topics()[0])
    for k in range(10):
        w.write("/flow_rates", joint_bytes(k, [k, k]), k)
    w.flush()
    full = os.open("/dev/full", os.O_WRONLY)
    os.dup2(full, w._file.fileno())           # the disk is now full for this file
    os.close(full)
    w.write("/flow_rates", joint_bytes(11, [1, 1]), 11)
    with pytest.raises(BagWriteError, match=r"No space left on device"):
        w.flush()
    with pytest.raises(BagWriteError, match=r"No space left"):
        w.write("/flow_rates", joint_bytes(12, [1, 1]), 12)
    assert BagReader(tmp_path / "b").message_count == 10


def test_writer_errors(tmp_path):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("x")
    with pytest.raises(BagError, match="already exists and is not an empty directory"):
        BagWriter(tmp_path / "busy")
    (tmp_path / "file").write_text("x")
    with pytest.raises(BagError, match="cannot create the bag at .*: Not a directory"):
        BagWriter(tmp_path / "file" / "bag")
    with pytest.raises(BagError, match="compression must be one of"):
        BagWriter(tmp_path / "c", compression="gzip")
    with BagWriter(tmp_path / "ok") as w:
        with pytest.raises(BagError, match="not registered: call add_topic"):
            w.write("/nope", b"", 0)
        w.add_topic(topics()[0])
        with pytest.raises(BagError, match="already recorded as sensor_msgs/msg/JointState"):
            w.add_topic(TopicInfo("/flow_rates", LOG, full_definition(LOG)))
        with pytest.raises(BagError, match="log time must be >= 0"):
            w.write("/flow_rates", b"", -1)
    assert BagWriter(tmp_path / "empty_dir_is_fine").close()["message_count"] == 0


def test_reader_errors(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "nothing")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(BagError, match="bad magic"):
        BagReader(tmp_path / "junk.mcap")
    (tmp_path / "sq").mkdir()
    (tmp_path / "sq" / "metadata.yaml").write_text(yaml.safe_dump(
        {"rosbag2_bagfile_information": {"storage_identifier": "sqlite3",
                                         "relative_file_paths": ["sq_0.db3"]}}))
    with pytest.raises(BagError, match="uses storage 'sqlite3'"):
        BagReader(tmp_path / "sq")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="neither metadata.yaml nor .mcap"):
        BagReader(tmp_path / "empty")


def test_qos_yaml_round_trip():
    assert yaml.safe_load(qos_yaml([BEST_EFFORT, RELIABLE])) == [BEST_EFFORT, RELIABLE]
    assert BEST_EFFORT["deadline"] == {"sec": 9223372036, "nsec": 854775807}


def test_safe_yaml_is_safe_dump_on_a_bags_metadata(tmp_path):
    # the C dumper must write the very text of yaml.safe_dump (metadata.yaml, QoS)
    with BagWriter(tmp_path / "b", custom_data={"experiment": "a: b # c", "x": "1e-9"}) as w:
        for info in topics():
            w.add_topic(info)
        w.write("/flow_rates", joint_bytes(10, [1.0, 2.0]), 10)
    meta = w.metadata()
    for doc in (meta, {"rosbag2_bagfile_information": meta}, [BEST_EFFORT, RELIABLE]):
        assert safe_yaml(doc) == yaml.safe_dump(doc, default_flow_style=False, sort_keys=False)
    assert (tmp_path / "b" / "metadata.yaml").read_text() == yaml.safe_dump(
        {"rosbag2_bagfile_information": meta}, default_flow_style=False, sort_keys=False)


def test_progress_prints_only_for_long_runs():
    now = [0.0]
    out = io.StringIO()
    p = Progress("x", period_s=2.0, stream=out, clock=lambda: now[0])
    p(0.5)
    assert out.getvalue() == ""
    now[0] = 3.0
    p(0.5)
    assert "50.0 %" in out.getvalue() and "~3.0 s left" in out.getvalue()
