"""Excitation records from bags (identification.data): the command/measure
alignment and every refusal, each with its one clear line, through
fit_bags and the identify_fit command (exit 2, no file written)."""

from pathlib import Path

import numpy as np
import pytest

from microflu_experiments.identification import IdentificationError, fit_bags
from microflu_experiments.identification.cli import main
from microflu_experiments.identification.data import MIN_SAMPLES, held_commands
from microflu_experiments.identification.simulate import random_step_commands, \
    simulate_excitation
from microflu_experiments.inprocess_bag import LoopBag
from microflu_common.units import s_to_ns
from microflu_plant.bench import load_bench

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = CONFIG / "bench.yaml"
DT = 0.1
N = 400


@pytest.fixture(scope="module")
def clean():
    """A short, good excitation on the nominal bench: t, u, q, p."""
    bench = load_bench(BENCH)
    u = random_step_commands(bench, N, DT, seed=5)
    t, q, p, _ = simulate_excitation(bench, u, DT, seed=6)
    return t, u, q, p


def write(path, t, u, q, p, *, effort=True, commands=True, second=None, drop=()):
    names = ["line_1", "line_2", "line_3"]
    topics = ["/flow_rates"] + (["/pressure_commands"] if commands else [])
    bag = LoopBag(path, topics)
    for k, tk in enumerate(t):
        if k not in drop:
            bag.joint_state("/flow_rates", s_to_ns(tk), names, velocity=q[k],
                            effort=p[k] if effort else ())
        if commands:
            bag.joint_state("/pressure_commands", s_to_ns(tk), names, effort=u[k])
        if second is not None and k % 7 == 3:
            bag.joint_state("/pressure_commands", s_to_ns(tk), names, effort=second[k])
    bag.close()
    return path


def test_held_commands_are_the_last_stamped_at_or_before_each_sample():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    t_cmd = np.array([0.1, 0.0, 0.25])
    u_cmd = np.array([[2.0], [1.0], [3.0]])
    out = held_commands(t, t_cmd, u_cmd)
    assert out[:, 0].tolist() == [1.0, 2.0, 2.0, 3.0]
    assert np.isnan(held_commands(t, np.array([0.15]), u_cmd[:1])[:2]).all()


def test_a_good_short_bag_fits(tmp_path, clean):
    res = fit_bags([write(tmp_path / "ok", *clean)], BENCH)
    assert [r.order for r in res.regulators] == [3, 2, 3]
    assert min(res.validation_fit_pct.values()) > 90


def test_a_few_dropped_flow_messages_are_bridged(tmp_path, clean):
    """Best-effort flow_rates can lose a message under load: short runs are
    re-inserted as missing samples, the models run through them."""
    from microflu_experiments.identification.data import load_record
    drop = {50, 51, 120, 300, 301, 302}
    bag = write(tmp_path / "drops", *clean, drop=drop)
    rec = load_record(bag, ["line_1", "line_2", "line_3"])
    assert len(rec) == N and sorted(np.flatnonzero(~rec.present)) == sorted(drop)
    np.testing.assert_allclose(rec.t, clean[0], atol=1e-9)
    full = fit_bags([write(tmp_path / "full", *clean)], BENCH)
    res = fit_bags([bag], BENCH)
    for a, b in zip(res.regulators, full.regulators):
        np.testing.assert_allclose(a.coefficients, b.coefficients, rtol=0.02)
    np.testing.assert_allclose(res.hydraulics.r_line, full.hydraulics.r_line, rtol=1e-3)
    assert res.validation_fit_pct == pytest.approx(full.validation_fit_pct, abs=0.5)


def test_late_samples_of_a_busy_timer_keep_their_slot(tmp_path, clean):
    """A driver's timer on a loaded PC fires late (never early): a sample
    0.6 period late is its own slot's, not a dropped one, and the next one on
    time is not a duplicate; the fit is the same as on clean stamps."""
    from microflu_experiments.identification.data import grid_slots, load_record
    t = clean[0].copy()
    rng = np.random.default_rng(3)
    late = rng.choice(np.arange(5, N - 5), 40, replace=False)
    t[late] += DT * rng.uniform(0.3, 0.7, len(late))
    k, period, lateness = grid_slots(t)
    assert k.tolist() == list(range(N)) and period == pytest.approx(DT, rel=1e-3)
    assert lateness[late].min() > 0.2 and np.abs(np.delete(lateness, late)).max() < 0.1
    rec = load_record(write(tmp_path / "late", t, *clean[1:]), ["line_1", "line_2", "line_3"])
    assert len(rec) == N and rec.present.all()
    full = fit_bags([write(tmp_path / "full", *clean)], BENCH)
    res = fit_bags([write(tmp_path / "late2", t, *clean[1:])], BENCH)
    assert [r.order for r in res.regulators] == [r.order for r in full.regulators]
    np.testing.assert_allclose(res.hydraulics.r_line, full.hydraulics.r_line, rtol=2e-3)


def test_grid_slots_follow_a_timer_slower_than_its_median_and_see_drops():
    t = 0.10003 * np.arange(6000.0)   # 3 s behind a 0.1 s grid after 10 minutes
    t = np.delete(t, [100, 101, 4000])
    from microflu_experiments.identification.data import grid_slots
    k, period, _ = grid_slots(t)
    assert period == pytest.approx(0.10003, rel=1e-9)
    assert np.flatnonzero(np.diff(k) == 3).tolist() == [99]
    assert np.flatnonzero(np.diff(k) == 2).tolist() == [3997]
    assert (np.diff(k) >= 1).all()


def _cases(clean):
    t, u, q, p = clean
    nan_q = q.copy()
    nan_q[150:160, 1] = np.nan
    const_u = u.copy()
    const_u[:, 2] = 2.0e4
    const_p = p.copy()
    const_p[:, 0] = 3.0e4
    sat_p = p.copy()
    sat_p[100:200, 1] = 1.5e5
    low_p = p.copy()
    low_p[:, 2] = np.minimum(p[:, 2], 2.0e4)
    gap_t = t.copy()
    gap_t[200:] += 1.0
    late_u = u.copy()
    late_u[250:, 0] = late_u[250, 0]
    other_u = np.roll(u, 97, axis=0)
    short = MIN_SAMPLES - 1
    return {
        "no regulator pressure (effort) for line_1": ((t, u, q, p), {"effort": False}),
        "no 'pressure_commands' messages": ((t, u, q, p), {"commands": False}),
        "NaN gap in flow_rates.velocity (flow) of line_2 at t = 15 s (10 samples)":
            ((t, u, nan_q, p), {}),
        "no excitation on line_3: its command stays at 20000 Pa": ((t, const_u, q, p), {}),
        "constant pressure on line_1": ((t, u, q, const_p), {}),
        "saturated pressure on line_2: 25.0 % of the samples at the 150000 Pa limit":
            ((t, u, q, sat_p), {}),
        "saturated pressure on line_3: it stays at its maximum 20000 Pa": ((t, u, q, low_p), {}),
        "gap in flow_rates: 1.1 s between t = 19.9 s": ((gap_t, u, q, p), {}),
        "no excitation on line_1 in the validation part (the last 30 %)":
            ((t, late_u, q, p), {}),
        "pressure_commands has 57 stamps with different commands (first at t = 0.3 s":
            ((t, u, q, p), {"second": u + 1.0e4}),
        "the fitted model does not explain the data: validation fit line_1.pressure":
            ((t, other_u, q, p), {}),
        "gap in flow_rates: 0.7 s between t = 9.9 s and the next sample (sample period 0.1 s;"
        " samples late by less than 0.75 period, and"
        " up to 5 dropped samples in a row":
            ((t, u, q, p), {"drop": set(range(100, 106))}),
        f"too short: {short} samples": ((t[:short], u[:short], q[:short], p[:short]), {}),
    }


CASES = ["effort", "commands", "nan", "excitation", "constant", "saturated", "supply", "gap",
         "late", "two_publishers", "wrong_commands", "dropped_run", "short"]


@pytest.mark.parametrize("case", range(len(CASES)), ids=CASES)
def test_refusals_name_what_is_missing(tmp_path, clean, case):
    reason, (arrays, kw) = list(_cases(clean).items())[case]
    bag = write(tmp_path / "bad", *arrays, **kw)
    with pytest.raises(IdentificationError, match=reason.replace("(", r"\(")
                       .replace(")", r"\)").replace(".", r"\.")):
        fit_bags([bag], BENCH)


@pytest.mark.parametrize("case", [0, 3], ids=["effort", "excitation"])
def test_cli_refuses_with_one_line_exit_2_and_writes_nothing(tmp_path, clean, capsys, case):
    reason, (arrays, kw) = list(_cases(clean).items())[case]
    bag = write(tmp_path / "bad", *arrays, **kw)
    out = tmp_path / "results" / "ident"
    assert main([str(bag), "--bench", str(BENCH), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("identify_fit: ") and reason in err[0]
    assert not out.exists()
    assert not (tmp_path / "results").exists() or not any((tmp_path / "results").iterdir())


def test_cli_refuses_a_missing_bag_and_a_bad_fraction(tmp_path, clean, capsys):
    out = tmp_path / "o"
    assert main([str(tmp_path / "nothing"), "--bench", str(BENCH), "--out", str(out)]) == 2
    assert "cannot read the bag" in capsys.readouterr().err
    bag = write(tmp_path / "ok", *clean)
    assert main([str(bag), "--bench", str(BENCH), "--out", str(out),
                 "--validation-fraction", "1.5"]) == 2
    assert "validation_fraction must be in (0, 1), got 1.5" in capsys.readouterr().err
    assert not out.exists()
