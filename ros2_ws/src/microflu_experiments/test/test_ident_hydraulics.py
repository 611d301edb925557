"""
Joint resistance fit (identification.hydraulics) against the simplified
model's own steady state, noise-free and noisy, and the identifiability of
the inertances / compliance at a sample rate.
"""

from pathlib import Path

import numpy as np
import pytest

from microflu_experiments.identification.hydraulics import (
    dynamics_identifiability, fit_resistances, flows, linear_start)
from microflu_plant.bench import load_bench
from microflu_plant.hydraulics import lumped_elements
from microflu_plant.simplified_model import SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"


@pytest.fixture(scope="module")
def bench():
    return load_bench(CONFIG / "bench.yaml")


def pressures(n, seed, n_lines=3):
    return np.random.default_rng(seed).uniform(0.0, 1.0e5, (n, n_lines))


def test_steady_flows_are_the_simplified_models(bench):
    lb = lumped_elements(bench)
    p = pressures(20, 1)
    model = SimplifiedModel(bench)
    want = np.array([model.h_ctrl @ model.steady_state(row) for row in p])
    np.testing.assert_allclose(flows(lb.r_total, lb.r_out, p), want, rtol=1e-9)


def test_noise_free_exact_recovery(bench):
    lb = lumped_elements(bench)
    truth = np.array(list(lb.r_total) + [lb.r_out]) * np.array([1.2, 0.9, 1.05, 1.1])
    p = pressures(500, 2)
    q = flows(truth[:3], truth[3], p)
    np.testing.assert_allclose(linear_start(p, q), truth, rtol=1e-9)
    fit = fit_resistances(p, q)
    np.testing.assert_allclose(fit.r_line + (fit.r_out,), truth, rtol=1e-10)


def test_noisy_recovery_within_the_stated_standard_errors(bench):
    lb = lumped_elements(bench)
    truth = np.array(list(lb.r_total) + [lb.r_out])
    p = pressures(3000, 3)
    clean = flows(truth[:3], truth[3], p)
    est, ses = [], []
    for seed in range(8):
        rng = np.random.default_rng(200 + seed)
        q = clean + rng.normal(0.0, bench.flowmeter_noise_std_m3_s, clean.shape)
        fit = fit_resistances(p + rng.normal(0.0, 50.0, p.shape), q)
        est.append(fit.r_line + (fit.r_out,))
        ses.append(fit.r_line_se + (fit.r_out_se,))
        assert fit.residual_std_m3_s == pytest.approx(bench.flowmeter_noise_std_m3_s, rel=0.1)
    est, ses = np.array(est), np.array(ses)
    assert np.all(np.abs(est - truth) / ses < 4.0)
    ratio = est.std(axis=0, ddof=1) / ses.mean(axis=0)
    assert np.all((ratio > 0.3) & (ratio < 3.0)), ratio


def test_one_line_at_a_time_cannot_give_the_joint_answer(bench):
    """
    The junction couples the lines: fitting P_i = R Q_i line by line
    (no outlet term) is far off, which is why the fit is joint.
    """
    lb = lumped_elements(bench)
    p = pressures(500, 4)
    q = flows(lb.r_total, lb.r_out, p)
    naive = [np.linalg.lstsq(q[:, [i]], p[:, i], rcond=None)[0][0] for i in range(3)]
    assert np.max(np.abs(np.array(naive) / np.array(lb.r_total) - 1)) > 0.1


def test_inertance_and_compliance_are_not_identifiable_at_10_hz(bench):
    lb = lumped_elements(bench)
    seen, text = dynamics_identifiability(lb, 0.1)
    assert not seen and "previous bench's values are kept" in text
    seen, text = dynamics_identifiability(lb, 1.0e-4)
    assert seen and "keeps the previous values" in text
