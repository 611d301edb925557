"""Table 1, settling times, constraint checks, figures and the Markdown report
of a set of experiment runs (see ``run_experiments``).  Everything is read
back from the recorded bags through :func:`analysis.analyze_bag`.

The columns are the controllers of the runs: the product's controllers in the
graph's order (:mod:`microflu_common.graph`: MPC, then the PI baseline), then
any other in the order of the runs.  The first is compared with each of the
others, cell by cell ("MPC below PI in 9 of 9 cells") and by settling time
("PI/MPC").
"""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path

import numpy as np

from microflu_common.graph import GRAPH
from microflu_common.topics import FLOW_RATES, PLANT_STATE
from microflu_common.units import M3_S_PER_UL_S as UL

from .analysis import analyze_bag
from .figures import plot_analysis
#: steady state = the last quarter of each hold (at least 1 s) of a hold that
#: lasted long enough to settle (a run cut short ends on a transient)
STEADY_FRACTION = 0.25
STEADY_MIN_HOLD_S = 4.0


def _steady_state_errors(analysis) -> dict[str, list[float]]:
    """Mean flow error (uL/s) over the end of every constant-setpoint hold."""
    t = analysis.flow_t
    out = {}
    for k, name in enumerate(analysis.line_names):
        errors = []
        for step in analysis.lines[name].steps:
            if step.hold_s < STEADY_MIN_HOLD_S:
                continue
            t0 = step.t_change_s + analysis.t_start
            t1 = t0 + step.hold_s
            w0 = t1 - max(1.0, STEADY_FRACTION * step.hold_s)
            sel = (t >= w0) & (t < t1)
            if sel.sum() >= 5:
                err = analysis.flows[sel, k] - analysis.setpoints_held[sel, k]
                errors.append(float(err.mean() / UL))
        out[name] = errors
    return out


def analyse_runs(results, bench_file: Path, args) -> int:
    """Analyse every successful run not analysed yet, in place; return the
    number of constraint violations found in all of them (commands out of
    bounds or too fast).  The runner analyses each run while the next one
    starts (:func:`analyse_run`); this picks up the rest."""
    for r in results:
        if r.ok and r.metrics is None:
            analyse_run(r, bench_file, args)
    return sum(r.violations for r in results if r.violations)


def analyse_run(r, bench_file: Path, args) -> None:
    """Analyse one successful run in place (metrics, steady-state errors,
    violations, figure); a failure marks the run failed with the reason."""
    source = PLANT_STATE if args.flow_source == "true" else FLOW_RATES
    print(f"analysing {r.profile} / {r.controller} ...", flush=True)
    try:
        a = analyze_bag(r.bag, source=source, limits_node=r.controller,
                        bench_file=str(bench_file),
                        settling_abs_tol_m3_s=args.settling_floor * UL)
    except Exception as exc:  # noqa: BLE001 - report it as a failed run
        r.ok, r.error = False, f"analysis failed: {exc}"
        return
    r.metrics = a
    r.steady_errors = _steady_state_errors(a)
    r.violations = sum(m.violations.total for m in a.lines.values() if m.violations)
    if a.limits is None:
        r.ok, r.error = False, f"constraints not checked: {a.limits_note}"
    r.figure = plot_analysis(a, r.bag.parent / "figure.png",
                             title=f"{r.profile} - {r.controller.upper()}")


def _cell(x: float) -> str:
    return f"{x:.3f}" if x is not None and math.isfinite(x) else "  -  "


def controllers_of(results) -> list[str]:
    """The controllers of ``results``: the graph's first, in its order, then
    the others in the order of the runs."""
    present = list(dict.fromkeys(r.controller for r in results))
    known = [c for c in GRAPH.controllers() if c in present]
    return known + [c for c in present if c not in known]


def table1(results) -> tuple[list[str], list[tuple[str, str, int, int]]]:
    """Rows of the paper's Table 1 and, for the first controller against each
    other one, ``(first, other, cells where first < other, cells compared)``."""
    done = {(r.profile, r.controller): r for r in results if r.ok and r.metrics}
    profiles = list(dict.fromkeys(r.profile for r in results))
    controllers = controllers_of(results)
    lines = next((r.metrics.line_names for r in done.values()), [])
    head = f"{'Reference':<18}{'':<6}" + "".join(f"{'RMSE ' + n:>14}" for n in lines)
    rows = [head, "-" * len(head)]
    for p in profiles:
        first_row = True
        for c in controllers:
            r = done.get((p, c))
            if r is None:
                continue
            rows.append(f"{p if first_row else '':<18}{c.upper():<6}"
                        + "".join(f"{_cell(r.metrics.rmse_ul_s[n]):>14}" for n in lines))
            first_row = False
    comparisons = []
    for other in controllers[1:]:
        better = compared = 0
        for p in profiles:
            m, q = done.get((p, controllers[0])), done.get((p, other))
            if m and q:
                for n in lines:
                    compared += 1
                    better += m.metrics.rmse_ul_s[n] < q.metrics.rmse_ul_s[n]
        comparisons.append((controllers[0], other, better, compared))
    return rows, comparisons


def _mean_settling(run, line: str) -> list[float]:
    return [s.settling_time_s for s in run.metrics.lines[line].steps if s.settled]


def settling_rows(results) -> list[str]:
    """Mean 2 % settling time per line of every run, and the ratios of every
    other controller's to the first's."""
    rows = []
    by = {(r.profile, r.controller): r for r in results
          if r.ok and r.metrics and r.kind == "steps"}
    for r in by.values():
        cells = []
        for n in r.metrics.line_names:
            st = _mean_settling(r, n)
            steps = len(r.metrics.lines[n].steps)
            cells.append(f"{n} {np.mean(st):.2f} s ({len(st)}/{steps})" if st
                         else f"{n} - (0/{steps})")
        rows.append(f"{r.profile:<18}{r.controller.upper():<6}" + ", ".join(cells))
    controllers = controllers_of(results)
    for p in dict.fromkeys(k[0] for k in by):
        for other in controllers[1:]:
            m, q = by.get((p, controllers[0])), by.get((p, other))
            if not (m and q):
                continue
            ratios = []
            for n in m.metrics.line_names:
                sm, sp = _mean_settling(m, n), _mean_settling(q, n)
                if sm and sp:
                    ratios.append(f"{n} {np.mean(sp) / np.mean(sm):.1f}x")
            if ratios:
                rows.append(f"{p:<18}{other.upper()}/{controllers[0].upper()} "
                            + ", ".join(ratios))
    return rows


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


def _source_text(args) -> str:
    return f"true flows ({PLANT_STATE})" if args.flow_source == "true" else \
        f"measured flows ({FLOW_RATES}, with noise)"


def _run_line(r) -> str:
    """One run's summary line: sim and wall time, state, violations, solve time."""
    state = "ok" if r.ok else f"FAILED: {r.error}"
    extra = ""
    if r.metrics is not None:
        sse = [abs(e) for errs in r.steady_errors.values() for e in errs]
        solve = next((s for s in r.metrics.solve_times), None)
        extra = (f", {r.violations} constraint violations"
                 + (f", max |steady-state error| {max(sse):.3f} uL/s" if sse else "")
                 + (f", solve p50 {solve.median_ms:.2f} ms p99 {solve.p99_ms:.2f} ms"
                    if solve else ""))
    speed = r.sim_s / r.wall_s if r.wall_s else 0.0
    return (f"{r.profile:<18}{r.controller.upper():<5}{r.sim_s:5.1f} s sim in "
            f"{r.wall_s:5.1f} s wall ({speed:4.1f}x incl. start-up): {state}{extra}")


def report_text(results, runs_wall_s: float, args) -> tuple[list[str], list]:
    """The printed report (Table 1, settling, one line per run) and the
    comparisons of :func:`table1`."""
    rows, comparisons = table1(results)
    text = ["", f"Table 1: RMSE of the {_source_text(args)} against the setpoints, uL/s",
            *rows]
    for first, other, better, compared in comparisons:
        if compared:
            text.append(f"{first.upper()} below {other.upper()} in {better} of {compared} "
                        "cells")
    text += ["", f"settling time (band max(2 % of the step, {args.settling_floor:g} uL/s)), "
             "mean over the setpoint changes (settled/changes):",
             *settling_rows(results), ""]
    text += [_run_line(r) for r in results]
    text.append(f"\nruns took {runs_wall_s:.0f} s wall on {_machine()}")
    return text, comparisons


def _markdown(results, results_dir: Path, text: list[str], args) -> str:
    md = ["# microflu experiments", "",
          f"Bench of the plant: `{args.plant_bench or 'nominal bench.yaml'}`; flows for the "
          f"RMSE: {_source_text(args)}; overrides: {args.overrides or 'none'}; "
          f"seed {args.seed}.", "", "```", *text, "```", ""]
    for r in results:
        md.append(f"## {r.profile} — {r.controller.upper()}")
        md.append("")
        if r.figure:
            md.append(f"![{r.profile} {r.controller}]({r.figure.relative_to(results_dir)})")
        md.append(f"bag: `{r.bag.relative_to(results_dir)}`, logs: "
                  f"`{(r.bag.parent / 'logs').relative_to(results_dir)}`")
        if not r.ok:
            md.append(f"**failed**: {r.error}")
        md.append("")
    return "\n".join(md)


def _summary(results, runs_wall_s: float, comparisons, args) -> dict:
    """``results.json``: the runs with their analyses, and the comparisons
    (the first also as ``<first>_better_cells`` / ``cells``)."""
    summary = {
        "machine": _machine(), "runs_wall_s": runs_wall_s, "flow_source": args.flow_source,
        "plant_bench": str(args.plant_bench) if args.plant_bench else None,
        "overrides": args.overrides}
    if comparisons:
        first, _, better, compared = comparisons[0]
        summary.update({f"{first}_better_cells": better, "cells": compared})
    summary["comparisons"] = [{"controller": a, "against": b, "better_cells": n, "cells": m}
                              for a, b, n, m in comparisons]
    summary["runs"] = [
        {"profile": r.profile, "controller": r.controller, "ok": r.ok, "error": r.error,
         "wall_s": r.wall_s, "sim_s": r.sim_s, "bag": str(r.bag),
         "figure": str(r.figure) if r.figure else None, "violations": r.violations,
         "steady_state_errors_ul_s": r.steady_errors,
         "analysis": r.metrics.to_dict() if r.metrics is not None else None}
        for r in results]
    return summary


def write_report(results, results_dir: Path, runs_wall_s: float, args) -> Path:
    """Print the tables and write ``report.md`` and ``results.json``."""
    text, comparisons = report_text(results, runs_wall_s, args)
    print("\n".join(text), flush=True)
    report = results_dir / "report.md"
    report.write_text(_markdown(results, results_dir, text, args))
    (results_dir / "results.json").write_text(
        json.dumps(_summary(results, runs_wall_s, comparisons, args), indent=1, default=str))
    return report
