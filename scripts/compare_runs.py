#!/usr/bin/env python3
"""Are two experiment runs the same, bit for bit?

    scripts/compare_runs.py RESULTS_A RESULTS_B [--topics flow_rates,pressure_commands]

Compares every run folder (``<profile>_<controller>/bag``) that both results
folders of ``run_experiments`` hold: for each JointState topic, the header
stamps and the ``position``/``velocity``/``effort`` arrays must be equal to
the last bit (NaN equal to NaN).  A lockstep run is deterministic per seed, so
a refactoring that keeps the behaviour keeps these equal.  Prints one line per
run and topic, and the first differing sample where they differ; exits 1 if
any run differs or is missing on one side, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from microflu_experiments.bagdata import load_bag

DEFAULT_TOPICS = ("flow_rates", "pressure_commands", "state_estimate", "flow_setpoints",
                  "plant_state")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def compare_series(sa, sb) -> str:
    """'' if two JointSeries are identical, else what differs first."""
    if sa is None or sb is None:
        return "missing on one side" if (sa is None) != (sb is None) else ""
    if sa.names != sb.names:
        return f"names differ: {sa.names} vs {sb.names}"
    if not _same(sa.t, sb.t):
        n = min(len(sa.t), len(sb.t))
        k = next((i for i in range(n) if sa.t[i] != sb.t[i]), n)
        return f"stamps differ ({len(sa.t)} vs {len(sb.t)} samples; first at index {k})"
    for field in ("position", "velocity", "effort"):
        a, b = sa.field(field), sb.field(field)
        if not _same(a, b):
            rows = np.nonzero(~np.all((a == b) | (np.isnan(a) & np.isnan(b)), axis=1))[0]
            k = int(rows[0])
            return (f"{field} differs in {len(rows)} of {len(a)} samples; first at t = "
                    f"{sa.t[k]:.3f} s: {a[k].tolist()} vs {b[k].tolist()}")
    return ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--topics", default=",".join(DEFAULT_TOPICS))
    args = ap.parse_args(argv)
    for folder in (args.a, args.b):
        if not folder.is_dir():
            print(f"compare_runs: '{folder}' is not a results folder", file=sys.stderr)
            return 2
    runs_a = {p.parent.name for p in args.a.glob("*/bag")}
    runs_b = {p.parent.name for p in args.b.glob("*/bag")}
    bad = 0
    for run in sorted(runs_a ^ runs_b):
        print(f"{run}: only in {'A' if run in runs_a else 'B'}")
        bad += 1
    for run in sorted(runs_a & runs_b):
        da, db = load_bag(args.a / run / "bag"), load_bag(args.b / run / "bag")
        for topic in args.topics.split(","):
            diff = compare_series(da.series(topic), db.series(topic))
            n = len(da.series(topic)) if da.series(topic) is not None else 0
            print(f"{run:<22} {topic:<18} {'IDENTICAL' if not diff else 'DIFFERENT'}"
                  f" ({n} samples){': ' + diff if diff else ''}")
            bad += bool(diff)
    print("all identical" if not bad else f"{bad} differences")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
