"""
The online regulator identification: RLS, the ZOH conversion, the per-line
estimator on known systems (exact without noise, within bounds with noise), the
excitation check, the bounds and rate limit, and the adaptive MPC's rebuild.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import cont2discrete, lfilter

from microflu_common.regulator_model import RegulatorModel, is_stable
from microflu_mpc.adaptation import (AdaptationSettings, LineAdaptation, RegulatorAdaptation,
                                     adapted_model, time_scales, zoh_arx)
from microflu_mpc.adaptive import AdaptiveMPC
from microflu_mpc.mpc import MPCSettings
from microflu_mpc.rls import RecursiveLeastSquares
from microflu_plant.bench import load_bench

CONFIG = Path(__file__).resolve().parents[4] / "config"
DT = 0.1
FILE = (0.35, 0.035, 0.001)
FAST = (0.048, 0.00192, 6.4e-5)


# ------------------------------------------------------------------ RLS
def test_rls_recovers_a_linear_regression_exactly_without_noise():
    rng = np.random.default_rng(0)
    theta = np.array([1.5, -0.7, 0.2])
    rls = RecursiveLeastSquares(np.zeros(3), p0=1e4, forgetting=1.0)
    for _ in range(200):
        phi = rng.normal(size=3)
        rls.update(phi, phi @ theta)
    np.testing.assert_allclose(rls.theta, theta, atol=1e-6)


def test_rls_with_noise_is_within_its_standard_error():
    rng = np.random.default_rng(1)
    theta = np.array([2.0, -1.0])
    rls = RecursiveLeastSquares(np.zeros(2), p0=1e4, forgetting=1.0)
    for _ in range(2000):
        phi = rng.normal(size=2)
        rls.update(phi, phi @ theta + 0.1 * rng.normal())
    assert np.all(np.abs(rls.theta - theta) < 5 * 0.1 / math.sqrt(2000))


def test_rls_covariance_never_exceeds_the_prior_in_an_unexcited_direction():
    rls = RecursiveLeastSquares(np.zeros(2), p0=2.0, forgetting=0.9)
    for _ in range(500):
        rls.update([1.0, 0.0], 1.0)            # only the first direction excited
    assert np.max(np.linalg.eigvalsh(rls.p)) <= 2.0 + 1e-12
    assert rls.theta[1] == pytest.approx(0.0, abs=1e-12)


def test_rls_refuses_bad_input():
    with pytest.raises(ValueError, match="forgetting factor must be in"):
        RecursiveLeastSquares([0.0], forgetting=1.5)
    rls = RecursiveLeastSquares([0.0, 0.0])
    with pytest.raises(ValueError, match="phi"):
        rls.update([1.0], 1.0)
    with pytest.raises(ValueError, match="y must be finite"):
        rls.update([1.0, 0.0], math.nan)


# ------------------------------------------------------------------ conversions
@pytest.mark.parametrize("coefficients", [FILE, (0.25, 0.015), FAST, (0.3,), (0.3, 0.0225)])
def test_zoh_arx_matches_scipy(coefficients):
    a, b = zoh_arx(coefficients, DT, 1.2)
    num, den, _ = cont2discrete(([1.2], np.r_[np.asarray(coefficients)[::-1], 1.0]), DT,
                                method="zoh")
    np.testing.assert_allclose(a, den[1:], atol=1e-6)
    np.testing.assert_allclose(b, np.squeeze(num)[1:], atol=1e-6)


def test_adapted_model_scales_the_input_by_the_gain():
    bench = load_bench(CONFIG / "bench.yaml")
    models = [RegulatorModel(1.0, tuple(c)) for c in bench.regulators]
    models[1] = RegulatorModel(1.1, models[1].coefficients)
    base, scaled = adapted_model(bench, [RegulatorModel(1.0, tuple(c))
                                         for c in bench.regulators]), adapted_model(bench, models)
    np.testing.assert_allclose(scaled.dc_gain()[:, 1], 1.1 * base.dc_gain()[:, 1])


# ------------------------------------------------------------------ one line
def _drive(line: LineAdaptation, true, u: np.ndarray, noise_pa: float = 0.0, seed: int = 0):
    a, b = zoh_arx(true, DT)
    p = lfilter(np.r_[0.0, b], np.r_[1.0, a], u)       # P(k) from u(k-1), ...
    p = p + noise_pa * np.random.default_rng(seed).normal(size=p.size)
    for k in range(1, u.size):
        line.observe(p[k], u[k - 1])
    return line


def _commands(seed: int = 0, n: int = 60, hold: int = 8) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.r_[np.zeros(5), np.repeat(rng.uniform(5e3, 60e3, n), hold)]


def test_known_system_is_found_exactly_without_noise():
    line = _drive(LineAdaptation(FILE, DT, AdaptationSettings()), FAST, _commands(n=120))
    # from a model 7x too slow to the truth within 0.2 % (Gauss-Newton, one step a sample)
    np.testing.assert_allclose(line.candidate().coefficients, FAST, rtol=2e-3)
    np.testing.assert_allclose(line.model.coefficients, FAST, rtol=2e-3)
    assert line.updates > 100 and line.rejected <= 0.01 * line.updates


def test_known_system_with_read_back_noise_is_within_bounds():
    line = _drive(LineAdaptation(FILE, DT, AdaptationSettings()), FAST, _commands(1, 120),
                  noise_pa=50.0, seed=3)
    err = np.abs(np.log(time_scales(line.model.coefficients) / time_scales(FAST)))
    assert err[0] < 0.1                   # the dominant time scale within 10 %
    assert is_stable(line.model.coefficients)


def test_no_excitation_no_update():
    u = np.full(400, 30e3)                # a constant command: only noise in the data
    line = _drive(LineAdaptation(FILE, DT, AdaptationSettings()), FILE, u, noise_pa=50.0)
    assert line.updates == 0
    assert line.model == line.nominal
    assert line.excitation_pa < AdaptationSettings().min_command_variation_pa


def test_bounds_hold_the_time_scales_near_the_file():
    s = AdaptationSettings(max_ratio=2.0)
    line = _drive(LineAdaptation(FILE, DT, s), FAST, _commands())
    ratio = time_scales(line.model.coefficients) / time_scales(FILE)
    assert np.all(ratio >= 0.5 - 1e-9) and np.all(ratio <= 2.0 + 1e-9)
    assert is_stable(line.model.coefficients)


def test_rate_limit_bounds_the_move_per_sample():
    s = AdaptationSettings(max_rate_per_s=0.5)
    line = LineAdaptation(FILE, DT, s)
    a, b = zoh_arx(FAST, DT)
    u = _commands()
    p = lfilter(np.r_[0.0, b], np.r_[1.0, a], u)
    before = np.log(time_scales(line.model.coefficients))
    for k in range(1, u.size):
        line.observe(p[k], u[k - 1])
        now = np.log(time_scales(line.model.coefficients))
        assert np.max(np.abs(now - before)) <= 0.5 * DT + 1e-9
        before = now


def test_non_finite_pressure_restarts_the_predictor_without_an_update():
    line = LineAdaptation(FILE, DT, AdaptationSettings())
    assert line.observe(math.nan, 1e4) is False
    assert line.updates == 0


def test_settings_refuse_bad_values():
    with pytest.raises(ValueError, match="forgetting must be finite and in"):
        AdaptationSettings(forgetting=0.0)
    with pytest.raises(ValueError, match="max_ratio must be finite and >= 1"):
        AdaptationSettings(max_ratio=0.5)


# ------------------------------------------------------------------ all lines, MPC
def test_rebuild_due_only_after_a_move_and_commit_resets_it():
    bench = load_bench(CONFIG / "bench.yaml")
    ad = RegulatorAdaptation(bench, DT, AdaptationSettings())
    assert not ad.rebuild_due()
    true = [FAST, bench.regulators[1], bench.regulators[2]]
    u = _commands()
    arx = [zoh_arx(c, DT) for c in true]
    p = np.array([lfilter(np.r_[0.0, b], np.r_[1.0, a], u) for a, b in arx]).T
    due = False
    for k in range(1, u.size):
        ad.observe(p[k], np.full(3, u[k - 1]))
        due = due or ad.rebuild_due()
        if ad.rebuild_due():
            ad.commit()
    assert due and ad.rebuilds >= 1
    assert not ad.rebuild_due()
    with pytest.raises(ValueError, match="one entry per line"):
        ad.observe([1.0], [1.0])


def test_adaptive_mpc_rebuilds_its_prediction_model_and_publishes():
    bench = load_bench(CONFIG / "bench.yaml")
    ctrl = AdaptiveMPC(bench, DT, MPCSettings(solver="daqp"), AdaptationSettings())
    rebuilds0 = ctrl.controller.rebuilds
    x = np.zeros(ctrl.controller.n_states)
    u = _commands()
    arx = [zoh_arx(c, DT) for c in (FAST, bench.regulators[1], bench.regulators[2])]
    p = np.array([lfilter(np.r_[0.0, b], np.r_[1.0, a], u) for a, b in arx]).T
    published = []
    for k in range(1, 120):
        ctrl.step(x, np.full(3, 1e-9), np.full(3, u[k - 1]), p_meas=p[k])
        if ctrl.published:
            published.append(ctrl.published)
    assert published and ctrl.controller.rebuilds > rebuilds0
    assert all(is_stable(m.coefficients) for models in published for m in models)
    off = AdaptiveMPC(bench, DT, MPCSettings(solver="daqp"), enabled=False)
    for k in range(1, 120):
        off.step(x, np.full(3, 1e-9), np.full(3, u[k - 1]), p_meas=p[k])
    assert off.adaptation.rebuilds == 0 and off.published is None


def test_measure_then_learn_is_observe_and_learn_runs_once_per_sample():
    u = _commands(2, 60)
    a, b = zoh_arx(FAST, DT)
    p = lfilter(np.r_[0.0, b], np.r_[1.0, a], u)
    whole = LineAdaptation(FILE, DT, AdaptationSettings())
    split = LineAdaptation(FILE, DT, AdaptationSettings())
    for k in range(1, u.size):
        whole.observe(p[k], u[k - 1])
        excited = split.measure(p[k], u[k - 1])
        fit_before = split.fit_error_pa          # the caution reads it between the halves
        updated = split.learn()                  # False too when undone as unstable
        assert (updated <= excited) and not split.learn()       # one update per sample
        assert split.fit_error_pa == fit_before
    assert split.updates == whole.updates > 50 and split.rejected == whole.rejected
    assert split.model == whole.model and np.array_equal(split.rls.theta, whole.rls.theta)


def test_adaptive_mpc_commands_come_before_the_identification_of_their_sample():
    """
    ``control`` answers on the model in force; ``adapt`` (after the command)
    updates the estimates and rebuilds: a rebuild reaches the next command,
    never the one of its own sample, and control + adapt is step.
    """
    bench = load_bench(CONFIG / "bench.yaml")
    u = _commands()
    arx = [zoh_arx(c, DT) for c in (FAST, bench.regulators[1], bench.regulators[2])]
    p = np.array([lfilter(np.r_[0.0, b], np.r_[1.0, a], u) for a, b in arx]).T
    x = np.zeros(13)
    stepped = AdaptiveMPC(bench, DT, MPCSettings(solver="daqp"), AdaptationSettings())
    split = AdaptiveMPC(bench, DT, MPCSettings(solver="daqp"), AdaptationSettings())
    rebuilt_at = []
    for k in range(1, 120):
        args = (x, np.full(3, 1e-9), np.full(3, u[k - 1]))
        before = split.controller.rebuilds
        u_split = split.control(*args, p_meas=p[k])
        assert split.controller.rebuilds == before        # no rebuild on the command path
        if split.adapt():
            rebuilt_at.append(k)
        np.testing.assert_array_equal(u_split, stepped.step(*args, p_meas=p[k]))
    assert rebuilt_at and split.adapt() is None          # nothing owed after adapt
