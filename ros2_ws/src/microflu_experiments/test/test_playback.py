"""
Playback schedule on a fake wall clock: original spacing / rate, start
offset, topic filter, loop, the bag time for /clock.
"""

import math

import pytest

from microflu_experiments.bag import BagError, BagReader, BagWriter, TopicInfo
from microflu_experiments.msgdefs import full_definition
from microflu_experiments.playback import Player

LOG = "rcl_interfaces/msg/Log"
T0 = 1_000_000_000_000          # bag start, ns


@pytest.fixture
def bag(tmp_path):
    """Irregularly spaced messages on two topics."""
    times = {"/a": [0.0, 0.1, 0.25, 0.3, 1.0, 2.0], "/b": [0.05, 0.3, 1.5]}
    with BagWriter(tmp_path / "b") as w:
        for topic in times:
            w.add_topic(TopicInfo(topic, LOG, full_definition(LOG)))
        for topic, ts in times.items():
            for t in ts:
                w.write(topic, b"\x00\x01\x00\x00" + topic.encode(), T0 + int(t * 1e9))
    return BagReader(tmp_path / "b"), times


def play(player, clock, until, step=0.001):
    """Advance the fake clock, collecting (wall, bag_s, topic)."""
    out = []
    while clock[0] < until and not player.done:
        for m in player.due():
            out.append((clock[0], (m.log_time_ns - T0) * 1e-9, m.topic))
        clock[0] += step
    return out


@pytest.mark.parametrize("rate", [1.0, 10.0, 0.5])
def test_spacing_scaled_by_rate(bag, rate):
    reader, times = bag
    clock = [100.0]
    p = Player(reader, rate=rate, clock=lambda: clock[0])
    p.start()
    got = play(p, clock, 100 + 3.0 / rate + 1)
    expected = sorted((t, topic) for topic, ts in times.items() for t in ts)
    assert [(round(b, 9), tp) for _, b, tp in got] == expected    # log-time order
    for wall, bag_s, _ in got:                  # due within one fake tick
        assert wall - 100.0 == pytest.approx(bag_s / rate, abs=1.5e-3)
    assert p.done and p.sent == 9


def test_offset_and_topic_filter(bag):
    reader, _ = bag
    clock = [0.0]
    p = Player(reader, ["/a"], start_offset_s=0.28, clock=lambda: clock[0])
    p.start()
    got = play(p, clock, 5)
    assert [b for _, b, _ in got] == pytest.approx([0.3, 1.0, 2.0])
    assert {tp for _, _, tp in got} == {"/a"}
    assert got[0][0] == pytest.approx(0.02, abs=1.5e-3)    # 0.3 s - 0.28 s offset


def test_loop_restarts_after_the_last_message(bag):
    reader, _ = bag
    clock = [0.0]
    p = Player(reader, ["/b"], loop=True, clock=lambda: clock[0])
    p.start()
    got = play(p, clock, 4.6)
    assert [b for _, b, _ in got] == pytest.approx([0.05, 0.3, 1.5] * 3 + [0.05], abs=1e-9)
    # the next cycle starts (bag time = bag start) when the last message went out
    assert got[3][0] == pytest.approx(1.5 + 0.05, abs=2e-3)
    assert p.cycle == 3 and not p.done


def test_bag_time_advances_and_stops_at_the_next_message(bag):
    reader, _ = bag
    clock = [0.0]
    p = Player(reader, ["/a"], rate=2.0, clock=lambda: clock[0])
    assert p.bag_time_ns() == T0
    p.start()
    clock[0] = 0.05
    assert p.bag_time_ns() == T0               # held at the next message (t=0)
    p.due()
    assert p.bag_time_ns() == T0 + 100_000_000     # now held at 0.1 s
    clock[0] = 0.06
    p.due()
    assert p.bag_time_ns() == pytest.approx(T0 + 120_000_000, abs=2)
    assert p.seconds_to_next() == pytest.approx((0.25 - 0.12) / 2)
    clock[0] = 10
    p.due()
    assert p.done and p.seconds_to_next() == math.inf


def test_errors(bag):
    reader, _ = bag
    with pytest.raises(ValueError, match="rate must be"):
        Player(reader, rate=0.0)
    with pytest.raises(ValueError, match="start_offset_s must be >= 0"):
        Player(reader, start_offset_s=-1)
    with pytest.raises(BagError, match=r"topics \['/c'\] are not in the bag"):
        Player(reader, ["/c"])
    with pytest.raises(BagError, match="nothing to play"):
        Player(reader, start_offset_s=10.0)
