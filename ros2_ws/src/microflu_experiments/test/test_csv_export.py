"""CSV export of a run: the tidy time series reloads (the csv module: pandas
is not in the environment) with the documented columns and units, its RMSE
is the report's to 1e-9 uL/s, the values are the bag's in uL/s and kPa, and
the metrics and steps tables are the analysis'."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from microflu_common.graph import GRAPH
from microflu_experiments import bag2csv
from microflu_experiments.analysis import analyze_bag
from microflu_experiments.bagdata import load_bag
from microflu_experiments.csv_export import (METRICS_COLUMNS, STEPS_COLUMNS,
                                             TIMESERIES_COLUMNS, write_csv)
from microflu_experiments.inprocess import Loop
from microflu_experiments.sim_graph import SimRun

CONFIG = Path(__file__).resolve().parents[4] / "config"
BENCH = CONFIG / "bench.yaml"


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    """12 s of different_steps with the MPC (and so the estimator), in process."""
    path = tmp_path_factory.mktemp("csv") / "different_steps_mpc" / "bag"
    run = SimRun(bag=path, duration_s=12.0, seed=5, nominal_bench=BENCH, plant_bench=BENCH,
                 profile_file=CONFIG / "profiles.yaml", profile_name="different_steps")
    Loop(GRAPH.sim("mpc"), run, lambda e: None if e.params_file is None
         else CONFIG / e.params_file, {}).execute()
    return path


def _read(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return rows


def _num(cell: str) -> float:
    return math.nan if cell == "" else float(cell)


@pytest.mark.parametrize("source, column", [("flow_rates", "flow_ul_s"),
                                            ("plant_state", "true_flow_ul_s"),
                                            ("flow_estimate", "estimate_ul_s")])
def test_timeseries_reloads_with_units_and_the_reports_rmse(run_bag, tmp_path, source, column):
    a = analyze_bag(run_bag, source=source)
    ts, metrics, steps = write_csv(a, tmp_path / "run")
    assert [p.name for p in (ts, metrics, steps)] == ["run_timeseries.csv", "run_metrics.csv",
                                                      "run_steps.csv"]
    rows = _read(ts)
    assert tuple(rows[0]) == TIMESERIES_COLUMNS         # simulated: true_flow_ul_s too
    assert len(rows) == len(a.flow_t) * 3
    for line in a.line_names:
        mine = [r for r in rows if r["line"] == line]
        e = np.array([_num(r[column]) - _num(r["setpoint_ul_s"]) for r in mine
                      if r["setpoint_ul_s"] != ""])
        assert abs(math.sqrt(np.mean(e**2)) - a.rmse_ul_s[line]) < 1e-9
    by_line = {r["line"]: r for r in _read(metrics)}
    assert tuple(_read(metrics)[0]) == METRICS_COLUMNS
    for line in a.line_names:
        assert abs(float(by_line[line]["rmse_ul_s"]) - a.rmse_ul_s[line]) < 1e-9
        assert by_line[line]["source"] == source
        assert int(by_line[line]["samples"]) == a.lines[line].samples
        assert int(by_line[line]["commands"]) > 0 and by_line[line]["above_max"] == "0"


def test_columns_are_the_bags_signals_in_ul_s_and_kpa(run_bag, tmp_path):
    a = analyze_bag(run_bag)
    rows = _read(write_csv(a, tmp_path / "run")[0])
    data = load_bag(run_bag)
    fr, cmd, est = (data.series(t) for t in ("flow_rates", "pressure_commands",
                                             "flow_estimate"))
    k = 40                                      # a sample after the first command
    t = fr.t[k]
    row = next(r for r in rows if r["line"] == "line_2" and float(r["stamp_s"]) == t)
    assert float(row["time_s"]) == pytest.approx(t - a.t_start, abs=1e-12)
    assert float(row["flow_ul_s"]) == pytest.approx(fr.velocity[k, 1] * 1e9, rel=1e-15)
    assert float(row["regulator_pressure_kpa"]) == pytest.approx(fr.effort[k, 1] / 1e3,
                                                                 rel=1e-15)
    j = np.searchsorted(cmd.t, t, side="right") - 1
    assert float(row["command_kpa"]) == pytest.approx(cmd.effort[j, 1] / 1e3, rel=1e-15)
    j = np.searchsorted(est.t, t, side="right") - 1
    assert float(row["estimate_ul_s"]) == pytest.approx(est.velocity[j, 1] * 1e9, rel=1e-15)
    setpoints = {r["setpoint_ul_s"] for r in rows if r["line"] == "line_1"}
    assert {float(x) for x in setpoints if x} >= {1.0}        # uL/s, not m^3/s


def test_steps_table_is_the_reports(run_bag, tmp_path):
    a = analyze_bag(run_bag)
    rows = _read(write_csv(a, tmp_path / "run")[2])
    assert tuple(rows[0]) == STEPS_COLUMNS
    steps = [s for m in a.lines.values() for s in m.steps]
    assert len(rows) == len(steps) > 0
    for r, s in zip(rows, steps):
        assert r["line"] == s.line and float(r["to_ul_s"]) == pytest.approx(s.to_m3_s * 1e9)
        assert _num(r["settling_time_s"]) == pytest.approx(s.settling_time_s, nan_ok=True)


def test_bag2csv_names_files_after_the_run_and_reports_failures(run_bag, tmp_path, capsys):
    out = tmp_path / "csv"
    code = bag2csv.run([str(run_bag), str(tmp_path / "missing"), "--out-dir", str(out),
                        "--source", "plant_state"])
    assert code == 2
    assert sorted(p.name for p in out.iterdir()) == [
        "different_steps_mpc_metrics.csv", "different_steps_mpc_steps.csv",
        "different_steps_mpc_timeseries.csv"]
    assert _read(out / "different_steps_mpc_metrics.csv")[0]["source"] == "plant_state"
    assert "does not exist" in capsys.readouterr().err
    assert bag2csv.run([str(run_bag), str(run_bag), "--out-dir", str(out)]) == 2
    assert "several bags would write the same files" in capsys.readouterr().err
