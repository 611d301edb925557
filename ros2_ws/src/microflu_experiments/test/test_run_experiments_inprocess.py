"""
run_experiments --in-process end to end (no DDS): runs, bags, analysis,
report and the time split; a refused override fails its run with the reason.
"""

import json
from pathlib import Path

from microflu_experiments.run_experiments import RunResult, main, time_split

CONFIG = Path(__file__).resolve().parents[4] / "config"


def test_in_process_runs_analyse_and_report(tmp_path, capsys):
    results = tmp_path / "results"
    code = main(["--config-dir", str(CONFIG), "--results", str(results), "--in-process",
                 "--profiles", "equal_steps", "--duration", "9"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "in process" in out and "time split: start-up" in out
    summary = json.loads((results / "results.json").read_text())
    runs = {r["controller"]: r for r in summary["runs"]}
    assert set(runs) == {"mpc", "pi"} and all(r["ok"] for r in runs.values())
    for controller, run in runs.items():
        assert run["violations"] == 0
        assert (results / f"equal_steps_{controller}" / "figure.png").stat().st_size > 20_000
        lines = run["analysis"]["lines"]
        assert all(m["samples"] == 91 for m in lines.values())      # 9 s at 10 Hz, 0 .. 9 s
    assert (results / "report.md").read_text().count("figure.png") == 2


def test_a_refused_override_fails_the_run_with_the_reason(tmp_path, capsys):
    code = main(["--config-dir", str(CONFIG), "--results", str(tmp_path / "r"),
                 "--in-process", "--profiles", "equal_steps", "--controllers", "pi",
                 "--duration", "1", "--set", "pi.kp=1.0"])
    captured = capsys.readouterr()
    assert code == 1
    assert "unknown parameter 'kp' for pi" in captured.err
    assert "1 run(s) failed: equal_steps/pi" in captured.out


def test_time_split_adds_the_phases_up_to_the_total():
    runs = [RunResult("p", "mpc", Path("b"), startup_s=1.0, loop_s=2.0, stop_s=0.5),
            RunResult("p", "pi", Path("b"), startup_s=1.0, loop_s=1.0, stop_s=0.5)]
    text = time_split(runs, runs_wall_s=7.0, analysis_s=3.0)
    assert text == ("time split: start-up 2.0 s (20 %), loop 3.0 s (30 %), stop 1.0 s (10 %), "
                    "between runs 1.0 s (10 %), analysis 3.0 s (30 %); total 10.0 s wall")
    assert time_split([], 0.0, 0.0).endswith("analysis 0 s; total 0.0 s wall")
