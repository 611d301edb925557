"""``analyze``: the paper's metrics and figure from a bag.

    analyze BAG [--source flow_rates|plant_state|flow_estimate] [--png FILE]
                [--json FILE] [--start S] [--end S] [--settling-band 0.02]
                [--settling-tol-ul-s 0] [--min-hold 1.0] [--limits-node /mpc]
                [--bench-file FILE] [--pressure-min-pa P --pressure-max-pa P
                --rate-max-pa-s R] [--namespace NS] [--csv [PREFIX]] [--quiet]
    analyze BAG --info              # what is in the bag (like ros2 bag info)
    analyze BAG --repair DST        # rewrite a crashed recording as a complete bag

BAG is a bag directory (MCAP; sqlite3 and ROS 1 ``.bag`` with rosbags installed),
a directory left by a killed recorder, or a lone
``.mcap``.  The figure goes to ``--png`` (default ``<BAG>.png`` next to the
bag).  ``--csv`` also writes ``<PREFIX>_timeseries.csv``, ``_metrics.csv`` and
``_steps.csv`` (default PREFIX: the bag path; :mod:`.csv_export`; ``bag2csv``
does it for several bags).  Progress is printed on stderr for long bags.  Exit status: 0, or 2
with one clear line on stderr when the bag cannot be analysed.
See :mod:`microflu_experiments.analysis` for the definitions.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from microflu_common.topics import FLOW_RATES

from .analysis import SOURCES, UL, Limits, analyze_bag
from .anybag import open_bag
from .bag import BagError, Progress, repair_bag


def strip_ros_args(argv: list[str]) -> list[str]:
    """Drop a ``--ros-args ... [--]`` block (``ros2 run`` may pass one)."""
    out, skip = [], False
    for a in argv:
        if a == "--ros-args":
            skip = True
            continue
        if skip:
            if a == "--":
                skip = False
            continue
        out.append(a)
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="analyze", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="bag directory or .mcap file")
    ap.add_argument("--source", choices=sorted(SOURCES), default=FLOW_RATES,
                    help=f"flows compared with the setpoints (default: {FLOW_RATES})")
    ap.add_argument("--png", help="figure file (default: <bag>.png)")
    ap.add_argument("--no-png", action="store_true", help="do not write the figure")
    ap.add_argument("--json", help="also write the metrics as JSON to this file")
    ap.add_argument("--csv", nargs="?", const="", metavar="PREFIX",
                    help="also write PREFIX_timeseries.csv (per sample and line, uL/s and "
                         "kPa), PREFIX_metrics.csv and PREFIX_steps.csv (default PREFIX: "
                         "the bag path)")
    ap.add_argument("--start", type=float, help="window start, bag time (s)")
    ap.add_argument("--end", type=float, help="window end, bag time (s)")
    ap.add_argument("--settling-band", type=float, default=0.02,
                    help="settling band as a fraction of the step (default 0.02)")
    ap.add_argument("--settling-tol-ul-s", type=float, default=0.0,
                    help="floor of the settling band (uL/s), e.g. the noise level")
    ap.add_argument("--min-hold", type=float, default=1.0,
                    help="shortest constant setpoint run counted as a step (s)")
    ap.add_argument("--limits-node", help="controller node whose parameter events give "
                    "the pressure limits (default: the only one)")
    ap.add_argument("--bench-file", help="bench file for limits without parameter events")
    ap.add_argument("--pressure-min-pa", type=float)
    ap.add_argument("--pressure-max-pa", type=float)
    ap.add_argument("--rate-max-pa-s", type=float)
    ap.add_argument("--namespace", help="namespace of the run when a bag holds several")
    ap.add_argument("--progress-period", type=float, default=2.0,
                    help="seconds between progress lines (0: none)")
    ap.add_argument("--info", action="store_true", help="only describe the bag")
    ap.add_argument("--repair", metavar="DST", help="rewrite the readable part as a "
                    "complete bag at DST")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return ap


def run(argv: list[str]) -> int:
    args = build_parser().parse_args(strip_ros_args(argv))
    try:
        if args.info:
            print(open_bag(args.bag).describe())
            return 0
        if args.repair:
            r = repair_bag(args.bag, args.repair)
            lost = [f"{x.path.name}: {x.problem}" for x in r.recovery if not x.complete]
            print(f"wrote {r.message_count} messages to {args.repair}"
                  + (f" (source was cut: {'; '.join(lost)})" if lost else ""))
            return 0
        given = [args.pressure_min_pa, args.pressure_max_pa, args.rate_max_pa_s]
        limits = None
        if any(v is not None for v in given):
            if any(v is None for v in given):
                raise ValueError("give all of --pressure-min-pa, --pressure-max-pa and "
                                 "--rate-max-pa-s, or none")
            limits = Limits.constant(*given, source="command line")
        progress = Progress("analyze", args.progress_period)
        a = analyze_bag(args.bag, source=args.source, t_start_s=args.start,
                        t_end_s=args.end, settling_band=args.settling_band,
                        settling_abs_tol_m3_s=args.settling_tol_ul_s * UL,
                        min_hold_s=args.min_hold, limits=limits,
                        limits_node=args.limits_node, bench_file=args.bench_file,
                        namespace=args.namespace, progress=progress)
        if not args.quiet:
            print(a.report())
        if not args.no_png:
            from .figures import plot_analysis
            png = Path(args.png) if args.png else Path(str(Path(args.bag)).rstrip("/")
                                                       + ".png")
            plot_analysis(a, png)
            if not args.quiet:
                print(f"\nfigure   {png}")
        if args.json:
            Path(args.json).write_text(json.dumps(a.to_dict(), indent=2))
            if not args.quiet:
                print(f"metrics  {args.json}")
        if args.csv is not None:
            from .csv_export import write_csv
            files = write_csv(a, args.csv or str(Path(args.bag)).rstrip("/"))
            if not args.quiet:
                print("csv      " + "\n         ".join(str(f) for f in files))
        return 0
    except (BagError, ValueError, OSError) as exc:
        print(f"[analyze] {exc}", file=sys.stderr, flush=True)
        return 2


def main(argv=None):
    raise SystemExit(run(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    main()
