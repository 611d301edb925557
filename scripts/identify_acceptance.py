#!/usr/bin/env python3
"""Issue 12's acceptance on simulated rigs: ``identify`` on each rig bench,
then the identified numbers against the rig's truth and the closed loop
against the reference (MPC with the nominal file on the nominal bench).

    scripts/identify_acceptance.py [--rigs config/rigs/a.yaml,...] [--results DIR]
                                   [--domain-id N] [--profiles ...] [--duration S]
                                   [--fresh-processes]

Prints per rig: regulator order and largest coefficient error against the
truth, the resistance errors (lines and outlet, lumped as the simplified
model has them), the lowest validation fit, and the Table-1 cells where the
MPC on the identified file beats the PI and stays within 10 % of the
reference; writes ``DIR/acceptance.json``.  Run it with ``. scripts/env.sh``.

A rig slower than the nominal bench cannot track as well as the nominal
bench, whatever the model: so each rig also gets the *true-model* MPC (the
rig's own bench file as the filter's and the MPC's model, i.e. a perfect
identification), and the identified file is also compared with that, the
best any identification can reach on that rig.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


def _truth(bench_path: Path) -> dict:
    from microflu_plant.bench import load_bench
    from microflu_plant.hydraulics import lumped_elements
    bench = load_bench(bench_path)
    lumped = lumped_elements(bench)
    return {"regulators": [list(c) for c in bench.regulators],
            "r_line": list(lumped.r_total), "r_out": lumped.r_out}


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def fit_errors(rig: Path, out: Path) -> dict:
    """The identified numbers of ``out`` against the truth of ``rig``."""
    truth = _truth(rig)
    fit = json.loads((out / "identification.json").read_text())
    regs = []
    for true, found in zip(truth["regulators"], fit["regulators"]):
        same = len(true) == found["order"]
        err = max(_rel(a, b) for a, b in zip(found["coefficients"], true)) if same else None
        regs.append({"true_order": len(true), "order": found["order"], "max_rel_err": err})
    r_err = [_rel(a, b) for a, b in zip(fit["r_line_pa_s_m3"], truth["r_line"])]
    return {"regulators": regs, "r_line_rel_err": r_err,
            "r_out_rel_err": _rel(fit["r_out_pa_s_m3"], truth["r_out"]),
            "min_validation_fit_pct": min(fit["validation_fit_pct"].values()),
            "validation_fit_pct": fit["validation_fit_pct"]}


def loop_cells(out: Path, reference: dict, true_model: dict) -> dict:
    """Table-1 cells: identified-file MPC below PI, within 10 % of the
    reference, and within 10 % of the true-model MPC on the same rig."""
    from microflu_experiments.identify import rmse_table
    rows = rmse_table({"nominal": out / "nominal", "identified": out / "identified"})
    below = within = within_true = nominal_below = cells = 0
    for profile, by_label in rows.items():
        if profile is None:
            continue
        pi, mpc = by_label["PI"], by_label["MPC identified file"]
        ref = reference[profile]
        cells += len(pi)
        below += sum(a < b for a, b in zip(mpc, pi))
        nominal_below += sum(a < b for a, b in zip(by_label["MPC nominal file"], pi))
        within += sum(a <= 1.1 * r for a, r in zip(mpc, ref))
        within_true += sum(a <= 1.1 * r for a, r in zip(mpc, true_model[profile]))
        by_label["MPC true model"] = true_model[profile]
    return {"cells": cells, "identified_below_pi": below, "nominal_below_pi": nominal_below,
            "identified_within_10pct_of_reference": within,
            "identified_within_10pct_of_true_model": within_true, "table": rows}


def _mpc_rmse(config_dir: Path, folder: Path, args, extra=()) -> dict:
    """RMSE per profile and line of the MPC runs of ``config_dir`` into ``folder``."""
    from microflu_experiments.run_experiments import main as run_main
    argv = ["--config-dir", str(config_dir), "--controllers", "mpc", "--results", str(folder)]
    argv += list(extra) + _common(args)
    if run_main(argv) != 0:
        raise SystemExit(f"identify_acceptance: the MPC runs into {folder} failed")
    summary = json.loads((folder / "results.json").read_text())
    return {r["profile"]: [v["rmse_ul_s"] for v in r["analysis"]["lines"].values()]
            for r in summary["runs"]}


def true_model_rmse(rig: Path, args) -> dict:
    """The MPC with the rig's own file as its model (and the filter's), on the rig."""
    with tempfile.TemporaryDirectory(prefix="microflu_true_model_") as tmp:
        config = Path(tmp) / "config"
        shutil.copytree(CONFIG, config)
        shutil.copyfile(rig, config / "bench.yaml")
        return _mpc_rmse(config, args.results / rig.stem / "true_model", args,
                         ["--plant-bench", str(rig)])


def reference_rmse(args) -> dict:
    """RMSE per profile and line of the MPC with the nominal file on the nominal bench."""
    return _mpc_rmse(CONFIG, args.results / "reference", args)


def _common(args) -> list[str]:
    out = []
    if args.domain_id is not None:
        out += ["--domain-id", str(args.domain_id)]
    if args.profiles:
        out += ["--profiles", args.profiles]
    if args.duration is not None:
        out += ["--duration", str(args.duration)]
    if args.fresh_processes:
        out.append("--fresh-processes")
    return out


def _line(name: str, fit: dict, loop: dict, wall: float) -> str:
    regs = ", ".join(f"{r['order']}/{r['true_order']}"
                     + (f" {100 * r['max_rel_err']:.2f} %" if r["max_rel_err"] is not None
                        else "") for r in fit["regulators"])
    r_err = max(fit["r_line_rel_err"] + [fit["r_out_rel_err"]])
    return (f"{name:22s} orders (fit/true, worst coeff err) {regs}; R err <= {100 * r_err:.2f} %;"
            f" validation >= {fit['min_validation_fit_pct']:.2f} %; identified MPC < PI in "
            f"{loop['identified_below_pi']}/{loop['cells']} (nominal-file MPC "
            f"{loop['nominal_below_pi']}/{loop['cells']}), within 10 % of the reference in "
            f"{loop['identified_within_10pct_of_reference']}/{loop['cells']} and of the "
            f"true-model MPC in {loop['identified_within_10pct_of_true_model']}/{loop['cells']}"
            f"; {wall:.0f} s wall")


def main(argv=None) -> int:
    from microflu_experiments import identify
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rigs", default=",".join(str(p) for p in
                                               sorted((CONFIG / "rigs").glob("*.yaml"))))
    ap.add_argument("--results", type=Path, default=ROOT / "results" / "identify_acceptance")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--profiles", default="")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--fresh-processes", action="store_true")
    args = ap.parse_args(argv)
    reference = reference_rmse(args)
    report, lines = {"reference": reference, "rigs": {}}, []
    for rig in [Path(p) for p in args.rigs.split(",") if p]:
        out = args.results / rig.stem
        t0 = time.monotonic()
        code = identify.main(["--config-dir", str(CONFIG), "--plant-bench", str(rig),
                              "--results", str(out)] + _common(args))
        wall = time.monotonic() - t0
        if code != 0:
            lines.append(f"{rig.stem:22s} identify failed (status {code})")
            continue
        fit = fit_errors(rig, out)
        loop = loop_cells(out, reference, true_model_rmse(rig, args))
        report["rigs"][rig.stem] = {"fit": fit, "loop": loop, "wall_s": wall}
        print("\n".join(identify.table_text(loop["table"], rig)))
        lines.append(_line(rig.stem, fit, loop, wall))
    (args.results / "acceptance.json").write_text(json.dumps(report, indent=1, default=str))
    print("\n".join(["", "identification acceptance:"] + lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
