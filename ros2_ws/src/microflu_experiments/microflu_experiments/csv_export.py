"""A run as CSV for spreadsheets, pandas and Matlab: one tidy time series,
the metrics table and the setpoint changes (``analyze BAG --csv``,
``bag2csv BAG...``).

``<prefix>_timeseries.csv`` -- one row per sample of the analysed flow
source in the analysis window and per line (tidy: ``pandas.read_csv`` then
``groupby("line")``; Matlab ``readtable``).  Columns, units in the names:

=========================  ===================================================
``time_s``                 sample time relative to the analysis start (as in
                           the report and the figure)
``stamp_s``                the sample's header stamp (bag time)
``line``                   line name
``setpoint_ul_s``          setpoint in effect (last ``flow_setpoints`` stamped
                           ``<=`` the sample: the report's zero-order hold)
``flow_ul_s``              measured flow (``flow_rates`` velocity)
``estimate_ul_s``          Kalman estimate (``flow_estimate``)
``true_flow_ul_s``         simulator only: true line flow (``plant_state``
                           ``<line>.q_line``); the column is left out for a rig
``command_kpa``            pressure reference in effect (``pressure_commands``)
``regulator_pressure_kpa`` regulator read-back (``flow_rates`` effort)
=========================  ===================================================

Pressures are gauge.  A value not known at a sample (no estimator in the
graph, before the first command) is an empty cell (NaN in pandas).  The
column of the analysed source holds exactly the flows the metrics used, so
``sqrt(mean((flow_ul_s - setpoint_ul_s)**2))`` per line over the rows with a
setpoint is the report's RMSE.  Other columns are the last sample of their
topic stamped ``<=`` the row's time.  Numbers are written with 15
significant digits (relative error < 1e-15, and 3e-9 m^3/s reads 3, not
3.0000000000000004).

``<prefix>_metrics.csv`` -- one row per line: RMSE, samples, setpoint
changes, settling and overshoot summary, constraint violations.
``<prefix>_steps.csv`` -- one row per setpoint change.  No rclpy here.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from microflu_common.topics import (FLOW_ESTIMATE, FLOW_RATES, PLANT_STATE,
                                    PRESSURE_COMMANDS)
from microflu_common.units import PA_PER_KPA, UL_S_PER_M3_S

from .analysis import BagAnalysis, zero_order_hold

#: timeseries columns, in file order (``true_flow_ul_s`` only with a simulator)
TIMESERIES_COLUMNS = ("time_s", "stamp_s", "line", "setpoint_ul_s", "flow_ul_s",
                      "estimate_ul_s", "true_flow_ul_s", "command_kpa",
                      "regulator_pressure_kpa")
METRICS_COLUMNS = ("line", "source", "rmse_ul_s", "samples", "setpoint_changes", "settled",
                   "mean_settling_time_s", "max_settling_time_s", "max_overshoot_pct",
                   "commands", "below_min", "above_max", "too_fast")
STEPS_COLUMNS = ("line", "t_change_s", "from_ul_s", "to_ul_s", "hold_s", "settling_time_s",
                 "overshoot_pct", "band_ul_s")
#: (column, topic, JointState field, name suffix, scale from SI)
_SIGNALS = (("flow_ul_s", FLOW_RATES, "velocity", "", UL_S_PER_M3_S),
            ("estimate_ul_s", FLOW_ESTIMATE, "velocity", "", UL_S_PER_M3_S),
            ("true_flow_ul_s", PLANT_STATE, "position", ".q_line", UL_S_PER_M3_S),
            ("command_kpa", PRESSURE_COMMANDS, "effort", "", 1.0 / PA_PER_KPA),
            ("regulator_pressure_kpa", FLOW_RATES, "effort", "", 1.0 / PA_PER_KPA))
_SOURCE_COLUMN = {FLOW_RATES: "flow_ul_s", FLOW_ESTIMATE: "estimate_ul_s",
                  PLANT_STATE: "true_flow_ul_s"}


def _cell(x) -> str:
    """A CSV cell: '' for NaN/None, 15 significant digits for floats."""
    if x is None:
        return ""
    if isinstance(x, (float, np.floating)):
        return "" if not math.isfinite(x) else format(float(x), ".15g")
    return str(x)


def _held(analysis: BagAnalysis, topic: str, field: str, suffix: str) -> np.ndarray | None:
    """(N, n) values of ``topic`` held at the analysis samples, in line
    order; None if the topic is not in the bag; NaN columns for lines it lacks."""
    s = analysis.data.series(topic)
    if s is None or not len(s):
        return None
    out = np.full((len(analysis.flow_t), len(analysis.line_names)), np.nan)
    for i, name in enumerate(analysis.line_names):       # s.t is sorted
        if name + suffix in s.names:
            out[:, i] = zero_order_hold(analysis.flow_t, s.t,
                                        s.columns(field, [name + suffix])[:, 0])
    return out


def timeseries_columns(analysis: BagAnalysis) -> dict[str, np.ndarray]:
    """The timeseries table (see the module docstring) as ``{column: (N, n)}``
    arrays in display units, plus ``time_s`` and ``stamp_s`` ``(N,)``."""
    cols: dict[str, np.ndarray] = {"time_s": analysis.flow_t - analysis.t_start,
                                   "stamp_s": analysis.flow_t,
                                   "setpoint_ul_s": analysis.setpoints_held * UL_S_PER_M3_S}
    n = (len(analysis.flow_t), len(analysis.line_names))
    for column, topic, field, suffix, scale in _SIGNALS:
        if column == _SOURCE_COLUMN.get(analysis.source):
            cols[column] = analysis.flows * UL_S_PER_M3_S
            continue
        held = _held(analysis, topic, field, suffix)
        if held is None and column == "true_flow_ul_s":
            continue                       # a rig: no simulator truth
        cols[column] = np.full(n, np.nan) if held is None else held * scale
    return cols


def write_timeseries(analysis: BagAnalysis, path) -> Path:
    """Write ``<prefix>_timeseries.csv`` (see the module docstring)."""
    cols = timeseries_columns(analysis)
    header = [c for c in TIMESERIES_COLUMNS if c in cols or c == "line"]
    path = Path(path)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for k in range(len(analysis.flow_t)):
            for i, name in enumerate(analysis.line_names):
                w.writerow([name if c == "line" else
                            _cell(cols[c][k] if cols[c].ndim == 1 else cols[c][k, i])
                            for c in header])
    return path


def metrics_rows(analysis: BagAnalysis) -> list[dict]:
    """One dict per line with :data:`METRICS_COLUMNS`."""
    rows = []
    for name, m in analysis.lines.items():
        settle = [s.settling_time_s for s in m.steps if s.settled]
        v = m.violations
        rows.append({
            "line": name, "source": analysis.source, "rmse_ul_s": m.rmse_ul_s,
            "samples": m.samples, "setpoint_changes": len(m.steps), "settled": len(settle),
            "mean_settling_time_s": float(np.mean(settle)) if settle else math.nan,
            "max_settling_time_s": max(settle) if settle else math.nan,
            "max_overshoot_pct": max((s.overshoot_pct for s in m.steps), default=math.nan),
            "commands": v.commands if v else None, "below_min": v.below_min if v else None,
            "above_max": v.above_max if v else None, "too_fast": v.too_fast if v else None})
    return rows


def steps_rows(analysis: BagAnalysis) -> list[dict]:
    """One dict per setpoint change with :data:`STEPS_COLUMNS`."""
    return [{"line": s.line, "t_change_s": s.t_change_s,
             "from_ul_s": s.from_m3_s * UL_S_PER_M3_S, "to_ul_s": s.to_m3_s * UL_S_PER_M3_S,
             "hold_s": s.hold_s, "settling_time_s": s.settling_time_s,
             "overshoot_pct": s.overshoot_pct, "band_ul_s": s.band_m3_s * UL_S_PER_M3_S}
            for m in analysis.lines.values() for s in m.steps]


def _write_rows(path: Path, columns, rows) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r[c]) for c in columns])
    return path


def write_csv(analysis: BagAnalysis, prefix) -> list[Path]:
    """Write the three CSV files of a run at ``<prefix>_timeseries.csv``,
    ``<prefix>_metrics.csv`` and ``<prefix>_steps.csv``; their paths.

    Raises
    ------
    OSError
        A file cannot be written (the folder is created if missing).
    """
    prefix = Path(str(prefix).rstrip("/"))
    prefix.parent.mkdir(parents=True, exist_ok=True)
    return [write_timeseries(analysis, f"{prefix}_timeseries.csv"),
            _write_rows(Path(f"{prefix}_metrics.csv"), METRICS_COLUMNS, metrics_rows(analysis)),
            _write_rows(Path(f"{prefix}_steps.csv"), STEPS_COLUMNS, steps_rows(analysis))]
