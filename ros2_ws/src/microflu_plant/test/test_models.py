"""
Full and simplified models: structure, steady states, discretisation and
the fast integrator against scipy's Radau on the same right-hand side.
"""

from pathlib import Path

import numpy as np
import pytest
from microflu_plant.bench import load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.simplified_model import SimplifiedModel
from microflu_plant.simulator import FullModelIntegrator, SimulatedBench
from scipy.integrate import solve_ivp
from scipy.linalg import expm

BENCH = load_bench(Path(__file__).resolve().parents[4] / "config" / "bench.yaml")


@pytest.fixture(scope="module")
def full():
    return FullModel(BENCH)


@pytest.fixture(scope="module")
def simple():
    return SimplifiedModel(BENCH)


def test_state_counts_follow_the_bench(full, simple):
    assert full.n_states == 22 and simple.n_states == 13
    assert len(full.state_names) == 22 and len(set(full.state_names)) == 22
    assert simple.state_names[:5] == ("line_1.q", "line_2.q", "line_3.q", "q_out", "p_junction")
    assert list(simple.flow_indices) == [0, 1, 2, 3]
    assert len(simple.pressure_indices) == 9


def test_dc_gain_is_minus_h_ainv_b(simple):
    g = simple.dc_gain()
    np.testing.assert_allclose(g, -simple.h_ctrl @ np.linalg.inv(simple.a) @ simple.b, rtol=1e-12)
    # 10 kPa on all lines gives 1-4 uL/s, as the paper reports
    q = g @ np.full(3, 1.0e4) * 1e9
    assert np.all((q > 1.0) & (q < 4.0))


@pytest.mark.parametrize("u", [np.full(3, 1.0e4), np.array([1.0e4, 5.0e3, 2.0e4]),
                               np.full(3, 1.5e5)])
def test_full_and_simplified_steady_states_agree(full, simple, u):
    x_full = full.steady_state(u)
    q_full = full.measured_flows(x_full)
    q_simple = simple.h_ctrl @ simple.steady_state(u)
    np.testing.assert_allclose(q_simple, q_full, rtol=5e-3)
    # at rest the right-hand side vanishes: the air law's regularisation does
    # not move the equilibrium (P_res = P_reg exactly)
    flows = np.r_[full.idx_q_chip, full.idx_q_out, full.idx_q_line]
    floor = np.ones(full.n_states)
    floor[flows] = 1e-15
    drift_per_s = np.abs(full.rhs(0.0, x_full, u)) / (np.abs(x_full) + floor)
    assert drift_per_s.max() < 1e-9
    np.testing.assert_allclose(x_full[full.idx_p_res], u, rtol=1e-12)


def test_steady_state_is_reached_by_integration(full):
    u = np.full(3, 1.0e4)
    integ = FullModelIntegrator(full)
    x = integ.advance(u, 5.0)
    np.testing.assert_allclose(full.measured_flows(x), full.measured_flows(full.steady_state(u)),
                               rtol=1e-6)


def test_jacobian_matches_finite_differences(full):
    rng = np.random.default_rng(1)
    u = np.array([2.0e4, 1.0e4, 3.0e4])
    x = full.steady_state(u * 0.7)
    x[full.idx_p_reg] += rng.uniform(-500.0, 500.0, 3)   # air not at rest
    x[full.idx_p_res] += np.array([-30.0, 5.0, 2000.0])  # small, tiny, and big gaps
    jac = full.jacobian(0.0, x, u)
    scale = np.maximum(np.abs(x), 1.0) * 1e-7
    fd = np.empty_like(jac)
    for k in range(full.n_states):
        dx = np.zeros(full.n_states)
        dx[k] = scale[k]
        fd[:, k] = (full.rhs(0.0, x + dx, u) - full.rhs(0.0, x - dx, u)) / (2 * scale[k])
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-6 * np.abs(jac).max())


def test_air_law_is_odd_continuous_and_choked(full):
    air = full.air
    p = np.linspace(-3000.0, 3000.0, 2001) + 50000.0
    m, _, _ = air.mass_flow(np.full_like(p, 50000.0), p)
    assert np.all(np.diff(m) < 0)            # more reservoir pressure, less inflow
    assert m[1000] == 0.0
    m_up, _, _ = air.mass_flow(np.array([1.0e5]), np.array([0.0]))
    m_choked, _, _ = air.mass_flow(np.array([5.0e5]), np.array([0.0]))
    # 6 bar abs into 1 bar abs is choked: flow proportional to upstream pressure
    m_choked2, _, _ = air.mass_flow(np.array([7.0e5]), np.array([0.0]))
    np.testing.assert_allclose(m_choked2 / m_choked, (7.0e5 + 101325) / (5.0e5 + 101325))
    assert m_up[0] > 0


def test_discretisation_is_expm_of_augmented_matrix(simple):
    dt = 0.1
    d = simple.discretize(dt)
    n, m = simple.b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = simple.a, simple.b
    e = expm(aug * dt)
    np.testing.assert_allclose(d.f, e[:n, :n], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(d.g, e[:n, n:], rtol=1e-10, atol=1e-20)


def test_discrete_model_matches_continuous_simulation(simple):
    dt = 0.1
    d = simple.discretize(dt)
    rng = np.random.default_rng(3)
    u_seq = rng.uniform(0.0, 2.0e4, (20, 3))
    x = np.zeros(simple.n_states)
    xs = []
    for u in u_seq:
        x = d.f @ x + d.g @ u
        xs.append(x)
    xc = np.zeros(simple.n_states)
    for k, u in enumerate(u_seq):
        sol = solve_ivp(lambda t, z: simple.a @ z + simple.b @ u, (0.0, dt), xc,
                        method="Radau", jac=simple.a, rtol=1e-10, atol=1e-20)
        xc = sol.y[:, -1]
        np.testing.assert_allclose(simple.h_ctrl @ xs[k], simple.h_ctrl @ xc, rtol=1e-6,
                                   atol=1e-15)


def test_integrator_matches_radau_on_the_full_model(full):
    u = np.array([5.0e3, 8.0e3, 1.0e4])
    t_eval = np.arange(1, 11) * 0.1
    flows = np.r_[full.idx_q_chip, full.idx_q_out, full.idx_q_line]
    atol = np.full(full.n_states, 1e-5)   # Pa (and Pa/s^k for regulator derivatives)
    atol[flows] = 1e-17                    # m^3/s
    sol = solve_ivp(lambda t, x: full.rhs(t, x, u), (0.0, 1.0), np.zeros(full.n_states),
                    method="Radau", jac=lambda t, x: full.jacobian(t, x, u),
                    rtol=1e-9, atol=atol, t_eval=t_eval)
    assert sol.success
    integ = FullModelIntegrator(full)
    q_final = np.abs(full.measured_flows(sol.y[:, -1])).max()
    for k in range(len(t_eval)):
        x = integ.advance(u, 0.1)
        np.testing.assert_allclose(full.measured_flows(x), full.measured_flows(sol.y[:, k]),
                                   atol=1e-4 * q_final)
        np.testing.assert_allclose(x[full.idx_p_reg], sol.y[full.idx_p_reg, k], rtol=1e-9,
                                   atol=1e-6)


def test_integrator_input_checks(full):
    integ = FullModelIntegrator(full)
    with pytest.raises(ValueError, match=r"u must have shape \(3,\)"):
        integ.advance(np.zeros(2), 0.1)
    with pytest.raises(ValueError, match="u must be finite"):
        integ.advance(np.array([0.0, np.nan, 0.0]), 0.1)
    with pytest.raises(ValueError, match="duration must be >= 0"):
        integ.advance(np.zeros(3), -1.0)
    with pytest.raises(ValueError, match="max_substep_s must be > 0"):
        FullModelIntegrator(full, 0.0)


def test_simulated_bench_is_deterministic_per_seed(full):
    def run(seed):
        sim = SimulatedBench(full, 1.0e-10, seed)
        out = []
        for k in range(30):
            sim.advance(np.array([1.0e4, 5.0e3, 2.0e4]) * (k > 3), 0.1)
            out.append(sim.measure()[0])
        return np.array(out)
    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))
    sim = SimulatedBench(full, 1.0e-10, 11)
    sim.advance(np.full(3, 1.0e4), 1.0)
    noise = np.array([sim.measure()[0] - full.measured_flows(sim.state) for _ in range(2000)])
    assert noise.std() == pytest.approx(1.0e-10, rel=0.05)
    assert abs(noise.mean()) < 1.0e-11
