"""
The recorder's core without DDS: configuration from the parameter table,
log and publish times (wall and simulated), holding what comes before the
first /clock, drops and errors, the schedule and the diagnostics.
"""

import os
from datetime import datetime

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from microflu_experiments import recording
from microflu_experiments.bag import BagReader, BagWriteError, TopicInfo
from microflu_experiments.discovery import Discovery
from microflu_experiments.msgdefs import full_definition
from microflu_experiments.recorder_params import TABLE
from microflu_experiments.recording import (ERROR, ERROR_LOG_PERIOD_S, OK, WARN,
                                            RecorderConfig, Recording, Schedule,
                                            parse_custom_data, recorder_status)

STORE = get_typestore(Stores.ROS2_JAZZY)
JS = "sensor_msgs/msg/JointState"
S = 1_000_000_000


def js_bytes(stamp_ns: int) -> bytes:
    T, H = STORE.types["builtin_interfaces/msg/Time"], STORE.types["std_msgs/msg/Header"]
    msg = STORE.types[JS](header=H(stamp=T(sec=stamp_ns // S, nanosec=stamp_ns % S),
                                   frame_id=""), name=[], position=np.array([]),
                          velocity=np.array([]), effort=np.array([]))
    return bytes(STORE.serialize_cdr(msg, JS))


def values(**changes):
    return {**TABLE.defaults(), **changes}


def in_ns(t: str) -> str:
    return t if t.startswith("/") else f"/ns/{t}"


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


# ------------------------------------------------------------------ config
def test_config_resolves_dedupes_and_names_the_bag(tmp_path):
    cfg = RecorderConfig.from_values(
        values(topics=["flow_rates", "/diagnostics", "/ns/flow_rates"],
               wake_topics=["flow_rates", ""], bag_root=str(tmp_path), bag_prefix="run",
               custom_data=["experiment = steps", ""]),
        in_ns, now=lambda: datetime(2026, 1, 2, 3, 4, 5))
    assert cfg.topics == ["/ns/flow_rates", "/diagnostics"]
    assert cfg.wake_topics == {"/ns/flow_rates"}
    assert cfg.bag_path == str(tmp_path / "run_2026_01_02-03_04_05")
    assert cfg.writer_options == {"chunk_size_bytes": 786432, "compression": "none",
                                  "flush_period_s": 0.5, "fsync": False,
                                  "custom_data": {"experiment": "steps"}}
    assert (cfg.qos_depth, cfg.discovery_period_s, cfg.idle_drain_period_s) == (100, 0.5, 0.25)


def test_config_defaults_record_the_contract_and_wake_on_commands():
    cfg = RecorderConfig.from_values(values(bag_path="~/b"))
    assert cfg.topics == ["flow_rates", "pressure_commands", "plant_state", "state_estimate",
                          "flow_estimate", "flow_setpoints", "setpoint_preview", "regulator_model",
                          "/diagnostics", "/rosout", "/parameter_events"]
    assert cfg.wake_topics == {"pressure_commands"}
    assert cfg.bag_path == os.path.expanduser("~/b")


@pytest.mark.parametrize("changes, match", [
    ({"topics": []}, r"parameter 'topics' must list topic names, got \[\]"),
    ({"topics": ["a", ""]}, r"parameter 'topics' must list topic names"),
    ({"topics": ["flow_rates"]}, r"parameter 'wake_topics' must name recorded topics; "
                                 r"\['/ns/pressure_commands'\] is not in 'topics' "
                                 r"\['/ns/flow_rates'\]"),
    ({"custom_data": ["novalue"]}, r"custom_data entries must be 'key=value', got 'novalue'"),
    ({"custom_data": ["=v"]}, r"custom_data entries must be 'key=value', got '=v'"),
])
def test_config_errors_name_the_parameter(changes, match):
    with pytest.raises(ValueError, match=match):
        RecorderConfig.from_values(values(bag_path="/tmp/x", **changes), in_ns)


def test_table_refuses_a_bad_compression_by_name():
    with pytest.raises(ValueError, match=r"'compression' must be a string one of "
                                         r"\['none', 'lz4', 'zstd'\], got 'gzip'"):
        TABLE.check({"compression": "gzip"})


def test_custom_data_keeps_everything_after_the_first_equals():
    assert parse_custom_data(["a=b=c", " k = v "]) == {"a": "b=c", "k": "v"}


# ------------------------------------------------------------------ recording
def make(tmp_path, **kw):
    cfg = RecorderConfig.from_values(values(bag_path=str(tmp_path / "bag")))
    failures = []
    rec = Recording(cfg, now_ns=lambda: 777, on_fail=failures.append, **kw)
    rec.add_topic(TopicInfo("/js", JS, full_definition(JS)), stamped=True)
    rec.add_topic(TopicInfo("/raw", JS, full_definition(JS)), stamped=False)
    return rec, failures


def read(rec):
    rec.close()
    return [(m.topic, m.log_time_ns, m.publish_time_ns)
            for m in BagReader(rec.bag_path).messages()]


def test_wall_time_logs_reception_and_publishes_the_source_timestamp(tmp_path):
    """
    rosbag2's times: log = the reception stamp, publish = the DDS source
    timestamp (not the header stamp, 5 s here); the node clock, and then
    the log time, for what the middleware did not stamp.
    """
    rec, _ = make(tmp_path)
    rec.batch([("/js", js_bytes(5 * S), {"source_timestamp": 6 * S - 40,
                                         "received_timestamp": 6 * S}),
               ("/raw", js_bytes(5 * S), {"received_timestamp": 7 * S}),
               ("/js", js_bytes(8 * S), {})])                   # no stamp: the node clock
    assert rec.batches == 1
    assert read(rec) == [("/js", 777, 777), ("/js", 6 * S, 6 * S - 40),
                         ("/raw", 7 * S, 7 * S)]


def test_sim_time_publish_times_are_simulated_too(tmp_path):
    """
    A /rosout line or a diagnostic sent between /clock 10 s and 10.1 s is
    published at 10 s in the bag (the simulated clock), whatever wall time its
    header or its source timestamp holds.
    """
    rec, _ = make(tmp_path)
    rec.sim_time = True
    rec.clock_received(1000 * S, 10 * S)
    rec.clock_received(1000 * S + S // 10, 10 * S + S // 10)
    wall_header = js_bytes(1_766_000_000 * S)
    rec.batch([("/raw", wall_header, {"source_timestamp": 1000 * S + 5,
                                      "received_timestamp": 1000 * S + S // 10 + 7}),
               ("/js", js_bytes(10 * S), {"source_timestamp": 1000 * S + 9,
                                          "received_timestamp": 1000 * S + 20})])
    assert read(rec) == [("/raw", 10 * S, 10 * S), ("/js", 10 * S, 10 * S)]


def test_sim_time_maps_receptions_through_the_clock_received_before(tmp_path):
    rec, _ = make(tmp_path)
    rec.sim_time = True
    rec.clock_received(1000 * S, 0)
    rec.clock_received(1001 * S, 10 * S)
    rec.batch([("/js", js_bytes(0), {"received_timestamp": 1000 * S + 5}),
               ("/js", js_bytes(10 * S), {"received_timestamp": 1001 * S + 5}),
               ("/js", js_bytes(10 * S), {})])                  # no stamp: the latest
    assert [t for _, t, _ in read(rec)] == [0, 10 * S, 10 * S]


def test_sim_time_follows_the_send_times_not_a_burst_of_receptions(tmp_path):
    """
    A descheduled recorder's middleware stamps its backlog at once: /clock
    t, t+0.1, t+0.2 and the sample of t all 'received' within microseconds.
    The source timestamps keep their order; the log time is the sample's step.
    """
    rec, _ = make(tmp_path)
    rec.sim_time = True
    burst = 2000 * S
    sent = 1000 * S
    rng = np.random.default_rng(7)
    msgs = []
    for k in range(50):                 # clock k, then the sample of k, 6.7 ms a step
        t_send = sent + k * 6_700_000
        rec.clock_received(t_send, k * S // 10)
        msgs.append(("/js", js_bytes(k * S // 10),
                     {"source_timestamp": t_send + 50_000,
                      "received_timestamp": burst + int(rng.integers(0, 30_000))}))
    rec.batch(msgs)
    got = read(rec)
    assert [lt for _, lt, _ in got] == [pt for _, _, pt in got] == [k * S // 10
                                                                    for k in range(50)]


def test_messages_before_the_first_clock_wait_for_it(tmp_path):
    rec, _ = make(tmp_path)
    rec.sim_time = True
    rec.batch([("/js", js_bytes(42 * S), {"received_timestamp": 5 * S})])
    assert len(rec.held) == 1 and rec.writer.message_count == 0
    level, message, vals = recorder_status(rec, Discovery(["/js"]))
    assert (level, message) == (WARN, "use_sim_time: waiting for /clock, 1 messages held")
    assert vals["held_before_clock"] == 1
    rec.clock_received(6 * S, 42 * S)
    rec.batch([("/js", js_bytes(43 * S), {"received_timestamp": 7 * S})])
    assert rec.held == [] and read(rec) == [("/js", 42 * S, 42 * S), ("/js", 42 * S, 42 * S)]


def test_held_messages_are_bounded_and_the_oldest_dropped(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "HELD_BEFORE_CLOCK_MAX", 3)
    rec, _ = make(tmp_path)
    rec.sim_time = True
    rec.batch([("/raw", js_bytes(k * S), {"received_timestamp": k}) for k in range(5)])
    assert rec.dropped == 2 and [i["received_timestamp"] for _, _, i in rec.held] == [2, 3, 4]
    assert len(read(rec)) == 3            # never a /clock: written at close, at t = 0


def test_close_without_write_held_leaves_them_out(tmp_path):
    rec, _ = make(tmp_path)
    rec.sim_time = True
    rec.batch([("/raw", js_bytes(0), {"received_timestamp": 1})])
    meta, line = rec.close(write_held=False)
    assert meta["message_count"] == 0
    assert line == f"wrote 0 messages (2 topics, 0.0 s) to {rec.bag_path}"
    assert rec.close() == (None, "")                            # idempotent


class FailingWriter:
    """Opens, then fails every write as a full disk does."""

    def __init__(self, path, **_):
        self.aborted = 0

    def add_topic(self, info):
        pass

    def write(self, *args):
        raise BagWriteError("writing 'x' failed: [Errno 28] No space left on device")

    def abort(self):
        self.aborted += 1


def test_a_write_error_stops_the_recording_counts_drops_and_is_logged_again(tmp_path):
    clock = FakeClock()
    rec, failures = make(tmp_path, writer=FailingWriter, clock=clock)
    writer = rec.writer
    rec.batch([("/js", js_bytes(0), {"received_timestamp": k + 1}) for k in range(4)])
    assert failures == ["writing 'x' failed: [Errno 28] No space left on device"]   # once
    assert writer.aborted == 1 and rec.writer is None and rec.dropped == 4
    level, message, vals = recorder_status(rec, Discovery(["/js"]))
    assert level == ERROR and message.startswith("not recording: writing 'x' failed")
    assert vals["dropped"] == 4
    assert rec.error_log_due() is None
    clock.t += ERROR_LOG_PERIOD_S
    assert rec.error_log_due() == ("not recording: writing 'x' failed: [Errno 28] No space "
                                   "left on device (4 messages dropped since)")
    assert rec.error_log_due() is None
    assert rec.close() == (None, "")
    assert not rec.add_topic(TopicInfo("/late", JS, full_definition(JS)), stamped=True)


def test_an_unwritable_path_is_the_first_failure(tmp_path):
    (tmp_path / "file").write_text("x")
    cfg = RecorderConfig.from_values(values(bag_path=str(tmp_path / "file" / "bag")))
    failures = []
    rec = Recording(cfg, now_ns=lambda: 0, on_fail=failures.append)
    assert rec.writer is None and "Not a directory" in rec.error and failures == [rec.error]
    rec.batch([("/js", b"", {})])
    assert rec.dropped == 1


def test_status_ok_and_unrecordable(tmp_path):
    rec, _ = make(tmp_path)
    disc = Discovery(["/js", "/raw", "/odd", "/later"], ["/js"])
    for t in ("/js", "/raw"):
        disc.done(t, None)
    rec.batch([("/js", js_bytes(0), {"received_timestamp": 1})])
    level, message, vals = recorder_status(rec, disc)
    assert (level, message) == (OK, f"recording 2 topics to {rec.bag_path}")
    assert vals["subscribed"] == ["/js", "/raw"] and vals["waiting_for_publishers"] == [
        "/odd", "/later"]
    assert (vals["messages"], vals["batches"], vals["count /js"]) == (1, 1, 1)
    assert vals["wake_topics"] == ["/js"]
    disc.unrecordable["/odd"] = "not installed"
    level, message, vals = recorder_status(rec, disc)
    assert (level, message) == (WARN, "recording 2 topics; cannot record ['/odd']")
    assert vals["unrecordable"] == "/odd: not installed"
    rec.close()
    assert recorder_status(rec, disc)[:2] == (OK, "closed")


def test_status_warns_on_any_possible_loss_and_the_bag_keeps_the_counts(tmp_path):
    rec, _ = make(tmp_path)
    disc = Discovery(["/js"])
    disc.done("/js", None)
    steps = [k for k in range(40) if k not in (20, 21, 22)]
    rec.batch([("/js", js_bytes(k * S // 10), {"received_timestamp": k + 1}) for k in steps])
    level, message, vals = recorder_status(rec, disc)
    assert level == WARN and "stamp gaps /js=3" in message
    assert vals["loss_stamp_gaps"] == "/js=3" and vals["loss_periodic_topics"] == "/js"
    rec.loss.taken("/js", rec.loss.qos_depth)
    assert "/js=1" in recorder_status(rec, disc)[2]["loss_queue_overflows"]
    rec.close()
    meta = BagReader(rec.bag_path).custom_data
    assert (meta["loss_stamp_gaps"], meta["loss_queue_overflows"], meta["recorder_dropped"]) == (
        "/js=3", "/js=1", "0")
    assert meta["loss_first_gap_after_s"] == "/js=1.900"


# ------------------------------------------------------------------ schedule
def test_schedule_batches_when_idle_and_housekeeps_when_due_or_overdue():
    clock = FakeClock()
    s = Schedule(idle_drain_period_s=0.25, discovery_period_s=0.5, flush_period_s=0.5,
                 clock=clock)
    assert s.tick_period_s == 0.125                       # min(idle, flush / 4)
    clock.t += 0.2
    assert not s.drain_due()
    clock.t += 0.05
    assert s.drain_due()
    s.batched()
    assert not s.drain_due()
    clock.t += 0.26                                       # 0.51 s since start
    assert s.due(overdue_s=0.125) == (False, False)       # from the timer: not yet
    assert s.due(overdue_s=0.0) == (True, False)          # after a batch: due
    assert s.due(overdue_s=0.0) == (False, False)         # done
    clock.t += 0.5                                        # 1.01 s
    assert s.due(overdue_s=0.0) == (True, True)
