"""
The DAQP back-end on its own: random dense QPs against CVXPY/Clarabel,
plain-bound rows as simple bounds, updates, statuses, bad matrices.
"""

import cvxpy as cp
import numpy as np
import pytest
from scipy import sparse

from microflu_mpc.qp import QPSettings, QPStatus, make_backend
from microflu_mpc.qp_daqp import DAQPBackend, simple_bound_rows

SETTINGS = QPSettings(1e-6, 1e-6, 1e-9, max_iter=4000, polish=True, time_limit_s=0.0)


def _random_qp(rng, n=8, k=6):
    m = rng.normal(size=(n, n))
    p = m @ m.T + 0.5 * np.eye(n)
    a = np.vstack([rng.normal(size=(k, n)), np.eye(n)[: n // 2]])     # general + bounds
    lo = np.concatenate([rng.uniform(-2, -0.5, k), np.full(n // 2, -0.3)])
    hi = np.concatenate([rng.uniform(0.5, 2, k), np.full(n // 2, np.inf)])
    return p, rng.normal(size=n) * 3, a, lo, hi


def _oracle(p, q, a, lo, hi):
    z = cp.Variable(len(q))
    fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
    cons = [a[fin_hi] @ z <= hi[fin_hi], a[fin_lo] @ z >= lo[fin_lo]]
    cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(p)) + q @ z), cons).solve(
        solver=cp.CLARABEL, tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    return z.value


@pytest.mark.parametrize("seed", range(6))
def test_random_qps_match_the_interior_point_oracle_after_updates(seed):
    rng = np.random.default_rng(seed)
    p, q, a, lo, hi = _random_qp(rng)
    qp = make_backend("daqp")
    qp.setup(sparse.csc_matrix(p), q, sparse.csc_matrix(a), lo, hi, SETTINGS)
    for _ in range(3):                          # hot-started from the last working set
        res = qp.solve()
        assert res.status is QPStatus.SOLVED and res.polished and not res.refined
        np.testing.assert_allclose(res.x, _oracle(p, q, a, lo, hi), atol=1e-6)
        assert res.objective == pytest.approx(0.5 * res.x @ p @ res.x + q @ res.x, rel=1e-9)
        q, lo = rng.normal(size=len(q)) * 3, lo * rng.uniform(0.5, 1.5, len(lo))
        qp.update(q=q, l=lo)
    p2 = p + np.eye(len(q))
    qp.update_matrices(p=sparse.csc_matrix(p2))
    np.testing.assert_allclose(qp.solve().x, _oracle(p2, q, a, lo, hi), atol=1e-6)


def test_plain_bound_rows_become_simple_bounds():
    a = sparse.csc_matrix(np.array([[1.0, 2.0], [0.0, 1.0], [2.0, 0.0], [0.0, 1.0]]))
    assert simple_bound_rows(a).tolist() == [-1, 1]     # 2 x0 is not a plain bound; first row
    qp = DAQPBackend()
    qp.setup(sparse.eye(2, format="csc"), np.array([-5.0, -5.0]), a,
             np.full(4, -np.inf), np.array([2.0, 0.5, 1.0, 0.25]), SETTINGS)
    res = qp.solve()
    np.testing.assert_allclose(res.x, [0.5, 0.25], atol=1e-9)     # both rows on x1 hold


def test_infeasible_problem_reports_it_and_gives_no_solution():
    qp = make_backend("daqp")
    qp.setup(sparse.eye(1, format="csc"), np.zeros(1), sparse.csc_matrix([[1.0], [1.0]]),
             np.array([2.0, -3.0]), np.array([5.0, -1.0]), SETTINGS)
    res = qp.solve()
    assert res.status is QPStatus.PRIMAL_INFEASIBLE and res.x is None
    assert not res.status.usable and res.status_val == -1


def test_changed_shapes_or_bound_rows_are_refused():
    qp = make_backend("daqp")
    qp.setup(sparse.eye(2, format="csc"), np.zeros(2), sparse.eye(2, format="csc"),
             np.full(2, -1.0), np.full(2, 1.0), SETTINGS)
    with pytest.raises(ValueError, match=r"P must keep its shape \(2, 2\), got \(3, 3\)"):
        qp.update_matrices(p=sparse.eye(3, format="csc"))
    with pytest.raises(ValueError, match=r"A must keep its shape \(2, 2\) and its plain bound"):
        qp.update_matrices(a=sparse.csc_matrix([[1.0, 1.0], [0.0, 1.0]]))


def test_warm_start_from_a_point_gives_the_same_solution():
    rng = np.random.default_rng(9)
    p, q, a, lo, hi = _random_qp(rng)
    qp = make_backend("daqp")
    qp.setup(sparse.csc_matrix(p), q, sparse.csc_matrix(a), lo, hi, SETTINGS)
    x = qp.solve().x
    qp.warm_start(np.zeros(len(q)))
    np.testing.assert_allclose(qp.solve().x, x, atol=1e-9)
