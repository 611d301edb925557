"""
The report's columns come from the controllers of the runs: MPC/PI give
the paper's Table 1 text exactly as before; a third controller gets its rows
and its comparison without any change to the report.
"""

import json
import math
from pathlib import Path
from types import SimpleNamespace

from microflu_experiments.analysis import StepMetrics
from microflu_experiments.experiment_report import (controllers_of, settling_rows, table1,
                                                    write_report)
from microflu_experiments.run_experiments import RunResult

LINES = ["line_1", "line_2"]


class _Metrics(SimpleNamespace):
    def to_dict(self):
        return {"rmse_ul_s": self.rmse_ul_s}


def _run(profile, controller, rmse, settling, kind="steps"):
    steps = {n: [StepMetrics(n, 0.0, 0.0, 1e-9, 10.0, s, 1.0, 2e-11)] for n, s in
             zip(LINES, settling)}
    metrics = _Metrics(line_names=LINES, rmse_ul_s=dict(zip(LINES, rmse)),
                       lines={n: SimpleNamespace(steps=steps[n]) for n in LINES},
                       solve_times=[])
    return RunResult(profile=profile, controller=controller, bag=Path("/r") / f"{profile}_"
                     f"{controller}" / "bag", kind=kind, ok=True, metrics=metrics,
                     violations=0, sim_s=20.0, wall_s=4.0)


RESULTS = [_run("steps_a", "pi", [0.5, 0.7], [2.0, 4.0]),
           _run("steps_a", "mpc", [0.2, 0.8], [0.5, 0.5]),
           _run("ramp_b", "mpc", [0.2, 0.3], [math.nan, math.nan], kind="ramp"),
           _run("ramp_b", "pi", [0.4, 0.6], [math.nan, math.nan], kind="ramp")]


def test_mpc_and_pi_give_the_papers_table_whatever_the_run_order():
    rows, comparisons = table1(RESULTS)
    assert rows == [
        "Reference                  RMSE line_1   RMSE line_2",
        "-" * 52,
        "steps_a           MPC            0.200         0.800",
        "                  PI             0.500         0.700",
        "ramp_b            MPC            0.200         0.300",
        "                  PI             0.400         0.600"]
    assert comparisons == [("mpc", "pi", 3, 4)]
    assert settling_rows(RESULTS) == [
        "steps_a           PI    line_1 2.00 s (1/1), line_2 4.00 s (1/1)",
        "steps_a           MPC   line_1 0.50 s (1/1), line_2 0.50 s (1/1)",
        "steps_a           PI/MPC line_1 4.0x, line_2 8.0x"]


def test_a_third_controller_is_a_column_of_its_own():
    results = RESULTS + [_run("steps_a", "toy", [0.1, 0.9], [1.0, math.nan])]
    assert controllers_of(results) == ["mpc", "pi", "toy"]
    rows, comparisons = table1(results)
    assert rows[4] == "                  TOY            0.100         0.900"
    assert comparisons == [("mpc", "pi", 3, 4), ("mpc", "toy", 1, 2)]
    assert settling_rows(results)[-1] == "steps_a           TOY/MPC line_1 2.0x"
    only_toy = [_run("steps_a", "toy", [0.1, 0.9], [1.0, 1.0])]
    assert table1(only_toy)[1] == [] and controllers_of(only_toy) == ["toy"]


def test_report_files_carry_every_comparison(tmp_path, capsys):
    results = [_run("steps_a", "mpc", [0.2, 0.8], [0.5, 0.5]),
               _run("steps_a", "toy", [0.3, 0.9], [1.0, 1.0])]
    for r in results:
        r.bag = tmp_path / f"steps_a_{r.controller}" / "bag"
    args = SimpleNamespace(flow_source="true", settling_floor=0.15, plant_bench=None,
                           overrides={}, seed=0)
    report = write_report(results, tmp_path, 12.0, args)
    out = capsys.readouterr().out
    assert "Table 1: RMSE of the true flows (plant_state) against" in out
    assert "MPC below TOY in 2 of 2 cells" in out
    summary = json.loads((tmp_path / "results.json").read_text())
    assert summary["mpc_better_cells"] == 2 and summary["cells"] == 2
    assert summary["comparisons"] == [{"controller": "mpc", "against": "toy",
                                       "better_cells": 2, "cells": 2}]
    assert "## steps_a — TOY" in report.read_text()
