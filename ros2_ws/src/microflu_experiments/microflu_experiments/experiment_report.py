"""Table 1, settling times, constraint checks, figures and the Markdown report
of a set of experiment runs (see ``run_experiments``).  Everything is read
back from the recorded bags through :func:`analysis.analyze_bag`."""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path

import numpy as np

from .analysis import analyze_bag
from .figures import plot_analysis

from microflu_common.units import M3_S_PER_UL_S as UL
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
    """Analyse every successful run in place; return the number of
    constraint violations found (commands out of bounds or too fast)."""
    source = "plant_state" if args.flow_source == "true" else "flow_rates"
    violations = 0
    for r in results:
        if not r.ok:
            continue
        print(f"analysing {r.profile} / {r.controller} ...", flush=True)
        try:
            a = analyze_bag(r.bag, source=source, limits_node=r.controller,
                            bench_file=str(bench_file),
                            settling_abs_tol_m3_s=args.settling_floor * UL)
        except Exception as exc:  # noqa: BLE001 - report it as a failed run
            r.ok, r.error = False, f"analysis failed: {exc}"
            continue
        r.metrics = a
        r.steady_errors = _steady_state_errors(a)
        r.violations = sum(m.violations.total for m in a.lines.values() if m.violations)
        if a.limits is None:
            r.ok, r.error = False, f"constraints not checked: {a.limits_note}"
        violations += r.violations
        r.figure = plot_analysis(a, r.bag.parent / "figure.png",
                                 title=f"{r.profile} - {r.controller.upper()}")
    return violations


def _cell(x: float) -> str:
    return f"{x:.3f}" if x is not None and math.isfinite(x) else "  -  "


def table1(results) -> tuple[list[str], int, int]:
    """Rows of the paper's Table 1 and (cells where MPC < PI, cells compared)."""
    done = {(r.profile, r.controller): r for r in results if r.ok and r.metrics}
    profiles = list(dict.fromkeys(r.profile for r in results))
    lines = next((r.metrics.line_names for r in done.values()), [])
    head = f"{'Reference':<18}{'':<6}" + "".join(f"{'RMSE ' + n:>14}" for n in lines)
    rows = [head, "-" * len(head)]
    better = compared = 0
    for p in profiles:
        for c in ("mpc", "pi"):
            r = done.get((p, c))
            if r is None:
                continue
            rows.append(f"{p if c == 'mpc' or (p, 'mpc') not in done else '':<18}"
                        f"{c.upper():<6}" + "".join(f"{_cell(r.metrics.rmse_ul_s[n]):>14}"
                                                   for n in lines))
        m, q = done.get((p, "mpc")), done.get((p, "pi"))
        if m and q:
            for n in lines:
                compared += 1
                better += m.metrics.rmse_ul_s[n] < q.metrics.rmse_ul_s[n]
    return rows, better, compared


def settling_rows(results) -> list[str]:
    """Mean 2 % settling time per line of every run, and PI/MPC ratios."""
    rows = []
    by = {(r.profile, r.controller): r for r in results
          if r.ok and r.metrics and r.kind == "steps"}
    for r in by.values():
        cells = []
        for n in r.metrics.line_names:
            st = [s.settling_time_s for s in r.metrics.lines[n].steps if s.settled]
            steps = len(r.metrics.lines[n].steps)
            cells.append(f"{n} {np.mean(st):.2f} s ({len(st)}/{steps})" if st
                         else f"{n} - (0/{steps})")
        rows.append(f"{r.profile:<18}{r.controller.upper():<6}" + ", ".join(cells))
    for p in dict.fromkeys(k[0] for k in by):
        m, q = by.get((p, "mpc")), by.get((p, "pi"))
        if not (m and q):
            continue
        ratios = []
        for n in m.metrics.line_names:
            sm = [s.settling_time_s for s in m.metrics.lines[n].steps if s.settled]
            sp = [s.settling_time_s for s in q.metrics.lines[n].steps if s.settled]
            if sm and sp:
                ratios.append(f"{n} {np.mean(sp) / np.mean(sm):.1f}x")
        if ratios:
            rows.append(f"{p:<18}PI/MPC " + ", ".join(ratios))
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


def write_report(results, results_dir: Path, runs_wall_s: float, args) -> Path:
    """Print the tables and write ``report.md`` and ``results.json``."""
    rows, better, compared = table1(results)
    source = "true flows (plant_state)" if args.flow_source == "true" else \
        "measured flows (flow_rates, with noise)"
    text = ["", f"Table 1: RMSE of the {source} against the setpoints, uL/s", *rows]
    if compared:
        text.append(f"MPC below PI in {better} of {compared} cells")
    text += ["", f"settling time (band max(2 % of the step, {args.settling_floor:g} uL/s)), "
             "mean over the setpoint changes (settled/changes):",
             *settling_rows(results), ""]
    for r in results:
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
        text.append(f"{r.profile:<18}{r.controller.upper():<5}{r.sim_s:5.1f} s sim in "
                    f"{r.wall_s:5.1f} s wall ({speed:4.1f}x incl. start-up): {state}{extra}")
    text.append(f"\nruns took {runs_wall_s:.0f} s wall on {_machine()}")
    print("\n".join(text), flush=True)

    md = ["# microflu experiments", "",
          f"Bench of the plant: `{args.plant_bench or 'nominal bench.yaml'}`; flows for the "
          f"RMSE: {source}; overrides: {args.overrides or 'none'}; seed {args.seed}.", "",
          "```", *text, "```", ""]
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
    report = results_dir / "report.md"
    report.write_text("\n".join(md))
    summary = {
        "machine": _machine(), "runs_wall_s": runs_wall_s, "flow_source": args.flow_source,
        "plant_bench": str(args.plant_bench) if args.plant_bench else None,
        "overrides": args.overrides, "mpc_better_cells": better, "cells": compared,
        "runs": [{"profile": r.profile, "controller": r.controller, "ok": r.ok,
                  "error": r.error, "wall_s": r.wall_s, "sim_s": r.sim_s,
                  "bag": str(r.bag), "figure": str(r.figure) if r.figure else None,
                  "violations": r.violations,
                  "steady_state_errors_ul_s": r.steady_errors,
                  "analysis": r.metrics.to_dict() if r.metrics is not None else None}
                 for r in results]}
    (results_dir / "results.json").write_text(json.dumps(summary, indent=1, default=str))
    return report
