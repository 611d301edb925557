"""
The shared plausibility rule and its reasons (that the PI and the Kalman
gate agree on it: microflu_mpc/test/test_pi_plausibility.py).
"""

from __future__ import annotations

import math

import pytest

from microflu_common.plausibility import flow_problem, sample_problem, stamp_problem

RANGE, TOL, STAMP_TOL = 16.7e-9, 2.0e-9, 10**9


@pytest.mark.parametrize("y, reason", [
    ([1e-9, 2e-9, 3e-9], ""),
    ([1e3, 0.0, 0.0], "line 1 reads 1e+12 uL/s, outside the meter's range +-16.7 uL/s"),
    ([0.0, -5e-9, 0.0], "line 2 reads -5 uL/s, below -2 uL/s (flows only go forward)"),
    ([0.0, 0.0, -1.9e-9], ""),
    ([0.0, 0.0, 16.7e-9], ""),
    ([0.0, math.nan, 0.0], "line 2 reads nan uL/s, outside the meter's range +-16.7 uL/s"),
    ([-20e-9, 0.0, 0.0], "line 1 reads -20 uL/s, outside the meter's range +-16.7 uL/s"),
])
def test_flow_bounds_and_their_reasons(y, reason):
    assert flow_problem(y, flow_range_m3_s=RANGE, flow_tolerance_m3_s=TOL) == reason


def test_stamps_ahead_or_behind_beyond_the_tolerance():
    assert stamp_problem(5 * 10**9, 5 * 10**9 + STAMP_TOL, STAMP_TOL) == ""
    assert stamp_problem(3 * 10**9, 5 * 10**9, STAMP_TOL) == (
        "stamp 3.000 s is 2 s behind the clock (5.000 s; tolerance 1 s)")
    assert stamp_problem(3 * 10**9, 5 * 10**9, STAMP_TOL, behind_ok=True) == ""
    assert sample_problem([0.0] * 3, 10**15, 0, flow_range_m3_s=RANGE, flow_tolerance_m3_s=TOL,
                          stamp_tolerance_ns=STAMP_TOL) == ""     # clock at 0: not checked
