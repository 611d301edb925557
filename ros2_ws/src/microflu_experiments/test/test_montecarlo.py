"""
The Monte Carlo campaign (microflu_experiments.paper.montecarlo, rigs,
mc_report) and the in-memory recording it analyses: seed reproducibility
whatever the workers, resume, refusal to mix campaigns, the rig draws, the
statistics on hand-made results, and the memory recording against the bag.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from microflu_experiments.paper import mc_report, rigs
from microflu_experiments.paper.montecarlo import Campaign, failed, prepare, run_campaign
from microflu_experiments.paper.runs import run_loop
from microflu_plant.bench import load_bench

CONFIG = Path(__file__).resolve().parents[4] / "config"
BASE = yaml.safe_load((CONFIG / "bench.yaml").read_text())


def _campaign(path: Path, seed: int = 3) -> Campaign:
    return Campaign(path, CONFIG, seed=seed, n_rigs=2, profiles=("equal_steps",),
                    controllers=("pi", "mpc"), duration_s=2.0)


def _results(c: Campaign) -> dict:
    return {f.name: json.loads(f.read_text())["rmse_ul_s"]
            for f in sorted((c.out_dir / "runs").glob("*.json"))}


def test_same_seed_same_results_with_any_workers_and_resume(tmp_path):
    a, b = _campaign(tmp_path / "a"), _campaign(tmp_path / "b")
    run_campaign(a, workers=2, log=lambda *_: None)
    run_campaign(b, workers=1, log=lambda *_: None)
    ra = _results(a)
    assert len(ra) == 6 and ra == _results(b)       # 2 nominal + 2 rigs x 2 controllers
    # resume: only the missing run is run again, and gives the same numbers
    gone = a.run_file(1, "equal_steps", "mpc")
    gone.unlink()
    kept = {f: f.stat().st_mtime_ns for f in (a.out_dir / "runs").glob("*.json")}
    run_campaign(a, log=lambda *_: None)
    assert gone.is_file() and _results(a) == ra
    assert all(f.stat().st_mtime_ns == t for f, t in kept.items())
    other = _campaign(tmp_path / "c", seed=4)
    run_campaign(other, workers=1, log=lambda *_: None)
    rc = _results(other)
    assert rc["rig_0000_equal_steps_pi.json"] != ra["rig_0000_equal_steps_pi.json"]


def test_a_folder_holds_one_campaign(tmp_path):
    prepare(_campaign(tmp_path))
    with pytest.raises(ValueError, match=r"other \['seed'\]"):
        prepare(_campaign(tmp_path, seed=9))


def test_rig_draws_are_reproducible_valid_and_spread(tmp_path):
    one, s1 = rigs.draw_rig(BASE, 5, 17)
    two, s2 = rigs.draw_rig(BASE, 5, 17)
    assert one == two and s1 == s2
    assert rigs.draw_rig(BASE, 5, 18)[0] != one
    rigs.write_rig(one, tmp_path / "rig.yaml")
    bench = load_bench(tmp_path / "rig.yaml")           # a valid bench file
    assert bench.n_lines == 3 and all(rigs.hurwitz(r) for r in bench.regulators)
    draws = [rigs.draw_rig(BASE, 0, i)[0] for i in range(300)]
    lengths = np.array([[ln["length"] for ln in d["lines"]] for d in draws]) / 0.40
    assert 0.74 < lengths.min() and lengths.max() < 1.26 and abs(np.median(lengths) - 1) < 0.05
    orders = np.array([[len(r) for r in d["regulators"]] for d in draws])
    changed = np.mean(orders != np.array([3, 2, 3]))
    assert 0.10 < changed < 0.20                        # probability 0.15 per line
    assert all(rigs.hurwitz(r) for d in draws for r in d["regulators"])


def test_hurwitz_oracle():
    assert rigs.hurwitz([0.35, 0.035, 0.001])           # c1 c2 > c3
    assert not rigs.hurwitz([0.01, 0.001, 0.1])         # c1 c2 < c3
    assert not rigs.hurwitz([-0.1, 0.01])


def test_statistics_on_hand_made_results(tmp_path):
    c = Campaign(tmp_path, CONFIG, n_rigs=4, profiles=("p",), controllers=("mpc", "pi"))
    nominal = {("p", "mpc"): {"ok": True, "rmse_ul_s": {"a": 1.0, "b": 1.0}},
               ("p", "pi"): {"ok": True, "rmse_ul_s": {"a": 2.0, "b": 2.0}}}
    runs = {}
    for i, (m, q) in enumerate([(1.0, 2.0), (1.5, 2.0), (3.0, 2.0), (1.2, 5.0)]):
        runs[(i, "p", "mpc")] = {"ok": True, "rmse_ul_s": {"a": m, "b": 1.0}}
        runs[(i, "p", "pi")] = {"ok": True, "rmse_ul_s": {"a": q, "b": 2.0}}
    s = mc_report.summarise(c, nominal, runs)
    assert s["win_rate_cells"] == pytest.approx(7 / 8)  # line a: 3 of 4, line b: 4 of 4
    assert s["win_rate_runs_all_lines"] == pytest.approx(3 / 4)
    e = s["profiles"]["p"]
    assert e["mpc"]["failure_rate"] == pytest.approx(1 / 4)     # 3.0 > 2 x 1.0
    assert e["pi"]["failure_rate"] == pytest.approx(1 / 4)      # 5.0 > 2 x 2.0
    assert e["mpc"]["a"]["median"] == pytest.approx(1.35)
    assert failed({"ok": False}, nominal[("p", "mpc")])
    path = mc_report.figure(c, runs, nominal, tmp_path / "mc.png")
    assert path.stat().st_size > 10_000
    assert "87.5 %" in mc_report.markdown(c, s, 1.0, path)


@pytest.mark.parametrize("controller", ["mpc", "pi"])
def test_memory_recording_gives_the_bags_analysis(tmp_path, controller):
    kw = dict(controller=controller, config_dir=CONFIG, profile_file=CONFIG / "profiles.yaml",
              profile_name="triangle", duration_s=3.0, time_steps=False)
    on_disk = run_loop(tmp_path / "bag", **kw).analysis
    memory = run_loop(tmp_path / "none", in_memory=True, **kw).analysis
    assert not (tmp_path / "none").exists()
    assert memory.rmse_ul_s == on_disk.rmse_ul_s
    assert memory.limits.describe() == on_disk.limits.describe()
    for base, series in on_disk.data.joint.items():
        other = memory.data.joint[base]
        assert other.names == series.names and np.array_equal(other.t, series.t)
        for fld in ("position", "velocity", "effort"):
            assert np.array_equal(other.field(fld), series.field(fld), equal_nan=True)
