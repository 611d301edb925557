"""The condensed QP: scaling, matrix structure and the per-step bounds."""

from pathlib import Path

import numpy as np
import pytest

from microflu_common.units import UL_S_PER_M3_S
from microflu_mpc.mpc_qp import CondensedQP, move_scale
from microflu_mpc.mpc_settings import MPCSettings, resolve_bounds
from microflu_mpc.prediction import Prediction
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"
SM = SimplifiedModel(load_bench(CONFIG / "bench.yaml"))
DM = SM.discretize(0.1)
PRED = Prediction.from_model(DM, 4)


def test_move_scale_is_the_inverse_of_the_largest_dc_gain():
    """Oracle: the continuous model's DC gain (the discretisation keeps it)."""
    dc = np.abs(SM.dc_gain()) * UL_S_PER_M3_S                 # uL/s per Pa
    assert move_scale(PRED) == pytest.approx(1.0 / dc.max(), rel=1e-9)


def test_matrices_are_the_scaled_physical_problem():
    qp = CondensedQP(PRED, alpha=1e-7, soft_penalty_quadratic=100.0)
    nv, ns = qp.n_moves, qp.n_slack
    assert (nv, ns, qp.n_variables) == (12, 12, 36)
    phys = qp.physical({"tracking_error": np.zeros(ns)})
    p = qp.p_mat.toarray()
    np.testing.assert_allclose(p[:nv, :nv], phys["hessian"] * qp.u_scale ** 2, rtol=1e-12)
    np.testing.assert_array_equal(p[nv:, nv:], 200.0 * np.eye(2 * ns))
    np.testing.assert_array_equal(p[:nv, nv:], 0.0)
    # A z = [C2 v; v; Phi_s v + s_lo - s_hi; s_lo; s_hi]
    rng = np.random.default_rng(0)
    v, s_lo, s_hi = rng.normal(size=nv), rng.random(ns), rng.random(ns)
    az = qp.a_mat @ np.concatenate([v, s_lo, s_hi])
    want = np.concatenate([np.cumsum(v.reshape(4, 3), axis=0).ravel(), v,
                           PRED.phi @ (v * qp.u_scale) + s_lo - s_hi, s_lo, s_hi])
    np.testing.assert_allclose(az, want, rtol=1e-12, atol=1e-12)


def test_bounds_widen_the_first_move_to_reach_a_tightened_cap():
    b = resolve_bounds(MPCSettings(u_max=9500.0, du_max=200.0, y_max=3e-9), 3, 3)
    qp = CondensedQP(PRED, alpha=1e-7, soft_penalty_quadratic=100.0)
    free = np.ones(12)
    prob = qp.bounds(free, np.full(12, 2.0), np.array([12000.0, 5000.0, 5000.0]), b)
    np.testing.assert_array_equal(prob["du_lo"][:3], [-2500.0, -200.0, -200.0])
    np.testing.assert_array_equal(prob["du_lo"][3:], -200.0)
    np.testing.assert_array_equal(prob["u_hi"][:3], [-2500.0, 4500.0, 4500.0])
    np.testing.assert_allclose(prob["y_hi"], 3.0 - free, rtol=1e-12)
    np.testing.assert_array_equal(prob["tracking_error"], -1.0)
    q, lo, hi = qp.vectors(prob, soft_penalty=1e3)
    np.testing.assert_array_equal(q[12:], 1e3)
    np.testing.assert_array_equal(lo[-24:], 0.0)
    assert np.all(hi[-24:] == np.inf)
    np.testing.assert_allclose(lo[12:15] * qp.u_scale, [-2500.0, -200.0, -200.0], rtol=1e-12)


def test_split_recovers_moves_in_pa_and_the_larger_slack():
    qp = CondensedQP(PRED, alpha=1e-7, soft_penalty_quadratic=100.0)
    z = np.concatenate([np.ones(12), np.arange(12.0), np.arange(12.0)[::-1]])
    du, slack = qp.split(z)
    np.testing.assert_array_equal(du, qp.u_scale * np.ones(12))
    np.testing.assert_array_equal(slack, np.maximum(np.arange(12.0), np.arange(12.0)[::-1]))
