"""
Estimate/measurement matching of mpc_node, without ROS: whatever order
estimates and measurements arrive in, each estimate goes on exactly once, in
stamp order, and finds its measurement whenever that measurement came
before the estimate was released.
"""

from __future__ import annotations

import numpy as np
import pytest

from microflu_mpc.matching import CACHE_SIZE, WAIT_S, EstimateMatcher


def test_estimate_after_its_measurement_goes_on_at_once():
    m = EstimateMatcher()
    assert m.on_measurement(100, "y100", 0.0) == []
    assert m.on_estimate(100, "x100", 0.0, hold=True) == ["x100"]
    assert m.measurement(100) == "y100" and m.unmatched == 0


def test_estimate_before_its_measurement_waits_for_it():
    m = EstimateMatcher()
    assert m.on_estimate(100, "x100", 0.0, hold=True) == []
    assert m.waiting
    assert m.on_measurement(90, "y90", 0.01) == []          # another stamp: still waiting
    assert m.on_measurement(100, "y100", 0.02) == ["x100"]
    assert not m.waiting and m.measurement(100) == "y100"


def test_without_hold_nothing_waits():
    m = EstimateMatcher()
    assert m.on_estimate(100, "x100", 0.0, hold=False) == ["x100"]
    assert m.measurement(100) is None and m.unmatched == 0   # nothing kept: not a miss


def test_a_newer_estimate_releases_the_waiting_one():
    m = EstimateMatcher()
    m.on_measurement(50, "y50", 0.0)
    assert m.on_estimate(100, "x100", 0.0, hold=True) == []
    assert m.on_estimate(200, "x200", 0.05, hold=True) == ["x100"]
    assert m.measurement(100) is None and m.unmatched == 1    # it went on without
    assert m.on_measurement(200, "y200", 0.06) == ["x200"]


def test_a_lost_measurement_does_not_reorder_the_estimates():
    """
    Best-effort flow_rates may lose a sample: the estimate waiting for it
    goes on before the next estimate, even when that one is matched at once.
    """
    m = EstimateMatcher()
    assert m.on_estimate(100, "x100", 0.0, hold=True) == []    # y100 is lost
    assert m.on_measurement(200, "y200", 0.1) == []
    assert m.on_estimate(200, "x200", 0.1, hold=True) == ["x100", "x200"]
    assert m.release_due(10.0) == []


def test_a_waiting_estimate_goes_on_after_the_wait():
    m = EstimateMatcher()
    m.on_estimate(100, "x100", 10.0, hold=True)
    assert m.release_due(10.0 + WAIT_S) == []                # not more than the wait yet
    assert m.release_due(10.0 + WAIT_S + 1e-6) == ["x100"]
    assert m.release_due(20.0) == [] and not m.waiting


def test_the_cache_keeps_the_last_measurements_and_clear_forgets_them():
    m = EstimateMatcher()
    for k in range(CACHE_SIZE + 5):
        m.on_measurement(k, k, 0.0)
    assert m.measurement(4) is None and m.measurement(5) == 5
    m.clear()
    assert m.measurement(CACHE_SIZE + 4) is None
    assert m.unmatched == 1          # the first miss only: after clear() nothing is kept


@pytest.mark.parametrize("seed", range(8))
def test_any_delivery_order_processes_each_estimate_once_and_matched(seed):
    """
    The executor delivers the two streams in a random interleaving (each
    stream in order).  Oracle: every estimate is released once, in stamp
    order, and -- since no estimate waits longer than its measurement takes
    here -- every step finds its own measurement.
    """
    rng = np.random.default_rng(seed)
    stamps = [k * 100 for k in range(60)]
    est = np.maximum.accumulate(np.array(stamps) + rng.uniform(0, 150, len(stamps)))
    meas = np.maximum.accumulate(np.array(stamps) + rng.uniform(0, 150, len(stamps)))
    events = sorted([(w, "est", s) for w, s in zip(est, stamps)]
                    + [(w, "meas", s) for w, s in zip(meas, stamps)])
    m = EstimateMatcher()
    released, matched = [], []
    for wall, kind, stamp in events:
        wall *= 1e-6                                 # well within WAIT_S
        out = (m.on_estimate(stamp, stamp, wall, hold=True) if kind == "est"
               else m.on_measurement(stamp, -stamp, wall))
        for x in out:
            released.append(x)
            matched.append(m.measurement(x) == -x)
    released += m.release_due(1e9)
    assert sorted(released) == released
    # an estimate overtaken by the next estimate before its measurement goes on unmatched
    overtaken = {s for s in stamps if any(
        k == "est" and st > s and w < next(w2 for w2, k2, s2 in events
                                           if k2 == "meas" and s2 == s)
        for w, k, st in events)}
    assert set(released) == set(stamps)
    assert {x for x, ok in zip(released, matched) if not ok} <= overtaken
