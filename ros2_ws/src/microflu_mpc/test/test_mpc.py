"""
MPC core against independent oracles.

* Prediction: ``Psi x + Phi dU`` against a plain forward simulation of the
  discrete model with ``u = u(k-1) + cumsum(dU)``.
* One QP step: against CVXPY + Clarabel on a formulation written from the
  model recurrence (not from Psi/Phi), with and without active constraints,
  to 1e-5 relative in the whole move sequence.
* Soft bounds: a slightly negative estimated flow makes the hard-bounded QP
  infeasible (shown with Clarabel) while the controller still solves it.
* Closed loop on the simplified model: the paper's settling; integral action
  against a plant whose gains differ from the model's.
"""

import math
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from microflu_common.units import UL_S_PER_M3_S
from microflu_mpc.mpc import MPCController, MPCSettings
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import DiscreteModel, SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = load_bench(CONFIG / "bench.yaml")
SM = SimplifiedModel(BENCH)
DM = SM.discretize(0.1)
from microflu_common.units import M3_S_PER_UL_S as UL  # noqa: E402 (m^3/s per uL/s)
REF = np.array([1.0, 2.0, 3.0]) * UL


def _settings(**kw) -> MPCSettings:
    base = dict(horizon=10, alpha=1.0e-7, u_min=0.0, u_max=150000.0, du_max=10000.0,
                y_min=0.0, y_max=math.inf)
    base.update(kw)
    return MPCSettings(**base)


def _settle_time(t, y, target, band=0.02):
    """First sample time after which ``y`` stays within ``band`` of ``target``."""
    out = np.abs(y - target) > band * abs(target)
    if not out.any():
        return t[0]
    last = np.flatnonzero(out)[-1]
    return t[last + 1] if last + 1 < len(t) else math.inf


# ------------------------------------------------------------------ prediction
@pytest.mark.parametrize("horizon", [1, 5, 10, 23])
def test_prediction_matrices_match_forward_simulation(horizon):
    rng = np.random.default_rng(horizon)
    ctrl = MPCController(DM, _settings(horizon=horizon))
    x_prev = SM.steady_state(rng.uniform(0, 20000, 3))
    u_prev = rng.uniform(0, 20000, 3)
    x_hat = DM.f @ x_prev + DM.g @ u_prev           # consistent with u(k-1)
    du = rng.normal(0, 2000, (horizon, 3))
    # oracle: simulate x_m with u(k+j) = u(k-1) + sum_{i<=j} du(k+i)
    x, y = x_hat.copy(), []
    for u in u_prev + np.cumsum(du, axis=0):
        x = DM.f @ x + DM.g @ u
        y.append(DM.h_ctrl @ x)
    y = np.array(y).ravel() * UL_S_PER_M3_S
    pred = ctrl.psi @ ctrl.augmented_state(x_hat, x_prev) + ctrl.phi @ du.ravel()
    np.testing.assert_allclose(pred, y, rtol=1e-9, atol=1e-9 * np.max(np.abs(y)))


# ------------------------------------------------------------------ QP vs CVXPY
def _cvxpy_move(x_hat, x_prev, u_prev, y_ref, s: MPCSettings, *, hard=False):
    """
    The same step, written from the model recurrence, solved by Clarabel.

    For the interior-point solver's sake the oracle works with flows in uL/s
    (state scaled by ``D``) and moves in kPa: a change of variables only.
    Returns (dU (N, m) in Pa or None, status).
    """
    n_h, m, p = s.horizon, DM.g.shape[1], DM.h_ctrl.shape[0]
    d = np.where(np.isin(np.arange(SM.n_states), SM.flow_indices), 1.0 / UL, 1.0)
    f = DM.f * d[:, None] / d[None, :]             # D F D^-1
    g = DM.g * d[:, None] * 1.0e3                  # D G, input in kPa
    h = DM.h_ctrl / d[None, :] / UL                     # output in uL/s
    yd = np.broadcast_to(np.asarray(y_ref, float), (n_h, p)) / UL
    du = cp.Variable((n_h, m))                     # kPa
    slack = cp.Variable((n_h, p), nonneg=True)     # uL/s
    dx = d * (x_hat - x_prev)
    y = h @ (d * x_hat)
    cost, cons = 0, []
    u = u_prev / 1.0e3
    y_lo = np.broadcast_to(np.asarray(s.y_min, float) / UL, (p,))
    y_hi = np.broadcast_to(np.asarray(s.y_max, float) / UL, (p,))
    for j in range(n_h):
        # augmented recurrence: dx+ = F dx + G du, y+ = y + H dx+
        dx = f @ dx + g @ du[j]
        y = y + h @ dx
        u = u + du[j]
        cost += cp.sum_squares(y - yd[j]) + s.alpha * 1.0e6 * cp.sum_squares(du[j])
        cons += [u >= s.u_min / 1.0e3, u <= s.u_max / 1.0e3,
                 cp.abs(du[j]) <= s.du_max / 1.0e3]
        lo = [i for i in range(p) if np.isfinite(y_lo[i])]
        hi = [i for i in range(p) if np.isfinite(y_hi[i])]
        if hard:
            cons += [y[i] >= y_lo[i] for i in lo] + [y[i] <= y_hi[i] for i in hi]
        else:
            cons += [y[i] + slack[j, i] >= y_lo[i] for i in lo]
            cons += [y[i] - slack[j, i] <= y_hi[i] for i in hi]
    if not hard:
        cost += s.soft_penalty * cp.sum(slack) + s.soft_penalty_quadratic * cp.sum_squares(slack)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10,
               max_iter=500)
    return (None if du.value is None else du.value * 1.0e3), prob.status


CASES = {
    # name: (settings changes, reference (p,) or (N, p), u_prev, start state pressures)
    "unconstrained": ({}, REF, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    "pressure_cap_9.5kPa": ({"u_max": 9500.0}, REF, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    "rate_cap_2kPa_s": ({"du_max": 200.0}, REF, [3000.0, 5000.0, 4000.0],
                        [3000.0, 5000.0, 4000.0]),
    "flow_caps": ({"y_max": np.array([0.8, 1.5, 2.5]) * UL}, REF, [4000.0, 9000.0, 7000.0],
                  [4000.0, 9000.0, 7000.0]),
    "decrease_to_min": ({"u_min": 1000.0}, np.zeros(3), [6000.0, 12000.0, 9000.0],
                        [6000.0, 12000.0, 9000.0]),
    "preview": ({}, np.vstack([np.zeros((4, 3)), np.tile(REF, (6, 1))]), [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0]),
    "all_at_once": ({"u_max": 9500.0, "du_max": 1500.0,
                     "y_max": np.array([0.9, 1.8, 2.7]) * UL},
                    REF, [2000.0, 2000.0, 2000.0], [1000.0, 1500.0, 2000.0]),
}


SOLVERS = ["osqp", "daqp"]


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("name", list(CASES))
def test_one_step_equals_cvxpy_clarabel(name, solver):
    changes, y_ref, u_prev, p_start = CASES[name]
    s = _settings(solver=solver, **changes)
    ctrl = MPCController(DM, s)
    u_prev = np.array(u_prev)
    x_prev = SM.steady_state(np.array(p_start))
    x_hat = DM.f @ x_prev + DM.g @ u_prev
    ctrl.step(x_prev, y_ref, u_prev)                 # primes x_hat(k-1)
    u = ctrl.step(x_hat, y_ref, u_prev)
    assert ctrl.last_status.status == "solved"
    ref, status = _cvxpy_move(x_hat, x_prev, u_prev, y_ref, s)
    assert status == "optimal"
    du = ctrl.last_du.reshape(ref.shape)
    err = np.max(np.abs(du - ref)) / np.max(np.abs(ref))
    assert err <= 1e-5, f"{name}: relative dU error {err:.2e}"
    np.testing.assert_allclose(u, u_prev + ref[0], rtol=1e-5, atol=1e-5 * np.max(np.abs(ref)))


def test_cases_exercise_the_constraints_they_name():
    """The comparison above covers active constraints, not just free moves."""
    expect = {"unconstrained": set(), "pressure_cap_9.5kPa": {"u_max"},
              "rate_cap_2kPa_s": {"du_max"}, "flow_caps": {"y_max"},
              "decrease_to_min": {"u_min"}}
    for name, kinds in expect.items():
        changes, y_ref, u_prev, p_start = CASES[name]
        ctrl = MPCController(DM, _settings(**changes))
        x_prev = SM.steady_state(np.array(p_start))
        ctrl.step(x_prev, y_ref, np.array(u_prev))
        ctrl.step(DM.f @ x_prev + DM.g @ np.array(u_prev), y_ref, np.array(u_prev))
        active = {k for k, v in ctrl.last_status.active.items() if v}
        assert kinds <= active and (kinds or not active), (name, ctrl.last_status.active)


# ------------------------------------------------------------------ soft bounds
@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("du_max, flow_ul_s", [(200.0, -0.05), (10000.0, -0.3), (200.0, -0.2)])
def test_negative_estimated_flow_is_infeasible_hard_but_solved_soft(du_max, flow_ul_s, solver):
    """
    Estimated flows slightly below y_min = 0 (flow-meter noise is 0.1 uL/s):
    u(k) moves y(k+1) only through the regulator lag, so hard output bounds
    make the QP infeasible (Clarabel says so) -- the soft ones do not.
    """
    s = _settings(du_max=du_max, solver=solver)
    x = SM.steady_state(np.zeros(3))
    x[:3] = flow_ul_s * UL
    _, hard_status = _cvxpy_move(x, x, np.zeros(3), np.zeros(3), s, hard=True)
    assert hard_status == "infeasible"
    ctrl = MPCController(DM, s)
    u = ctrl.step(x, np.zeros(3), np.zeros(3))
    assert ctrl.last_status.used and ctrl.last_status.status == "solved"
    assert ctrl.last_status.slack_max_ul_s > 0
    assert np.all(np.isfinite(u)) and np.all(u >= 0) and np.all(u <= du_max)
    ref, status = _cvxpy_move(x, x, np.zeros(3), np.zeros(3), s)
    assert status == "optimal"
    du = ctrl.last_du.reshape(ref.shape)
    assert np.max(np.abs(du - ref)) <= 1e-5 * max(np.max(np.abs(ref)), du_max)


def test_failed_polish_is_refined_to_the_exact_solution():
    """
    Setpoint 0 = y_min with flows below it and the 2 kPa/s rate limit binding
    over the whole horizon: degenerate, OSQP's polish at the loose tolerance
    fails; the warm-started tight pass still gives the interior-point solution.
    """
    s = _settings(du_max=200.0)
    x = SM.steady_state(np.zeros(3))
    x[:3] = -0.2 * UL
    ctrl = MPCController(DM, s)
    ctrl.step(x, np.zeros(3), np.zeros(3))
    st = ctrl.last_status
    assert st.refined and st.refinements == 1 and st.polished and st.used
    ref, _ = _cvxpy_move(x, x, np.zeros(3), np.zeros(3), s)
    assert np.max(np.abs(ctrl.last_du.reshape(ref.shape) - ref)) <= 1e-5 * 200.0
    # the loose tolerance is restored for the next step
    assert ctrl._backend.solver.settings.eps_abs == s.eps_abs


@pytest.mark.parametrize("solver", SOLVERS)
def test_exact_penalty_gives_the_hard_solution_when_that_exists(solver):
    s = _settings(y_max=np.array([0.8, 1.5, 2.5]) * UL, solver=solver)
    u_prev = np.array([3000.0, 7000.0, 6000.0])
    x_prev = SM.steady_state(u_prev)
    ctrl = MPCController(DM, s)
    ctrl.step(x_prev, REF, u_prev)
    ctrl.step(x_prev, REF, u_prev)
    hard, status = _cvxpy_move(x_prev, x_prev, u_prev, REF, s, hard=True)
    assert status == "optimal"
    assert ctrl.last_status.active["y_max"] > 0
    assert ctrl.last_status.slack_max_ul_s < 1e-6
    err = np.max(np.abs(ctrl.last_du.reshape(hard.shape) - hard)) / np.max(np.abs(hard))
    assert err < 1e-5


@pytest.mark.parametrize("seed", range(5))
def test_any_estimate_gives_a_safe_command(seed):
    """
    Wild but finite estimates, bounds and previous commands: the QP stays
    feasible and the command is finite, within bounds and the rate limit.
    """
    rng = np.random.default_rng(seed)
    s = _settings(u_max=20000.0, du_max=500.0, y_max=np.array([1.0, 2.0, 3.0]) * UL)
    ctrl = MPCController(DM, s)
    u_prev = rng.uniform(0, 20000, 3)
    for _ in range(30):
        x = SM.steady_state(rng.uniform(-5000, 30000, 3)) * rng.uniform(-3, 3, SM.n_states)
        u = ctrl.step(x, rng.uniform(-2, 6, 3) * UL, u_prev)
        assert ctrl.last_status.status in ("solved", "solved inaccurate")
        assert np.all(np.isfinite(u))
        assert np.all(u >= 0.0) and np.all(u <= 20000.0)
        assert np.all(np.abs(u - u_prev) <= 500.0 * (1 + 1e-12))
        u_prev = u


def test_previous_command_above_a_tightened_cap_goes_to_the_cap():
    ctrl = MPCController(DM, _settings(u_max=9500.0, du_max=200.0))
    u_prev = np.array([12000.0, 5000.0, 5000.0])
    x = SM.steady_state(u_prev)
    u = ctrl.step(x, REF, u_prev)
    assert ctrl.last_status.status == "solved"
    assert u[0] == pytest.approx(9500.0)
    assert np.all(np.abs(u[1:] - u_prev[1:]) <= 200.0 + 1e-9)


# ------------------------------------------------------------------ failures
def test_solver_failure_holds_the_last_command_and_counts_it():
    ctrl = MPCController(DM, _settings(max_iter=1, polish=False))
    u_prev = np.array([1000.0, 2000.0, 3000.0])
    x = SM.steady_state(u_prev)
    u = ctrl.step(x, REF, u_prev)
    st = ctrl.last_status
    assert st.status == "maximum iterations reached" and not st.used
    assert st.fallbacks == 1
    np.testing.assert_array_equal(u, u_prev)
    assert ctrl.last_du is None
    ctrl.step(x, REF, u_prev)
    assert ctrl.last_status.fallbacks == 2


def test_default_previous_command_is_the_last_output():
    ctrl = MPCController(DM, _settings(du_max=100.0))
    x = SM.steady_state(np.zeros(3))
    u1 = ctrl.step(x, REF)
    np.testing.assert_allclose(u1, [100.0, 100.0, 100.0])     # from zero, rate-limited
    u2 = ctrl.step(DM.f @ x + DM.g @ u1, REF)
    np.testing.assert_allclose(u2, [200.0, 200.0, 200.0])


# ------------------------------------------------------------------ settings
def test_rebuild_only_when_structure_changes():
    ctrl = MPCController(DM, _settings())
    assert ctrl.rebuilds == 1
    assert not ctrl.update_settings(u_max=9500.0, du_max=200.0,
                                    y_max=np.array([1.0, 2.0, 3.0]) * UL)
    assert ctrl.rebuilds == 1 and ctrl.settings.u_max == 9500.0
    assert not ctrl.update_settings(model=SM.discretize(0.1))      # same numbers
    assert ctrl.update_settings(alpha=1.0e-6) and ctrl.rebuilds == 2
    assert ctrl.update_settings(horizon=20) and ctrl.psi.shape == (60, 16)
    assert ctrl.update_settings(model=SM.discretize(0.05)) and ctrl.model.dt == 0.05
    assert ctrl.rebuilds == 4


def test_daqp_drops_infinite_slack_and_rebuilds_when_a_bound_becomes_finite():
    """
    DAQP's QP has no slack for y_max = inf (N p = 30 fewer variables);
    a finite y_max on one line brings that line's slack back (a rebuild), a
    new finite value does not; the commands equal OSQP's full problem.
    """
    ctrl = MPCController(DM, _settings(solver="daqp"))
    full = MPCController(DM, _settings(solver="osqp"))
    assert ctrl._qp.n_variables == 30 + 30 and full._qp.n_variables == 30 + 60
    y_max = np.array([0.8, math.inf, math.inf]) * UL
    assert ctrl.update_settings(y_max=y_max) and ctrl._qp.n_variables == 30 + 40
    assert not ctrl.update_settings(y_max=np.array([0.7, math.inf, math.inf]) * UL)
    assert ctrl.rebuilds == 2
    full.update_settings(y_max=np.array([0.7, math.inf, math.inf]) * UL)
    u_prev = np.array([3000.0, 7000.0, 6000.0])
    x = SM.steady_state(u_prev)
    for _ in range(3):
        u, u_full = ctrl.step(x, REF, u_prev), full.step(x, REF, u_prev)
        np.testing.assert_allclose(u, u_full, rtol=0, atol=1e-6)
        assert ctrl.last_status.active == full.last_status.active
        assert ctrl.last_status.active["y_max"] > 0
        x, u_prev = DM.f @ x + DM.g @ u, u


def test_bounds_change_takes_effect_without_rebuild():
    ctrl = MPCController(DM, _settings())
    x = SM.steady_state(np.zeros(3))
    ctrl.update_settings(u_max=2000.0)
    u = ctrl.step(x, REF, np.zeros(3))
    assert np.all(u <= 2000.0) and ctrl.last_status.active["u_max"] > 0


@pytest.mark.parametrize("changes, match", [
    ({"horizon": 0}, "horizon must be an integer >= 1"),
    ({"horizon": 2.5}, "horizon must be an integer >= 1"),
    ({"alpha": -1.0}, "alpha must be a finite number > 0"),
    ({"alpha": float("nan")}, "alpha must be a finite number > 0"),
    ({"u_min": 5000.0, "u_max": 5000.0}, "u_min .* must be below u_max"),
    ({"du_max": 0.0}, r"du_max must be > 0"),
    ({"y_min": 2e-9, "y_max": 1e-9}, "y_min .* must be below y_max"),
    ({"u_max": [1.0, 2.0]}, r"u_max must be a number or have one value per line \(shape \(3,\)"),
    ({"u_max": float("inf")}, "u_max must be finite"),
    ({"soft_penalty": 0.0}, "soft_penalty must be a finite number > 0"),
    ({"solver": "qpoases"}, r"solver must be one of \['daqp', 'osqp'\], got 'qpoases'"),
])
def test_invalid_settings_are_refused_and_nothing_changes(changes, match):
    ctrl = MPCController(DM, _settings())
    before = ctrl.settings
    with pytest.raises(ValueError, match=match):
        ctrl.update_settings(**changes)
    assert ctrl.settings is before and ctrl.rebuilds == 1


def test_unknown_setting_is_refused():
    ctrl = MPCController(DM, _settings())
    with pytest.raises(ValueError, match="unknown MPC setting"):
        ctrl.update_settings(horizn=3)


@pytest.mark.parametrize("args, match", [
    ((np.zeros(12), REF), r"x_hat must have shape \(13,\)"),
    ((np.full(13, np.nan), REF), "x_hat must be finite"),
    ((np.zeros(13), np.zeros(2)), r"y_ref must have shape \(3,\) .* or \(10, 3\)"),
    ((np.zeros(13), np.zeros((9, 3))), r"y_ref must have shape"),
    ((np.zeros(13), np.array([1e-9, np.inf, 0.0])), "y_ref must be finite"),
    ((np.zeros(13), REF, np.zeros(4)), r"u_prev must have shape \(3,\)"),
    ((np.zeros(13), REF, np.array([0.0, np.nan, 0.0])), "u_prev must be finite"),
])
def test_bad_step_inputs_raise(args, match):
    ctrl = MPCController(DM, _settings())
    with pytest.raises(ValueError, match=match):
        ctrl.step(*args)


def test_bad_model_is_refused():
    bad = DiscreteModel(f=DM.f, g=DM.g[:5], h_ctrl=DM.h_ctrl, dt=0.1, state_names=DM.state_names)
    with pytest.raises(ValueError, match=r"model G must have shape \(13, m\)"):
        MPCController(bad, _settings())


# ------------------------------------------------------------------ closed loop
def _closed_loop(ctrl, plant: DiscreteModel, steps=60, ref=REF, y_scale=1.0):
    x = np.zeros(plant.f.shape[0])
    u = np.zeros(3)
    ys = []
    for _ in range(steps):
        u = ctrl.step(x, ref, u)
        x = plant.f @ x + plant.g @ u
        ys.append(plant.h_ctrl @ x * y_scale)
    return 0.1 * np.arange(1, steps + 1), np.array(ys)


def test_paper_tuning_settles_like_the_reference_implementation():
    """The issue's independent implementation: 1.1 / 0.8 / 0.9 s (2 %, no noise)."""
    t, y = _closed_loop(MPCController(DM, _settings()), DM)
    settle = [_settle_time(t, y[:, i], REF[i]) for i in range(3)]
    np.testing.assert_allclose(settle, [1.1, 0.8, 0.9], atol=0.1 + 1e-9)
    overshoot = np.max(y, axis=0) / REF - 1
    assert np.all(overshoot < 0.10)


def test_integral_action_removes_a_gain_error():
    """
    The plant's flows are 25 % below the model's (its state fed back as the
    estimate): the dU formulation still reaches the setpoints exactly.
    """
    plant = DiscreteModel(f=DM.f, g=DM.g, h_ctrl=DM.h_ctrl * 0.75, dt=0.1,
                          state_names=DM.state_names)
    ctrl = MPCController(DM, _settings())
    x = np.zeros(SM.n_states)
    u = np.zeros(3)
    for _ in range(300):
        # the controller sees a state whose flows are the plant's (gain error)
        x_seen = x.copy()
        x_seen[:3] = plant.h_ctrl @ x
        u = ctrl.step(x_seen, REF, u)
        x = plant.f @ x + plant.g @ u
    np.testing.assert_allclose(plant.h_ctrl @ x, REF, rtol=1e-4)


# ------------------------------------------------------------------ offset-free filter
def test_output_disturbance_filter_converges_to_the_measurement_bias():
    model = SimplifiedModel(BENCH).discretize(0.1)
    ctrl = MPCController(model, MPCSettings(offset_filter_time_s=0.5))
    x = SimplifiedModel(BENCH).steady_state(np.full(3, 5.0e3))
    bias = np.array([0.2e-9, -0.1e-9, 0.0])
    gain = 1.0 - np.exp(-0.1 / 0.5)
    for k in range(1, 31):
        ctrl.step(x, np.full(3, 2.0e-9), y_meas=model.h_ctrl @ x + bias)
        np.testing.assert_allclose(ctrl.output_disturbance, bias * (1 - (1 - gain) ** k),
                                   rtol=1e-12, atol=1e-30)
    # the augmented output seen by the QP is the measurement in steady state
    xa = ctrl.augmented_state(x, x, ctrl.output_disturbance)
    np.testing.assert_allclose(xa[-3:], (model.h_ctrl @ x + bias) * 1e9, rtol=1e-3)


def test_output_disturbance_filter_off_and_input_checks():
    model = SimplifiedModel(BENCH).discretize(0.1)
    off = MPCController(model, MPCSettings(offset_filter_time_s=float("inf")))
    x = np.zeros(model.f.shape[0])
    off.step(x, np.zeros(3), y_meas=np.full(3, 1.0e-9))
    assert off.output_disturbance is None
    on = MPCController(model, MPCSettings())
    on.step(x, np.zeros(3))                       # no measurement: nothing to filter
    assert on.output_disturbance is None
    with pytest.raises(ValueError, match="y_meas must be 3 finite measured flows"):
        on.step(x, np.zeros(3), y_meas=np.array([1.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"offset_filter_time_s must be > 0 \(s; inf = off\)"):
        MPCSettings(offset_filter_time_s=0.0)


def test_clamped_is_computed_when_read_from_the_last_step():
    from microflu_mpc.mpc_settings import MPCStatus
    st = MPCStatus()
    assert st.clamped is False                                  # no step yet
    st.clamp_pair = (np.array([1.0, math.nan]), np.array([1.0, 0.0]))
    assert st.clamped is True                                   # non-finite proposal
    st.clamp_pair = (np.array([1.0e4, 2.0e4]), np.array([1.0e4, 2.0e4 - 1e-3]))
    assert st.clamped is False                                  # within 1e-6 relative
    st.clamp_pair = (np.array([1.0e4, 2.0e4]), np.array([1.0e4, 1.5e4]))
    assert st.clamped is True
    ctrl = MPCController(DM, _settings(solver="daqp"))
    ctrl.step(SM.steady_state(np.zeros(3)), REF, np.zeros(3))
    assert ctrl.last_status.clamped is False                    # the QP respects the bounds
