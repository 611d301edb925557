"""``bag2csv``: the CSV files of one or more runs (:mod:`.csv_export`).

    bag2csv BAG [BAG ...] [--out-dir DIR] [any option of ``analyze``]

For each bag: ``<prefix>_timeseries.csv``, ``<prefix>_metrics.csv`` and
``<prefix>_steps.csv``.  The prefix is the bag path (files next to the bag),
or ``DIR/<run>`` with ``--out-dir``, where ``<run>`` is the bag folder's
name -- its parent's for the runner's ``<results>/<profile>_<controller>/bag``.
Analysis options (``--source``, ``--start``, ``--bench-file``...) are those
of ``analyze`` and apply to every bag.  Exit status: 0, or 2 if any bag
could not be exported (each failure is one line on stderr; the others are
still written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import analyze

RUNNER_BAG_NAME = "bag"


def run_label(bag) -> str:
    """The name of a run's files: the bag folder's (its parent's for a
    runner's ``.../<run>/bag``; a lone ``.mcap``/``.bag`` file's stem)."""
    p = Path(str(bag).rstrip("/"))
    if p.suffix in (".mcap", ".bag"):
        return p.stem
    return p.parent.name if p.name == RUNNER_BAG_NAME and p.parent.name else p.name


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="bag2csv", description=__doc__.split("\n\n")[0],
        epilog="other options go to analyze (see analyze --help)")
    ap.add_argument("bags", nargs="+", help="bag directories or files")
    ap.add_argument("--out-dir", type=Path,
                    help="write DIR/<run>_*.csv instead of next to each bag")
    return ap


def run(argv: list[str]) -> int:
    args, options = build_parser().parse_known_args(analyze.strip_ros_args(argv))
    labels = [run_label(b) for b in args.bags]
    if args.out_dir is not None:
        clash = sorted({x for x in labels if labels.count(x) > 1})
        if clash:
            print(f"[bag2csv] several bags would write the same files in {args.out_dir}: "
                  f"{clash}; export them to different folders", file=sys.stderr)
            return 2
    status = 0
    for bag, label in zip(args.bags, labels):
        prefix = (str(args.out_dir / label) if args.out_dir is not None
                  else str(bag).rstrip("/"))
        code = analyze.run([str(bag), *options, "--csv", prefix, "--no-png", "--quiet"])
        if code == 0:
            print(f"{bag}: {prefix}_timeseries.csv, _metrics.csv, _steps.csv", flush=True)
        status = max(status, code)
    return status


def main(argv=None):
    raise SystemExit(run(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    main()
