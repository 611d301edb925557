"""The adaptive controller through the node graph: ``run_experiments
--controllers adaptive --plant-bench <rig>`` starts adaptive_node with the
filter, the lockstep plant on a mismatched rig, the reference and the
recorder; the node identifies line 1's faster regulator from the measured
pressures, rebuilds its model, and says so on /diagnostics (recorded)."""

import json

from ros_harness import CONFIG, runner_domain_id

from microflu_experiments import run_experiments
from microflu_experiments.bagdata import load_bag


def test_adaptive_controller_identifies_a_faster_regulator(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(runner_domain_id()))
    results = tmp_path / "results"
    code = run_experiments.main([
        "--config-dir", str(CONFIG), "--results", str(results), "--profiles", "equal_steps",
        "--controllers", "adaptive", "--duration", "12",
        "--plant-bench", str(CONFIG / "rigs" / "fast_barely_damped.yaml")])
    out = capsys.readouterr().out
    run_dir = results / "equal_steps_adaptive"
    assert code == 0, out[-3000:] + "\n".join(
        p.read_text()[-1500:] for p in (run_dir / "logs").glob("*.log"))
    logs = sorted(p.stem for p in (run_dir / "logs").glob("*.log"))
    assert logs == ["adaptive", "kalman", "plant", "recorder", "reference"]
    run = json.loads((results / "results.json").read_text())["runs"][0]
    assert run["controller"] == "adaptive" and run["ok"] and run["violations"] == 0
    diags = [d for d in load_bag(run_dir / "bag").diagnostics if d.name.startswith("adaptive: ")]
    assert diags, "no adaptive_node diagnostics in the bag"
    last = diags[-1].values
    assert int(last["model_rebuilds"]) >= 1
    c1 = float(last["line_1.coefficients"].split(",")[0])
    assert c1 < 0.2               # the file says 0.35 s, the rig's regulator 0.048 s
    assert "loop_monitor" in last and "control_mode" in last
    log = (run_dir / "logs" / "adaptive.log").read_text()
    assert "regulator models (online estimate" in log
