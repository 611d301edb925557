"""
The recorder's loss accounting: stamp gaps on periodic topics, full queues,
the middleware's lost-sample totals, and what goes to diagnostics and the bag.
"""

import numpy as np
import pytest

from microflu_experiments.loss import PERIODIC_MIN_SAMPLES, LossCounters, StampGaps

MS = 1_000_000


def fed(stamps) -> StampGaps:
    g = StampGaps()
    for s in stamps:
        g.add(None if s is None else int(s))
    return g


def test_a_complete_grid_loses_nothing():
    g = fed(np.arange(1000) * 100 * MS)
    assert g.periodic and g.period_ns == 100 * MS and g.lost == 0


@pytest.mark.parametrize("missing", [[500], list(range(300, 322)), [10, 11, 700]])
def test_skipped_steps_are_counted_one_by_one(missing):
    stamps = np.delete(np.arange(1000) * 100 * MS, missing)
    g = fed(stamps)
    assert g.lost == len(missing)
    assert g.first_gap_ns == (missing[0] - 1) * 100 * MS


def test_a_random_subset_is_counted_exactly():
    rng = np.random.default_rng(3)
    keep = np.sort(rng.choice(5000, 4900, replace=False))
    g = fed(keep * 50 * MS)
    # the oracle: steps between first and last kept stamp minus the kept ones
    assert g.lost == (keep[-1] - keep[0] + 1) - len(keep)


def test_irregular_topics_are_not_periodic_and_report_no_gaps():
    rng = np.random.default_rng(4)
    g = fed(np.cumsum(rng.uniform(10, 1000, 500) * MS))
    assert not g.periodic and g.lost == 0
    assert not fed(np.arange(PERIODIC_MIN_SAMPLES - 1) * MS).periodic
    assert fed([None] * 50).increments == 0


def test_a_smaller_step_later_resets_the_period():
    stamps = list(np.arange(0, 100) * 200 * MS) + list(19_800 * MS + np.arange(1, 200) * 100 * MS)
    g = fed(stamps)
    assert g.period_ns == 100 * MS
    assert g.lost == 0 and g.periodic


def test_counters_summarise_every_kind_and_flag_loss():
    c = LossCounters(qos_depth=100)
    for t in np.arange(100) * 100 * MS:
        c.stamp("/flow_rates", int(t))
        c.stamp("/clock", int(t))
    assert not c.any and c.line() == ""
    c.taken("/flow_rates", 99)
    assert not c.any
    c.taken("/flow_rates", 100)
    c.sample_lost("/plant_state", 3)
    c.sample_lost("/plant_state", 1)           # a running total never decreases
    s = c.summary()
    assert s["loss_queue_overflows"] == "/flow_rates=1"
    assert s["loss_sample_lost"] == "/plant_state=3"
    assert s["loss_stamp_gaps"] == "none"
    assert s["loss_periodic_topics"] == "/clock, /flow_rates"
    assert c.any and "qos_depth 100" in c.line()


def test_a_clock_gap_is_reported_with_where_it_started():
    c = LossCounters(qos_depth=100)
    for k in [k for k in range(100) if not 40 <= k < 63]:
        c.stamp("/clock", k * 100 * MS)
    s = c.summary()
    assert s["loss_stamp_gaps"] == "/clock=23"
    assert s["loss_first_gap_after_s"] == "/clock=3.900"
