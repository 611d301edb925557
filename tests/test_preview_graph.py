"""Setpoint preview through the node graph: reference_node publishes the
coming setpoints on setpoint_preview, mpc_node (use_preview) tracks them,
the recorder records them; the in-process loop gives the same run to the
last bit (true flows and commands), and the preview starts the MPC moving
before the profile's first change."""

import subprocess

import numpy as np
from ros_harness import CONFIG, executable, runner_domain_id

from microflu_common.topics import PRESSURE_COMMANDS, SETPOINT_PREVIEW
from microflu_experiments.bag import BagReader
from microflu_experiments.bagdata import load_bag
from microflu_experiments.paper.study_runner import compare_bags

PREVIEW = ("--set", "mpc.use_preview=true", "--set", "reference.preview_steps=20")


def _run(tmp_path, name, *args):
    results = tmp_path / name
    cmd = [str(executable("microflu_experiments", "run_experiments")),
           "--config-dir", str(CONFIG), "--results", str(results), "--profiles", "equal_steps",
           "--controllers", "mpc", "--duration", "10", "--domain-id",
           str(runner_domain_id()), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return results / "equal_steps_mpc" / "bag"


def test_preview_through_the_graph_is_the_in_process_run_and_anticipates(tmp_path):
    graph = _run(tmp_path, "graph", *PREVIEW)
    inproc = _run(tmp_path, "inproc", *PREVIEW, "--in-process")
    same, text = compare_bags(graph, inproc)
    assert same, text
    reader = BagReader(graph)
    assert "/" + SETPOINT_PREVIEW in reader.topics          # recorded like the rest
    assert sum(1 for _ in reader.messages(["/" + SETPOINT_PREVIEW])) >= 90
    # equal_steps changes 1 -> 2 uL/s at 8 s: with a 1 s horizon the commands rise from ~7 s
    plain = _run(tmp_path, "plain", "--in-process")
    u_prev = load_bag(graph).series(PRESSURE_COMMANDS)
    u_plain = load_bag(plain).series(PRESSURE_COMMANDS)
    before = (u_prev.t > 7.2) & (u_prev.t < 7.95)
    assert np.all(u_prev.effort[before].mean(axis=0)
                  > u_plain.effort[before].mean(axis=0) + 200.0)
