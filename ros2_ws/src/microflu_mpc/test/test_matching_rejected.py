"""
The matcher never hands the offset filter a measurement the Kalman
filter rejected: an estimate marked rejected (``header.frame_id``) goes on at
once, unmatched, whether its measurement came before or after it.
"""

from __future__ import annotations

from types import SimpleNamespace

from microflu_common.topics import REJECTED_FRAME_ID
from microflu_mpc.matching import EstimateMatcher, measurement_rejected


def _estimate(stamp_ns: int, rejected: bool):
    frame = REJECTED_FRAME_ID if rejected else ""
    return SimpleNamespace(header=SimpleNamespace(frame_id=frame), stamp=stamp_ns)


def test_rejected_estimate_forgets_the_measurement_that_came_first():
    m = EstimateMatcher()
    m.on_measurement(100, "y100 (absurd)", 0.0)
    est = _estimate(100, rejected=True)
    assert m.on_estimate(100, est, 0.0, hold=True) == [est]     # no wait
    assert m.measurement(100) is None
    assert m.rejected == 1 and m.unmatched == 0


def test_rejected_estimate_does_not_wait_and_a_late_measurement_is_not_kept():
    m = EstimateMatcher()
    est = _estimate(200, rejected=True)
    assert m.on_estimate(200, est, 0.0, hold=True) == [est] and not m.waiting
    assert m.on_measurement(200, "y200 (absurd)", 0.01) == []
    assert m.measurement(200) is None and m.unmatched == 0


def test_accepted_estimates_still_match_around_a_rejected_one():
    m = EstimateMatcher()
    for k, rejected in enumerate([False, True, False]):
        stamp = 100 * (k + 1)
        m.on_measurement(stamp, f"y{stamp}", 0.0)
        est = _estimate(stamp, rejected)
        assert m.on_estimate(stamp, est, 0.0, hold=True) == [est]
        assert m.measurement(stamp) == (None if rejected else f"y{stamp}")
    assert m.rejected == 1 and m.unmatched == 0


def test_items_without_a_header_are_never_rejected():
    assert not measurement_rejected("x100")
    assert not measurement_rejected(SimpleNamespace(header=SimpleNamespace(frame_id="")))
    assert measurement_rejected(_estimate(1, True))
