"""The command clamp, unit conversions and the topic table."""

import numpy as np
import pytest

from microflu_common import topics, units
from microflu_common.clamp import clamp_command, jumped_bounds


def _reference_clamp(u, last, lo, hi, du):
    """
    Independent oracle: the PI's window formulation (intersection of the
    rate window and the bounds, collapsing onto the nearer bound when empty).
    """
    lower = np.minimum(np.maximum(lo, last - du), hi)
    upper = np.maximum(np.minimum(hi, last + du), lo)
    return np.clip(np.where(np.isfinite(u), u, last), lower, upper)


def test_clamp_matches_the_window_formulation_on_random_cases():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        n = int(rng.integers(1, 5))
        last = rng.uniform(-2e5, 3e5, n)
        u = rng.uniform(-5e5, 5e5, n)
        u[rng.random(n) < 0.1] = np.nan
        lo, hi = np.sort(rng.uniform(-1e5, 2e5, 2))
        du = float(rng.uniform(0, 2e4))
        got = clamp_command(u, last, u_min_pa=lo, u_max_pa=hi, du_max_pa=du)
        np.testing.assert_array_equal(got, _reference_clamp(u, last, lo, hi, du))


def test_bounds_win_over_the_rate_limit():
    out = clamp_command([5.0e4], [1.0e5], u_min_pa=0.0, u_max_pa=6.0e4, du_max_pa=1.0e4)
    assert out.tolist() == [6.0e4]
    assert jumped_bounds(out, [1.0e5], 1.0e4)
    assert not jumped_bounds([9.0e4], [1.0e5], 1.0e4)


def test_units_round_trip():
    assert units.ul_s_to_m3_s(2.0) == 2.0e-9
    assert units.m3_s_to_ul_s(3.0e-9) == pytest.approx(3.0)
    assert units.M3_S_PER_UL_MIN * 60.0 == pytest.approx(units.M3_S_PER_UL_S)
    assert units.s_to_ns(1.5) == 1_500_000_000 and units.ns_to_s(250_000_000) == 0.25


def test_topic_table():
    assert topics.topic("flow_rates").qos == "sensor"
    assert "plant_state" in topics.JOINT_TOPICS and "/diagnostics" not in topics.JOINT_TOPICS
    with pytest.raises(KeyError, match="unknown topic 'flow'"):
        topics.topic("flow")
