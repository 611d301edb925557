#!/usr/bin/env python3
"""Where the experiments' wall time goes, today's code against a baseline.

Runs ``run_experiments`` (the node graph, every profile and controller of
the config, analysis included, as ``scripts/run.sh`` does after its set-up)
with today's packages and with those of git revision ``--baseline`` (default
``main``), alternately, ``--repeat`` times, so that both see the same minutes
of a shared machine; prints each run's time split (start-up, loop, stop,
between runs, analysis, total wall) and the baseline's total over today's.

Usage:  . scripts/env.sh && python scripts/bench_startup.py [--repeat 3]
        [--baseline main] [--profiles equal_steps] [-- extra run_experiments args]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_baseline import baseline_env, current_env, export_revision

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("start-up", "loop", "stop", "between runs", "analysis")


def one_run(env: dict, results: Path, extra: list[str]) -> dict:
    """The time split of one run_experiments (s), and its whole wall time."""
    cmd = [sys.executable, "-m", "microflu_experiments.run_experiments", "--config-dir",
           str(ROOT / "config"), "--results", str(results), *extra]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1200)
    wall = time.monotonic() - t0
    line = next((x for x in proc.stdout.splitlines() if x.startswith("time split:")), None)
    if proc.returncode != 0 or line is None:
        tail = (proc.stdout + proc.stderr)[-3000:]
        return {"failed": tail.replace("\r", "\n").splitlines()[-3:], "command": wall}
    split = {name: float(re.search(rf"{name} ([\d.]+) s", line).group(1)) for name in PARTS}
    split["command"] = wall
    return split


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", default="main", metavar="REV")
    ap.add_argument("extra", nargs="*", help="run_experiments arguments (after --)")
    args = ap.parse_args(argv)
    tree = export_revision(args.baseline)
    work = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    try:
        print(f"{'rep':>3} {'code':>8} " + " ".join(f"{p:>12}" for p in PARTS)
              + f" {'command s':>10} {'base/now':>8} {'load':>5}")
        for rep in range(1, args.repeat + 1):
            runs = {}
            for label, env in (("now", current_env()), (args.baseline[:8], baseline_env(tree))):
                runs[label] = one_run(env, work / f"{label}_{rep}", args.extra)
            now = runs["now"]["command"]
            for label, split in runs.items():
                if "failed" in split:
                    print(f"{rep:>3} {label:>8} FAILED: {' | '.join(split['failed'])}")
                    continue
                print(f"{rep:>3} {label:>8} " + " ".join(f"{split[p]:>12.1f}" for p in PARTS)
                      + f" {split['command']:>10.1f} {split['command'] / now:>8.2f} "
                      f"{os.getloadavg()[0]:>5.1f}", flush=True)
    finally:
        shutil.rmtree(tree, ignore_errors=True)
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
