"""
The identification's outputs: the bench file with comments saying where
each number came from, the markdown report (fitted vs previous values,
uncertainties, fits) and the validation figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from microflu_common.units import M3_S_PER_UL_S
from microflu_plant.bench import BenchError, bench_from_dict
from microflu_plant.hydraulics import lumped_elements

from .bench_writer import bench_yaml
from .regulator import ORDER_MARGIN

#: the measurement is drawn wide and grey under the thin model line
MEASURED_STYLE = {"color": "0.55", "lw": 2.6, "alpha": 0.7}


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def _bench_comments(result) -> tuple[list[str], dict]:
    hyd = result.hydraulics
    header = [
        f"Identified bench: written by identify_fit on {result.created_utc}",
        f"from {len(result.sources)} bag(s): {', '.join(result.sources)}",
        f"({result.n_samples} samples at {result.sample_time_s:g} s; the last "
        f"{100 * result.validation_fraction:g} % of each held out for validation).",
        f"Previous bench: {result.previous_source}.  Everything not marked 'identified'",
        "is the previous file's value.  Lengths of the tubing, chip inlets and outlet are",
        "effective lengths: scaled so the lumped resistances are the identified ones",
        "(microflu_experiments.identification.bench_writer); the inertances follow.",
        hyd.dynamics_note.replace("; ", ";\n# ") + ".",
        "Report: identification_report.md next to this file.",
        ""]
    comments = {}
    for i, (name, reg) in enumerate(zip(result.line_names, result.regulators)):
        comments[f"regulators[{i}]"] = (
            f"{name}: identified, order {reg.order}, se {_fmt(reg.std_errors)}, validation "
            f"fit {reg.validation_fit_pct[reg.order]:.2f} %")
        comments[f"lines[{i}]"] = (
            f"{name}: length effective: lumped R = {hyd.r_line[i]:.6g} +- "
            f"{hyd.r_line_se[i]:.2g} Pa s/m^3 identified")
        comments[f"chip.inlets[{i}]"] = f"{name}: length effective (scaled with the line)"
    comments["chip.outlet"] = (f"length effective: R_out = {hyd.r_out:.6g} +- "
                               f"{hyd.r_out_se:.2g} Pa s/m^3 identified")
    return header, comments


def _regulator_rows(result, previous) -> list[str]:
    rows = ["| line | previous (order: c1, c2, c3) | identified | standard error | "
            "validation fit by order (%) |", "|---|---|---|---|---|"]
    for i, (name, reg) in enumerate(zip(result.line_names, result.regulators)):
        prev = previous.regulators[i]
        fits = ", ".join(f"{n}: {f:.2f}" for n, f in reg.validation_fit_pct.items())
        rows.append(f"| {name} | {len(prev)}: {_fmt(prev)} | {reg.order}: "
                    f"{_fmt(reg.coefficients)} | {_fmt(reg.std_errors)} | {fits} |")
    return rows


def _hydraulic_rows(result, previous) -> list[str]:
    lb = lumped_elements(previous)
    hyd = result.hydraulics
    rows = ["| element | previous (Pa s/m^3) | identified (Pa s/m^3) | standard error | "
            "change |", "|---|---|---|---|---|"]
    items = [(f"{n} (line + chip inlet)", lb.r_total[i], hyd.r_line[i], hyd.r_line_se[i])
             for i, n in enumerate(result.line_names)]
    items.append(("outlet", lb.r_out, hyd.r_out, hyd.r_out_se))
    for label, prev, new, se in items:
        rows.append(f"| {label} | {prev:.5g} | {new:.5g} | {se:.2g} | "
                    f"{100 * (new / prev - 1):+.2f} % |")
    return rows


def _noise_lines(result, previous) -> list[str]:
    """The sensor noise the residuals show next to the file's (kept)."""
    p_rms = ", ".join(f"{np.sqrt(r.validation_mse[r.order]):.3g}" for r in result.regulators)
    file_p = getattr(previous, "pressure_noise_std_pa", 0.0)
    return [
        "Sensor noise seen in the residuals (an upper bound: model error adds to it; the "
        "file's values are kept): flow "
        f"{result.hydraulics.residual_std_m3_s / M3_S_PER_UL_S:.3g} uL/s (file "
        f"{previous.flowmeter_noise_std_m3_s / M3_S_PER_UL_S:.3g}), regulator pressures "
        f"{p_rms} Pa validation RMS per line (file {file_p:.3g})."]


def report_text(result) -> str:
    """The markdown report of ``result``."""
    previous = bench_from_dict(result.previous, result.previous_source)
    fits = ["| channel | validation fit (%) |", "|---|---|"]
    fits += [f"| {k} | {v:.2f} |" for k, v in result.validation_fit_pct.items()]
    parts = [
        "# Identification report", "",
        f"Written {result.created_utc} by identify_fit; fit took {result.fit_seconds:.2f} s.",
        f"Bags: {', '.join(result.sources)}; {result.n_samples} samples at "
        f"{result.sample_time_s:g} s; the last {100 * result.validation_fraction:g} % of each "
        "bag held out for validation.  Previous bench: " + result.previous_source + ".", "",
        "## Regulators: u = P + c1 P' + c2 P'' + c3 P'''", "",
        "Output-error fit of the ZOH-discretised model; the order is the lowest whose "
        f"validation mean-square error is within {100 * ORDER_MARGIN:g} % of the best.", "",
        *_regulator_rows(result, previous), "",
        "## Hydraulics: joint fit of the lumped resistances", "",
        *_hydraulic_rows(result, previous), "",
        f"Flow residual std {result.hydraulics.residual_std_m3_s / M3_S_PER_UL_S:.3g} uL/s "
        f"over {result.hydraulics.n_samples} samples.  "
        + result.hydraulics.dynamics_note + ".", "",
        *_noise_lines(result, previous), "",
        "## Validation: the identified bench's simplified model vs the measurements", "",
        "NRMSE fit as Matlab `compare`: 100 (1 - |y - yhat| / |y - mean y|), on the "
        "held-out samples, simulated from the recorded commands.", "",
        *fits, "", "![validation](validation.png)", ""]
    return "\n".join(parts)


def write_figure(result, path: Path) -> None:
    """
    Measured vs model on the validation samples: pressures (top) and
    flows (bottom), one column per line, every record.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from microflu_common.units import PA_PER_KPA
    n = len(result.line_names)
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 6.0), squeeze=False, sharex="col")
    for s in result.series:
        for i, name in enumerate(result.line_names):
            top, bottom = axes[0, i], axes[1, i]
            top.plot(s.t, s.p[:, i] / PA_PER_KPA, label="measured", **MEASURED_STYLE)
            top.plot(s.t, s.p_model[:, i] / PA_PER_KPA, color="C0", lw=1.0, label="model")
            bottom.plot(s.t, s.q[:, i] / M3_S_PER_UL_S, label="measured", **MEASURED_STYLE)
            bottom.plot(s.t, s.q_model[:, i] / M3_S_PER_UL_S, color="C1", lw=1.0,
                        label="model")
    for i, name in enumerate(result.line_names):
        fp = result.validation_fit_pct[f"{name}.pressure"]
        fq = result.validation_fit_pct[f"{name}.flow"]
        axes[0, i].set_title(f"{name}: pressure fit {fp:.1f} %, flow fit {fq:.1f} %",
                             fontsize=9)
        axes[1, i].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("regulator pressure (kPa)")
    axes[1, 0].set_ylabel("flow (uL/s)")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(result, out_dir: Path, previous_bench_path=None) -> dict:
    """
    Write the three outputs into ``out_dir`` (created); paths by kind.

    The bench file is checked by the bench loader before anything is
    written.  ``previous_bench_path`` (a bench file) replaces the mapping
    the fit started from as the base of the new file.
    """
    from .fit import BENCH_FILE, FIGURE_FILE, REPORT_FILE
    from microflu_common.checks import read_yaml
    from .data import IdentificationError
    prev = None
    if previous_bench_path is not None:
        prev = read_yaml(previous_bench_path, "bench", IdentificationError)
        try:
            names = bench_from_dict(prev, str(previous_bench_path)).line_names
        except BenchError as exc:
            raise IdentificationError(str(exc)) from None
        if names != result.line_names:
            raise IdentificationError(
                f"{previous_bench_path}: lines {names}, but the fit is of lines "
                f"{result.line_names}: write onto the bench the fit started from")
    doc = result.bench_dict(prev)
    bench_from_dict(doc, "<identified bench>")
    header, comments = _bench_comments(result)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"bench": out_dir / BENCH_FILE, "report": out_dir / REPORT_FILE,
             "figure": out_dir / FIGURE_FILE}
    paths["bench"].write_text(bench_yaml(doc, header, comments))
    paths["report"].write_text(report_text(result))
    write_figure(result, paths["figure"])
    return paths
