"""
``fit_bags``: regulators, hydraulics and validation from excitation bags,
and the :class:`IdentificationResult` that writes the new bench file, the
report and the figure.
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from microflu_common.checks import read_yaml
from microflu_plant.bench import Bench, BenchError, bench_from_dict
from microflu_plant.hydraulics import lumped_elements

from .bench_writer import identified_dict
from .data import (MIN_EXCITATION_FRACTION, IdentificationError, check_same_period,
                   records_from_bags)
from .hydraulics import HydraulicFit, dynamics_identifiability, fit_resistances
from .regulator import RegulatorFit, fit_regulator
from .validation import ValidationSeries, validate

#: the validation segment must hold at least this many samples per record
MIN_VALIDATION_SAMPLES = 50
#: a channel whose validation fit is below this (%) is not explained by the
#: model class at all (wrong data, not a poor rig): the fit is refused
MIN_VALIDATION_FIT_PCT = 50.0
#: the issue's acceptance level (%); below it the summary and report warn
TARGET_VALIDATION_FIT_PCT = 95.0

BENCH_FILE = "bench_identified.yaml"
REPORT_FILE = "identification_report.md"
FIGURE_FILE = "validation.png"


@dataclass
class IdentificationResult:
    """
    What :func:`fit_bags` found (see the module docs of the parts).

    Attributes
    ----------
    line_names : list of str
    regulators : list of RegulatorFit
    hydraulics : HydraulicFit
    validation_fit_pct : dict
        ``'<line>.pressure'`` / ``'<line>.flow'`` -> NRMSE fit (%) of the
        identified bench's simplified model on the validation samples.
    previous : dict
        The bench mapping the fit started from (its lumped values are the
        "previous" column of the report).
    previous_source : str
    sources : list of str
        The bags.
    sample_time_s, validation_fraction : float
    n_samples : int
    fit_seconds : float
    created_utc : str
    series : list of ValidationSeries

    """

    line_names: list[str]
    regulators: list[RegulatorFit]
    hydraulics: HydraulicFit
    validation_fit_pct: dict
    previous: dict
    previous_source: str
    sources: list[str]
    sample_time_s: float
    validation_fraction: float
    n_samples: int
    fit_seconds: float = 0.0
    created_utc: str = ""
    series: list[ValidationSeries] = field(default_factory=list, repr=False)

    def bench_dict(self, previous_bench_dict: Mapping[str, Any] | None = None) -> dict:
        """
        A new bench mapping of ``previous_bench_dict``'s schema (default:
        the one fitted against) with the identified values
        (:mod:`.bench_writer`).
        """
        prev = self.previous if previous_bench_dict is None else previous_bench_dict
        return identified_dict(prev, [r.coefficients for r in self.regulators],
                               self.hydraulics.r_line, self.hydraulics.r_out)

    def bench(self) -> Bench:
        """The identified bench, validated by the bench loader."""
        return bench_from_dict(self.bench_dict(), "<identified bench>")

    def write(self, out_dir, previous_bench_path=None) -> dict:
        """
        Write ``bench_identified.yaml``, ``identification_report.md`` and
        ``validation.png`` into ``out_dir`` (created); their paths by kind.
        """
        from .report import write_outputs
        return write_outputs(self, Path(out_dir), previous_bench_path)


def _previous(bench) -> tuple[Bench, dict, str]:
    """The previous bench parsed once: (Bench, its mapping, its source)."""
    prev_dict, prev_source = _previous_dict(bench)
    try:
        return bench_from_dict(prev_dict, prev_source), prev_dict, prev_source
    except BenchError as exc:
        raise IdentificationError(str(exc)) from None


def _previous_dict(bench) -> tuple[dict, str]:
    if isinstance(bench, Bench):
        if not Path(bench.source).is_file():
            raise IdentificationError(
                f"the bench {bench.source!r} has no file to read: pass its path or mapping")
        bench = bench.source
    if isinstance(bench, (str, os.PathLike)):
        return dict(read_yaml(bench, "bench", IdentificationError)), str(bench)
    if isinstance(bench, Mapping):
        return dict(bench), "<dict>"
    raise IdentificationError(f"bench must be a path, a mapping or a Bench, got "
                              f"{type(bench).__name__}")


def _splits(records, fraction: float, span_pa: float) -> list[int]:
    if not 0.0 < fraction < 1.0:
        raise IdentificationError(f"validation_fraction must be in (0, 1), got {fraction}")
    splits = [int(round(len(r) * (1.0 - fraction))) for r in records]
    for rec, split in zip(records, splits):
        if len(rec) - split < MIN_VALIDATION_SAMPLES:
            raise IdentificationError(
                f"{rec.source}: too short: {len(rec) - split} validation samples at fraction "
                f"{fraction}, at least {MIN_VALIDATION_SAMPLES} are needed")
        _check_segments(rec, split, fraction, span_pa)
    return splits


def _check_segments(rec, split: int, fraction: float, span_pa: float) -> None:
    """
    Every line's command varies in both the estimation and the validation
    part (a line excited only before the split cannot be validated).
    """
    for part, sl in (("estimation", slice(0, split)), ("validation", slice(split, None))):
        for i, name in enumerate(rec.names):
            if np.std(rec.u[sl, i]) < MIN_EXCITATION_FRACTION * span_pa:
                raise IdentificationError(
                    f"{rec.source}: no excitation on {name} in the {part} part (the "
                    f"{'first' if part == 'estimation' else 'last'} "
                    f"{100 * (1 - fraction if part == 'estimation' else fraction):g} %): "
                    "excite every line in both, or change the validation fraction")


def _fit_hydraulics(records, splits, previous: Bench, dt: float) -> HydraulicFit:
    p = np.concatenate([r.p[:s][r.present[:s]] for r, s in zip(records, splits)])
    q = np.concatenate([r.q[:s][r.present[:s]] for r, s in zip(records, splits)])
    lb = lumped_elements(previous)
    fit = fit_resistances(p, q, fallback=list(lb.r_total) + [lb.r_out])
    fit.dynamics_note = dynamics_identifiability(lb, dt)[1]
    return fit


def fit_records(records, bench, *, validation_fraction: float = 0.3, max_order: int = 3,
                progress=None) -> IdentificationResult:
    """
    :func:`fit_bags` on records already loaded and checked
    (:func:`.data.records_from_bags`); ``bench`` as there.
    """
    return _fit_loaded(records, _previous(bench), validation_fraction, max_order, progress)


def _fit_loaded(records, prev, validation_fraction, max_order, progress) -> IdentificationResult:
    t0 = time.perf_counter()
    say = progress or (lambda text: None)
    previous, prev_dict, prev_source = prev
    if not 1 <= int(max_order) <= 3:
        raise IdentificationError(f"max_order must be 1, 2 or 3, got {max_order}")
    dt = check_same_period(records)
    lim = previous.limits
    splits = _splits(records, validation_fraction, lim.pressure_max_pa - lim.pressure_min_pa)
    regs = []
    for i, name in enumerate(previous.line_names):
        reg = fit_regulator(records, i, splits, dt, max_order=int(max_order),
                            previous=previous.regulators[i])
        say(f"{name}: regulator order {reg.order}, c = "
            + ", ".join(f"{c:.4g}" for c in reg.coefficients))
        regs.append(reg)
    hyd = _fit_hydraulics(records, splits, previous, dt)
    say("resistances (Pa s/m^3): " + ", ".join(f"{r:.4g}" for r in hyd.r_line)
        + f"; outlet {hyd.r_out:.4g}")
    result = IdentificationResult(
        line_names=previous.line_names, regulators=regs, hydraulics=hyd,
        validation_fit_pct={}, previous=prev_dict, previous_source=prev_source,
        sources=[r.source for r in records], sample_time_s=dt,
        validation_fraction=float(validation_fraction),
        n_samples=int(sum(len(r) for r in records)),
        created_utc=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"))
    result.validation_fit_pct, result.series = validate(result.bench(), records, splits, dt)
    check_validation(result.validation_fit_pct)
    result.fit_seconds = time.perf_counter() - t0
    return result


def check_validation(fits: Mapping[str, float]) -> None:
    """
    Refuse a fit whose model explains a channel worse than
    ``MIN_VALIDATION_FIT_PCT`` on the validation samples.

    Raises
    ------
    IdentificationError

    """
    bad = {k: v for k, v in fits.items() if not v >= MIN_VALIDATION_FIT_PCT}
    if bad:
        text = ", ".join(f"{k} {v:.1f} %" for k, v in bad.items())
        raise IdentificationError(
            f"the fitted model does not explain the data: validation fit {text} (below "
            f"{MIN_VALIDATION_FIT_PCT:g} %): are the commands and the measurements from one "
            "open-loop excitation of this rig?")


def fit_bags(bags, bench, *, validation_fraction: float = 0.3, max_order: int = 3,
             progress=None) -> IdentificationResult:
    """
    Identify a bench from bags recorded during excitation.

    Parameters
    ----------
    bags : sequence of path
        Bags with ``pressure_commands`` (``effort`` = commands, Pa) and
        ``flow_rates`` (``velocity`` = flows, m^3/s; ``effort`` = measured
        regulator pressures, Pa).  ``plant_state`` is never used.
    bench : path, mapping or Bench
        The previous bench: line names, limits, the start values and the
        values the data cannot identify (inertances, compliances, air).
    validation_fraction : float
        Share of each record, at its end, held out for the order choice and
        the validation fits.
    max_order : int
        Highest regulator order tried (1..3).
    progress : callable, optional
        Called with one line of text per step.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    IdentificationError
        The data cannot support a fit (no excitation on a line, saturated or
        constant pressures, missing effort, too short, NaN gaps, a bad bench);
        the message is one line naming what is missing.

    """
    say = progress or (lambda text: None)
    prev = _previous(bench)
    records = records_from_bags([str(b) for b in bags], prev[0])
    say(f"read {len(records)} bag(s): {sum(len(r) for r in records)} samples")
    return _fit_loaded(records, prev, validation_fraction, max_order, progress)
