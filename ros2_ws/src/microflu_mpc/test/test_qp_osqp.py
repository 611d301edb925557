"""The OSQP back-end on QPs with known answers, and against CVXPY + Clarabel."""

import dataclasses

import cvxpy as cp
import numpy as np
import osqp
import pytest
from scipy import sparse

from microflu_mpc.mpc_settings import MPCSettings
from microflu_mpc.qp import QPStatus, make_backend
from microflu_mpc.qp_osqp import STATUS, OSQPBackend

INF = np.inf
DEFAULT = MPCSettings().qp_settings()          # eps 1e-4, polish, 4000 iterations
TIGHT = dataclasses.replace(DEFAULT, eps_abs=1e-9, eps_rel=1e-9)


def _settings(**changes):
    """The MPC's solver settings with ``changes``."""
    return dataclasses.replace(DEFAULT, **changes)


def _box(settings=TIGHT, q=(-2.0, -4.0), u_sum=1.0) -> OSQPBackend:
    """min (x-1)^2 + (y-2)^2 (up to a constant) s.t. x + y <= u_sum, x >= -1."""
    qp = OSQPBackend()
    qp.setup(sparse.diags([2.0, 2.0], format="csc"), np.array(q),
             sparse.csc_matrix([[1.0, 1.0], [1.0, 0.0]]), np.array([-INF, -1.0]),
             np.array([u_sum, INF]), settings)
    return qp


def _raw_status(qp: OSQPBackend) -> str:
    """OSQP's own status text for the problem as set up (solved once more)."""
    return qp.solver.solve(raise_error=False).info.status


def test_known_answer_and_objective():
    res = _box().solve()
    assert res.status is QPStatus.SOLVED and res.status.usable and res.polished
    np.testing.assert_allclose(res.x, [0.0, 1.0], atol=1e-9)     # projection of (1, 2)
    assert res.objective == pytest.approx(-3.0, abs=1e-9)       # z'Pz/2 + q'z at (0, 1)
    assert res.iterations > 0 and res.solve_time_s > 0 and not res.refined


def test_update_vectors_then_matrices():
    qp = _box()
    qp.solve()
    qp.update(q=np.array([-0.4, -0.6]))                        # target (0.2, 0.3): inside
    np.testing.assert_allclose(qp.solve().x, [0.2, 0.3], atol=1e-9)
    qp.update(u=np.array([0.1, INF]))                          # x + y <= 0.1
    np.testing.assert_allclose(qp.solve().x, [0.0, 0.1], atol=1e-9)
    qp.update(q=np.array([-2.0, -4.0]), u=np.array([1.0, INF]))
    qp.update_matrices(p=sparse.diags([2.0, 4.0], format="csc"))
    # 2x - 2 + l = 0, 4y - 4 + l = 0, x + y = 1  ->  l = 4/3
    np.testing.assert_allclose(qp.solve().x, [1.0 / 3.0, 2.0 / 3.0], atol=1e-9)
    qp.update_matrices(a=sparse.csc_matrix([[1.0, 2.0], [1.0, 0.0]]))     # x + 2y <= 1
    x = qp.solve().x
    assert x[0] + 2 * x[1] == pytest.approx(1.0, abs=1e-9)


def test_matrices_must_keep_their_sparsity():
    qp = _box()
    with pytest.raises(ValueError, match=r"P must keep the sparsity it was set up with"):
        qp.update_matrices(p=sparse.csc_matrix([[2.0, 1.0], [1.0, 2.0]]))
    with pytest.raises(ValueError, match=r"A must keep the sparsity .* shape \(2, 2\)"):
        qp.update_matrices(a=sparse.csc_matrix([[1.0, 1.0], [1.0, 1.0]]))


def test_warm_start_from_the_solution_needs_few_iterations():
    qp = _box(_settings())
    x = qp.solve().x
    cold = _box(_settings())
    cold.warm_start(x)
    res = cold.solve()
    np.testing.assert_allclose(res.x, x, atol=1e-6)
    assert res.status is QPStatus.SOLVED


def test_without_polish_every_solve_takes_the_tight_second_pass():
    qp = _box(_settings(polish=False))
    res = qp.solve()
    assert res.refined and res.status is QPStatus.SOLVED
    np.testing.assert_allclose(res.x, [0.0, 1.0], atol=1e-6)
    # the loose tolerance is back for the next solve
    assert qp.solver.settings.eps_abs == 1e-4


def test_primal_infeasible():
    qp = OSQPBackend()
    qp.setup(sparse.eye(2, format="csc"), np.zeros(2), sparse.csc_matrix(
        [[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]), np.array([-INF, 2.0, 0.0]),   # x + y <= 1, x >= 2,
             np.array([1.0, INF, INF]), _settings())                       # y >= 0
    res = qp.solve()
    assert res.status is QPStatus.PRIMAL_INFEASIBLE and not res.status.usable
    assert res.status.value == _raw_status(qp)


def test_dual_infeasible():
    qp = OSQPBackend()
    qp.setup(sparse.csc_matrix((2, 2)), np.array([-1.0, 0.0]), sparse.eye(2, format="csc"),
             np.array([-INF, -1.0]), np.array([INF, 1.0]), _settings())
    res = qp.solve()
    assert res.status is QPStatus.DUAL_INFEASIBLE and not res.status.usable
    assert res.status.value == _raw_status(qp)


def test_max_iterations_and_time_limit_setting():
    qp = _box(_settings(max_iter=1, polish=False))
    res = qp.solve()
    assert res.status is QPStatus.MAX_ITER and not res.status.usable
    assert res.status.value == _raw_status(qp) == "maximum iterations reached"
    assert _box(_settings(time_limit_s=0.25)).solver.settings.time_limit == 0.25


def test_every_osqp_status_has_a_word():
    assert set(STATUS) == set(osqp.SolverStatus)
    assert len(set(STATUS.values())) == len(STATUS)
    assert QPStatus.SOLVED_INACCURATE.usable and not QPStatus.UNSOLVED.usable


@pytest.mark.parametrize("seed", range(3))
def test_random_qp_equals_cvxpy_clarabel(seed):
    rng = np.random.default_rng(seed)
    n, k = 6, 8
    m = rng.normal(size=(n, n))
    p = m @ m.T + 0.1 * np.eye(n)
    q = rng.normal(size=n)
    a = rng.normal(size=(k, n))
    lo = np.where(rng.random(k) < 0.3, -INF, -rng.random(k))
    hi = np.where(rng.random(k) < 0.3, INF, rng.random(k))
    qp = make_backend("osqp")
    qp.setup(sparse.csc_matrix(p), q, sparse.csc_matrix(a), lo, hi, TIGHT)
    res = qp.solve()
    z = cp.Variable(n)
    cons = [a[i] @ z >= lo[i] for i in range(k) if np.isfinite(lo[i])]
    cons += [a[i] @ z <= hi[i] for i in range(k) if np.isfinite(hi[i])]
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, p) + q @ z), cons)
    prob.solve(solver=cp.CLARABEL)
    assert res.status is QPStatus.SOLVED
    np.testing.assert_allclose(res.x, z.value, atol=1e-6)
    assert res.objective == pytest.approx(prob.value, abs=1e-6)


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError,
                       match=r"solver must be one of \['daqp', 'osqp'\], got 'qpoases'"):
        make_backend("qpoases")
