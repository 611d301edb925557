"""
The plant's side of the lockstep protocol, without DDS: answers that arrive
early, late, twice or stale, timeouts, and the start-up gate.
"""

import numpy as np
import pytest
from microflu_common.lockstep import NEVER, PlantLockstep, StartGate
from microflu_common.topics import FLOW_RATES, PLANT_STATE, PRESSURE_COMMANDS, REFERENCE_ACK

T = 100_000_000  # one 10 Hz period in ns


def _lockstep(ack=(REFERENCE_ACK,), timeout_s=2.0, t=0, now=0.0):
    ls = PlantLockstep(list(ack), timeout_s)
    ls.published(t, now)
    return ls


def test_the_sample_is_answered_by_the_command_and_every_ack():
    ls = _lockstep()
    assert not ls.answered()
    assert ls.missing() == [PRESSURE_COMMANDS, REFERENCE_ACK]
    assert not ls.command(0)
    assert ls.missing() == [REFERENCE_ACK]
    assert ls.ack(REFERENCE_ACK, 0)
    assert ls.missing() == []
    ls.published(T, 0.1)
    assert not ls.answered()
    assert ls.ack(REFERENCE_ACK, T) is False and ls.command(T) is True


def test_without_ack_topics_the_command_alone_answers():
    ls = _lockstep(ack=())
    assert ls.command(0)
    assert ls.ack_topics == [] and ls.missing() == []


def test_empty_ack_topic_names_are_ignored():
    assert PlantLockstep(["", REFERENCE_ACK, ""]).ack_topics == [REFERENCE_ACK]
    assert PlantLockstep(None).ack_topics == []


def test_an_early_answer_counts_for_the_sample_it_reaches():
    ls = _lockstep(ack=())
    # a controller that got ahead: its command stamped 2T answers t = T and 2T
    assert ls.command(2 * T)
    ls.published(T, 0.1)
    assert ls.answered()
    ls.published(2 * T, 0.2)
    assert ls.answered()
    ls.published(3 * T, 0.3)
    assert not ls.answered()
    assert ls.counters.stale == 0


def test_an_answer_arriving_before_its_sample_is_published_is_kept():
    ls = _lockstep(ack=())
    ls.command(0)
    ls.command(T)          # overtakes the plant's publish of t = T
    ls.published(T, 0.1)
    assert ls.answered() and ls.counters.stale == 0


def test_stale_stamps_answer_nothing_and_do_not_undo_an_answer():
    ls = _lockstep(t=5 * T)
    assert not ls.command(4 * T)
    assert not ls.ack(REFERENCE_ACK, 3 * T)
    assert ls.counters.stale == 2
    ls.command(5 * T)
    ls.ack(REFERENCE_ACK, 5 * T)
    assert ls.answered()
    # a late duplicate of an older command arriving now changes nothing
    assert ls.command(4 * T) and ls.ack(REFERENCE_ACK, 2 * T)
    assert ls.command_stamp_ns == 5 * T and ls.counters.stale == 4


def test_duplicates_are_counted_and_harmless():
    ls = _lockstep()
    ls.command(0)
    ls.command(0)
    ls.ack(REFERENCE_ACK, 0)
    ls.ack(REFERENCE_ACK, 0)
    assert ls.answered()
    assert ls.counters.duplicates == 2
    assert ls.counters.commands == 2 and ls.counters.acks == 2


def test_a_late_answer_after_the_timeout_does_not_count_twice():
    ls = _lockstep(timeout_s=2.0, now=10.0)
    assert not ls.timed_out(11.9)
    assert not ls.timed_out(12.0)          # strictly longer than the timeout
    assert ls.timed_out(12.01)
    assert ls.counters.timeouts == 1
    # the wait restarts: no second timeout at the next poll
    assert not ls.timed_out(12.02)
    ls.published(T, 12.02)                 # the plant went on with the last command
    ls.command(0)                          # the late answer for t = 0: stale now
    assert not ls.answered() and ls.counters.stale == 1
    assert ls.missing() == [PRESSURE_COMMANDS, REFERENCE_ACK]


def test_an_answered_sample_never_times_out():
    ls = _lockstep(ack=(), now=0.0)
    ls.command(0)
    assert not ls.timed_out(100.0)
    assert ls.counters.timeouts == 0


def test_a_plant_that_cannot_step_counts_one_timeout_per_timeout_period():
    ls = _lockstep(ack=(), timeout_s=1.0, now=0.0)
    polls = np.arange(0.0, 10.0, 0.01)
    assert sum(ls.timed_out(now) for now in polls) == 9
    assert ls.counters.timeouts == 9


def test_nothing_times_out_before_the_first_sample():
    ls = PlantLockstep([], 0.1)
    assert ls.sample_ns == NEVER and not ls.timed_out(1.0e6)


def test_the_timeout_can_change_while_waiting():
    ls = _lockstep(timeout_s=5.0, now=0.0)
    assert not ls.timed_out(1.5)
    ls.set_timeout(1.0)
    assert ls.timed_out(1.5)
    with pytest.raises(ValueError, match=r"'lockstep_timeout_s' must be a finite number .* > 0, "
                                         r"got 0"):
        ls.set_timeout(0)
    assert ls.timeout_s == 1.0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "2"])
def test_bad_timeouts_are_refused(bad):
    with pytest.raises(ValueError, match=r"'lockstep_timeout_s' must be a finite number"):
        PlantLockstep([], bad)


@pytest.mark.parametrize("topics", [[REFERENCE_ACK, REFERENCE_ACK], [PRESSURE_COMMANDS]])
def test_ack_topics_must_be_distinct_and_not_the_command_topic(topics):
    with pytest.raises(ValueError, match=r"'lockstep_ack_topics' must name distinct topics"):
        PlantLockstep(topics)


def test_an_ack_on_an_unknown_topic_is_an_error():
    ls = _lockstep()
    with pytest.raises(KeyError, match=r"'other_ack' is not a lockstep ack topic; expected "
                                       r"one of \['reference_ack'\]"):
        ls.ack("other_ack", 0)


def test_sample_times_must_not_go_back():
    ls = _lockstep(t=2 * T)
    ls.published(2 * T, 1.0)  # the same sample again is allowed (a restart of its wait)
    with pytest.raises(ValueError, match=r"must not go back: published t=100000000 ns after "
                                         r"t=200000000 ns"):
        ls.published(T, 1.0)


def test_random_event_orders_agree_with_an_independent_oracle():
    """
    Seeded random interleavings of publishes, answers (early, late,
    duplicated, stale) on two ack topics; the oracle recomputes "answered"
    from the whole event log.
    """
    rng = np.random.default_rng(11)
    topics = [REFERENCE_ACK, "other_ack"]
    for _ in range(200):
        ls = PlantLockstep(topics, 1.0)
        log: dict[str, list[int]] = {PRESSURE_COMMANDS: []}
        log.update({t: [] for t in topics})
        t = 0
        ls.published(t, 0.0)
        for _ in range(40):
            kind = rng.integers(4)
            if kind == 0:
                t += T * int(rng.integers(0, 2))
                ls.published(t, 0.0)
            else:
                topic = ([PRESSURE_COMMANDS] + topics)[kind - 1]
                stamp = max(0, t + T * int(rng.integers(-2, 3)))
                log[topic].append(stamp)
                if topic == PRESSURE_COMMANDS:
                    ls.command(stamp)
                else:
                    ls.ack(topic, stamp)
            oracle = all(any(s >= t for s in stamps) for stamps in log.values())
            assert ls.answered() == oracle
            assert ls.missing() == [k for k, stamps in log.items()
                                    if not any(s >= t for s in stamps)]


# ------------------------------------------------------------ start-up
def _counts(commanders=1, flow=1, state=0):
    return {PRESSURE_COMMANDS: commanders, FLOW_RATES: flow, PLANT_STATE: state}


def test_time_starts_once_the_loop_listened_for_start_wait_s():
    gate = StartGate(min_listeners=3, min_state_listeners=1, start_wait_s=0.5)
    assert not gate.ready(_counts(flow=2, state=1), 0.0)
    assert not gate.ready(_counts(flow=3, state=1), 1.0)
    assert not gate.ready(_counts(flow=3, state=1), 1.49)
    assert gate.ready(_counts(flow=3, state=1), 1.5)


@pytest.mark.parametrize("counts", [_counts(commanders=0, flow=3, state=1),
                                    _counts(flow=2, state=1), _counts(flow=3, state=0)])
def test_a_listener_lost_while_settling_restarts_the_wait(counts):
    gate = StartGate(min_listeners=3, min_state_listeners=1, start_wait_s=0.5)
    assert not gate.ready(_counts(flow=3, state=1), 0.0)
    assert not gate.ready(counts, 0.3)
    assert not gate.ready(_counts(flow=3, state=1), 0.6)
    assert gate.ready(_counts(flow=3, state=1), 1.1)


def test_no_settling_wait_starts_at_once():
    assert StartGate(1, 0, 0.0).ready(_counts(), 5.0)


@pytest.mark.parametrize("args, match", [
    ((0, 0, 0.5), r"'min_listeners' must be an integer >= 1, got 0"),
    ((1, -1, 0.5), r"'min_state_listeners' must be an integer >= 0, got -1"),
    ((1, 0, -0.1), r"'start_wait_s' must be a number of wall seconds >= 0, got -0.1"),
    ((1, 0, float("nan")), r"'start_wait_s' must be a number of wall seconds >= 0, got nan"),
])
def test_bad_start_gate_settings_are_refused(args, match):
    with pytest.raises(ValueError, match=match):
        StartGate(*args)
