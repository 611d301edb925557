"""Time of the identification fit alone on a 10-minute excitation bag (the
issue's budget: under 10 s on the 2-core machine), split into reading the bag
and fitting, repeated; printed next to the budget as a ratio.

    python scripts/bench_identify_fit.py [--minutes 10] [--repeat 3] [--command-phase-s 0.04]

The bag is simulated once (full plant of config/bench_perturbed.yaml, its
sensor noise, uncorrelated random steps on every line) and written with the
recorder's layout; the fit starts from config/bench.yaml.  With
``--command-phase-s`` the commands take over that long after each
measurement, as on a rig (the fit then simulates on its sub-sample grid).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from microflu_experiments.identification import fit_records, records_from_bags
from microflu_experiments.identification.simulate import random_step_commands, \
    simulate_excitation
from microflu_plant.bench import load_bench

ROOT = Path(__file__).resolve().parents[1]
BUDGET_S = 10.0
DT = 0.1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--command-phase-s", type=float, default=0.0)
    args = ap.parse_args(argv)
    rig = load_bench(ROOT / "config" / "bench_perturbed.yaml")
    nominal = load_bench(ROOT / "config" / "bench.yaml")
    n = int(round(args.minutes * 60 / DT))
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        simulate_excitation(rig, random_step_commands(rig, n, DT, 1), DT, 2, bag,
                            command_phase_s=args.command_phase_s)
        print(f"{args.minutes:g}-minute bag: {n} samples, commands "
              f"{args.command_phase_s:g} s after the measurements; budget {BUDGET_S:g} s")
        print("run  read (s)  fit (s)  total (s)  total/budget")
        for k in range(args.repeat):
            t0 = time.perf_counter()
            recs = records_from_bags([bag], nominal)
            t1 = time.perf_counter()
            fit_records(recs, ROOT / "config" / "bench.yaml")
            t2 = time.perf_counter()
            print(f"{k + 1:3d}  {t1 - t0:8.2f}  {t2 - t1:7.2f}  {t2 - t0:9.2f}  "
                  f"{(t2 - t0) / BUDGET_S:12.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
