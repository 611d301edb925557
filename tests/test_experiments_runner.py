"""The main job end to end: run_experiments starts the real node processes in
simulated time, records, analyses and reports (short profiles here)."""

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from ros_harness import CONFIG, executable, runner_domain_id


def _run(tmp_path, *args, name="results", timeout=300):
    results = tmp_path / name
    cmd = [str(executable("microflu_experiments", "run_experiments")),
           "--config-dir", str(CONFIG), "--results", str(results),
           "--domain-id", str(runner_domain_id()), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return proc, results


def _summary(results):
    return json.loads((results / "results.json").read_text())


@pytest.mark.slow
def test_short_runner_both_controllers_end_to_end(tmp_path):
    # 12 s of 'different_steps' includes the change at t = 10 s
    proc, results = _run(tmp_path, "--profiles", "different_steps", "--duration", "12")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Table 1" in proc.stdout and "MPC below PI in 3 of 3 cells" in proc.stdout
    summary = _summary(results)
    runs = {r["controller"]: r for r in summary["runs"]}
    assert set(runs) == {"mpc", "pi"} and all(r["ok"] for r in runs.values())
    for r in runs.values():
        assert r["violations"] == 0
        # the bag says what made it (the recorder's custom_data, from the runner)
        custom = r["analysis"]["custom_data"]
        assert (custom["profile"], custom["controller"], custom["seed"]) == \
            ("different_steps", r["controller"], "0")
        assert custom["bench_sha256"] == hashlib.sha256(
            Path(custom["bench_file"]).read_bytes()).hexdigest()
        assert "--profiles different_steps --duration 12" in custom["command_line"]
        assert custom["runner"] == "graph" and custom["microflu_git_revision"]
        figure = results / "different_steps_{}".format(r["controller"]) / "figure.png"
        assert figure.stat().st_size > 20_000
        lines = r["analysis"]["lines"]
        assert set(lines) == {"line_1", "line_2", "line_3"}
        # the bag holds the run from its start: 12 s at 10 Hz
        assert all(m["samples"] >= 115 for m in lines.values())
    mpc, pi = (runs[c]["analysis"]["lines"] for c in ("mpc", "pi"))
    for line in mpc:
        assert mpc[line]["rmse_ul_s"] < pi[line]["rmse_ul_s"]
    assert (results / "report.md").read_text().count("figure.png") == 2
    # the bags analyse again into the same table, without running anything
    again = subprocess.run([str(executable("microflu_experiments", "run_experiments")),
                            "--config-dir", str(CONFIG), "--reanalyse", str(results)],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-2000:]
    rerun = {r["controller"]: r for r in _summary(results)["runs"]}
    for c in ("mpc", "pi"):
        assert rerun[c]["analysis"]["lines"] == runs[c]["analysis"]["lines"]


def _bag_flows(bag_dir):
    from mcap_ros2.reader import read_ros2_messages
    mcap = next(bag_dir.glob("*.mcap"))
    return np.array([list(m.ros_msg.velocity) for m in read_ros2_messages(
        str(mcap), topics=["/flow_rates"])])


@pytest.mark.slow
def test_same_seed_gives_the_same_run(tmp_path):
    first, r1 = _run(tmp_path, "--profiles", "equal_steps", "--controllers", "mpc",
                     "--duration", "9", name="a")
    second, r2 = _run(tmp_path, "--profiles", "equal_steps", "--controllers", "mpc",
                      "--duration", "9", name="b")
    for proc in (first, second):
        assert proc.returncode == 0, proc.stdout[-1500:] + proc.stderr[-3000:]
    a = _bag_flows(r1 / "equal_steps_mpc" / "bag")
    b = _bag_flows(r2 / "equal_steps_mpc" / "bag")
    assert a.shape == b.shape and a.shape[0] >= 85
    # the setpoint change at t = 8 s lands on the same sample in both runs
    np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_perturbed_plant_still_tracks_every_step(tmp_path):
    proc, results = _run(tmp_path, "--profiles", "different_steps", "--controllers", "mpc",
                         "--robustness")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = _summary(results)["runs"][0]
    assert run["ok"] and run["violations"] == 0
    errors = [e for errs in run["steady_state_errors_ul_s"].values() for e in errs]
    assert len(errors) == 9                      # 3 holds x 3 lines
    assert max(abs(e) for e in errors) < 0.05    # zero mean, noise aside (std 0.1 uL/s)
    assert "bench_perturbed.yaml" in _summary(results)["plant_bench"]


@pytest.mark.parametrize("args, message", [
    (["--profiles", "sawtooth"], "unknown profile"),
    (["--controllers", "lqr"], "--controllers takes"),
    (["--set", "alpha=1.0"], "must look like node.parameter=value"),
    (["--domain-id", "300"], "--domain-id must be 0..232"),
])
def test_bad_arguments_are_refused_before_anything_starts(tmp_path, args, message):
    proc, results = _run(tmp_path, *args, timeout=60)
    assert proc.returncode != 0
    assert message in proc.stderr + proc.stdout
    assert not (results / "results.json").exists()


def test_plant_bench_with_other_line_count_is_refused(tmp_path):
    two = tmp_path / "two_lines.yaml"
    text = (CONFIG / "bench.yaml").read_text()
    import yaml
    data = yaml.safe_load(text)
    for key in ("lines", "regulators", "pi_baseline"):    # pi_baseline: older bench files
        if key in data:
            data[key] = data[key][:2]
    data["chip"]["inlets"] = data["chip"]["inlets"][:2]
    two.write_text(yaml.safe_dump(data))
    proc, _ = _run(tmp_path, "--plant-bench", str(two), timeout=60)
    assert proc.returncode != 0
    assert "--plant-bench has 2 lines, the nominal bench 3" in proc.stderr + proc.stdout
