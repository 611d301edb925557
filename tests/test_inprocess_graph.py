"""Three ways to run an experiment give the same run to the last bit: the
node graph with a new process per node and run (--fresh-processes), the node
graph in long-lived node hosts (the default) and the in-process loop
(--in-process).  The same profile, seed and parameters, compared topic by
topic with scripts/compare_runs.py (header stamps and every
position/velocity/effort value, NaN equal to NaN)."""

import subprocess
import sys

import pytest
from ros_harness import CONFIG, executable, runner_domain_id

ROOT = CONFIG.parent


def _run(tmp_path, name, *args):
    results = tmp_path / name
    cmd = [str(executable("microflu_experiments", "run_experiments")),
           "--config-dir", str(CONFIG), "--results", str(results),
           "--domain-id", str(runner_domain_id()), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return results, proc.stdout


def _compare(a, b) -> str:
    compare = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_runs.py"),
                              str(a), str(b)], capture_output=True, text=True, timeout=120)
    assert compare.returncode == 0, compare.stdout + compare.stderr
    assert "all identical" in compare.stdout
    for run in ("triangle_mpc", "triangle_pi"):
        assert f"{run:<22} flow_rates         IDENTICAL (121 samples)" in compare.stdout
    assert "triangle_mpc           state_estimate     IDENTICAL (121 samples)" in compare.stdout
    return compare.stdout


@pytest.mark.slow
def test_fresh_processes_hosted_nodes_and_in_process_runs_are_bit_identical(tmp_path):
    # 12 s of triangle: ramps (a setpoint request every step), the 60 kPa cap, a
    # non-default seed and a retuned MPC; both controllers, so each host runs
    # its node twice (the recorder, the plant and the reference)
    common = ("--profiles", "triangle", "--duration", "12", "--seed", "5",
              "--set", "mpc.alpha=2.0e-7")
    fresh, fresh_out = _run(tmp_path, "fresh", *common, "--fresh-processes")
    hosted, hosted_out = _run(tmp_path, "hosted", *common)
    inproc, inproc_out = _run(tmp_path, "inproc", *common, "--in-process")
    assert "through the node graph" in hosted_out and "in process" in inproc_out
    for out in (fresh_out, hosted_out, inproc_out):
        assert "time split: start-up" in out and "analysis" in out
    assert not (fresh / "hosts").exists()
    assert {p.name for p in (hosted / "hosts").iterdir()} == {
        f"{n}.host.log" for n in ("recorder", "kalman", "mpc", "pi", "reference", "plant")}
    plant_log = (hosted / "triangle_pi" / "logs" / "plant.log").read_text()
    assert "# in host_node" in plant_log.splitlines()[0]
    _compare(fresh, hosted)
    _compare(fresh, inproc)
