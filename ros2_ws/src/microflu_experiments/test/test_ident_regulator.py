"""
Regulator fit (identification.regulator) against known systems: the
plant's own regulator discretisation (microflu_plant.linear) as the oracle,
noise-free exact recovery, noisy recovery within the stated standard errors,
the order choice and the NRMSE fit.
"""

import numpy as np
import pytest

from microflu_experiments.identification.data import Record
from microflu_experiments.identification.regulator import (
    choose_order, discrete_tf, fit_regulator, nrmse_fit, simulate)
from microflu_plant.linear import regulator_block, zoh_discretize

DT = 0.1


def steps(n, seed, hold=(2, 40), top=1.2e5):
    rng = np.random.default_rng(seed)
    u = np.empty(n)
    k = 0
    while k < n:
        h = int(rng.integers(*hold))
        u[k:k + h] = rng.uniform(0.0, top)
        k += h
    return u


def oracle(coeffs, u, dt=DT):
    """The plant's regulator block, ZOH-discretised by microflu_plant.linear."""
    a, b = regulator_block(coeffs)
    f, g = zoh_discretize(a, b, dt)
    x = np.zeros(len(coeffs))
    out = np.empty(len(u))
    for k, uk in enumerate(u):
        out[k] = x[0]
        x = f @ x + g[:, 0] * uk
    return out


def record(u, p):
    n = len(u)
    return Record("test", ["line_1"], np.arange(n) * DT, u[:, None], p[:, None],
                  np.zeros((n, 1)))


@pytest.mark.parametrize("coeffs", [[0.1], [0.25, 0.015], [0.35, 0.035, 0.001],
                                    [0.2428, 0.01367, 0.00102]])
def test_simulation_matches_the_plants_regulator_block(coeffs):
    u = steps(400, 1)
    np.testing.assert_allclose(simulate(coeffs, u, 0.0, DT), oracle(coeffs, u),
                               rtol=0, atol=1e-6 * u.max())


def test_unstable_candidate_simulates_to_infinity_not_garbage():
    b, a = discrete_tf([0.1, 0.001, 1.0], DT)   # c1 c2 < c3: unstable (Routh)
    assert np.any(np.abs(np.roots(a)) >= 1)
    assert np.all(np.isinf(simulate([0.1, 0.001, 1.0], steps(50, 2), 0.0, DT)))


@pytest.mark.parametrize("coeffs", [[0.1], [0.25, 0.015], [0.35, 0.035, 0.001],
                                    [0.08, 0.0016, 3.0e-5]])
def test_noise_free_exact_recovery_and_order(coeffs):
    u = steps(1500, 3)
    fit = fit_regulator([record(u, oracle(coeffs, u))], 0, [1000], DT)
    assert fit.order == len(coeffs)
    np.testing.assert_allclose(fit.coefficients, coeffs, rtol=1e-6)
    assert fit.validation_fit_pct[fit.order] > 99.999


def test_noisy_recovery_within_the_stated_standard_errors():
    truth = np.array([0.35, 0.035, 0.001])
    u = steps(3000, 4)
    clean = oracle(truth, u)
    est, ses = [], []
    for seed in range(6):
        noisy = clean + np.random.default_rng(100 + seed).normal(0.0, 50.0, len(u))
        fit = fit_regulator([record(u, noisy)], 0, [2100], DT)
        assert fit.order == 3
        est.append(fit.coefficients)
        ses.append(fit.std_errors)
    est, ses = np.array(est), np.array(ses)
    z = (est - truth) / ses
    assert np.all(np.abs(z) < 4.0), z
    # the stated error is the spread one sees across noise draws (not 10x off)
    spread = est.std(axis=0, ddof=1)
    assert np.all((spread / ses.mean(axis=0) > 0.3) & (spread / ses.mean(axis=0) < 3.0))


def test_order_choice_is_the_lowest_within_the_margin():
    assert choose_order({1: 10.0, 2: 1.005, 3: 1.0}) == 2
    assert choose_order({1: 10.0, 2: 1.2, 3: 1.0}) == 3
    assert choose_order({1: 1.0, 2: 1.0, 3: 0.999}) == 1


def test_nrmse_fit_is_matlab_compares():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    assert nrmse_fit(y, y) == 100.0
    assert nrmse_fit(y, np.full(4, y.mean())) == pytest.approx(0.0)
    yhat = y + np.array([0.1, -0.1, 0.1, -0.1])
    assert nrmse_fit(y, yhat) == pytest.approx(100 * (1 - 0.2 / np.sqrt(5.0)))
    assert np.isnan(nrmse_fit(np.ones(3), np.ones(3)))
