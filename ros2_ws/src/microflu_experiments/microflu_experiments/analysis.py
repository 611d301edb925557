"""
Offline analysis of a recorded experiment: the paper's metrics from a bag.

Library use (the experiment runner builds Table 1 from this)::

    from microflu_experiments.analysis import analyze_bag
    a = analyze_bag("bags/mpc_different_steps", source="flow_rates")
    a.rmse_ul_s            # {'line_1': 0.33, 'line_2': 0.38, 'line_3': 0.26}
    a.lines["line_1"].steps[0].settling_time_s
    a.report()             # the text the ``analyze`` command prints

Definitions (all in SI inside; the report prints uL/s, kPa, ms):

* **Tracking error** of line ``i`` at a sample of the flow source stamped
  ``t``: ``e_i(t) = y_i(t) - r_i(t)`` with ``r_i(t)`` the setpoint in effect at
  ``t`` (the last ``flow_setpoints`` message stamped ``<= t``: a zero-order
  hold).  **RMSE** = ``sqrt(mean(e_i^2))`` over every sample in the window,
  which by default runs from the first setpoint to the last sample, so
  transients count, as in the paper's Table 1.
* **Flow source** (``source``): ``flow_rates`` (the flow meters, noisy),
  ``plant_state`` (the simulator's true line flows ``<line>.q_line``) or
  ``flow_estimate`` (the Kalman filter).
* **Setpoint change**: the start of a run of equal setpoints lasting at least
  ``min_hold_s`` (ramps, whose value changes every sample, have none).
  **2 % settling time**: time from the change to the first sample after which
  every sample until the next change stays within ``band * |step|`` (floored
  at ``abs_tol``) of the new setpoint; NaN if the output has not settled by
  the next change.  **Overshoot**: the largest excursion beyond the new
  setpoint in the direction of the step, in % of ``|step|`` (0 if none).
  The first run counts as a change from the output's first value.
* **Constraint violations** of ``pressure_commands``: a command below
  ``pressure_min_pa`` or above ``pressure_max_pa``, or moving faster than
  ``pressure_rate_max_pa_s`` between consecutive commands (``|du| / dt``, dt
  from their stamps).  Limits: given explicitly, else the values (and later
  changes) of those parameters in the recorded ``/parameter_events`` of the
  controller node, else the bench file's ``limits``.  A relative tolerance of
  ``1e-6`` absorbs float rounding.
* **MPC solve time**: statistics over the ``solve_time_ms`` key-values the
  controller publishes on ``/diagnostics`` (one value per report).

No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from microflu_common.topics import (FLOW_ESTIMATE, FLOW_RATES, FLOW_SETPOINTS, PLANT_STATE,
                                    PRESSURE_COMMANDS)
from microflu_common.units import M3_S_PER_UL_S as UL  # m^3/s per uL/s
from microflu_common.units import PA_PER_KPA

from .bag import BagError
from .bagdata import BagData, load_bag

SOURCES = {
    FLOW_RATES: f"measured flows ({FLOW_RATES} velocity)",
    PLANT_STATE: f"true flows ({PLANT_STATE} position <line>.q_line)",
    FLOW_ESTIMATE: f"estimated flows ({FLOW_ESTIMATE} velocity)",
}
LIMIT_PARAMETERS = ("pressure_min_pa", "pressure_max_pa", "pressure_rate_max_pa_s")
SOLVE_TIME_KEY = "solve_time_ms"
RATE_REL_TOL = 1.0e-6
BOUND_REL_TOL = 1.0e-9


# ===================================================================== core
def zero_order_hold(t_query: np.ndarray, t_src: np.ndarray, v_src: np.ndarray) -> np.ndarray:
    """
    Value of the last source sample stamped ``<= t`` for every ``t`` in
    ``t_query`` (NaN before the first).  ``v_src`` is ``(M,)`` or ``(M, n)``.

    Raises
    ------
    ValueError
        If ``t_src`` is not sorted or its length differs from ``v_src``'s.

    """
    t_query = np.asarray(t_query, dtype=float)
    t_src = np.asarray(t_src, dtype=float)
    v_src = np.asarray(v_src, dtype=float)
    if t_src.ndim != 1 or len(t_src) != len(v_src):
        raise ValueError(f"t_src must be 1-D with one time per value row, got shapes "
                         f"{t_src.shape} and {v_src.shape}")
    if len(t_src) > 1 and np.any(np.diff(t_src) < 0):
        raise ValueError("t_src must be sorted (non-decreasing)")
    idx = np.searchsorted(t_src, t_query, side="right") - 1
    out = v_src[np.clip(idx, 0, max(len(v_src) - 1, 0))] if len(v_src) else \
        np.full((len(t_query),) + v_src.shape[1:], np.nan)
    out = np.array(out, dtype=float)
    out[idx < 0] = np.nan
    return out


def rmse(error: np.ndarray) -> float:
    """Root mean square of the finite entries (NaN if there are none)."""
    e = np.asarray(error, dtype=float)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))) if e.size else math.nan


@dataclass
class StepMetrics:
    """
    Response of one line to one setpoint change (times relative to the
    analysis start, flows in m^3/s).
    """

    line: str
    t_change_s: float
    from_m3_s: float
    to_m3_s: float
    hold_s: float
    settling_time_s: float          # NaN: not settled before the next change
    overshoot_pct: float
    band_m3_s: float

    @property
    def settled(self) -> bool:
        return math.isfinite(self.settling_time_s)


def setpoint_changes(t: np.ndarray, r: np.ndarray, t_end: float, *, min_hold_s: float = 1.0,
                     tol: float = 0.0) -> list[tuple[float, float, float | None, float]]:
    """
    Runs of equal setpoints lasting at least ``min_hold_s``.

    Returns ``(t_change, t_next, r_from, r_to)`` per run: ``t_next`` is the
    start of the next run (or ``t_end``), ``r_from`` the setpoint before
    (None for the first run).
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(r, dtype=float)
    if t.shape != r.shape or t.ndim != 1:
        raise ValueError(f"t and r must be 1-D of equal length, got {t.shape} and {r.shape}")
    keep = np.isfinite(r)
    t, r = t[keep], r[keep]
    if not len(t):
        return []
    starts = [0] + [k for k in range(1, len(r)) if abs(r[k] - r[k - 1]) > tol]
    out = []
    for j, k in enumerate(starts):
        t_next = t[starts[j + 1]] if j + 1 < len(starts) else t_end
        if t_next - t[k] < min_hold_s:
            continue
        out.append((float(t[k]), float(t_next), None if k == 0 else float(r[k - 1]),
                    float(r[k])))
    return out


def step_response(t: np.ndarray, y: np.ndarray, t0: float, t1: float, r_from: float,
                  r_to: float, *, band: float = 0.02, abs_tol: float = 0.0
                  ) -> tuple[float, float, float]:
    """
    Settling time (s after ``t0``), overshoot (% of the step) and the
    band (m^3/s) of the response ``y(t)`` on ``[t0, t1)`` to a step from
    ``r_from`` to ``r_to`` (see the module docstring).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    sel = (t >= t0) & (t < t1) & np.isfinite(y)
    ts, ys = t[sel], y[sel]
    step = r_to - r_from
    width = max(band * abs(step), abs_tol)
    if not len(ts) or step == 0:
        return math.nan, math.nan, width
    outside = np.abs(ys - r_to) > width
    if outside[-1]:
        settling = math.nan
    elif not outside.any():
        settling = float(ts[0] - t0)
    else:
        last_out = int(np.nonzero(outside)[0][-1])
        settling = float(ts[last_out + 1] - t0)
    excess = (ys - r_to) if step > 0 else (r_to - ys)
    overshoot = max(float(excess.max()), 0.0) / abs(step) * 100.0
    return settling, overshoot, width


@dataclass
class Limits:
    """
    Pressure limits, each a step function of time: ``(times, values)``
    sorted; the first value also holds before its time.
    """

    pressure_min_pa: tuple[np.ndarray, np.ndarray]
    pressure_max_pa: tuple[np.ndarray, np.ndarray]
    pressure_rate_max_pa_s: tuple[np.ndarray, np.ndarray]
    source: str

    @classmethod
    def constant(cls, p_min: float, p_max: float, rate_max: float, source: str) -> "Limits":
        if not (math.isfinite(p_min) and math.isfinite(p_max) and p_min < p_max):
            raise ValueError(f"need finite pressure_min_pa < pressure_max_pa, got "
                             f"{p_min} and {p_max}")
        if not (math.isfinite(rate_max) and rate_max > 0):
            raise ValueError(f"pressure_rate_max_pa_s must be finite and > 0, got {rate_max}")
        one = np.array([-np.inf])
        return cls((one, np.array([p_min])), (one, np.array([p_max])),
                   (one, np.array([rate_max])), source)

    def at(self, name: str, t: np.ndarray) -> np.ndarray:
        times, values = getattr(self, name)
        idx = np.searchsorted(times, np.asarray(t, dtype=float), side="right") - 1
        return values[np.clip(idx, 0, len(values) - 1)]

    def describe(self) -> str:
        def fmt(name, scale, unit):
            _, v = getattr(self, name)
            vals = sorted(set(float(x) for x in v), key=list(v).index)
            return "/".join(f"{x / scale:g}" for x in vals) + f" {unit}"
        return (f"p in [{fmt('pressure_min_pa', PA_PER_KPA, 'kPa')}, "
                f"{fmt('pressure_max_pa', PA_PER_KPA, 'kPa')}], rate "
                f"{fmt('pressure_rate_max_pa_s', PA_PER_KPA, 'kPa/s')} ({self.source})")


@dataclass
class Violations:
    """Commands of one line outside the limits (counts, worst excess, first time)."""

    commands: int = 0
    below_min: int = 0
    above_max: int = 0
    too_fast: int = 0
    worst_below_pa: float = 0.0
    worst_above_pa: float = 0.0
    worst_rate_pa_s: float = 0.0
    first_t_s: float = math.nan

    @property
    def total(self) -> int:
        return self.below_min + self.above_max + self.too_fast


def pressure_violations(t: np.ndarray, u: np.ndarray, limits: Limits,
                        t_ref: float = 0.0) -> list[Violations]:
    """
    Per column of ``u`` (``(N, n)`` commands stamped ``t``), the commands
    outside ``limits`` (see the module docstring); times relative to ``t_ref``.
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or len(t) != len(u):
        raise ValueError(f"u must be (N, n) with one row per time, got {u.shape} for "
                         f"{len(t)} times")
    lo = limits.at("pressure_min_pa", t)
    hi = limits.at("pressure_max_pa", t)
    rate = limits.at("pressure_rate_max_pa_s", t)
    out = []
    for i in range(u.shape[1]):
        v = Violations(commands=int(np.isfinite(u[:, i]).sum()))
        col = u[:, i]
        below = col < lo - BOUND_REL_TOL * np.maximum(np.abs(lo), 1.0)
        above = col > hi + BOUND_REL_TOL * np.maximum(np.abs(hi), 1.0)
        fast = np.zeros(len(col), dtype=bool)
        if len(col) > 1:
            dt = np.diff(t)
            du = np.abs(np.diff(col))
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(dt > 0, du / np.where(dt > 0, dt, 1.0),
                             np.where(du > 0, np.inf, 0.0))
            fast[1:] = r > rate[1:] * (1 + RATE_REL_TOL)
            if fast.any():
                v.worst_rate_pa_s = float(r[fast[1:]].max())
        v.below_min, v.above_max, v.too_fast = int(below.sum()), int(above.sum()), \
            int(fast.sum())
        if below.any():
            v.worst_below_pa = float((lo - col)[below].max())
        if above.any():
            v.worst_above_pa = float((col - hi)[above].max())
        bad = below | above | fast
        if bad.any():
            v.first_t_s = float(t[np.argmax(bad)] - t_ref)
        out.append(v)
    return out


@dataclass
class SolveTimeStats:
    status: str
    key: str
    n: int
    mean_ms: float
    median_ms: float
    p95_ms: float
    p99_ms: float
    max_ms: float


def solve_time_stats(samples: list[tuple[str, float]], key: str = SOLVE_TIME_KEY
                     ) -> list[SolveTimeStats]:
    """Statistics per diagnostic status name of ``(status_name, value_ms)`` pairs."""
    by: dict[str, list[float]] = {}
    for name, v in samples:
        if math.isfinite(v):
            by.setdefault(name, []).append(v)
    out = []
    for name, vals in sorted(by.items()):
        a = np.asarray(vals)
        out.append(SolveTimeStats(name, key, len(a), float(a.mean()), float(np.median(a)),
                                  float(np.percentile(a, 95)), float(np.percentile(a, 99)),
                                  float(a.max())))
    return out


# ===================================================================== bag
@dataclass
class LineMetrics:
    name: str
    rmse_m3_s: float
    samples: int
    steps: list[StepMetrics] = field(default_factory=list)
    violations: Violations | None = None

    @property
    def rmse_ul_s(self) -> float:
        return self.rmse_m3_s / UL


@dataclass
class BagAnalysis:
    """Everything :func:`analyze_bag` found; see :meth:`report`."""

    bag: str
    complete: bool
    recovery_note: str
    source: str
    source_description: str
    line_names: list[str]
    t_start: float                      # analysis window, bag time (s)
    t_end: float
    lines: dict[str, LineMetrics]
    limits: Limits | None
    limits_note: str
    solve_times: list[SolveTimeStats]
    warnings: list[str]
    data: BagData = field(repr=False)
    flows: np.ndarray = field(repr=False)          # (N, n) source flows in the window
    flow_t: np.ndarray = field(repr=False)
    setpoints_held: np.ndarray = field(repr=False)  # (N, n) r(t) at the flow samples

    @property
    def rmse_ul_s(self) -> dict[str, float]:
        return {n: m.rmse_ul_s for n, m in self.lines.items()}

    @property
    def rmse_m3_s(self) -> dict[str, float]:
        return {n: m.rmse_m3_s for n, m in self.lines.items()}

    def to_dict(self) -> dict:
        """JSON-friendly summary (SI units, NaN as None)."""
        def clean(x):
            if isinstance(x, float):
                return x if math.isfinite(x) else None
            if isinstance(x, dict):
                return {k: clean(v) for k, v in x.items()}
            if isinstance(x, (list, tuple)):
                return [clean(v) for v in x]
            return x
        return clean({
            "bag": self.bag, "complete": self.complete, "recovery_note": self.recovery_note,
            "source": self.source, "source_description": self.source_description,
            "t_start_s": self.t_start, "t_end_s": self.t_end,
            "lines": {n: {"rmse_m3_s": m.rmse_m3_s, "rmse_ul_s": m.rmse_ul_s,
                          "samples": m.samples, "steps": [asdict(s) for s in m.steps],
                          "violations": asdict(m.violations) if m.violations else None}
                      for n, m in self.lines.items()},
            "limits": self.limits.describe() if self.limits else None,
            "limits_note": self.limits_note,
            "solve_times": [asdict(s) for s in self.solve_times],
            "warnings": list(self.warnings), "custom_data": dict(self.data.custom_data)})

    def report(self) -> str:
        """The text printed by the ``analyze`` command."""
        state = "complete" if self.complete else f"RECOVERED ({self.recovery_note})"
        out = [f"bag      {self.bag} ({state}, {self.data.duration_s:.1f} s)",
               f"source   {self.source_description}",
               f"window   {self.t_start:.3f} .. {self.t_end:.3f} s (bag time); times below "
               "are relative to its start", ""]
        out.append(f"{'line':<12}{'RMSE uL/s':>10}{'samples':>9}  "
                   f"{'settling 2% (s) per change':<30}{'overshoot (%)'}")
        for n, m in self.lines.items():
            st = ", ".join("-" if not s.settled else f"{s.settling_time_s:.2f}"
                           for s in m.steps) or "(no steps)"
            ov = ", ".join(f"{s.overshoot_pct:.1f}" for s in m.steps) or "-"
            out.append(f"{n:<12}{m.rmse_ul_s:>10.3f}{m.samples:>9}  {st:<30}{ov}")
        steps = [s for m in self.lines.values() for s in m.steps]
        if steps:
            out += ["", "setpoint changes ('-' = not settled before the next change):"]
            for s in steps:
                settle = f"{s.settling_time_s:.2f} s" if s.settled else "not settled"
                out.append(f"  {s.line:<10} t={s.t_change_s:7.2f} s  {s.from_m3_s / UL:6.2f} ->"
                           f" {s.to_m3_s / UL:6.2f} uL/s  settling {settle:<12} overshoot "
                           f"{s.overshoot_pct:5.1f} %  (band {s.band_m3_s / UL:.3f} uL/s)")
        out += ["", f"constraint violations of {PRESSURE_COMMANDS}"
                + (f": {self.limits.describe()}" if self.limits else "")]
        if self.limits is None:
            out.append(f"  not checked: {self.limits_note}")
        else:
            for n, m in self.lines.items():
                v = m.violations
                if v is None:
                    continue
                text = (f"  {n:<10} {v.commands} commands: {v.below_min} below min, "
                        f"{v.above_max} above max, {v.too_fast} faster than the rate limit")
                if v.total:
                    text += (f" (worst {v.worst_below_pa:g} Pa below, {v.worst_above_pa:g} Pa "
                             f"above, {v.worst_rate_pa_s:g} Pa/s; first at "
                             f"t={v.first_t_s:.2f} s)")
                out.append(text)
        out += ["", "MPC solve time (/diagnostics key solve_time_ms)"]
        if not self.solve_times:
            out.append("  none recorded (no controller reported solve_time_ms)")
        for s in self.solve_times:
            out.append(f"  {s.status}: {s.n} reports, mean {s.mean_ms:.3f} ms, median "
                       f"{s.median_ms:.3f}, p95 {s.p95_ms:.3f}, p99 {s.p99_ms:.3f}, "
                       f"max {s.max_ms:.3f} ms")
        if self.warnings:
            out += ["", "warnings:"] + [f"  {w}" for w in self.warnings]
        return "\n".join(out)


def _bench_limits(bench_file: str | None):
    from microflu_plant.bench import BenchError, load_bench
    if bench_file is None:
        try:
            from ament_index_python.packages import get_package_share_directory
            bench_file = f"{get_package_share_directory('microflu_plant')}/config/bench.yaml"
        except Exception as exc:  # noqa: BLE001 - not installed
            return None, f"no bench file given and microflu_plant is not installed ({exc})"
    try:
        lim = load_bench(bench_file).limits
    except BenchError as exc:
        return None, f"bench file unusable: {exc}"
    return {"pressure_min_pa": lim.pressure_min_pa, "pressure_max_pa": lim.pressure_max_pa,
            "pressure_rate_max_pa_s": lim.pressure_rate_max_pa_s}, f"bench file {bench_file}"


def resolve_limits(data: BagData, node: str | None = None, bench_file: str | None = None
                   ) -> tuple[Limits | None, str]:
    """
    The pressure limits in effect over the run (see the module docstring).

    Each of ``pressure_min_pa``, ``pressure_max_pa``, ``pressure_rate_max_pa_s``
    follows the recorded ``/parameter_events`` of the controller node (``node``,
    or the single node that has ``pressure_max_pa``) from its first event on;
    before that, or without events, the bench file's value holds (default:
    microflu_plant's installed ``bench.yaml``).  Returns ``(None, reason)`` if
    a limit is known from neither.
    """
    nodes = sorted({p.node for p in data.parameters if p.name in LIMIT_PARAMETERS})
    note = ""
    chosen = None
    if node is not None:
        chosen = "/" + node.lstrip("/")
        if chosen not in nodes:
            note = f"no limit parameter events of node {chosen} (nodes with some: {nodes})"
            chosen = None
    elif len(nodes) == 1:
        chosen = nodes[0]
    elif len(nodes) > 1:
        note = f"several nodes have limit parameters {nodes}: choose one with limits_node"
    bench, bench_src = _bench_limits(bench_file)
    series, from_events, from_bench = {}, [], []
    for name in LIMIT_PARAMETERS:
        ev = sorted(((p.log_t, float(p.value)) for p in data.parameters
                     if chosen is not None and p.node == chosen and p.name == name
                     and isinstance(p.value, (int, float)) and not isinstance(p.value, bool)),
                    key=lambda e: e[0])
        if ev:
            first = bench[name] if bench is not None else ev[0][1]
            series[name] = (np.array([-np.inf] + [e[0] for e in ev]),
                            np.array([first] + [e[1] for e in ev]))
            from_events.append(name)
        elif bench is not None:
            series[name] = (np.array([-np.inf]), np.array([bench[name]]))
            from_bench.append(name)
        else:
            return None, "; ".join(x for x in (note, f"{name}: no parameter event and "
                                               f"{bench_src}") if x)
    parts = []
    if from_events:
        parts.append(f"{', '.join(from_events)} from parameter events of {chosen}")
    if from_bench:
        parts.append(f"{', '.join(from_bench)} from {bench_src}")
    return Limits(series["pressure_min_pa"], series["pressure_max_pa"],
                  series["pressure_rate_max_pa_s"], "; ".join(parts)), note


def analyze_bag(path, *, source: str = FLOW_RATES, t_start_s: float | None = None,
                t_end_s: float | None = None, settling_band: float = 0.02,
                settling_abs_tol_m3_s: float = 0.0, min_hold_s: float = 1.0,
                limits: Limits | None = None, limits_node: str | None = None,
                bench_file: str | None = None, namespace: str | None = None,
                progress: Callable[[float], None] | None = None,
                data: BagData | None = None) -> BagAnalysis:
    """
    Analyse a recorded experiment (see the module docstring).

    Parameters
    ----------
    path : path-like
        Bag directory, crashed-recording directory or lone ``.mcap``.
    source : {'flow_rates', 'plant_state', 'flow_estimate'}
        Which flows are compared with the setpoints.
    t_start_s, t_end_s : float, optional
        Analysis window in bag time (s); default first setpoint .. last sample.
    settling_band, settling_abs_tol_m3_s, min_hold_s
        Settling band (fraction of the step), its floor (m^3/s), shortest step (s).
    limits, limits_node, bench_file : optional
        Pressure limits; default from the parameter events of ``limits_node`` (any single
        node that has them), else from ``bench_file``.
    namespace, progress : optional
        Namespace of the bag's topics; called with the fraction of the bag read.
    data : BagData, optional
        Already loaded data (to analyse one bag with several sources).

    Raises
    ------
    BagError
        The bag cannot be read, or lacks what the metrics need (the message names the
        topic).  ValueError: unknown source or bad option values.

    """
    _check_options(source, settling_band, settling_abs_tol_m3_s, min_hold_s)
    if data is None:
        data = load_bag(path, namespace=namespace, progress=progress)
    warnings: list[str] = []
    sp = _setpoints(data, warnings)
    line_names = [n for n in sp.names]
    t_all, y_all = _source_flows(data, source, line_names)
    (t0, t1), t_w, y_w, r_w = _window(sp, t_all, y_all, t_start_s, t_end_s)
    lines = {name: _line_metrics(sp, i, name, t_w, y_w, r_w, (t0, t1), t_start_s is not None,
                                 (settling_band, settling_abs_tol_m3_s, min_hold_s))
             for i, name in enumerate(line_names)}
    limits, limits_note = (limits, "given by the caller") if limits is not None else \
        resolve_limits(data, limits_node, bench_file)
    _check_commands(data, limits, line_names, (t0, t1), lines, warnings)
    if not data.complete:
        warnings.append(f"bag was not closed cleanly; analysed what was recovered "
                        f"({data.recovery_note})")
    return BagAnalysis(
        bag=data.path, complete=data.complete, recovery_note=data.recovery_note,
        source=source, source_description=f"{SOURCES[source]} on "
        f"{data.topics.get(source, source)}", line_names=line_names, t_start=t0, t_end=t1,
        lines=lines, limits=limits, limits_note=limits_note,
        solve_times=(_solve_window_stats(data)
                     or solve_time_stats(_solve_samples(data))), warnings=warnings, data=data,
        flows=y_w, flow_t=t_w, setpoints_held=r_w)


def _check_options(source: str, settling_band: float, settling_abs_tol_m3_s: float,
                   min_hold_s: float) -> None:
    if source not in SOURCES:
        raise ValueError(f"source must be one of {sorted(SOURCES)}, got '{source}'")
    if not 0 < settling_band < 1:
        raise ValueError(f"settling_band must be in (0, 1), got {settling_band}")
    if settling_abs_tol_m3_s < 0 or min_hold_s < 0:
        raise ValueError("settling_abs_tol_m3_s and min_hold_s must be >= 0")


def _setpoints(data: BagData, warnings: list[str]):
    sp = data.series(FLOW_SETPOINTS)
    if sp is None or not len(sp):
        raise BagError(f"{data.path} has no {FLOW_SETPOINTS} messages: the tracking metrics "
                       f"need the setpoints (record {FLOW_SETPOINTS})")
    if sp.skipped:
        warnings.append(f"{sp.skipped} {FLOW_SETPOINTS} messages with other line names "
                        "skipped")
    return sp


def _source_flows(data: BagData, source: str, line_names) -> tuple[np.ndarray, np.ndarray]:
    """(times, flows (N, n)) of the analysed source, columns in line order."""
    if source == PLANT_STATE:
        ps = data.series(PLANT_STATE)
        if ps is None or not len(ps):
            raise BagError(f"{data.path} has no {PLANT_STATE} messages: true flows exist "
                           f"only in simulation (use source='{FLOW_RATES}')")
        try:
            return ps.t, ps.columns("position", [f"{n}.q_line" for n in line_names])
        except KeyError as exc:
            raise BagError(f"{PLANT_STATE} lacks the true line flows: {exc.args[0]}") from None
    s = data.series(source)
    if s is None or not len(s):
        raise BagError(f"{data.path} has no {source} messages")
    try:
        return s.t, s.columns("velocity", line_names)
    except KeyError as exc:
        raise BagError(f"{source} and {FLOW_SETPOINTS} name different lines: "
                       f"{exc.args[0]}") from None


def _window(sp, t_all, y_all, t_start_s, t_end_s):
    """((t0, t1), times, flows and held setpoints) of the analysis window."""
    t0 = float(sp.t[0]) if t_start_s is None else float(t_start_s)
    t1 = float(t_all[-1]) if t_end_s is None else float(t_end_s)
    if t1 <= t0:
        raise BagError(f"empty analysis window: start {t0:.3f} s >= end {t1:.3f} s")
    win = (t_all >= t0) & (t_all <= t1)
    t_w, y_w = t_all[win], y_all[win]
    return (t0, t1), t_w, y_w, zero_order_hold(t_w, sp.t, sp.velocity)


def _line_metrics(sp, i: int, name: str, t_w, y_w, r_w, window, windowed: bool,
                  options) -> LineMetrics:
    """
    RMSE and steps of line ``i``; ``options`` = (settling band, its floor,
    minimum hold).
    """
    err = y_w[:, i] - r_w[:, i]
    return LineMetrics(name, rmse(err), int(np.isfinite(err).sum()),
                       _line_steps(sp, i, name, t_w, y_w[:, i], window, windowed, *options))


def _line_steps(sp, i: int, name: str, t_w, y_i, window, windowed: bool, settling_band,
                settling_abs_tol_m3_s, min_hold_s) -> list[StepMetrics]:
    """The setpoint changes of line ``i`` in the window and their responses."""
    t0, t1 = window
    r_sp = sp.velocity
    sp_sel = (sp.t >= t0) & (sp.t <= t1)
    t_sp, r_line = sp.t[sp_sel], r_sp[sp_sel, i]
    if windowed:      # the setpoint in effect at the window start
        r0 = zero_order_hold(np.array([t0]), sp.t, r_sp[:, i])
        if np.isfinite(r0[0]) and (not len(t_sp) or t_sp[0] > t0):
            t_sp, r_line = np.r_[t0, t_sp], np.r_[r0[0], r_line]
    steps = []
    for (tc, tn, r_from, r_to) in setpoint_changes(t_sp, r_line, t1 + 1e-9,
                                                   min_hold_s=min_hold_s):
        if r_from is None:
            first = y_i[(t_w >= tc) & np.isfinite(y_i)]
            if not len(first):
                continue
            r_from = float(first[0])
        if abs(r_to - r_from) <= max(1e-3 * abs(r_to), 1e-15):
            continue
        settle, over, band = step_response(t_w, y_i, tc, tn, r_from, r_to,
                                           band=settling_band, abs_tol=settling_abs_tol_m3_s)
        steps.append(StepMetrics(name, tc - t0, r_from, r_to, tn - tc, settle, over, band))
    return steps


def _check_commands(data: BagData, limits, line_names, window, lines, warnings) -> None:
    """The violations of the recorded commands in the window, per line."""
    t0, t1 = window
    cmd = data.series(PRESSURE_COMMANDS)
    if cmd is None or not len(cmd):
        warnings.append(f"no {PRESSURE_COMMANDS} recorded: constraints not checked")
        return
    if limits is None:
        return
    try:
        u = cmd.columns("effort", line_names)
    except KeyError as exc:
        warnings.append(f"{PRESSURE_COMMANDS}: {exc.args[0]}; constraints not checked")
        return
    sel = (cmd.t >= t0) & (cmd.t <= t1)
    for name, v in zip(line_names, pressure_violations(cmd.t[sel], u[sel], limits, t0)):
        lines[name].violations = v


def _solve_window_stats(data: BagData) -> list[SolveTimeStats]:
    """
    Per status name, the last report's statistics of every solve in the
    node's window (``solve_time_p99_ms``, ...: microflu_common.diagnostics
    .solve_time_values); empty for a bag without them.
    """
    last: dict[str, dict] = {}
    for d in data.diagnostics:
        if d.values.get("solve_time_p99_ms", ""):
            last[d.name] = d.values
    out = []
    for name, v in sorted(last.items()):
        try:
            out.append(SolveTimeStats(name, SOLVE_TIME_KEY, int(v["solve_time_count"]),
                                      *(float(v[f"solve_time_{k}_ms"])
                                        for k in ("mean", "p50", "p95", "p99", "max"))))
        except (KeyError, ValueError):
            continue
    return out


def _solve_samples(data: BagData) -> list[tuple[str, float]]:
    samples = []
    for d in data.diagnostics:
        if SOLVE_TIME_KEY in d.values:
            try:
                samples.append((d.name, float(d.values[SOLVE_TIME_KEY])))
            except ValueError:
                pass
    return samples
