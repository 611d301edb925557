"""
reference_node's decisions without ROS: profile time 0, which update is
due (against an oracle that scans the schedule), the lockstep preview,
requests in flight with their time-outs and held acknowledgements, and the
diagnostics.
"""

from __future__ import annotations

import numpy as np
import pytest

from microflu_mpc.profiles import profile_from_dict
from microflu_mpc.reference_player import (FINISHED, PLAYING, WAITING, ReferencePlayer,
                                           RequestBook, reference_status)
from microflu_mpc.supervisor import ERROR, OK, WARN

STEPS = profile_from_dict("steps", {
    "kind": "steps", "duration": 2.0, "pressure_max": 9500.0,
    "lines": [[[0.0, 1.0], [0.5, 3.0], [1.2, 2.0]], [[0.0, 2.0], [1.2, 1.0]],
              [[0.0, 3.0], [0.5, 2.0]]]})
RAMP = profile_from_dict("ramp", {
    "kind": "ramp", "duration": 1.0,
    "lines": [[[0.0, 0.0], [1.0, 2.0]], [[0.0, 1.0], [1.0, 1.0]],
              [[0.0, 2.0], [0.5, 0.0], [1.0, 0.0]]]})


def player(profile=STEPS, period=0.1, start=0.0) -> ReferencePlayer:
    return ReferencePlayer(profile, ramp_period_s=period, start_time_s=start,
                           sample_time_s=0.1)


@pytest.mark.parametrize("start, found, t0, late", [
    (0.0, 0.3, 0.3, 0.0),          # no start time: when the service appears
    (0.4, 0.1, 0.4, 0.0),          # the service was early: at the start time
    (0.4, 0.7, 0.7, 0.3),          # late: reported
])
def test_profile_time_zero(start, found, t0, late):
    p = player(start=start)
    assert p.state == WAITING and p.profile_time_s(1.0) is None
    assert p.start(found) == pytest.approx(late)
    assert p.state == PLAYING and p.t0_s == pytest.approx(t0)
    assert p.profile_time_s(t0 + 0.25) == pytest.approx(0.25)


@pytest.mark.parametrize("profile, period", [(STEPS, 0.1), (RAMP, 0.1), (RAMP, 0.2)])
@pytest.mark.parametrize("seed", range(3))
def test_due_updates_follow_the_schedule_oracle(profile, period, seed):
    """
    Checks at random profile times: an update is sent iff a scheduled time
    passed since the last one; it is the latest passed, valued there.
    """
    rng = np.random.default_rng(seed)
    p = player(profile, period)
    p.start(0.0)
    times = np.sort(rng.uniform(-0.05, profile.duration_s + 0.2, 40))
    sent_up_to = -1
    for t in times:
        passed = [k for k, s in enumerate(p.schedule) if s <= t + 1e-9]
        update = p.due(t)
        if passed and passed[-1] > sent_up_to:
            k = passed[-1]
            assert update == (float(p.schedule[k]),
                              [float(v) for v in profile.setpoints_ul_s(p.schedule[k])])
            sent_up_to = k
        else:
            assert update is None
        done = sent_up_to == len(p.schedule) - 1 and t >= profile.duration_s - 1e-9
        assert p.state == (FINISHED if done else PLAYING)
    assert p.state == FINISHED


def test_ramp_schedule_has_every_period_and_the_corners():
    np.testing.assert_allclose(player(RAMP, 0.2).schedule, [0.0, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0])
    assert len(player(RAMP, 0.1).schedule) == 11


def test_lockstep_preview_is_the_next_step():
    p = player(start=0.0)
    p.start(0.3)
    assert p.step_time_s(500_000_000) == pytest.approx(0.5 + 0.1 - 0.3)
    assert p.due(p.step_time_s(0)) is None              # before profile time 0: nothing due
    p2 = player()
    p2.start(0.0)
    assert p2.due(p2.step_time_s(300_000_000)) == (0.0, [1.0, 2.0, 3.0])
    assert p2.due(p2.step_time_s(400_000_000)) == (0.5, [3.0, 2.0, 2.0])   # due at 0.5


def test_requests_answers_timeouts_and_held_acks():
    book = RequestBook()
    book.count()
    r1 = book.add("f1", 10.0, "setpoints A")
    book.count()
    r2 = book.add("f2", 12.0, "setpoints B")
    assert (book.sent, len(book)) == (2, 2) and r1 != r2
    book.hold_ack(r1, "stamp1")
    assert book.expired(14.9, 5.0) == []
    assert book.expired(15.5, 5.0) == [(r1, "f1", "setpoints A")]
    assert book.answered(r1) is None                   # timed out: not counted twice
    assert book.pop_ack(r1) == "stamp1" and book.pop_ack(r1) is None
    assert book.answered(r2) == "setpoints B" and len(book) == 0
    book.fail("setpoints A", "no answer within 5 s")
    assert book.failures == 1 and book.last_failure == "setpoints A: no answer within 5 s"


def test_status_levels():
    p, book = player(), RequestBook()
    kw = dict(profile_name="steps", service_name="/pi/set_parameters", now_s=1.0)
    level, message, values = reference_status(p, book, **kw)
    assert (level, message) == (WARN, "waiting for /pi/set_parameters")
    assert values["profile_time_s"] == "" and values["requests_pending"] == 0
    p.start(0.25)
    level, message, values = reference_status(p, book, **kw)
    assert (level, message, values["profile_time_s"]) == (OK, "playing", 0.75)
    book.fail("x", "refused")
    level, message, values = reference_status(p, book, **kw)
    assert level == ERROR and message == "1 requests failed; last: x: refused"
    assert list(values) == ["state", "profile", "kind", "controller_service",
                            "profile_time_s", "duration_s", "requests_sent",
                            "requests_pending", "failures", "last_failure",
                            "last_setpoints_ul_s"]
