"""
The filter timeline without DDS or a filter: stamps, commands and
measurements in; what the filter is asked to do, in order, out.  A seeded
random run is checked against an oracle that recomputes u(k-1) from the
whole command history.
"""

import numpy as np
import pytest
from microflu_estimator import timeline as tl
from microflu_estimator.timeline import FilterTimeline, Measurement

T = 100_000_000            # ns
U0 = np.array([0.0, 0.0, 0.0])


def _u(k: float) -> np.ndarray:
    return np.array([1000.0 * k, 2.0, 3.0])


def _y(k: float) -> np.ndarray:
    return np.array([1e-9 * k, 2e-9, 3e-9])


def _m(k: float, y=True, reason="bad") -> Measurement:
    """Measurement number ``k`` (stamp k T), tagged k; ``y=None`` unreadable."""
    return Measurement(int(round(k * T)), _y(k) if y is True else y,
                       "" if y is not None else reason, tag=k)


def ops(events):
    """Events as comparable tuples (the filter calls and the estimates)."""
    out = []
    for e in events:
        u = None if e.u is None else e.u.tolist()
        y = None if e.y is None else e.y.tolist()
        if e.kind == tl.PREDICT:
            out.append((e.kind, u))
        elif e.kind == tl.UPDATE:
            out.append((e.kind, y))
        elif e.kind == tl.STEP:
            out.append((e.kind, u, y))
        elif e.kind == tl.ESTIMATE:
            out.append((e.kind, e.tag))
        else:
            out.append((e.kind,))
    return out


def filter_ops(events):
    """Only what the filter does and what is published."""
    return [o for o in ops(events) if o[0] not in (tl.WARN, tl.WAIT, tl.STOP_WAIT)]


def _timeline(wait_s=0.05, u0=U0):
    return FilterTimeline(T, u0, wait_s)


def _answered(t: FilterTimeline, n: int = 3) -> list:
    """
    y(0) .. y(n-1), each answered by u(k) stamped at it, as a lockstep
    controller does: the timeline then expects every answer.
    """
    out = []
    for k in range(n):
        out += t.measurement(_m(k))
        out += t.command(k * T, _u(k))
    return out


# ----------------------------------------------------------------- one step
def test_first_measurement_is_an_update_only_then_steps_use_the_command_before():
    t = _timeline()
    assert filter_ops(t.measurement(_m(0))) == [("update", _y(0).tolist()), ("estimate", 0)]
    t.command(0, _u(0))
    t.command(T, _u(1))                              # stamped at y(1): not applied before it
    assert filter_ops(t.measurement(_m(1))) == [("step", _u(0).tolist(), _y(1).tolist()),
                                                ("estimate", 1)]
    assert filter_ops(t.measurement(_m(2))) == [("step", _u(1).tolist(), _y(2).tolist()),
                                                ("estimate", 2)]
    assert t.measurements == 3 and t.last_stamp_ns == 2 * T


def test_before_any_command_the_initial_command_holds():
    u0 = np.array([5.0, 6.0, 7.0])
    t = _timeline(u0=u0)
    t.measurement(_m(0))
    assert filter_ops(t.measurement(_m(1)))[0] == ("step", u0.tolist(), _y(1).tolist())
    assert t.take_command_ages() == []               # no command yet: no age


def test_an_unreadable_measurement_is_a_predict_only_step_and_counted():
    t = _timeline()
    t.measurement(_m(0))
    t.command(0, _u(0))
    events = t.measurement(_m(1, y=None, reason="'velocity' has non-finite values"))
    assert ops(events) == [("warn",), ("step", _u(0).tolist(), None), ("estimate", 1)]
    assert "skipped (predict only): 'velocity' has non-finite" in events[0].text
    assert t.skipped_measurements == 1 and t.measurements == 2
    assert t.last_skip_reason == "'velocity' has non-finite values"
    # unreadable first measurement: nothing to update, still an estimate (the prior)
    t2 = _timeline()
    assert filter_ops(t2.measurement(_m(0, y=None))) == [("estimate", 0)]


def test_a_duplicate_stamp_is_ignored_and_counted():
    t = _timeline()
    t.measurement(_m(0))
    assert t.measurement(_m(0)) == []
    assert t.duplicate_measurements == 1 and t.measurements == 1


def test_missing_samples_are_bridged_each_with_its_own_command():
    t = _timeline()
    t.measurement(_m(0))
    t.command(0, _u(0))
    t.command(int(1.5 * T), _u(1.5))                 # between the missing y(1) and y(2)
    assert filter_ops(t.measurement(_m(4))) == [
        ("predict", _u(0).tolist()),                 # to y(1): the latest before it
        ("predict", _u(1.5).tolist()),               # to y(2): u(1.5) came in between
        ("predict", _u(1.5).tolist()),               # to y(3)
        ("step", _u(1.5).tolist(), _y(4).tolist()), ("estimate", 4)]
    assert t.missing_samples == 3


def test_a_long_gap_is_bridged_by_at_most_max_bridged_samples():
    t = _timeline()
    t.measurement(_m(0))
    gap = tl.MAX_BRIDGED_SAMPLES + 500
    kinds = [o[0] for o in filter_ops(t.measurement(_m(gap)))]
    assert kinds == ["predict"] * tl.MAX_BRIDGED_SAMPLES + ["step", "estimate"]
    assert t.missing_samples == gap - 1


def test_a_stamp_going_back_resets_and_forgets_the_commands():
    t = _timeline()
    _answered(t, 3)
    t.initial_command = np.array([9.0, 9.0, 9.0])    # a retune: used from the reset on
    events = t.measurement(_m(1.0))
    assert filter_ops(events) == [("reset",), ("update", _y(1.0).tolist()), ("estimate", 1.0)]
    assert "went back from 0.200 s to 0.100 s" in events[0].text and t.resets == 1
    assert filter_ops(t.measurement(_m(2)))[0] == ("step", [9.0, 9.0, 9.0], _y(2).tolist())


def test_command_ages_are_reported_once():
    t = _timeline(wait_s=0.0)
    t.measurement(_m(0))
    t.command(0, _u(0))
    t.measurement(_m(1))
    t.measurement(_m(2))                              # no new command: held, two periods old
    assert t.take_command_ages() == pytest.approx([0.1, 0.2], rel=1e-15)
    assert t.take_command_ages() == []


def test_the_command_history_is_bounded_oldest_first():
    t = _timeline(wait_s=0.0)
    t.measurement(_m(0))
    for k in range(tl.COMMAND_HISTORY + 1):         # all stamped after y(1)
        t.command(5 * T + k, _u(k))
    # the oldest left the history and became the held command
    assert filter_ops(t.measurement(_m(1)))[0] == ("step", _u(0).tolist(), _y(1).tolist())


# ----------------------------------------------------------------- waiting
def test_a_measurement_overtaking_its_command_waits_for_it():
    t = _timeline()
    _answered(t, 3)                                  # y(0..2) answered by u(0..2)
    # u(2) answered y(2), so y(3) has its command: no wait
    assert ops(t.measurement(_m(3))) == [("step", _u(2).tolist(), _y(3).tolist()),
                                         ("estimate", 3)]
    assert t.command_waits == 0 and not t.pending
    # now y(4) comes before u(3)
    assert ops(t.measurement(_m(4))) == [("wait",)]
    assert len(t.pending) == 1 and t.command_waits == 1 and t.measurements == 4
    assert ops(t.command(3 * T, _u(3))) == [("step", _u(3).tolist(), _y(4).tolist()),
                                            ("estimate", 4), ("stop_wait",)]
    assert not t.pending and t.late_commands == 0


def test_several_overtaking_measurements_wait_in_order():
    t = _timeline()
    _answered(t, 3)                                  # last: u(2) for y(2)
    t.measurement(_m(3))                             # processed (u(2) is in)
    assert ops(t.measurement(_m(4))) == [("wait",)]  # u(3) missing
    assert ops(t.measurement(_m(5))) == []           # behind y(4)
    assert ops(t.command(3 * T, _u(3))) == [("step", _u(3).tolist(), _y(4).tolist()),
                                            ("estimate", 4), ("wait",)]
    assert ops(t.command(4 * T, _u(4))) == [("step", _u(4).tolist(), _y(5).tolist()),
                                            ("estimate", 5), ("stop_wait",)]
    assert t.command_waits == 2 and t.late_commands == 0


def test_the_wait_timer_releases_the_oldest_with_the_held_command():
    t = _timeline(wait_s=0.3)
    _answered(t, 3)
    t.measurement(_m(3))
    t.measurement(_m(4))                             # waits for u(3)
    events = t.wait_timeout()
    assert ops(events) == [("stop_wait",), ("warn",), ("step", _u(2).tolist(), _y(4).tolist()),
                           ("estimate", 4), ("stop_wait",)]
    assert "measurement at 0.300 s within 0.3 s: holding the previous one (1 so far)" \
        in events[1].text
    assert t.late_commands == 1
    # the controller went quiet: y(5) does not wait
    assert filter_ops(t.measurement(_m(5))) == [("step", _u(2).tolist(), _y(5).tolist()),
                                                ("estimate", 5)]
    assert t.command_waits == 1
    assert ops(t.wait_timeout()) == [("stop_wait",)]  # a stale timer does nothing


def test_too_many_waiting_measurements_release_the_oldest_late():
    t = _timeline()
    _answered(t, 3)
    t.measurement(_m(3))
    for k in range(4, 4 + tl.PENDING_MAX):
        t.measurement(_m(k))
    assert len(t.pending) == tl.PENDING_MAX and t.late_commands == 0
    events = t.measurement(_m(4 + tl.PENDING_MAX))
    # y(4) goes on late with u(2); the controller is then no longer expected
    # to answer, so the rest follows at once, in order, with the held command
    assert filter_ops(events) == [op for k in range(4, 5 + tl.PENDING_MAX) for op in
                                  (("step", _u(2).tolist(), _y(k).tolist()), ("estimate", k))]
    assert t.late_commands == 1 and not t.pending and t.measurements == 5 + tl.PENDING_MAX


def test_duplicates_and_backward_stamps_do_not_wait():
    t = _timeline()
    _answered(t, 3)
    t.measurement(_m(3))
    assert ops(t.measurement(_m(3))) == []           # duplicate: ignored, not waiting
    assert filter_ops(t.measurement(_m(1)))[0] == ("reset",)
    assert not t.pending and t.command_waits == 0


def test_with_command_wait_zero_nothing_waits():
    t = _timeline(wait_s=0.0)
    _answered(t, 3)
    t.measurement(_m(3))
    assert filter_ops(t.measurement(_m(4))) == [("step", _u(2).tolist(), _y(4).tolist()),
                                                ("estimate", 4)]
    assert t.command_waits == 0


# ----------------------------------------------------------------- oracle
def _oracle_command(history, stamp_ns):
    """
    u(k-1) from the whole history of received commands: the last one
    stamped before ``stamp_ns`` (stamps increase), else the initial one.
    """
    before = [u for s, u in history if s < stamp_ns]
    return before[-1] if before else U0


@pytest.mark.parametrize("seed", range(5))
def test_random_interleaving_matches_the_oracle(seed):
    """
    Increasing command stamps, measurements with gaps, duplicates and
    unreadable samples, in a random order of arrival; no waiting.
    """
    rng = np.random.default_rng(seed)
    t = _timeline(wait_s=0.0)
    history, last, k, c = [], None, 0, 0
    for _ in range(400):
        if rng.random() < 0.5:
            c += int(rng.integers(1, 3)) * T // 2
            u = rng.normal(5e3, 1e3, 3)
            history.append((c, u))
            assert ops(t.command(c, u)) == [("stop_wait",)]
            continue
        k += int(rng.choice([0, 1, 1, 1, 2, 4]))
        y = None if rng.random() < 0.1 else rng.normal(1e-9, 1e-10, 3)
        got = filter_ops(t.measurement(Measurement(k * T, y, "bad" if y is None else "", k)))
        if last is None:
            want = [("update", y.tolist())] if y is not None else []
        elif k == last:
            assert got == []
            continue
        else:
            want = [("predict", _oracle_command(history, (last + j) * T).tolist())
                    for j in range(1, k - last)]
            want.append(("step", _oracle_command(history, k * T).tolist(),
                         None if y is None else y.tolist()))
        assert got == want + [("estimate", k)]
        last = k


# ----------------------------------------------------------------- errors
@pytest.mark.parametrize("period, wait, match", [
    (0, 0.05, r"period_ns must be a positive integer \(ns\), got 0"),
    (0.1, 0.05, r"period_ns must be a positive integer \(ns\), got 0.1"),
    (T, -1.0, r"command_wait_s must be >= 0 \(s\), got -1.0"),
    (T, float("nan"), r"command_wait_s must be >= 0 \(s\), got nan"),
])
def test_bad_construction_names_the_key(period, wait, match):
    with pytest.raises(ValueError, match=match):
        FilterTimeline(period, U0, wait)


# ----------------------------------------------------------------- applied set points
def test_a_measurement_reporting_the_applied_set_points_is_predicted_with_them():
    """A restarted plant (or driver) holds 0 Pa until it matches the commands:
    the filter predicts with what the regulators held, not with the commands."""
    t = _timeline()
    t.measurement(_m(0))
    t.command(0, _u(5))
    held = np.array([0.0, 0.0, 0.0])
    m = Measurement(T, _y(1), tag=1, applied=held)
    assert filter_ops(t.measurement(m)) == [("step", held.tolist(), _y(1).tolist()),
                                            ("estimate", 1)]
    # not reported: the command before it, as before
    t.command(T, _u(6))
    assert filter_ops(t.measurement(_m(2)))[0] == ("step", _u(6).tolist(), _y(2).tolist())


def test_the_applied_set_points_of_a_message_are_read_only_when_complete_and_finite():
    from microflu_common.topics import applied_setpoints
    assert applied_setpoints([1.0, 2.0, 3.0], 3).tolist() == [1.0, 2.0, 3.0]
    assert applied_setpoints([], 3) is None                 # an older bag: not reported
    assert applied_setpoints([1.0, 2.0], 3) is None
    assert applied_setpoints([1.0, float("inf"), 3.0], 3) is None
