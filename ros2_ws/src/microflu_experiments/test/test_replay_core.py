"""
The replay's core on a fake wall clock, without DDS: QoS from the recorded
offers, opening the bag from the parameters, the start gate, /clock before
each message and at its rate, progress lines, the end.
"""

import math

import pytest

from microflu_experiments.bag import BagReader, BagWriter, TopicInfo
from microflu_experiments.discovery import Request
from microflu_experiments.msgdefs import full_definition
from microflu_experiments.replay_core import (DRAIN_S, MAX_SLEEP_S, WAIT_POLL_S, ReplayLoop,
                                              open_player, publications, qos_for_offers,
                                              recovery_warning)
from microflu_experiments.replay_params import TABLE

LOG = "rcl_interfaces/msg/Log"
T0 = 1_000_000_000_000          # bag start, ns
MS = 1_000_000


@pytest.fixture
def bag(tmp_path):
    """/a at 0, 0.1, 0.2 s and /clock at 0.1 s (bag time)."""
    path = tmp_path / "b"
    with BagWriter(path) as w:
        for topic in ("/a", "/clock"):
            w.add_topic(TopicInfo(topic, LOG, full_definition(LOG)))
        for t_ms in (0, 100, 200):
            w.write("/a", b"\x00\x01\x00\x00a", T0 + t_ms * MS)
        w.write("/clock", b"\x00\x01\x00\x00c", T0 + 100 * MS)
    return path


def values(**changes):
    return {**TABLE.defaults(), **changes}


class Clock:
    def __init__(self, t=50.0):
        self.t = t

    def __call__(self):
        return self.t


@pytest.mark.parametrize("offers, want", [
    ([{"reliability": "best_effort", "durability": "volatile"}] * 2, Request(False, False)),
    ([{"reliability": "reliable", "durability": "transient_local"}], Request(True, True)),
    ([{"reliability": 2, "durability": 1}], Request(False, True)),      # older integer enums
    ([{"reliability": "best_effort", "durability": "volatile"},
      {"reliability": "reliable", "durability": "volatile"}], Request(True, False)),
    ([], Request(True, False)),                                         # nothing recorded
])
def test_qos_follows_the_recorded_offers_when_they_agree(offers, want):
    assert qos_for_offers(offers) == want


def test_open_player_selects_topics_and_leaves_out_a_recorded_clock(bag):
    assert open_player(values(bag_path=str(bag))).topics == ["/a", "/clock"]
    p = open_player(values(bag_path=str(bag), publish_clock=True, rate=2.0, loop=True))
    assert p.topics == ["/a"] and p.rate == 2.0 and p.loop
    assert open_player(values(bag_path=str(bag), topics=["/clock"])).topics == ["/clock"]


@pytest.mark.parametrize("changes, match", [
    ({"bag_path": ""}, r"parameter 'bag_path' is empty: pass -p bag_path:=/path/to/bag"),
    ({"bag_path": "/nonexistent/bag"}, r"bag '/nonexistent/bag' does not exist"),
    ({"topics": ["/nope"]}, r"topics \['/nope'\] are not in the bag"),
    ({"start_offset_s": 5.0}, r"nothing to play"),
])
def test_open_player_errors_say_why(bag, changes, match):
    with pytest.raises(ValueError, match=match):
        open_player(values(**{"bag_path": str(bag), **changes}))


def test_publications_need_installed_types(bag):
    reader = BagReader(bag)
    (topic, cls, request), = publications(reader, ["/a"])
    assert (topic, cls.__name__, request) == ("/a", "Log", Request(True, False))
    reader.topics["/a"].type = "no_pkg/msg/Nope"
    with pytest.raises(ValueError, match=r"cannot replay /a: message type 'no_pkg/msg/Nope' "
                                         r"is not importable"):
        publications(reader, ["/a"])


def test_a_crashed_bag_is_played_with_a_warning(bag, tmp_path):
    assert recovery_warning(BagReader(bag)) is None
    w = BagWriter(tmp_path / "crashed")
    w.add_topic(TopicInfo("/a", LOG, full_definition(LOG)))
    w.write("/a", b"\x00\x01\x00\x00a", T0)
    w.flush()
    w.abort()                                            # no summary, no footer
    assert recovery_warning(BagReader(tmp_path / "crashed")).startswith(
        "bag was not closed cleanly; playing what was recovered: file ends at byte")


def make_loop(bag, clock, subscribers=lambda t: 0, **kw):
    player = open_player(values(bag_path=str(bag), topics=["/a"]), clock=clock)
    out, logs = [], []
    loop = ReplayLoop(player, publish=lambda m: out.append(("msg", clock.t, m.log_time_ns)),
                      publish_clock=lambda ns: out.append(("clock", clock.t, ns)),
                      subscribers=subscribers, log=lambda lv, text: logs.append((lv, text)),
                      clock=clock, **kw)
    return loop, out, logs


def run(loop, clock, until):
    while clock.t < until and not loop.finished:
        wait = loop.tick()
        clock.t += max(min(wait, MAX_SLEEP_S), 1e-4)


def test_start_waits_for_the_delay_and_the_subscribers_then_times_out(bag):
    clock = Clock()
    subs = {"/a": 0}
    loop, out, logs = make_loop(bag, clock, subscribers=subs.get, start_delay_s=0.5,
                                wait_for_topics=["/a"], wait_timeout_s=2.0)
    assert loop.tick() == WAIT_POLL_S and not loop.player.started
    clock.t += 1.0                                       # delay over, nobody listens
    assert loop.tick() == WAIT_POLL_S and not loop.player.started
    subs["/a"] = 1
    loop.tick()
    assert loop.player.started and logs == []
    loop2, _, logs2 = make_loop(bag, Clock(), wait_for_topics=["/b"], start_delay_s=0.0,
                                wait_timeout_s=0.0)
    loop2.tick()
    assert loop2.player.started
    assert logs2 == [("warning", "no subscriber on ['/b'] after 0 s; playing anyway")]


def test_clock_goes_before_each_message_at_its_rate_and_never_twice(bag):
    clock = Clock()
    loop, out, logs = make_loop(bag, clock, start_delay_s=0.0, clock_rate_hz=20.0,
                                progress_period_s=0.1)
    run(loop, clock, 60.0)
    assert loop.finished and loop.tick() == math.inf
    msgs = [(t, ns) for kind, t, ns in out if kind == "msg"]
    assert [ns - T0 for _, ns in msgs] == [0, 100 * MS, 200 * MS]
    for k, (kind, t, ns) in enumerate(out):
        if kind == "msg":                                # /clock hit the message's time
            assert out[k - 1][0] == "clock" and out[k - 1][2] == ns
    clocks = [ns for kind, _, ns in out if kind == "clock"]
    assert clocks == sorted(clocks) and len(set(clocks)) == len(clocks)
    assert clocks[0] == T0 and clocks[-1] == T0 + 200 * MS
    assert len(clocks) >= 4                              # 20 Hz in between (0.2 s)
    done = [t for lv, t in logs if t.startswith("replay done")]
    assert done == ["replay done: 3 messages published"]
    assert any(t.startswith("replay ") and "% (bag t=" in t for lv, t in logs)
    # finished DRAIN_S after the last message (delivery)
    assert clock.t - msgs[-1][0] == pytest.approx(DRAIN_S, abs=2 * MAX_SLEEP_S)


def test_progress_line_names_the_cycle_when_looping(bag):
    clock = Clock()
    player = open_player(values(bag_path=str(bag), topics=["/a"], loop=True), clock=clock)
    loop = ReplayLoop(player, publish=lambda m: None, clock=clock, start_delay_s=0.0)
    loop.tick()
    # the first message went out at once; the next is half-way through the bag
    assert loop.progress(clock.t) == "replay  50.0 % (bag t=0.0/0.2 s, 1 messages, cycle 1)"
