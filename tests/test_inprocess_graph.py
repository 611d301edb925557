"""The in-process loop gives the node graph's run to the last bit: the same
profile, seed and parameters through run_experiments with the processes and
with --in-process, compared topic by topic with scripts/compare_runs.py
(header stamps and every position/velocity/effort value, NaN equal to NaN)."""

import subprocess
import sys

import pytest
from ros_harness import CONFIG, executable

ROOT = CONFIG.parent


def _run(tmp_path, name, *args):
    results = tmp_path / name
    cmd = [str(executable("microflu_experiments", "run_experiments")),
           "--config-dir", str(CONFIG), "--results", str(results), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return results, proc.stdout


@pytest.mark.slow
def test_in_process_runs_are_the_graph_runs_bit_for_bit(tmp_path):
    # 12 s of triangle: ramps (a setpoint request every step), the 60 kPa cap, a
    # non-default seed and a retuned MPC; both controllers
    common = ("--profiles", "triangle", "--duration", "12", "--seed", "5",
              "--set", "mpc.alpha=2.0e-7")
    graph, graph_out = _run(tmp_path, "graph", *common)
    inproc, inproc_out = _run(tmp_path, "inproc", *common, "--in-process")
    assert "through the node graph" in graph_out and "in process" in inproc_out
    for out in (graph_out, inproc_out):
        assert "time split: start-up" in out and "analysis" in out
    compare = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_runs.py"),
                              str(graph), str(inproc)], capture_output=True, text=True,
                             timeout=120)
    assert compare.returncode == 0, compare.stdout + compare.stderr
    assert "all identical" in compare.stdout
    for run in ("triangle_mpc", "triangle_pi"):
        assert f"{run:<22} flow_rates         IDENTICAL (121 samples)" in compare.stdout
    assert "triangle_mpc           state_estimate     IDENTICAL (121 samples)" in compare.stdout
