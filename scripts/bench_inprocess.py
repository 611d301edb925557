#!/usr/bin/env python3
"""How fast is the in-process lockstep loop?  Side by side with the node graph.

Runs a profile (default ``triangle``, 40 s simulated, 10 Hz) in process
(:mod:`microflu_experiments.inprocess`: plant, Kalman filter, controller,
reference, bag writing) for the MPC with each QP back-end and for the PI,
and -- unless ``--no-graph`` -- the same runs through ``run_experiments``
(separate processes over DDS), whose loop time (simulated time running,
start-up and stop excluded) comes from the runner's printed time split.
Every repeat runs everything one after the other, so the ratios compare the
same minute of a shared machine.

With ``--baseline REV`` the in-process runs (no graph) run with today's
packages and with those of git revision ``REV``, alternately in fresh
processes, and the last column is the baseline's loop CPU over today's.

Usage:  . scripts/env.sh && python scripts/bench_inprocess.py [--repeat 3]
        [--profile triangle] [--no-graph] [--baseline REV]
Prints per repeat and configuration: set-up (s), loop wall and CPU (s),
real-time factor (simulated s per wall s, and per CPU s of this process: the
figure a shared machine's load does not change much), the 1-minute load
average, and the graph loop's wall over the in-process loop's (x).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
#: (label, controller, --set overrides)
CONFIGURATIONS = (("MPC daqp", "mpc", ["mpc.qp_solver=daqp"]),
                  ("MPC osqp", "mpc", ["mpc.qp_solver=osqp"]),
                  ("PI", "pi", []))


def in_process(profile: str, controller: str, sets: list[str], work: Path) -> tuple[float, ...]:
    """(set-up s, loop wall s, simulated s, loop CPU s) of one in-process run."""
    from microflu_common.graph import GRAPH
    from microflu_experiments.inprocess import Loop
    from microflu_experiments.process_graph import parse_override
    from microflu_experiments.sim_graph import SimRun
    from microflu_mpc.profiles import load_profile
    overrides: dict = {}
    for text in sets:
        node, param, value = parse_override(text)
        overrides.setdefault(node, {})[param] = value
    duration = load_profile(CONFIG / "profiles.yaml", profile).duration_s
    bag = work / f"{controller}_{len(list(work.iterdir()))}"
    run = SimRun(bag, duration, 0, CONFIG / "bench.yaml", CONFIG / "bench.yaml",
                 CONFIG / "profiles.yaml", profile)
    t0 = time.perf_counter()
    loop = Loop(GRAPH.sim(controller), run,
                lambda e: None if e.params_file is None else CONFIG / e.params_file, overrides)
    setup = time.perf_counter() - t0
    done = loop.execute()
    return setup, done.wall_s, done.sim_s, done.cpu_s


def graph(profile: str, controller: str, sets: list[str], work: Path) -> tuple[float, ...]:
    """(start-up s, loop wall s, simulated s) of one run through the node graph."""
    results = work / f"graph_{controller}_{len(list(work.iterdir()))}"
    cmd = [sys.executable, "-m", "microflu_experiments.run_experiments", "--config-dir",
           str(CONFIG), "--results", str(results), "--profiles", profile,
           "--controllers", controller]
    for text in sets:
        cmd += ["--set", text]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    split = re.search(r"start-up ([\d.]+) s .*?loop ([\d.]+) s", proc.stdout)
    if proc.returncode != 0 or split is None:
        raise SystemExit(f"bench_inprocess: the graph run failed:\n{proc.stdout[-2000:]}"
                         f"{proc.stderr[-2000:]}")
    from microflu_mpc.profiles import load_profile
    duration = load_profile(CONFIG / "profiles.yaml", profile).duration_s
    return float(split.group(1)), float(split.group(2)), duration


def against_baseline(args, work: Path) -> None:
    """In-process runs, today's code and ``args.baseline``'s side by side."""
    from bench_baseline import baseline_env, current_env, export_revision
    tree = export_revision(args.baseline)

    def worker(env: dict, label: str, sets: list[str], controller: str) -> dict:
        cmd = [sys.executable, __file__, "--worker", "--profile", args.profile,
               "--controller", controller, *[x for s in sets for x in ("--set", s)]]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
        if proc.returncode != 0:
            raise SystemExit(f"bench_inprocess: {label} worker failed:\n{proc.stderr[-3000:]}")
        return json.loads(proc.stdout.splitlines()[-1])
    try:
        for rep in range(1, args.repeat + 1):
            for label, controller, sets in CONFIGURATIONS:
                runs = {"now": worker(current_env(), "now", sets, controller),
                        args.baseline[:8]: worker(baseline_env(tree), args.baseline, sets,
                                                  controller)}
                for code, r in runs.items():
                    print(f"[{rep}] {label:<9} {code:>8}: loop {r['wall']:6.3f} s wall "
                          f"{r['cpu']:6.3f} s CPU, {r['sim'] / r['wall']:5.0f}x real time "
                          f"({r['sim'] / r['cpu']:5.0f}x per CPU s), base/now CPU "
                          f"{runs[args.baseline[:8]]['cpu'] / runs['now']['cpu']:5.2f}, "
                          f"load {os.getloadavg()[0]:.1f}", flush=True)
    finally:
        shutil.rmtree(tree, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", default="triangle")
    ap.add_argument("--no-graph", action="store_true", help="in-process runs only")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="in-process runs of this git revision's packages, side by side")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--controller", default="mpc", help=argparse.SUPPRESS)
    ap.add_argument("--set", dest="sets", action="append", default=[], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench_inprocess_"))
    try:
        if args.worker:
            setup, wall, sim, cpu = in_process(args.profile, args.controller, args.sets, work)
            print(json.dumps({"setup": setup, "wall": wall, "sim": sim, "cpu": cpu}))
            return 0
        if args.baseline:
            print(f"profile {args.profile}; in-process loop, today's code and {args.baseline}")
            against_baseline(args, work)
            return 0
        print(f"profile {args.profile}; set-up / loop wall / real-time factor "
              f"(simulated s per wall s)")
        for rep in range(1, args.repeat + 1):
            for label, controller, sets in CONFIGURATIONS:
                setup, wall, sim, cpu = in_process(args.profile, controller, sets, work)
                line = (f"[{rep}] {label:<9} in process: set-up {setup:6.3f} s, loop "
                        f"{wall:6.3f} s wall {cpu:6.3f} s CPU, {sim / wall:5.0f}x real time "
                        f"({sim / cpu:5.0f}x per CPU s), load {os.getloadavg()[0]:.1f}")
                if not args.no_graph:
                    _, g_wall, g_sim = graph(args.profile, controller, sets, work)
                    line += (f" | graph: loop {g_wall:6.2f} s, {g_sim / g_wall:5.1f}x real "
                             f"time | in process {g_wall / wall:5.1f}x faster")
                print(line, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
