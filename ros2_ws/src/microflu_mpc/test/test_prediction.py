"""
Prediction matrices against an independent oracle: the discrete model
simulated step by step (not the augmented recurrence the module builds on).
"""

from pathlib import Path

import numpy as np
import pytest

from microflu_common.units import UL_S_PER_M3_S
from microflu_mpc.prediction import Prediction, check_model, same_model
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import DiscreteModel, SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"
SM = SimplifiedModel(load_bench(CONFIG / "bench.yaml"))
DM = SM.discretize(0.1)


def _random_model(rng, n=4, m=2, p=3, dt=0.5) -> DiscreteModel:
    f = rng.normal(0, 0.4, (n, n))
    return DiscreteModel(f=f, g=rng.normal(0, 1, (n, m)), h_ctrl=rng.normal(0, 1, (p, n)) * 1e-9,
                         dt=dt, state_names=tuple(f"x{i}" for i in range(n)))


def _simulate(model, x_prev, x_hat, u_prev, du):
    """Outputs (uL/s) at k+1..k+N with u(k+j) = u(k-1) + du(k) + ... + du(k+j)."""
    x, ys = x_hat.copy(), []
    for u in u_prev + np.cumsum(du, axis=0):
        x = model.f @ x + model.g @ u
        ys.append(model.h_ctrl @ x)
    return np.array(ys).ravel() * UL_S_PER_M3_S


@pytest.mark.parametrize("seed, horizon", [(0, 1), (1, 3), (2, 8)])
def test_psi_phi_predict_the_simulated_outputs(seed, horizon):
    rng = np.random.default_rng(seed)
    model = _random_model(rng)
    pred = Prediction.from_model(model, horizon)
    x_prev, u_prev = rng.normal(0, 1, 4), rng.normal(0, 1, 2)
    x_hat = model.f @ x_prev + model.g @ u_prev           # consistent with u(k-1)
    du = rng.normal(0, 1, (horizon, 2))
    y = _simulate(model, x_prev, x_hat, u_prev, du)
    got = pred.free_response(pred.augmented_state(x_hat, x_prev)) + pred.phi @ du.ravel()
    np.testing.assert_allclose(got, y, rtol=1e-10, atol=1e-10 * np.max(np.abs(y)))
    assert pred.psi.shape == (3 * horizon, 4 + 3) and pred.phi.shape == (3 * horizon, 2 * horizon)


def test_bench_model_prediction_and_markov_blocks():
    rng = np.random.default_rng(5)
    pred = Prediction.from_model(DM, 6)
    x_prev = SM.steady_state(rng.uniform(0, 20000, 3))
    u_prev = rng.uniform(0, 20000, 3)
    x_hat = DM.f @ x_prev + DM.g @ u_prev
    du = rng.normal(0, 2000, (6, 3))
    y = _simulate(DM, x_prev, x_hat, u_prev, du)
    got = pred.psi @ pred.augmented_state(x_hat, x_prev) + pred.phi @ du.ravel()
    np.testing.assert_allclose(got, y, rtol=1e-9, atol=1e-9 * np.max(np.abs(y)))
    # H F^k G of the move form is the model's step response: H_m sum_{i<=k} F_m^i G_m
    step = sum(np.linalg.matrix_power(DM.f, i) @ DM.g for i in range(3))
    np.testing.assert_allclose(pred.markov[2], DM.h_ctrl @ step * UL_S_PER_M3_S,
                               rtol=1e-9, atol=1e-12)
    # Phi is block lower triangular
    assert not np.any(pred.phi[:3, 3:])


def test_prediction_uses_the_controlled_output_not_the_measured_one():
    h_meas = np.vstack([DM.h_ctrl, np.eye(SM.n_states)[-1:]])      # plus a pressure meter
    model = DiscreteModel(f=DM.f, g=DM.g, h_ctrl=DM.h_ctrl, dt=0.1, state_names=DM.state_names,
                          h_meas=h_meas)
    pred = Prediction.from_model(model, 4)
    assert pred.n_outputs == 3
    np.testing.assert_array_equal(pred.phi, Prediction.from_model(DM, 4).phi)


def test_augmented_state_and_reference():
    pred = Prediction.from_model(DM, 4)
    x = SM.steady_state(np.full(3, 5000.0))
    d = np.array([1e-10, -2e-10, 0.0])
    xa = pred.augmented_state(x, None, d)
    np.testing.assert_array_equal(xa[:SM.n_states], 0.0)
    np.testing.assert_allclose(xa[SM.n_states:], (DM.h_ctrl @ x + d) * 1e9, rtol=1e-12)
    r = pred.reference(np.array([1.0, 2.0, 3.0]) * 1e-9)
    np.testing.assert_allclose(r, np.tile([1.0, 2.0, 3.0], 4), rtol=1e-12)
    preview = np.arange(12.0).reshape(4, 3) * 1e-9
    np.testing.assert_allclose(pred.reference(preview), np.arange(12.0), atol=1e-12)


@pytest.mark.parametrize("y_ref, match", [
    (np.zeros(2), r"y_ref must have shape \(3,\) .* or \(4, 3\)"),
    (np.zeros((5, 3)), r"y_ref must have shape"),
    (np.array([0.0, np.nan, 0.0]), "y_ref must be finite"),
])
def test_bad_reference_raises(y_ref, match):
    with pytest.raises(ValueError, match=match):
        Prediction.from_model(DM, 4).reference(y_ref)


@pytest.mark.parametrize("changes, match", [
    ({"f": np.zeros((13, 12))}, r"model F must be square"),
    ({"g": np.zeros((12, 3))}, r"model G must have shape \(13, m\)"),
    ({"h_ctrl": np.zeros((3, 12))}, r"model h_ctrl must have shape \(p, 13\)"),
    ({"g": np.full((13, 3), np.inf)}, "model G has non-finite entries"),
    ({"dt": 0.0}, r"model dt must be > 0 \(s\)"),
])
def test_check_model_names_the_bad_part(changes, match):
    kw = dict(f=DM.f, g=DM.g, h_ctrl=DM.h_ctrl, dt=0.1, state_names=DM.state_names)
    kw.update(changes)
    with pytest.raises(ValueError, match=match):
        check_model(DiscreteModel(**kw))


def test_check_model_and_same_model():
    assert check_model(DM) == (13, 3, 3)
    assert same_model(DM, SM.discretize(0.1))
    assert not same_model(DM, SM.discretize(0.2))
    other = DiscreteModel(f=DM.f, g=DM.g, h_ctrl=DM.h_ctrl, dt=0.1, state_names=DM.state_names,
                          h_meas=DM.h_ctrl * 2)
    assert not same_model(DM, other)
