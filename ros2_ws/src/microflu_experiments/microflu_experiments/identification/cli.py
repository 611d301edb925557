"""
``identify_fit BAG [BAG...] --bench FILE --out DIR [--validation-fraction F]``:
fit a bench to excitation bags and write ``bench_identified.yaml``,
``identification_report.md`` and ``validation.png`` into ``DIR``.

Exit 0 with a summary; on data or a bench that cannot support a fit, one
line ``identify_fit: <reason>`` and exit 2 with no file written (the
outputs are written to a temporary folder next to ``DIR`` and moved in at
the end).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from .data import IdentificationError
from .fit import TARGET_VALIDATION_FIT_PCT, fit_bags

PROG = "identify_fit"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description="Fit a bench to excitation bags: writes bench_identified.yaml, "
        "identification_report.md and validation.png into --out; exit 2 with one line and "
        "no file on data that cannot support a fit.")
    p.add_argument("bags", nargs="+", help="bags recorded during excitation")
    p.add_argument("--bench", required=True,
                   help="the previous bench file (start values, what the data cannot see)")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--validation-fraction", type=float, default=0.3,
                   help="share of each bag, at its end, held out for validation (0..1)")
    p.add_argument("--max-order", type=int, default=3, help="highest regulator order (1..3)")
    return p


def summary(result) -> list[str]:
    """The printed summary: per line regulator, resistances, fits."""
    hyd = result.hydraulics
    lines = ["identified:"]
    for i, (name, reg) in enumerate(zip(result.line_names, result.regulators)):
        coeffs = ", ".join(f"{c:.4g} +- {s:.2g}" for c, s in zip(reg.coefficients,
                                                                 reg.std_errors))
        lines.append(f"  {name}: regulator order {reg.order} [{coeffs}]; R = "
                     f"{hyd.r_line[i]:.5g} +- {hyd.r_line_se[i]:.2g} Pa s/m^3")
    lines.append(f"  outlet: R = {hyd.r_out:.5g} +- {hyd.r_out_se:.2g} Pa s/m^3")
    fits = ", ".join(f"{k} {v:.2f} %" for k, v in result.validation_fit_pct.items())
    lines.append(f"validation fit: {fits}")
    low = [k for k, v in result.validation_fit_pct.items() if v < TARGET_VALIDATION_FIT_PCT]
    if low:
        lines.append(f"WARNING: validation fit below {TARGET_VALIDATION_FIT_PCT:g} % on "
                     f"{', '.join(low)}: excite longer or richer, or check the rig")
    lines.append(f"fit took {result.fit_seconds:.2f} s")
    return lines


def _move_into(tmp: Path, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    moved = []
    for f in sorted(tmp.iterdir()):
        dest = out / f.name
        shutil.move(str(f), str(dest))
        moved.append(dest)
    return moved


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    out = Path(args.out)
    try:
        result = fit_bags(args.bags, args.bench, validation_fraction=args.validation_fraction,
                          max_order=args.max_order, progress=print)
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".{out.name}.", dir=out.parent) as tmp:
            result.write(tmp, args.bench)
            moved = _move_into(Path(tmp), out)
    except (IdentificationError, OSError) as exc:
        print(f"{PROG}: " + "; ".join(str(exc).splitlines()), file=sys.stderr)
        return 2
    for line in summary(result):
        print(line)
    for path in moved:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
