"""
``python -m microflu_experiments.paper.cli paper|montecarlo``: the paper's
design studies with their report, and the Monte Carlo robustness campaign.

    paper      [--config-dir config] [--out results/paper_<time>] [--no-graph-check]
               [--quick] [--seed 0]
    montecarlo [--config-dir config] [--out results/montecarlo_seed<seed>] [--rigs 200]
               [--seed 0] [--workers N] [--profiles a,b] [--controllers mpc,pi]
               [--keep-bags] [--set kalman.nis_gate_quantile=1.0 ...]

``paper`` prints every claim measured and confirmed or not, writes
``report.md`` (figures beside the paper's captions) and exits non-zero if a
run failed or the node graph gave another result than the in-process loop
(a claim that the numbers do not confirm is a finding, not an error).
``montecarlo`` resumes a campaign folder (same seed, profiles, controllers).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
import time
from pathlib import Path


def _config_dir(path: Path | None) -> Path:
    if path is None:
        from microflu_common.ros_edge import default_config_file
        path = Path(default_config_file("microflu_plant", "bench.yaml")).parent
    if not (path / "bench.yaml").is_file() or not (path / "profiles.yaml").is_file():
        raise SystemExit(f"paper: {path} has no bench.yaml and profiles.yaml: pass "
                         "--config-dir with the project's config folder")
    return path


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="microflu_experiments.paper.cli",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    for name in ("paper", "montecarlo"):
        p = sub.add_parser(name)
        p.add_argument("--config-dir", type=Path, default=None)
        p.add_argument("--out", type=Path, default=None)
        p.add_argument("--seed", type=int, default=0)
    p = sub.choices["paper"]
    p.add_argument("--no-graph-check", action="store_true",
                   help="skip the node-graph run of the check case")
    p.add_argument("--quick", action="store_true", help="cut-down cases (a smoke run)")
    p = sub.choices["montecarlo"]
    p.add_argument("--rigs", type=int, default=200)
    p.add_argument("--workers", type=int, default=None, help="default: every core")
    p.add_argument("--profiles", default="different_steps,equal_steps,triangle")
    p.add_argument("--controllers", default="mpc,pi")
    p.add_argument("--keep-bags", action="store_true")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="NODE.PARAM=VALUE",
                   help="a node parameter for every run, e.g. kalman.nis_gate_quantile=1.0")
    p.add_argument("--duration", type=float, default=None,
                   help="cut every profile to this many simulated seconds")
    return ap


def paper(args) -> int:
    from . import report, study_runner
    cfg = _config_dir(args.config_dir)
    out = args.out or Path("results") / ("paper_" + _dt.datetime.now().strftime("%Y%m%d-%H%M%S"))
    t0 = time.monotonic()
    print(f"paper: the design studies -> {out}", flush=True)
    run = study_runner.run_studies(out, cfg, quick=args.quick, seed=args.seed)
    study_runner.preview(run, cfg, quick=args.quick, seed=args.seed)
    if not args.no_graph_check:
        study_runner.graph_check(run, cfg, args.seed)
        print(f"graph check: {run.graph_check}", flush=True)
    run.wall_s = time.monotonic() - t0
    path = report.write(run, " ".join(["paper"] + sys.argv[2:]))
    print("\nclaims of the paper, measured:")
    for c in run.claims:
        print("  " + c.line())
    ok = sum(c.confirmed for c in run.claims)
    print(f"\n{ok} of {len(run.claims)} claims confirmed; report: {path} "
          f"({run.wall_s:.0f} s wall)")
    return 1 if run.errors or run.graph_check_ok is False else 0


def montecarlo(args) -> int:
    from . import mc_report
    from .montecarlo import Campaign, load_results, run_campaign
    cfg = _config_dir(args.config_dir)
    if args.rigs < 1:
        raise SystemExit(f"montecarlo: --rigs must be >= 1, got {args.rigs}")
    out = args.out or Path("results") / f"montecarlo_seed{args.seed}"
    from ..process_graph import parse_override
    try:
        sets = tuple(parse_override(text) for text in args.overrides)
    except ValueError as exc:
        raise SystemExit(f"montecarlo: {exc}") from None
    c = Campaign(out, cfg, seed=args.seed, n_rigs=args.rigs,
                 profiles=tuple(p for p in args.profiles.split(",") if p),
                 controllers=tuple(k for k in args.controllers.split(",") if k),
                 keep_bags=args.keep_bags, duration_s=args.duration, overrides=sets)
    try:
        wall = run_campaign(c, args.workers)
    except ValueError as exc:
        raise SystemExit(f"montecarlo: {exc}") from None
    nominal, runs = load_results(c)
    path, s = mc_report.write(c, nominal, runs, wall)
    print(f"MPC beats PI in {100 * s['win_rate_cells']:.1f} % of cells "
          f"({100 * s['win_rate_runs_all_lines']:.1f} % of runs on every line); failure rate "
          + ", ".join(f"{p} {k.upper()} {100 * e[k]['failure_rate']:.1f} %"
                      for p, e in s["profiles"].items() for k in c.controllers))
    print(f"report: {path} ({wall:.0f} s wall)")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    return paper(args) if args.command == "paper" else montecarlo(args)


if __name__ == "__main__":
    raise SystemExit(main())
