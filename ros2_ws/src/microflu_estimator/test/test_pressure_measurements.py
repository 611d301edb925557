"""Regulator pressure read-backs in the filter, the gate's pressure part, the
adoption of published regulator models and the start-up status (no rclpy)."""

from pathlib import Path

import numpy as np
import pytest
from microflu_common.regulator_model import RegulatorModel
from microflu_estimator import gate as gt
from microflu_estimator import status as st
from microflu_estimator.adoption import (ModelAdopter, adapted_model, bench_regulator_models,
                                         map_estimate, rebuild, regulator_blocks)
from microflu_estimator.kalman import is_symmetric_positive_definite
from microflu_estimator.kalman_params import TABLE, build_filter, tuning
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

BENCH = load_bench(Path(__file__).resolve().parents[4] / "config" / "bench.yaml")
MODEL = SimplifiedModel(BENCH)
N, T = BENCH.n_lines, 0.1
REG = MODEL.regulator_pressure_indices


def _values(**changes):
    v = TABLE.defaults(BENCH)
    v.update(changes)
    return TABLE.check(v, N)


def _filters(**changes):
    """(flows-only, with read-backs) filters of the same tuning."""
    off = build_filter(MODEL, tuning(MODEL, _values(use_pressure_measurements=False, **changes)), T)
    on = build_filter(MODEL, tuning(MODEL, _values(use_pressure_measurements=True, **changes)), T)
    return off, on


def _run(kfs, steps, y_of, u=np.array([5e3, 4e3, 3e3])):
    for k in range(steps):
        for kf in kfs:
            kf.predict(u)
            kf.update(y_of(kf, k))


# ----------------------------------------------------------------- the filter
def test_nan_read_backs_give_exactly_the_flows_only_update():
    """Oracle: the flows-only filter, to the last bit (same rows, same arithmetic)."""
    off, on = _filters()
    rng = np.random.default_rng(1)
    for k in range(30):
        q = 1e-9 * (1 + 0.1 * k) + rng.normal(0, 1e-10, N)
        u = rng.uniform(0, 1e4, N)
        for kf in (off, on):
            kf.predict(u)
        off.update(q)
        on.update(np.r_[q, [np.nan] * N])
        np.testing.assert_array_equal(on.x, off.x)
        np.testing.assert_array_equal(on.p, off.p)
        assert on.last_nis == off.last_nis and on.nis_of(range(N))[1] == N
        assert on.nis_of(range(N))[0] == pytest.approx(off.last_nis, rel=1e-12)
        assert np.isnan(on.nis_of(range(N, 2 * N))[0])


def test_some_nan_read_backs_use_the_others_per_line():
    _, on = _filters()
    q = np.full(N, 1e-9)
    on.predict(np.zeros(N))
    on.update(np.r_[q, 4000.0, np.nan, 3000.0])
    assert list(on.last_rows) == [0, 1, 2, 3, 5]
    assert np.isnan(on.last_innovation[4]) and on.nis_of(range(N, 2 * N))[1] == 2


def test_a_steady_read_back_pulls_the_regulator_estimate():
    """The rig at rest under references p (flows and read-backs consistent),
    the filter told u = p / 2 (a regulator gain of 2 it does not know): the
    read-backs pull P_reg to p within 5 % (the model pulls each step), while the flows-only filter stays
    several times further off, nearer its model's p / 2."""
    off, on = _filters()
    p = np.array([1e4, 2e4, 5e3])
    q = MODEL.steady_state(p)[:N]
    _run((off, on), 200, lambda kf, k: q if kf.n_outputs == N else np.r_[q, p], u=p / 2)
    err_on, err_off = np.abs(on.x[REG] - p), np.abs(off.x[REG] - p)
    assert np.all(err_on < 0.05 * p), err_on
    assert np.all(err_off > 5 * err_on), (err_off, err_on)


def test_read_backs_lower_the_regulator_state_covariance():
    """Information form: more measurements -> P_on <= P_off on the regulator
    pressures (strictly, by orders of magnitude after a while)."""
    off, on = _filters()
    _run((off, on), 100, lambda kf, k: (np.zeros(N) if kf.n_outputs == N
                                        else np.r_[np.zeros(N), np.full(N, 5e3)]))
    var_off, var_on = np.diag(off.p)[REG], np.diag(on.p)[REG]
    assert np.all(var_on < var_off / 5.0)
    assert np.all(var_on < 2500.0)                        # below the read-back's own variance
    assert is_symmetric_positive_definite(on.p)


def test_nan_in_a_required_row_and_inf_anywhere_are_refused():
    off, on = _filters()
    off.predict(np.zeros(N))
    with pytest.raises(ValueError, match="y must be finite"):
        off.update(np.array([1e-9, np.nan, 1e-9]))
    with pytest.raises(ValueError, match="y must be finite"):
        on.update(np.r_[np.zeros(N), np.inf, 0.0, 0.0])


# ----------------------------------------------------------------- the gate
def _gate(values=None):
    return gt.MeasurementGate(tuning(MODEL, values or _values(use_pressure_measurements=True)).gate)


def test_absurd_read_backs_are_dropped_the_flows_kept():
    g = _gate()
    lim = BENCH.limits
    y = np.r_[np.full(N, 1e-9), 5e3, lim.pressure_max_pa + 30001.0, -1e6]
    out, _, kind, _ = g.screen(y, 0, 0, None, 10**8)
    assert kind == "" and np.isnan(out[N + 1]) and np.isnan(out[N + 2]) and out[N] == 5e3
    assert g.pressure_rejected["bounds"] == 1 and "line 2 pressure read-back" in \
        g.last_pressure_reason
    assert g.health()[0] == 1 and g.run == 0


def test_pressure_nis_gate_uses_the_number_of_read_backs():
    """A read-back 10 kPa off the prediction is dropped by its own chi-square
    test (dimension = read-backs measured), the flows are used."""
    g = _gate()
    _, on = _filters()
    s = g.settings
    assert s.pressure_nis_max(1) < s.pressure_nis_max(2) < s.pressure_nis_max(3)
    assert s.pressure_nis_max(1) == pytest.approx(gt.nis_threshold(0.999999, 1))
    on.predict(np.zeros(N))
    on.update(np.zeros(2 * N))
    verdict = g.step(on, np.zeros(N), np.r_[np.zeros(N), 1e5, np.nan, np.nan], on.p)
    assert verdict == "accept" and g.pressure_rejected["nis"] == 1
    assert "1 read-backs" in g.last_pressure_reason and list(on.last_rows) == [0, 1, 2]


def test_flows_rejected_by_nis_still_update_with_the_read_backs():
    g = _gate()
    _, on = _filters()
    on.predict(np.zeros(N))
    on.update(np.zeros(2 * N))
    verdict = g.step(on, np.zeros(N), np.r_[np.full(N, 5e-9), np.full(N, 10.0)], on.p)
    assert verdict == "reject" and list(on.last_rows) == [3, 4, 5]


def test_read_back_orders_by_name_and_marks_missing():
    p, why = gt.read_back([3.0, 1.0, float("nan")], ["line_3", "line_1", "line_2"],
                          BENCH.line_names)
    assert why == "" and p[0] == 1.0 and np.isnan(p[1]) and p[2] == 3.0
    assert np.isnan(gt.read_back([], [], BENCH.line_names)[0]).all()
    p, why = gt.read_back([1.0, 2.0], [], BENCH.line_names)
    assert np.isnan(p).all() and "expected 0 or 3" in why


# ----------------------------------------------------------------- adoption
def test_adapted_model_with_unit_gain_is_the_files_and_gain_scales_the_input():
    same = adapted_model(BENCH, bench_regulator_models(BENCH))
    np.testing.assert_array_equal(same.a, MODEL.a)
    np.testing.assert_array_equal(same.b, MODEL.b)
    models = bench_regulator_models(BENCH)
    models[1] = RegulatorModel(0.9, models[1].coefficients)
    scaled = adapted_model(BENCH, models)
    u = np.array([1e4, 1e4, 1e4])
    np.testing.assert_allclose(scaled.steady_state(u)[REG], [1e4, 9e3, 1e4], rtol=1e-9)


def test_adoption_with_an_order_change_maps_the_states():
    """Line 1: 3rd -> 2nd order, line 2: 2nd -> 3rd.  Flows, q_out, p_junction,
    the common derivatives keep estimate and covariance; line 1's P restarts
    from its read-back; line 2's new P'' starts at 0 with P0's variance."""
    _, on = _filters()
    _run((on,), 40, lambda kf, k: np.r_[np.full(N, 1e-9), np.full(N, 5e3)])
    models = bench_regulator_models(BENCH)
    new_models = [RegulatorModel(1.0, (0.3, 0.02)), RegulatorModel(1.0, (0.28, 0.023, 5e-4)),
                  models[2]]
    a = rebuild(on, MODEL, models, new_models, _values(use_pressure_measurements=True),
                np.array([4800.0, np.nan, 5100.0]), started=True)
    old_b, new_b = regulator_blocks(MODEL), regulator_blocks(a.model)
    assert [b.size for b in new_b] == [2, 3, 3] and a.kf.n_states == N + 2 + 8
    x, p = a.kf.x, a.kf.p
    np.testing.assert_array_equal(x[:N + 2], on.x[:N + 2])
    np.testing.assert_array_equal(p[:N + 2, :N + 2], on.p[:N + 2, :N + 2])
    assert x[new_b[0][0]] == 4800.0 and p[new_b[0][0], new_b[0][0]] == 2500.0
    assert not p[new_b[0][0], :new_b[0][0]].any()
    assert x[new_b[0][1]] == on.x[old_b[0][1]]                        # P' kept
    np.testing.assert_array_equal(x[new_b[1][:2]], on.x[old_b[1]])    # line 2: no read-back
    assert x[new_b[1][2]] == 0.0 and p[new_b[1][2], new_b[1][2]] == a.tuning.p0[new_b[1][2],
                                                                                   new_b[1][2]]
    np.testing.assert_array_equal(x[new_b[2]], on.x[old_b[2]])        # unchanged line 3
    assert a.changed == (True, True, False)
    assert is_symmetric_positive_definite(p)
    a.kf.predict(np.zeros(N))
    a.kf.update(np.r_[np.full(N, 1e-9), np.full(N, 5e3)])             # and it filters on
    assert is_symmetric_positive_definite(a.kf.p)


def test_map_estimate_without_change_is_the_identity():
    _, on = _filters()
    _run((on,), 10, lambda kf, k: np.r_[np.full(N, 1e-9), np.full(N, 5e3)])
    x, p = map_estimate(MODEL, MODEL, on.x, on.p, np.eye(MODEL.n_states), [False] * N,
                        np.full(N, 1.0), [2500.0] * N)
    np.testing.assert_array_equal(x, on.x)
    np.testing.assert_allclose(p, on.p, rtol=0, atol=0)


def test_adopter_counts_refuses_and_ignores():
    _, on = _filters()
    ad = ModelAdopter(BENCH)
    files = bench_regulator_models(BENCH)
    assert ad.propose(on, MODEL, lambda: files, _values(), None, True) is None
    assert ad.unchanged == 1

    def bad():
        raise ValueError("regulator model of 'line_1': coefficients [0.1, 0.001, 1.0] are "
                         "not a stable regulator")
    with pytest.raises(ValueError, match="not a stable"):
        ad.propose(on, MODEL, bad, _values(), None, True)
    with pytest.raises(ValueError, match="tuning does not fit the new regulator orders"):
        ad.propose(on, MODEL, lambda: [RegulatorModel(1.0, (0.3,))] + files[1:],
                   _values(q_pressure_diag=[1e4] * 9), None, True)
    assert ad.refusals == 2 and ad.health()[0] == 1 and ad.health() is None
    assert ad.propose(on, MODEL, lambda: files, _values(adopt_regulator_models=False),
                      None, True) is None and ad.ignored == 1
    fast = [RegulatorModel(1.0, (0.08, 0.004, 1.25e-4))] + files[1:]
    a = ad.propose(on, MODEL, lambda: fast, _values(), None, True)
    assert a is not None and ad.adoptions == 1 and ad.models == tuple(fast)
    assert ad.values()["regulator_orders"] == [3, 2, 3] and "adopted (1 so far)" in ad.last_event


# ----------------------------------------------------------------- start-up status
def test_start_up_is_waiting_not_error():
    assert st.health(0.2, False, 0, "", (), 0.5, 2.0, 10.0) == \
        (st.OK, "waiting for first measurement")
    level, msg = st.health(5.0, False, 0, "", (), 0.5, 2.0, 10.0)
    assert level == st.WARN and "waiting for first measurement" in msg
    level, msg = st.health(11.0, False, 0, "", (), 0.5, 2.0, 10.0)
    assert level == st.ERROR and "no measurement since start" in msg
    assert st.health(3.0, True, 0, "", (), 0.5, 2.0, 10.0)[0] == st.ERROR   # a real gap
    assert st.health(0.1, True, 0, "", ((1, "x"), None), 0.5, 2.0, 10.0) == (1, "x")
