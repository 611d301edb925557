"""
The Kalman filter core: the paper's tuning, the steady-state gain against an
independent Riccati solution, consistency on its own model, accuracy on the
full nonlinear plant, 24 h of covariance recursion, and every error path.
"""

from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg as sl
import yaml
from microflu_estimator.kalman import (KalmanFilter, initial_covariance,
                                       is_symmetric_positive_definite,
                                       paper_measurement_noise, paper_process_noise)
from microflu_plant.bench import bench_from_dict, load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.simplified_model import DiscreteModel, SimplifiedModel
from microflu_plant.simulator import SimulatedBench

BENCH_FILE = Path(__file__).resolve().parents[4] / "config" / "bench.yaml"
BENCH = load_bench(BENCH_FILE)
MODEL = SimplifiedModel(BENCH)
T = 0.1
DISCRETE = MODEL.discretize(T)
REAL_RIG_Q_FLOW = np.array([50.0, 1.0, 10.0, 100.0]) * 1e-20
REAL_RIG_Q_PRESSURE = np.array([10.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0, 1.0]) * 1e5


def _bench_with_lines(n: int):
    """The reference bench cut down to its first ``n`` lines."""
    data = yaml.safe_load(BENCH_FILE.read_text())
    data["lines"] = data["lines"][:n]
    data["chip"]["inlets"] = data["chip"]["inlets"][:n]
    data["regulators"] = data["regulators"][:n]
    if "pi_baseline" in data:             # tuning leaves the bench file (issue 11)
        data["pi_baseline"] = data["pi_baseline"][:n]
    return bench_from_dict(data, f"{n}-line bench")


def _paper_filter(beta=1e-4, model=MODEL, discrete=DISCRETE, **q_kwargs):
    return KalmanFilter(discrete, paper_process_noise(model, beta, **q_kwargs),
                        paper_measurement_noise(model), p0=initial_covariance(model))


def _converged_gain(kf: KalmanFilter, max_steps: int = 5000) -> np.ndarray:
    u, y = np.zeros(kf.n_inputs), np.zeros(kf.n_outputs)
    kf.step(u, y)
    for _ in range(max_steps):
        previous = kf.gain
        kf.step(u, y)
        if np.array_equal(kf.gain, previous):
            return kf.gain
    return kf.gain


def _dare_gain(f, h, q, r) -> np.ndarray:
    """
    Stationary gain ``K = P H^T (H P H^T + R)^-1`` from scipy's DARE solver on
    the same problem in scaled coordinates ``x = D x_s``, ``y = E y_s``.

    The flow modes of ``F`` decay within one sample (eigenvalues ~1e-33) and
    the raw entries span 30 decades, so scipy's default (balanced) pencil
    reordering, which python-control's ``dlqe`` calls, reports the problem as
    ill-conditioned; after the diagonal scaling the unbalanced solver is
    accurate (its Riccati residual is checked here).
    """
    d = np.sqrt(np.diag(q))
    d = np.where(d > 0, d, 1.0)
    e = np.sqrt(np.diag(r))
    fs = f * d[None, :] / d[:, None]
    hs = h * d[None, :] / e[:, None]
    qs, rs = q / np.outer(d, d), r / np.outer(e, e)
    ps = sl.solve_discrete_are(fs.T, hs.T, qs, rs, balanced=False)
    s = hs @ ps @ hs.T + rs
    residual = fs @ ps @ fs.T - fs @ ps @ hs.T @ np.linalg.solve(s, hs @ ps @ fs.T) + qs - ps
    assert np.linalg.norm(residual) <= 1e-10 * np.linalg.norm(ps)
    ks = ps @ hs.T @ np.linalg.inv(s)
    return ks * d[:, None] / e[None, :]


def _rel_gain_error(k, k_ref) -> float:
    """
    Largest entry error relative to its row's largest entry (rows of K have
    the units of their state, so each row is compared on its own scale).
    """
    return float(np.max(np.abs(k - k_ref) / np.abs(k_ref).max(axis=1, keepdims=True)))


# ----------------------------------------------------------------- tuning
def test_paper_process_noise_is_the_papers_matrix():
    q = paper_process_noise(MODEL, 1e-4)
    expected = np.diag(np.concatenate((1e-4 * np.array([1.0, 1.0, 1.0, 9.0]) * 1e-18,
                                       1e-4 * np.ones(9) * 1e8)))
    np.testing.assert_array_equal(q, expected)
    np.testing.assert_array_equal(paper_measurement_noise(MODEL), np.eye(3) * 1e-20)


def test_real_rig_tuning_is_expressible_and_beta_does_not_scale_it():
    q = paper_process_noise(MODEL, 123.0, q_flow_diag=REAL_RIG_Q_FLOW,
                            q_pressure_diag=REAL_RIG_Q_PRESSURE)
    np.testing.assert_array_equal(np.diag(q), np.concatenate((REAL_RIG_Q_FLOW,
                                                              REAL_RIG_Q_PRESSURE)))
    # one block explicit, the other from beta
    q = paper_process_noise(MODEL, 1e-2, q_flow_diag=REAL_RIG_Q_FLOW)
    np.testing.assert_array_equal(np.diag(q)[4:], np.full(9, 1e-2 * 1e8))


@pytest.mark.parametrize("n_lines", [1, 2, 3])
def test_block_sizes_follow_the_bench(n_lines):
    model = SimplifiedModel(_bench_with_lines(n_lines))
    q = np.diag(paper_process_noise(model, 1.0))
    flows = q[model.flow_indices]
    np.testing.assert_array_equal(flows, np.r_[np.ones(n_lines), n_lines ** 2] * 1e-18)
    np.testing.assert_array_equal(q[model.pressure_indices], 1e8)
    assert q.size == n_lines + 2 + sum(model.bench.regulator_orders)
    assert paper_measurement_noise(model).shape == (n_lines, n_lines)


@pytest.mark.parametrize("kwargs, match", [
    ({"beta": 0.0}, "beta must be finite and > 0"),
    ({"beta": -1e-4}, "beta must be finite and > 0"),
    ({"beta": float("nan")}, "beta must be finite and > 0"),
    ({"q_flow_diag": [1e-20] * 3}, r"q_flow_diag .* must be 4 numbers"),
    ({"q_flow_diag": [1e-20, -1e-20, 1e-20, 1e-20]}, r"must be >= 0"),
    ({"q_pressure_diag": [1e5] * 8}, r"q_pressure_diag .* must be 9 numbers"),
    ({"q_pressure_diag": [1e5] * 8 + [float("inf")]}, "must be finite"),
])
def test_bad_tuning_is_rejected(kwargs, match):
    beta = kwargs.pop("beta", 1e-4)
    with pytest.raises(ValueError, match=match):
        paper_process_noise(MODEL, beta, **kwargs)


@pytest.mark.parametrize("r, match", [([1e-20, 1e-20], "must be 3 numbers"),
                                      ([1e-20, 0.0, 1e-20], "must be > 0"),
                                      (-1e-20, "must be > 0")])
def test_bad_measurement_noise_is_rejected(r, match):
    with pytest.raises(ValueError, match=match):
        paper_measurement_noise(MODEL, r)


# ----------------------------------------------------------------- the gain
@pytest.mark.parametrize("dt", [0.1, 0.05])
@pytest.mark.parametrize("tuning", ["beta=1e-6", "beta=1e-4", "beta=1e-2", "real rig"])
def test_steady_state_gain_matches_independent_riccati_solution(tuning, dt):
    discrete = MODEL.discretize(dt)
    if tuning == "real rig":
        kf = _paper_filter(discrete=discrete, q_flow_diag=REAL_RIG_Q_FLOW,
                           q_pressure_diag=REAL_RIG_Q_PRESSURE)
    else:
        kf = _paper_filter(beta=float(tuning.split("=")[1]), discrete=discrete)
    k = _converged_gain(kf)
    k_ref = _dare_gain(discrete.f, discrete.h_meas, kf.q, kf.r)
    assert _rel_gain_error(k, k_ref) < 1e-6
    assert is_symmetric_positive_definite(kf.p)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gain_matches_python_control_dlqe_on_a_generic_system(seed):
    """
    The filter is generic: on a random well-scaled system (where
    python-control's dlqe is reliable) its stationary gain is dlqe's.
    """
    rng = np.random.default_rng(seed)
    n, m, p = 6, 2, 3
    f = rng.normal(size=(n, n))
    f *= 0.95 / max(abs(np.linalg.eigvals(f)))
    g, h = rng.normal(size=(n, m)), rng.normal(size=(p, n))
    a = rng.normal(size=(n, n))
    q = a @ a.T * 0.1                          # full (non-diagonal) covariances
    b = rng.normal(size=(p, p))
    r = b @ b.T + 0.5 * np.eye(p)
    kf = KalmanFilter(DiscreteModel(f=f, g=g, h_ctrl=h, dt=1.0, state_names=tuple("abcdef")),
                      q, r, p0=np.eye(n))
    # dlqe gives the predictor form x(k+1) = A x + B u + L (y - C x), L = A K,
    # and P = the stationary a-priori covariance
    l_ref, p_ref, _ = control.dlqe(f, np.eye(n), h, q, r)
    k = _converged_gain(kf)
    np.testing.assert_allclose(f @ k, l_ref, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(f @ kf.p @ f.T + q, p_ref, rtol=1e-6, atol=1e-9)


def test_joseph_update_equals_the_papers_form():
    kf = _paper_filter()
    rng = np.random.default_rng(3)
    kf.step(rng.uniform(0, 1e4, 3), rng.normal(0, 1e-10, 3))
    p_prior = DISCRETE.f @ kf.p @ DISCRETE.f.T + kf.q
    kf.step(np.zeros(3), np.zeros(3))
    h = DISCRETE.h_meas
    k = p_prior @ h.T @ np.linalg.inv(h @ p_prior @ h.T + kf.r)
    paper = p_prior - k @ h @ p_prior
    d = np.sqrt(np.diag(paper))
    np.testing.assert_allclose(kf.p / np.outer(d, d), paper / np.outer(d, d), atol=1e-9)
    np.testing.assert_allclose(kf.gain, k, rtol=1e-9, atol=0)
    assert np.array_equal(kf.p, kf.p.T)


# ----------------------------------------------------------------- estimation
@pytest.mark.parametrize("seed", [0, 1])
def test_consistent_on_its_own_model(seed):
    """
    Data generated by the filter's own model with noises Q, R: the mean NIS
    is chi-square with p dof (mean p) and the state errors match P (NEES).
    """
    rng = np.random.default_rng(seed)
    kf = _paper_filter()
    n, steps = MODEL.n_states, 3000
    chol_q = np.sqrt(np.diag(kf.q))
    x = rng.normal(0.0, np.sqrt(np.diag(kf.p)))          # drawn from the prior
    u = np.zeros(3)
    nis, nees = [], []
    kf.update(DISCRETE.h_meas @ x + rng.normal(0, 1e-10, 3))
    for k in range(steps):
        if k % 50 == 0:
            u = rng.uniform(0, 1e4, 3)
        x = DISCRETE.f @ x + DISCRETE.g @ u + chol_q * rng.normal(size=n)
        kf.step(u, DISCRETE.h_meas @ x + rng.normal(0, 1e-10, 3))
        nis.append(kf.last_nis)
        e = x - kf.x
        d = np.sqrt(np.diag(kf.p))
        nees.append(float((e / d) @ np.linalg.solve(kf.p / np.outer(d, d), e / d)))
    # mean of 3000 chi2(3) / chi2(13) draws: std 0.045 / 0.093
    assert abs(np.mean(nis) - 3) < 0.25
    assert abs(np.mean(nees) - n) < 0.6


def _run_full_plant(seed: int, beta: float = 1e-4, duration_s: float = 12.0):
    """Stepped references on the full nonlinear plant (noise variance 1e-20)."""
    full = FullModel(BENCH)
    sim = SimulatedBench(full, noise_std_m3_s=1e-10, seed=seed)
    kf = _paper_filter(beta)
    schedule = [(0.0, [5000.0, 4000.0, 3000.0]), (3.0, [8000.0, 2000.0, 6000.0]),
                (6.0, [3000.0, 7000.0, 4000.0]), (9.0, [6000.0, 6000.0, 9000.0])]
    y, _ = sim.measure()
    kf.update(y)
    rows = []
    for k in range(1, int(round(duration_s / T)) + 1):
        u = np.array([v for t0, v in schedule if t0 <= (k - 1) * T + 1e-9][-1])
        sim.advance(u, T)
        y, _ = sim.measure()
        kf.step(u, y)
        xt = sim.state
        true_p = np.r_[xt[full.idx_p_junction], full.regulator_pressures(xt)]
        est_p = np.r_[kf.x[MODEL.n_outputs + 1], kf.x[MODEL.regulator_pressure_indices]]
        std_p = kf.std()[np.r_[MODEL.n_outputs + 1, MODEL.regulator_pressure_indices]]
        rows.append((k * T, kf.x[:3] - full.measured_flows(xt), est_p, true_p, std_p))
    return rows


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_accuracy_on_the_full_nonlinear_plant(seed):
    rows = [r for r in _run_full_plant(seed) if r[0] >= 1.0]
    flow_err = np.array([r[1] for r in rows])
    rms = np.sqrt(np.mean(flow_err ** 2, axis=0))
    assert np.all(rms < 0.5e-10), f"flow RMS errors {rms} m^3/s"
    # The pressures are not measured: they are inferred through the flows, so
    # the flow-meter noise (1e-10 m^3/s through ~3e12 Pa s/m^3 of line
    # resistance, ~300 Pa per sample) bounds them, not the model mismatch (the
    # full and simplified models agree to ~0.1 % here, see beta=1e-6 in
    # scripts/kalman_beta_study.py).  With beta = 1e-4 the filter's own std of
    # P_reg is ~145 Pa: every error stays inside 3 of its sigmas, and the RMS
    # error is within 5 % of the RMS pressure.  Pointwise 5 % fails only right
    # after steps to ~3 kPa (peaks ~190 Pa).
    est = np.array([r[2] for r in rows])
    true = np.array([r[3] for r in rows])
    std = np.array([r[4] for r in rows])
    err = est - true
    rel_rms = np.sqrt(np.mean(err ** 2, axis=0) / np.mean(true ** 2, axis=0))
    assert np.all(rel_rms < 0.05), f"RMS pressure errors {rel_rms} of RMS (P_M, P_reg)"
    assert np.all(np.abs(err) < 3 * std), \
        f"pressure errors up to {np.max(np.abs(err) / std, axis=0)} sigma (P_M, P_reg)"


# ----------------------------------------------------------------- long runs
def test_24_hours_keep_p_symmetric_positive_definite_and_bounded():
    """
    24 h at 10 Hz = 864000 steps, through the core's own step(), with one
    measurement in 37 missing (predict only).

    The covariance recursion does not depend on the data, so the sequence of
    ``P`` is a deterministic function of (phase in the dropout pattern, P).  In
    floating point it becomes exactly periodic after a few hundred steps; once a
    (phase, P) pair repeats bit for bit, every later P is a repeat, so checking
    all states up to the first repeat checks all 864000 (scripts/
    kalman_beta_study.py --long-run also runs the full count with data).
    """
    total, dropout = 864_000, 37
    kf = _paper_filter()
    u, y = np.zeros(3), np.zeros(3)
    seen: dict[bytes, int] = {}
    trace_max = 0.0
    for k in range(total):
        kf.step(u, None if k % dropout == dropout - 1 else y)
        assert is_symmetric_positive_definite(kf.p), f"P lost definiteness at step {k}"
        trace_max = max(trace_max, float(np.trace(kf.p)))
        key = (k % dropout).to_bytes(2, "little") + kf.p.tobytes()
        if key in seen:
            first, period = seen[key], k - seen[key]
            break
        seen[key] = k
    else:
        first = period = None
    assert first is not None, "no exact cycle: run the full count in the script"
    assert first < 10_000 and period % dropout == 0
    # the map is deterministic: replaying one period from the repeated P gives it again
    p_cycle = kf.p.copy()
    for j in range(period):
        kf.step(u, None if (k + 1 + j) % dropout == dropout - 1 else y)
    assert np.array_equal(kf.p, p_cycle)
    # bounded: by monotonicity of the Riccati map, no P in the cycle exceeds the
    # stationary prior propagated once more (a dropout followed by a predict)
    k_inf = _dare_gain(DISCRETE.f, DISCRETE.h_meas, kf.q, kf.r)
    ref = _paper_filter()
    _converged_gain(ref)                       # stationary posterior
    np.testing.assert_allclose(ref.gain, k_inf, rtol=1e-6, atol=0)
    ref.predict(u)
    ref.predict(u)
    bound = np.diag(ref.p) * (1 + 1e-9)
    for j in range(period):
        kf.step(u, None if (k + 1 + j) % dropout == dropout - 1 else y)
        assert np.all(np.diag(kf.p) <= bound)
    assert np.isfinite(trace_max)
    assert np.all(kf.std()[:3] < 1e-10)        # flows: better than one meter reading


# ----------------------------------------------------------------- API behaviour
def test_predict_only_step_grows_the_covariance_and_clears_the_innovation():
    a, b = _paper_filter(), _paper_filter()
    u = np.array([1000.0, 2000.0, 3000.0])
    for _ in range(20):
        a.step(u, np.zeros(3))
        b.step(u, np.zeros(3))
    x_pred = DISCRETE.f @ a.x + DISCRETE.g @ u
    a.step(u, None)
    b.predict(u)
    np.testing.assert_allclose(a.x, x_pred, rtol=1e-12, atol=1e-300)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.p, b.p)
    assert a.last_innovation is None and np.isnan(a.last_nis)
    c = _paper_filter()
    for _ in range(21):
        c.step(u, np.zeros(3))
    assert np.all(np.diag(a.p) >= np.diag(c.p)) and np.trace(a.p) > np.trace(c.p)


def test_set_noise_takes_effect_at_the_next_step():
    kf = _paper_filter()
    for _ in range(10):
        kf.step(np.zeros(3), np.zeros(3))
    x, p = kf.x.copy(), kf.p.copy()
    q_new = paper_process_noise(MODEL, 1e-2)
    kf.set_noise(q_new, np.eye(3) * 4e-20)
    np.testing.assert_array_equal(kf.x, x)              # nothing else changed
    np.testing.assert_array_equal(kf.p, p)
    kf.predict(np.zeros(3))
    expected = DISCRETE.f @ p @ DISCRETE.f.T + q_new
    np.testing.assert_allclose(np.diag(kf.p), np.diag(expected), rtol=1e-12)


def test_invalid_set_noise_changes_nothing():
    kf = _paper_filter()
    q, r = kf.q, kf.r
    with pytest.raises(ValueError, match="R .* diagonal must be > 0"):
        kf.set_noise(paper_process_noise(MODEL, 1e-2), np.array([1e-20, -1e-20, 1e-20]))
    np.testing.assert_array_equal(kf.q, q)
    np.testing.assert_array_equal(kf.r, r)


def test_reset_restores_the_prior():
    kf = _paper_filter()
    kf.step(np.full(3, 5e3), np.full(3, 1e-9))
    x0 = np.arange(13.0)
    kf.reset(x0, initial_covariance(MODEL, 4e-18, 1e6))
    np.testing.assert_array_equal(kf.x, x0)
    np.testing.assert_array_equal(np.diag(kf.p)[:4], 4e-18)
    assert kf.gain is None and kf.last_innovation is None and kf.steps == 0


def test_nis_is_the_normalised_innovation():
    kf = _paper_filter()
    kf.step(np.zeros(3), np.zeros(3))
    p_prior = DISCRETE.f @ kf.p @ DISCRETE.f.T + kf.q
    x_prior = DISCRETE.f @ kf.x
    y = np.array([1e-10, -2e-10, 3e-10])
    kf.step(np.zeros(3), y)
    nu = y - DISCRETE.h_meas @ x_prior
    s = DISCRETE.h_meas @ p_prior @ DISCRETE.h_meas.T + kf.r
    np.testing.assert_allclose(kf.last_innovation, nu, rtol=1e-9)
    assert kf.last_nis == pytest.approx(float(nu @ np.linalg.solve(s, nu)), rel=1e-9)


@pytest.mark.parametrize("call, match", [
    (lambda kf: kf.step(np.zeros(2), np.zeros(3)),
     r"u must have shape \(3,\) \(pressure references"),
    (lambda kf: kf.step(np.array([0.0, np.nan, 0.0]), np.zeros(3)), r"u must be finite"),
    (lambda kf: kf.step(np.zeros(3), np.zeros(4)), r"y must have shape \(3,\)"),
    (lambda kf: kf.step(np.zeros(3), np.array([0.0, np.inf, 0.0])), r"y must be finite"),
    (lambda kf: kf.update(np.zeros((3, 1))), r"y must have shape \(3,\)"),
    (lambda kf: kf.reset(np.zeros(12)), r"x0 must be 13 finite values"),
    (lambda kf: kf.reset(p0=np.ones(13) * -1.0), r"P0 .* must be > 0"),
    (lambda kf: kf.reset(p0=np.ones((13, 13))), r"P0 .* positive definite"),
    (lambda kf: kf.set_noise(np.eye(12), np.eye(3)), r"Q .* must be \(13, 13\)"),
    (lambda kf: kf.set_noise(np.triu(np.ones((13, 13))), np.eye(3)), r"Q .* symmetric"),
    (lambda kf: kf.set_noise(np.diag(np.ones(13)), np.zeros((3, 3))),
     r"R .* positive diagonal"),
])
def test_bad_inputs_raise_and_change_nothing(call, match):
    kf = _paper_filter()
    kf.step(np.full(3, 1e3), np.full(3, 1e-10))
    x, p = kf.x.copy(), kf.p.copy()
    with pytest.raises(ValueError, match=match):
        call(kf)
    np.testing.assert_array_equal(kf.x, x)
    np.testing.assert_array_equal(kf.p, p)


@pytest.mark.parametrize("f, g, h, match", [
    (np.eye(3)[:2], np.zeros((3, 1)), np.eye(3), "F must be square"),
    (np.eye(3), np.zeros((2, 1)), np.eye(3), r"model G must have shape \(3, m\)"),
    (np.eye(3), np.zeros((3, 1)), np.eye(2), r"model h_meas must have shape \(p, 3\)"),
    (np.eye(3) * np.nan, np.zeros((3, 1)), np.eye(3), "model F has non-finite entries"),
])
def test_bad_models_are_rejected(f, g, h, match):
    with pytest.raises(ValueError, match=match):
        KalmanFilter(DiscreteModel(f=f, g=g, h_ctrl=h, dt=0.1, state_names=("a", "b", "c")),
                     np.eye(3),
                     np.eye(h.shape[0]))


def test_singular_default_p0_asks_for_an_explicit_one():
    q = np.diag(np.r_[0.0, np.ones(12)])
    with pytest.raises(ValueError, match="pass p0 explicitly"):
        KalmanFilter(DISCRETE, q, np.eye(3) * 1e-20)
    KalmanFilter(DISCRETE, q, np.eye(3) * 1e-20, p0=initial_covariance(MODEL))


def test_spd_check_is_scale_free():
    p = initial_covariance(MODEL)                     # entries 1e-18 .. 1e8
    assert is_symmetric_positive_definite(p)
    bad = p.copy()
    bad[0, 1] = bad[1, 0] = 2e-18                     # correlation 2: indefinite
    assert not is_symmetric_positive_definite(bad)
    asym = p.copy()
    asym[0, 1] = 1e-19
    assert not is_symmetric_positive_definite(asym)
    assert not is_symmetric_positive_definite(-p)
