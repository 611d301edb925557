#!/usr/bin/env python3
"""Issue 13's acceptance for the adaptive controller and the loop monitor,
in the in-process loop (``microflu_experiments.inprocess``: the same cores,
parameters and bags as the node graph, no DDS).

    scripts/adaptive_acceptance.py [--rigs config/rigs/a.yaml,...] [--profiles ...]
                                   [--controllers mpc,adaptive,pi] [--results DIR]
                                   [--set node.param=value ...] [--drift-minutes 10]
                                   [--markdown FILE]

For every rig (the plant runs on it; filter and controllers start from the
*nominal* config/bench.yaml, no offline identification) and the nominal bench:
Table 1 (RMSE of the true flows, uL/s) of every controller side by side, the
largest steady-state error per run, the cells where the adaptive controller
beats the PI, and on the nominal bench the cells within 5 % of the paper's
MPC.  ``--drift-minutes`` runs the adaptive controller at a constant setpoint
on the nominal bench and prints how far the regulator model moved.  Writes
``DIR/acceptance.json``.  Run it with ``. scripts/env.sh``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
DEFAULT_RIGS = ["fast_barely_damped", "fast_underdamped", "order_changed", "slow_overdamped",
                "viscosity_minus10", "viscosity_plus10", "tubing_plus30", "tubing_minus30"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rigs", default=",".join(DEFAULT_RIGS),
                   help="comma-separated rig names under config/rigs or bench paths")
    p.add_argument("--profiles", default="different_steps,equal_steps,triangle")
    p.add_argument("--controllers", default="mpc,adaptive,pi")
    p.add_argument("--results", type=Path, default=None)
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--drift-minutes", type=float, default=0.0)
    p.add_argument("--no-nominal", action="store_true", help="skip the nominal bench")
    p.add_argument("--markdown", type=Path, default=None,
                   help="also write Table 1 of every rig as a markdown table to this file")
    return p


def _overrides(items) -> dict:
    import yaml
    out: dict = {}
    for item in items:
        key, _, value = item.partition("=")
        node, _, param = key.partition(".")
        out.setdefault(node, {})[param] = yaml.safe_load(value)
    return out


def run_loop(controller: str, profile: str, plant_bench: Path, bag: Path, overrides: dict,
             seed: int = 0, duration_s: float | None = None, profiles: Path | None = None):
    """One in-process run; ``(loop, analysis, steady-state errors)``."""
    from microflu_common.graph import GRAPH
    from microflu_common.topics import PLANT_STATE
    from microflu_experiments.analysis import analyze_bag
    from microflu_experiments.experiment_report import _steady_state_errors
    from microflu_experiments.inprocess import Loop
    from microflu_experiments.sim_graph import SimRun
    from microflu_mpc.profiles import load_profile

    profiles = profiles or CONFIG / "profiles.yaml"
    length = load_profile(profiles, profile).duration_s
    run = SimRun(bag=bag, duration_s=length if duration_s is None else duration_s, seed=seed,
                 nominal_bench=CONFIG / "bench.yaml", plant_bench=plant_bench,
                 profile_file=profiles, profile_name=profile)

    def params_file(entry):
        return None if entry.params_file is None else CONFIG / entry.params_file

    loop = Loop(GRAPH.sim(controller), run, params_file, overrides)
    loop.execute()
    a = analyze_bag(bag, source=PLANT_STATE, limits_node=controller,
                    bench_file=str(CONFIG / "bench.yaml"))
    return loop, a, _steady_state_errors(a)


def _rig_path(name: str) -> Path:
    p = Path(name)
    return p if p.suffix == ".yaml" else CONFIG / "rigs" / f"{name}.yaml"


def table(rig: str, plant_bench: Path, args, overrides, work: Path) -> dict:
    """Every controller on every profile on one rig; prints Table 1."""
    out: dict = {}
    lines = None
    for profile in args.profiles.split(","):
        for ctrl in args.controllers.split(","):
            bag = work / f"{rig}_{profile}_{ctrl}"
            t0 = time.monotonic()
            try:
                loop, a, sse = run_loop(ctrl, profile, plant_bench, bag, overrides, args.seed)
            except (RuntimeError, ValueError) as exc:
                out[f"{profile}/{ctrl}"] = {"error": str(exc)}
                print(f"  {profile:16s} {ctrl:9s} FAILED: {exc}", flush=True)
                continue
            lines = a.line_names
            rmse = [a.lines[n].rmse_ul_s for n in lines]
            worst = max((abs(e) for n in lines for e in sse[n]), default=float("nan"))
            extra = _controller_extra(loop)
            out[f"{profile}/{ctrl}"] = {"rmse_ul_s": rmse, "max_steady_error_ul_s": worst,
                                        **extra}
            print(f"  {profile:16s} {ctrl:9s} " + " ".join(f"{v:7.3f}" for v in rmse)
                  + f"   sse {worst:.3f}   ({time.monotonic() - t0:.1f} s) "
                  + extra.get("note", ""), flush=True)
    return out


def _controller_extra(loop) -> dict:
    core = loop.controller.core
    out: dict = {}
    guard = getattr(loop.controller, "guard", None)
    if guard is not None:
        out["monitor_events"] = list(guard.events)
        out["first_alarm_s"] = guard.first_alarm_s
        out["switches"] = guard.switch.switches
        out["note"] = (f"alarm at {guard.first_alarm_s:.1f} s, {guard.switch.switches} "
                       "switches; " if guard.first_alarm_s is not None else "no alarm; ")
    adaptation = getattr(core, "adaptation", None)
    if adaptation is not None:
        out["rebuilds"] = adaptation.rebuilds
        out["models"] = [[m.gain, *m.coefficients] for m in adaptation.models]
        out["note"] = out.get("note", "") + f"rebuilds {adaptation.rebuilds}; " + "; ".join(
            ",".join(f"{c:.3g}" for c in m.coefficients) for m in adaptation.models)
    return out


def run_rmse(per_line) -> float:
    """The RMSE of a whole run: the quadratic mean of its lines' RMSE (uL/s)."""
    return float(np.sqrt(np.mean(np.square(per_line))))


def markdown(results: dict) -> str:
    """Table 1 of every rig as one markdown table (docs/adaptive_mpc.md)."""
    rows = ["| rig | profile | paper MPC | adaptive | PI | adaptive < PI | adaptive max "
            "steady-state error |", "| --- | --- | --- | --- | --- | --- | --- |"]
    cell = (lambda r: " / ".join(f"{v:.3f}" for v in r["rmse_ul_s"]) if "rmse_ul_s" in r
            else r.get("error", "-"))
    for rig, res in results.items():
        for prof in sorted({k.split("/")[0] for k in res if "/" in k}):
            ad, pi, mpc = (res.get(f"{prof}/{c}", {}) for c in ("adaptive", "pi", "mpc"))
            beats = (f"{sum(a < p for a, p in zip(ad['rmse_ul_s'], pi['rmse_ul_s']))}/"
                     f"{len(ad['rmse_ul_s'])}" if "rmse_ul_s" in ad and "rmse_ul_s" in pi
                     else "-")
            sse = ad.get("max_steady_error_ul_s", float("nan"))
            rows.append(f"| {rig} | {prof} | {cell(mpc)} | {cell(ad)} | {cell(pi)} | {beats} | "
                        + ("–" if sse != sse else f"{sse:.3f}") + " |")
    return "\n".join(rows) + "\n"


def verdicts(rig: str, res: dict, nominal: bool) -> list[str]:
    """The acceptance lines of one rig's results."""
    out = []
    profiles = sorted({k.split("/")[0] for k in res})
    beats = within = cells = 0
    sse_ok, worst_sse = True, 0.0
    for prof in profiles:
        ad, pi, mpc = (res.get(f"{prof}/{c}", {}) for c in ("adaptive", "pi", "mpc"))
        if "rmse_ul_s" not in ad:
            continue
        if "rmse_ul_s" in pi:
            beats += sum(a < p for a, p in zip(ad["rmse_ul_s"], pi["rmse_ul_s"]))
        if "rmse_ul_s" in mpc:
            within += sum(a <= 1.05 * m for a, m in zip(ad["rmse_ul_s"], mpc["rmse_ul_s"]))
        cells += len(ad["rmse_ul_s"])
        sse = ad["max_steady_error_ul_s"]
        sse_ok &= not sse > 0.05
        worst_sse = max(worst_sse, sse) if sse == sse else worst_sse
    out.append(f"{rig}: adaptive below PI in {beats}/{cells} cells; largest steady-state "
               f"error {worst_sse:.3f} uL/s ({'< 0.05' if sse_ok else 'NOT < 0.05'})"
               + (f"; within 5 % of the paper MPC in {within}/{cells} cells" if nominal
                  else ""))
    for prof in profiles:
        m, pi = res.get(f"{prof}/mpc", {}), res.get(f"{prof}/pi", {})
        if "rmse_ul_s" in m:
            alarm = m.get("first_alarm_s")
            vs = ("" if "rmse_ul_s" not in pi else " RMSE no worse than PI in "
                  f"{sum(a <= p for a, p in zip(m['rmse_ul_s'], pi['rmse_ul_s']))}/"
                  f"{len(pi['rmse_ul_s'])} lines; run RMSE (all lines) "
                  f"{run_rmse(m['rmse_ul_s']):.3f} against PI's {run_rmse(pi['rmse_ul_s']):.3f}")
            out.append(f"  {prof}: paper MPC monitor "
                       + ("no alarm" if alarm is None else f"first alarm at {alarm:.1f} s, "
                          f"{m.get('switches', 0)} switches") + vs)
    return out


def drift(minutes: float, work: Path, overrides: dict) -> dict:
    """The adaptive controller at a constant setpoint on the nominal bench."""
    from microflu_mpc.adaptation import time_scales
    profile = work / "constant_profile.yaml"
    profile.write_text(f"constant:\n  kind: steps\n  duration: {60.0 * minutes}\n  lines:\n"
                       "    - [[0.0, 1.0]]\n    - [[0.0, 2.0]]\n    - [[0.0, 3.0]]\n")
    loop, a, _ = run_loop("adaptive", "constant", CONFIG / "bench.yaml", work / "drift",
                          overrides, profiles=profile)
    ad = loop.controller.core.adaptation
    first, _, _ = run_loop("adaptive", "constant", CONFIG / "bench.yaml", work / "drift1",
                           overrides, profiles=profile, duration_s=60.0)   # same seed
    ad1 = first.controller.core.adaptation

    def change(a, b):
        return [float(np.max(np.abs(np.log(time_scales(x.model.coefficients)
                                           / time_scales(y.model.coefficients)))))
                for x, y in zip(a.lines, b.lines)]
    return {"minutes": minutes,
            "max_log_change_from_file": [float(np.max(np.abs(np.log(
                time_scales(x.model.coefficients) / time_scales(x.nominal.coefficients)))))
                for x in ad.lines],
            "max_log_change_after_first_minute": change(ad, ad1),
            "rebuilds": ad.rebuilds, "rebuilds_first_minute": ad1.rebuilds,
            "updates": [line.updates for line in ad.lines],
            "updates_first_minute": [line.updates for line in ad1.lines],
            "models": [list(m.coefficients) for m in ad.models]}


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    overrides = _overrides(args.set)
    work = args.results or Path(tempfile.mkdtemp(prefix="adaptive_acceptance_"))
    work.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    rigs = [] if not args.rigs else args.rigs.split(",")
    todo = ([] if args.no_nominal else [("nominal", CONFIG / "bench.yaml")]) + \
        [(Path(r).stem, _rig_path(r)) for r in rigs]
    lines_out = []
    for rig, path in todo:
        print(f"== {rig} ({path.relative_to(ROOT) if path.is_relative_to(ROOT) else path})"
              "  RMSE line_1 line_2 line_3 (uL/s)", flush=True)
        results[rig] = table(rig, path, args, overrides, work)
        lines_out += verdicts(rig, results[rig], rig == "nominal")
    if args.drift_minutes > 0:
        results["drift"] = drift(args.drift_minutes, work, overrides)
        lines_out.append(f"drift over {args.drift_minutes:g} min at a constant setpoint: "
                         f"largest |ln tau| change per line after the first minute "
                         f"{results['drift']['max_log_change_after_first_minute']} (from the "
                         f"file: {results['drift']['max_log_change_from_file']}), updates "
                         f"{results['drift']['updates_first_minute']} -> "
                         f"{results['drift']['updates']}")
    print("\n".join(lines_out))
    (work / "acceptance.json").write_text(json.dumps(results, indent=1))
    if args.markdown:
        args.markdown.write_text(markdown({k: v for k, v in results.items() if k != "drift"}))
        print(f"table: {args.markdown}")
    print(f"results: {work / 'acceptance.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
