"""
The measurement gate core: bounds, stamp and innovation tests, the run of
rejections that makes ERROR, re-acquisition, the chi-square threshold against
closed forms, the false-rejection rate on data of the filter's own model and
on the full nonlinear plant, the parameters' conversion, and the error paths.
"""

import re
from pathlib import Path

import numpy as np
import pytest
from microflu_estimator import gate as gt
from microflu_estimator.gate import GateSettings, MeasurementGate, nis_threshold
from microflu_estimator.kalman import (KalmanFilter, initial_covariance,
                                       paper_measurement_noise, paper_process_noise)
from microflu_estimator.kalman_params import TABLE, gate_settings
from microflu_plant.bench import load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.simplified_model import SimplifiedModel
from microflu_plant.simulator import SimulatedBench

BENCH_FILE = Path(__file__).resolve().parents[4] / "config" / "bench.yaml"
BENCH = load_bench(BENCH_FILE)
MODEL = SimplifiedModel(BENCH)
T = 0.1
DISCRETE = MODEL.discretize(T)
from microflu_common.units import M3_S_PER_UL_S as UL  # noqa: E402 (m^3/s per uL/s)
from microflu_common.units import NS_PER_S as S  # noqa: E402 (ns per s)


def _gate(**kw) -> MeasurementGate:
    base = dict(flow_range_m3_s=16.7 * UL, flow_tolerance_m3_s=1.0 * UL, nis_max=30.0,
                stamp_tolerance_ns=S, error_run=3)
    base.update(kw)
    return MeasurementGate(GateSettings(**base))


def _filter(beta=1e-4) -> KalmanFilter:
    return KalmanFilter(DISCRETE, paper_process_noise(MODEL, beta),
                        paper_measurement_noise(MODEL), p0=initial_covariance(MODEL))


# ----------------------------------------------------------------- bounds, stamp
@pytest.mark.parametrize("y_ul, match", [
    ([1.0, 2.0, 1e12], "line 3 reads 1e\\+12 uL/s, outside the meter's range \\+-16.7 uL/s"),
    ([1.0, -5.0, 3.0], "line 2 reads -5 uL/s, below -1 uL/s"),
    ([-17.0, 2.0, 3.0], "line 1 reads -17 uL/s, outside the meter's range"),
])
def test_out_of_range_and_backward_flows_are_implausible(y_ul, match):
    reason = _gate().bounds_plausible(np.array(y_ul) * UL)
    assert re.search(match, reason), reason


def test_readings_inside_the_range_and_the_tolerance_pass():
    g = _gate()
    assert g.bounds_plausible(np.array([16.7, -1.0, 0.0]) * UL) == ""
    assert g.bounds_plausible(np.array([16.8, 0.0, 0.0]) * UL) != ""
    assert g.bounds_plausible(np.array([0.0, -1.01, 0.0]) * UL) != ""


@pytest.mark.parametrize("stamp_ns, now_ns, ok", [
    (100 * S, 100 * S, True), (101 * S, 100 * S, True), (99 * S, 100 * S, True),
    (101 * S + 1, 100 * S, False), (99 * S - 1, 100 * S, False),
    (10**6 * S, 100 * S, False), (10**6 * S, 0, True),     # clock 0: not started
])
def test_on_the_clock_stamps_beyond_the_tolerance_are_implausible(stamp_ns, now_ns, ok):
    g = _gate()
    assert g.stamp_plausible(99_900_000_000, 99_900_000_000) == "" and g.time_base == "clock"
    reason = g.stamp_plausible(stamp_ns, now_ns)
    assert (reason == "") == ok, reason
    if not ok:
        assert ("ahead of" if stamp_ns > now_ns else "behind") + " the clock" in reason


def test_a_stream_on_its_own_time_base_is_only_checked_for_jumps_ahead():
    """
    A simulated bag (stamps from 5 s) replayed at 10x into a filter on the
    wall clock: every sample plausible, pauses included; a stamp 1e6 s ahead
    is not, and the stream after it is again; a restart (stamps back) is the
    timeline's business.
    """
    g, wall = _gate(), 1_797_000_000 * S
    assert g.stamp_plausible(5 * S, wall) == "" and g.time_base == "stream"
    stamp = 5 * S
    for k in range(50):                        # 10x: 0.1 s of stamps per 10 ms of clock
        stamp, wall = stamp + S // 10, wall + S // 100
        assert g.stamp_plausible(stamp, wall) == ""
    wall += 100 * S                            # the replay paused for 100 s
    stamp += S // 10
    assert g.stamp_plausible(stamp, wall) == ""
    reason = g.stamp_plausible(stamp + 10**6 * S, wall + S // 100)
    assert "is 1e+06 s ahead of the stream's time" in reason
    assert g.stamp_plausible(stamp + 2 * S // 10, wall + 2 * S // 100) == ""
    assert g.stamp_plausible(1 * S, wall + 3 * S // 100) == ""   # restart: stamps back
    g.forget_time_base()
    assert g.time_base is None
    assert g.stamp_plausible(wall, wall) == "" and g.time_base == "clock"


def test_screen_places_a_bad_stamp_on_the_sample_grid():
    g, period = _gate(), S // 10
    y = np.array([1.0, 2.0, 3.0]) * UL
    assert g.screen(y, 5 * S, 5 * S, 4_900_000_000, period) == (y, 5 * S, "", "")
    out = g.screen(y, 10**6 * S, 5_230_000_000, 5 * S, period)
    assert out[0] is None and out[1:3] == (5_200_000_000, gt.STAMP)
    assert out[3].startswith("implausible: stamp 1000000.000 s is")
    # the clock behind the last sample (it has not ticked yet): one period on
    assert g.screen(y, 10**6 * S, 4 * S, 5 * S, period)[1] == 5_100_000_000
    assert g.screen(y, 10**6 * S, 4 * S, None, period)[1] == 4 * S
    # bounds are tested first; an unreadable sample goes on as unreadable
    assert g.screen(np.array([1e3, 0, 0]), 10**6 * S, 4 * S, None, period)[2] == gt.BOUNDS
    assert g.screen(None, 4 * S, 4 * S, None, period)[2] == gt.UNREADABLE


# ----------------------------------------------------------------- NIS
def test_threshold_is_the_chi_square_quantile():
    # closed forms: 2 dof: -2 ln(1 - q); 1 dof: the two-sided normal quantile squared
    for q in (0.9, 0.999, 0.999999):
        assert nis_threshold(q, 2) == pytest.approx(-2.0 * np.log(1.0 - q), rel=1e-9)
    assert nis_threshold(0.95, 1) == pytest.approx(1.959963984540054 ** 2, rel=1e-9)
    assert nis_threshold(0.999, 3) == pytest.approx(16.266, abs=1e-3)   # printed tables
    assert nis_threshold(1.0, 3) == np.inf


@pytest.mark.parametrize("q, dim, match", [
    (0.0, 3, "nis_gate_quantile must be in \\(0, 1\\]"), (1.5, 3, "must be in"),
    (0.99, 0, "dimension must be >= 1")])
def test_bad_threshold_arguments_are_rejected(q, dim, match):
    with pytest.raises(ValueError, match=match):
        nis_threshold(q, dim)


def test_innovation_nis_is_the_nis_the_update_reports():
    rng = np.random.default_rng(3)
    kf = _filter()
    kf.update(np.array([1.0, 2.0, 3.0]) * UL)
    for _ in range(20):
        kf.predict(rng.uniform(0, 1e4, 3))
        y = DISCRETE.h_meas @ kf.x + rng.normal(0, 3e-10, 3)
        x_before, p_before = kf.x.copy(), kf.p.copy()
        nis = kf.innovation_nis(y)
        assert np.array_equal(kf.x, x_before) and np.array_equal(kf.p, p_before)
        kf.update(y)
        assert nis == pytest.approx(kf.last_nis, rel=1e-9)


def test_step_rejects_updates_or_reacquires():
    u, y0 = np.full(3, 5000.0), np.array([1.0, 2.0, 3.0]) * UL
    kf, ref, g = _filter(), _filter(), _gate(nis_max=30.0, error_run=2)
    kf.update(y0)
    ref.update(y0)
    # a plausible sample is the plain filter step, bit for bit
    assert g.step(kf, u, y0, initial_covariance(MODEL)) == "accept"
    ref.step(u, y0)
    assert np.array_equal(kf.x, ref.x) and np.array_equal(kf.p, ref.p)
    assert g.settle("", "") == "" and g.run == 0
    # an outlier inside the range is predicted over
    outlier = y0 + np.array([10.0, 0.0, 0.0]) * UL
    assert g.step(kf, u, outlier, initial_covariance(MODEL)) == "reject"
    ref.predict(u)
    assert np.array_equal(kf.x, ref.x) and np.array_equal(kf.p, ref.p)
    assert g.settle("", "") == gt.NIS and g.rejected[gt.NIS] == 1
    assert g.nis_rejected_max > 30.0 and g.last_reason.startswith("implausible: NIS")
    # a bounds rejection screened earlier counts as such
    g.step(kf, u, None, initial_covariance(MODEL))
    assert g.settle(gt.BOUNDS, "implausible: range") == gt.BOUNDS and g.in_error
    # in ERROR, an outlier that persists is taken as the truth: widened, used
    assert g.step(kf, u, outlier, initial_covariance(MODEL)) == "reacquire"
    assert g.settle("", "") == "" and g.reacquisitions == 1 and not g.in_error
    assert abs(kf.x[0] - outlier[0]) < 1.0 * UL       # the filter followed the meter
    assert g.longest_run == 2


def test_a_sustained_model_mismatch_resynchronises_with_warn_not_error():
    # the meters read 20 % above what the model predicts, every sample: each
    # one fails the innovation test, a run that is the model's, not a meter's
    u = np.full(3, 5000.0)
    kf, g = _filter(), _gate(nis_max=30.0, error_run=5, resync_run=2)
    for _ in range(50):                       # converged on a rig the model fits
        kf.predict(u)
        kf.update(DISCRETE.h_meas @ kf.x)
    verdicts = []
    for _ in range(12):
        verdicts.append(g.step(kf, u, 1.2 * (DISCRETE.h_meas @ kf.x) + 2.0 * UL,
                               initial_covariance(MODEL)))
        g.settle("", "")
        assert not g.in_error
    # two predicted over, one re-synchronisation, then used as without the test
    assert verdicts[:3] == ["reject", "reject", "resync"] and g.mismatch
    assert set(verdicts[3:]) <= {"mismatch", "accept"} and "mismatch" in verdicts[3:]
    assert g.resyncs == 1 and g.mismatch_samples == verdicts.count("mismatch")
    assert g.reacquisitions == 0 and g.total_rejected == 2
    level, text = g.health()
    assert level == 1 and text.startswith(f"model mismatch: {g.resyncs + g.mismatch_samples} "
                                          "samples used although the model could not")
    assert "re-synchronised 1 times after 2 in a row" in text
    assert g.values()["resyncs"] == 1 and g.values()["mismatch"] is True
    assert g.health()[0] == 1                 # WARN while in mismatch, nothing new
    # the rig is the model's again: error_run consistent samples end the mismatch
    for _ in range(4):
        g.accept()
        assert g.mismatch
    g.accept()
    assert not g.mismatch and g.health() is None
    # a run with a bounds rejection in it is a meter's: it reaches ERROR
    g = _gate(error_run=3, resync_run=2)
    g.reject(gt.NIS, "n", 100.0)
    g.reject(gt.BOUNDS, "b")
    assert g.nis_run == 0
    assert g.nis_verdict(1e6) == "reject"
    g.reject(gt.NIS, "n", 1e6)
    assert g.in_error and g.health()[0] == 2


def test_the_window_threshold_is_the_chi_square_quantile_of_the_mean():
    # the mean of W chi-square(p) variables is chi-square(p W) / W
    from scipy.stats import chi2
    s = _gate(n_flows=3, nis_quantile=0.999, consistency_window=20).settings
    assert s.window_nis_max() == pytest.approx(chi2.ppf(0.999, 60) / 20, rel=1e-12)
    assert _gate(n_flows=3, nis_quantile=0.999).settings.window_nis_max() == float("inf")
    assert _gate(n_flows=3, consistency_window=20).settings.window_nis_max() == float("inf")


def _feed(g, nis_values):
    """The gate's decisions on a stream of flow NIS values (no filter needed)."""
    verdicts = []
    for nis in nis_values:
        g.observe_nis(nis)
        v = g.nis_verdict(nis)
        verdicts.append(v)
        if v == "reject":
            g.reject(gt.NIS, g.nis_reason(nis), nis)
        else:
            g.accept(v)
    return verdicts


def test_a_slight_mismatch_is_caught_by_the_window_not_by_a_run():
    """
    A model a little off: the NIS is a non-central chi-square (3 dof,
    non-centrality 6, mean 9) that crosses the gate (16.27, the 0.999
    quantile) one sample in ten, never six times in a row here.  Without the window
    those samples are rejected for good, one side's tail (a bias); with it
    the first crossing after a full inconsistent window re-synchronises and
    every later sample is used, however many pass the test in a row.
    """
    rng = np.random.default_rng(3)
    nis = rng.noncentral_chisquare(3, 6.0, size=400)
    base = dict(nis_max=nis_threshold(0.999, 3), error_run=10, resync_run=6, n_flows=3,
                nis_quantile=0.999)
    off = _feed(_gate(**base), nis)
    assert off.count("reject") > 25 and "resync" not in off and "mismatch" not in off
    g = _gate(**base, consistency_window=20)
    on = _feed(g, nis)
    first = on.index("resync")
    assert first >= 19 and set(on[:first]) <= {"accept", "reject"}
    assert "reject" not in on[first:] and g.mismatch and g.resyncs == 1
    # the rig fits again (central chi-square): the window clears, the mismatch ends
    _feed(g, rng.chisquare(3, size=60))
    assert not g.mismatch and g.total_rejected == on.count("reject")


def test_a_consistent_filter_never_fails_the_window():
    rng = np.random.default_rng(4)
    g = _gate(nis_max=nis_threshold(0.999999, 3), error_run=10, resync_run=6, n_flows=3,
              nis_quantile=0.999999, consistency_window=50)
    verdicts = _feed(g, rng.chisquare(3, size=20000))
    assert set(verdicts) == {"accept"} and not g.mismatch


def test_without_resynchronisation_a_mismatch_reaches_error():
    u = np.full(3, 5000.0)
    kf, g = _filter(), _gate(nis_max=30.0, error_run=3)      # resync_run 0: off
    for _ in range(50):
        kf.predict(u)
        kf.update(DISCRETE.h_meas @ kf.x)
    for _ in range(3):
        g.step(kf, u, 1.2 * (DISCRETE.h_meas @ kf.x) + 2.0 * UL, initial_covariance(MODEL))
        g.settle("", "")
    assert g.in_error and g.resyncs == 0


def test_a_run_of_rejections_is_error_and_a_used_sample_ends_it():
    g = _gate(error_run=3)
    levels = []
    for kind in (gt.BOUNDS, gt.STAMP, gt.UNREADABLE):
        g.reject(kind, f"because {kind}")
        levels.append(g.health())
    assert [lv[0] for lv in levels] == [1, 1, 2]
    assert levels[2][1] == ("3 consecutive measurements rejected, no estimate published: "
                            "because unreadable")
    assert g.health()[0] == 2                 # still in ERROR, nothing new
    g.accept()
    assert not g.in_error and g.health() is None
    assert g.total_rejected == 3 and g.values()["rejection_run_longest"] == 3
    with pytest.raises(ValueError, match="unknown rejection kind 'nan', expected one of"):
        g.reject("nan", "")


@pytest.mark.parametrize("kw, match", [
    (dict(flow_range_m3_s=0.0), "need flow_range > 0 and flow_tolerance >= 0"),
    (dict(flow_tolerance_m3_s=-1e-9), "need flow_range > 0"),
    (dict(nis_max=0.0), "nis_max must be > 0"),
    (dict(stamp_tolerance_ns=0), "need stamp_tolerance_ns > 0 and error_run >= 1"),
    (dict(error_run=0), "error_run >= 1"),
    (dict(error_run=3, resync_run=3),
     r"resync_run must be 0 \(off\) or in \[1, error_run - 1\] = \[1, 2\]"),
    (dict(resync_run=-1), "resync_run must be 0"),
    (dict(consistency_window=-1), r"consistency_window must be >= 0 samples \(0 = off\), got -1"),
])
def test_bad_settings_are_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        _gate(**kw)


def test_parameters_convert_to_si():
    values = TABLE.defaults(BENCH)
    values.update(flow_range_ul_s=20.0, flow_tolerance_ul_s=0.5, nis_gate_quantile=0.999,
                  stamp_tolerance_s=0.25, rejection_error_count=7, pressure_margin_pa=5000.0,
                  nis_resync_count=2)
    s = gate_settings(MODEL, values)
    lim = BENCH.limits
    assert s == GateSettings(20.0 * UL, 0.5 * UL, nis_threshold(0.999, 3), S // 4, 7, 3,
                             (lim.pressure_min_pa - 5000.0, lim.pressure_max_pa + 5000.0), 0.999,
                             2, 50)
    values.update(nis_resync_count=7)
    with pytest.raises(ValueError, match=r"nis_resync_count \(7\) must be 0 \(off\) or below "
                                         r"rejection_error_count \(7\)"):
        gate_settings(MODEL, values)
    assert s.pressure_nis_max(2) == pytest.approx(nis_threshold(0.999, 2))


# ----------------------------------------------------------------- false rejections
def test_false_rejection_rate_on_the_filters_own_model_is_the_quantiles():
    """
    Data of the filter's own model with noises Q, R: the NIS is chi-square
    with 3 dof, so a 0.99 gate rejects 1 % of the samples (binomial, 20000
    samples: std 0.07 %) and the default 1 - 1e-6 gate none.
    """
    rng = np.random.default_rng(11)
    kf = _filter()
    chol_q = np.sqrt(np.diag(kf.q))
    x = rng.normal(0.0, np.sqrt(np.diag(kf.p)))
    kf.update(DISCRETE.h_meas @ x + rng.normal(0, 1e-10, 3))
    loose, default = _gate(nis_max=nis_threshold(0.99, 3)), nis_threshold(0.999999, 3)
    u, rejected_default, n = np.zeros(3), 0, 20000
    for k in range(n):
        if k % 50 == 0:
            u = rng.uniform(0, 1e4, 3)
        x = DISCRETE.f @ x + DISCRETE.g @ u + chol_q * rng.normal(size=MODEL.n_states)
        y = DISCRETE.h_meas @ x + rng.normal(0, 1e-10, 3)
        kf.predict(u)
        nis = kf.innovation_nis(y)
        rejected_default += nis > default
        if loose.nis_verdict(nis) == "reject":
            loose.reject(gt.NIS, "")
        else:
            loose.accept()
        kf.update(y)               # the filter itself is not gated here
    assert abs(loose.rejected[gt.NIS] / n - 0.01) < 0.003
    assert rejected_default == 0


def test_no_false_rejection_on_the_full_plant_with_steps():
    """
    The full nonlinear plant (the paper's meter noise, 0.1 uL/s), random
    0-12 kPa references every 3 s for 600 s (harsher than any of the paper's
    experiments: transient backflow down to -1.3 uL/s), through the default
    gate: not one sample rejected (model mismatch and steps included).
    """
    values = TABLE.defaults(BENCH)
    g = MeasurementGate(gate_settings(MODEL, values))
    sim = SimulatedBench(FullModel(BENCH), noise_std_m3_s=1e-10, seed=4)
    rng = np.random.default_rng(4)
    kf = _filter(values["beta"])
    y, _ = sim.measure()
    kf.update(y)
    u, nis_max = np.zeros(3), 0.0
    for k in range(6000):
        if k % 30 == 0:
            u = rng.uniform(0.0, 12000.0, 3)
        sim.advance(u, T)
        y, _ = sim.measure()
        y, _, kind, _ = g.screen(y, k * S // 10, k * S // 10, None, S // 10)
        g.step(kf, u, y, initial_covariance(MODEL))
        nis_max = max(nis_max, kf.last_nis)
        g.settle(kind, "")
    assert g.total_rejected == 0, (g.rejected, g.last_reason)
    assert nis_max < g.settings.nis_max
