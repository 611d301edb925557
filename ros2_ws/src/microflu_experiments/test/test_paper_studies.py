"""
The paper's design studies on cut-down cases (microflu_experiments.paper):
each study runs, draws its figure, and measures what its claim is about,
checked here against the constraint it imposes (an oracle independent of the
claim's own criterion).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from microflu_experiments.paper import claims, report, study_runner
from microflu_experiments.paper import studies as st

CONFIG = Path(__file__).resolve().parents[4] / "config"


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    run = study_runner.run_studies(out, CONFIG, quick=True, log=lambda *_: None)
    study_runner.preview(run, CONFIG, quick=True, log=lambda *_: None)
    return run


def test_every_study_runs_draws_and_states_its_claims(quick):
    assert not quick.errors
    assert set(quick.outcomes) == set(claims.EVALUATORS) | {"preview"}
    for study, outcome in quick.outcomes.items():
        assert outcome.rows and outcome.claims, study
        assert quick.figures[study].stat().st_size > 10_000      # a real PNG
    path = report.write(quick)
    text = path.read_text()
    for title, _, caption in report.CAPTIONS.values():
        assert title in text and caption in text
    saved = json.loads((quick.out_dir / "claims.json").read_text())
    assert len(saved["claims"]) == len(quick.claims)


def test_constraint_studies_respect_their_constraints(quick):
    cap = quick.runs["pressure_cap"]
    assert st.commands(cap["capped"])[1].max() <= st.PRESSURE_CAP_PA + 1e-9
    assert st.commands(cap["free"])[1].max() > st.PRESSURE_CAP_PA   # the case has a peak
    limited = st.commands(quick.runs["rate_limit"]["steps limited"])[1]
    assert np.abs(np.diff(limited, axis=0)).max() <= st.RATE_LIMIT_PA_S * 0.1 * (1 + 1e-9)
    y = st.flows(quick.runs["flow_limits"]["bounded"])[1]
    assert np.all(y.max(axis=0) <= np.array(st.FLOW_MAX_UL_S) + st.FLOW_VIOLATION_TOL_UL_S)


def test_sweeps_measure_settling_overshoot_and_step_time(quick):
    for study in ("horizon", "alpha"):
        for res in quick.runs[study].values():
            s, o = st.settling(res), st.overshoot(res)
            assert len(s) == 3 and all(math.isfinite(x) and x > 0 for x in s)
            assert all(x >= 0 for x in o)
    n10 = quick.runs["horizon"]["N=10"]
    assert len(n10.step_times_s) == 31 and min(n10.step_times_s) > 0   # 3 s at 10 Hz


def test_observer_estimate_is_closer_than_the_meters(quick):
    res = quick.runs["observer"][f"beta={st.PAPER_BETA:g}"]
    err, noise = st.estimate_errors(res), st.measurement_noise_rms(res)
    for line in res.analysis.line_names:
        assert 0 < err[f"{line}.q"] < noise[line]
    assert "p_junction" in err and "line_1.p_reg" in err


def test_alpha_claim_follows_its_stated_criterion(monkeypatch):
    """
    The evaluator on hand-made responses (no simulation): the fastest alpha
    among those with overshoot <= 5 % on every line.
    """
    class Response:
        def __init__(self, settle, over):
            self.settle, self.over, self.step_times_s = settle, over, []

    monkeypatch.setattr(st, "settling", lambda r: r.settle)
    monkeypatch.setattr(st, "overshoot", lambda r: r.over)
    monkeypatch.setattr(st, "commands", lambda r: (np.arange(3.0), np.ones((3, 3))))
    runs = {"alpha=1e-08": Response([0.5] * 3, [9.0] * 3),
            "alpha=1e-07": Response([0.9] * 3, [3.0] * 3),
            "alpha=1e-06": Response([1.9] * 3, [0.0] * 3)}
    assert claims.alpha(runs).claims[0].confirmed       # 1e-8 is faster but overshoots
    runs["alpha=1e-08"].over = [4.0] * 3
    claim = claims.alpha(runs).claims[0]
    assert not claim.confirmed and "best alpha=1e-08" in claim.measured


def test_preview_row_beats_the_paper_mpc_after_the_start_up(quick):
    """
    12 s of each profile: equal_steps changes at 8 s, inside the run; the
    preview MPC's table row, ratios and causal bound are there, no violation.
    """
    rows = {(r[0], r[1]): r for r in quick.outcomes["preview"].rows}
    assert set(rows) == {(p, c) for p in ("different_steps", "equal_steps", "triangle")
                         for c in ("MPC", "MPC + preview", "PI")}
    ratios = [float(x) for x in rows[("equal_steps", "MPC + preview")][3].split(" / ")]
    assert all(r < 1.0 for r in ratios)
    assert all(rows[k][5] == "0" for k in rows if k[1] == "MPC + preview")
    assert "MPC + preview" in "\n".join(quick.outcomes["preview"].text)


def test_set_arguments_are_what_run_experiments_parses():
    from microflu_experiments.process_graph import parse_override
    args = study_runner.set_arguments({"mpc": {"horizon": 10, "alpha": 1e-7,
                                               "flow_max_ul_s": [0.8, 1.5, 2.5]}})
    parsed = [parse_override(a) for a in args[1::2]]
    assert parsed == [("mpc", "horizon", 10), ("mpc", "alpha", 1e-7),
                      ("mpc", "flow_max_ul_s", [0.8, 1.5, 2.5])]


def test_compare_bags_tells_identical_from_different(quick):
    a = quick.runs["horizon"]["N=10"].analysis.bag
    b = quick.runs["horizon"]["N=5"].analysis.bag
    assert study_runner.compare_bags(a, a)[0]
    same, text = study_runner.compare_bags(a, b)
    assert not same and "largest difference" in text
