"""Adding a controller is one module, one entry point and one graph entry: a
toy controller (tests/toy_controller_node.py, started as ``python -m``) runs
through the experiment runner's own machinery -- the graph composition, the
process launcher, the lockstep plant, the reference player, the recorder,
the analysis and the report -- with no change to any product file."""

import json
import os
from pathlib import Path

import pytest
from ros_harness import CONFIG, runner_domain_id

from microflu_common.graph import GRAPH
from microflu_experiments import run_experiments
from toy_controller_node import ENTRY

TESTS = Path(__file__).resolve().parent


def test_toy_controller_runs_through_the_runner(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(runner_domain_id()))
    monkeypatch.setenv("PYTHONPATH", f"{TESTS}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    graph = GRAPH.with_nodes(ENTRY)
    results = tmp_path / "results"
    code = run_experiments.main(["--config-dir", str(CONFIG), "--results", str(results),
                                 "--profiles", "equal_steps", "--controllers", "toy",
                                 "--duration", "9"], graph=graph)
    out = capsys.readouterr().out
    run_dir = results / "equal_steps_toy"
    assert code == 0, out[-3000:] + "\n".join(
        p.read_text()[-1500:] for p in (run_dir / "logs").glob("*.log"))
    # the graph chose the nodes: no filter for a controller on the measured flows
    logs = sorted(p.stem for p in (run_dir / "logs").glob("*.log"))
    assert logs == ["plant", "recorder", "reference", "toy"]
    toy_cmd = (run_dir / "logs" / "toy.log").read_text().splitlines()[0]
    assert " -m toy_controller_node --ros-args" in toy_cmd
    plant_cmd = (run_dir / "logs" / "plant.log").read_text().splitlines()[0]
    assert "-p min_listeners:=2" in plant_cmd        # recorder + toy
    reference_cmd = (run_dir / "logs" / "reference.log").read_text().splitlines()[0]
    assert "-p controller_node:=/toy" in reference_cmd
    # recorded, analysed and reported like the product's controllers
    run = json.loads((results / "results.json").read_text())["runs"][0]
    assert run["controller"] == "toy" and run["ok"] and run["violations"] == 0
    lines = run["analysis"]["lines"]
    assert all(m["samples"] >= 85 for m in lines.values())
    # feedforward on the nominal bench: the true flows reach every setpoint
    assert max(abs(e) for errs in run["steady_state_errors_ul_s"].values() for e in errs) \
        < 0.02
    assert "equal_steps       TOY" in out and "limits" not in run["error"]


def test_the_product_graph_knows_no_toy(tmp_path):
    assert "toy" not in GRAPH.controllers()
    with pytest.raises(SystemExit, match="--controllers takes"):
        run_experiments.main(["--config-dir", str(CONFIG), "--results", str(tmp_path / "r"),
                              "--controllers", "toy"])
