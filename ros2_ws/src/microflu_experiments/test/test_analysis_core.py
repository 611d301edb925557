"""
The analysis metrics on arrays, against independent oracles (scipy's
previous-value interpolation, python-control's step_info, direct formulas).
"""

import math

import control
import numpy as np
import pytest
from scipy.interpolate import interp1d

from microflu_experiments.analysis import (Limits, pressure_violations, rmse,
                                           setpoint_changes, solve_time_stats,
                                           step_response, zero_order_hold)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_zero_order_hold_matches_scipy_previous(seed):
    rng = np.random.default_rng(seed)
    t_src = np.sort(rng.uniform(0, 10, 30))
    v = rng.normal(size=(30, 3))
    tq = rng.uniform(t_src[0], 12, 200)
    oracle = interp1d(t_src, v, kind="previous", axis=0, bounds_error=False,
                      fill_value=(np.nan, v[-1]))(tq)
    np.testing.assert_array_equal(zero_order_hold(tq, t_src, v), oracle)
    assert np.isnan(zero_order_hold(np.array([t_src[0] - 1]), t_src, v)).all()
    # a query exactly at a source time takes that sample
    np.testing.assert_array_equal(zero_order_hold(t_src[5:6], t_src, v), v[5:6])


def test_zero_order_hold_rejects_bad_input():
    with pytest.raises(ValueError, match="must be sorted"):
        zero_order_hold(np.zeros(2), np.array([1.0, 0.0]), np.zeros(2))
    with pytest.raises(ValueError, match="one time per value row"):
        zero_order_hold(np.zeros(2), np.zeros(3), np.zeros(2))


def test_rmse_ignores_missing_samples():
    assert rmse(np.array([3.0, -4.0, np.nan])) == pytest.approx(math.sqrt(12.5))
    assert math.isnan(rmse(np.array([np.nan])))


@pytest.mark.parametrize("zeta,wn", [(0.3, 2.0), (0.6, 3.0), (1.0, 2.0), (2.0, 4.0)])
def test_step_metrics_match_python_control(zeta, wn):
    """Settling time (2 %) and overshoot of a second-order step response."""
    sys = control.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    dt = 1e-3
    t = np.arange(0, 20, dt)
    _, y = control.step_response(sys, t)
    r_from, r_to = 1.0e-9, 3.0e-9             # a 2 uL/s step from 1 uL/s at t0 = 5 s
    t0 = 5.0
    y_step = r_from + (r_to - r_from) * y
    settle, over, band = step_response(t + t0, y_step, t0, t0 + 20, r_from, r_to)
    info = control.step_info(sys, T=t, SettlingTimeThreshold=0.02)
    assert settle == pytest.approx(info["SettlingTime"], abs=2 * dt)
    assert over == pytest.approx(info["Overshoot"], abs=1e-3)
    assert band == pytest.approx(0.02 * 2e-9)


def test_step_down_overshoot_and_not_settled():
    t = np.arange(0, 5, 0.1)
    y = 2.0 - 1.5 * (1 - np.exp(-t / 0.3)) * (1 + 0.2 * np.exp(-t) * np.sin(5 * t))
    settle, over, _ = step_response(t, y, 0.0, 5.0, 2.0, 0.5)
    excess = np.max(0.5 - y)
    assert over == pytest.approx(excess / 1.5 * 100)
    settle, _, _ = step_response(t, y + 0.1 * (t > 4.5), 0.0, 5.0, 2.0, 0.5)
    assert math.isnan(settle)                 # leaves the band at the end
    # a band floor wider than the disturbance makes it settle
    settle, _, band = step_response(t, y + 0.1 * (t > 4.5), 0.0, 5.0, 2.0, 0.5,
                                    abs_tol=0.2)
    assert band == 0.2 and math.isfinite(settle)


def test_first_order_settling_is_tau_ln50_on_the_sample_grid():
    tau, dt = 0.4, 0.1
    t = np.arange(0, 10, dt)
    y = 1.0 - np.exp(-t / tau)
    settle, over, _ = step_response(t, y, 0.0, 10.0, 0.0, 1.0)
    assert settle == pytest.approx(math.ceil(tau * math.log(50) / dt - 1e-9) * dt)
    assert over == 0.0


def test_setpoint_changes_keep_steps_and_skip_ramps():
    t = np.round(np.arange(0, 40, 0.1), 10)
    r = np.where(t < 10, 1.0, np.where(t < 20, 3.0, 2.0))
    r[t >= 30] = 2.0 + (t[t >= 30] - 30) * 0.1     # a ramp after 30 s
    changes = setpoint_changes(t, r, 40.0, min_hold_s=1.0)
    assert [(c[0], c[2], c[3]) for c in changes] == [(0.0, None, 1.0), (10.0, 1.0, 3.0),
                                                     (20.0, 3.0, 2.0)]
    assert changes[2][1] == pytest.approx(30.1)    # the run ends where the ramp moves
    with pytest.raises(ValueError, match="1-D of equal length"):
        setpoint_changes(t, r[:-1], 40.0)


def test_violations_counts_and_time_varying_limits():
    t = np.arange(0, 3.0001, 0.1)
    u = np.zeros((len(t), 3))
    u[:, 0] = np.minimum(t * 1e5, 2e5)              # 100 kPa/s ramp: at the limit, allowed
    u[:, 1] = np.where(t < 1.0, 1e4, 5e4)           # one 400 kPa/s jump
    u[:, 2] = np.where(t < 2.0, -100.0, 0.0)        # below the minimum until 2 s
    lim = Limits((np.array([-np.inf]), np.array([0.0])),
                 (np.array([-np.inf, 1.5]), np.array([1.5e5, 1.0e5])),   # max drops at 1.5 s
                 (np.array([-np.inf]), np.array([1e5])), "test")
    v = pressure_violations(t, u, lim, t_ref=0.0)
    expected_above = int(np.sum(u[:, 0] > np.where(t >= 1.5, 1e5, 1.5e5)))
    assert (v[0].below_min, v[0].above_max, v[0].too_fast) == (0, expected_above, 0)
    assert v[0].first_t_s == pytest.approx(1.5)
    assert (v[1].below_min, v[1].above_max, v[1].too_fast) == (0, 0, 1)
    assert v[1].worst_rate_pa_s == pytest.approx(4e5)
    assert (v[2].below_min, v[2].too_fast) == (20, 0)      # the 100 Pa step back is slow
    assert v[2].worst_below_pa == pytest.approx(100.0)


def test_constant_limits_validate():
    with pytest.raises(ValueError, match="pressure_min_pa < pressure_max_pa"):
        Limits.constant(1.0, 0.0, 1.0, "x")
    with pytest.raises(ValueError, match="pressure_rate_max_pa_s"):
        Limits.constant(0.0, 1.0, 0.0, "x")


def test_solve_time_stats_against_numpy():
    rng = np.random.default_rng(5)
    vals = rng.gamma(2.0, 1.5, 200)
    s = solve_time_stats([("/mpc", v) for v in vals] + [("/mpc", math.nan)])
    assert len(s) == 1 and s[0].n == 200
    assert s[0].mean_ms == pytest.approx(vals.mean())
    assert s[0].p99_ms == pytest.approx(np.percentile(vals, 99))
    assert s[0].max_ms == vals.max()
