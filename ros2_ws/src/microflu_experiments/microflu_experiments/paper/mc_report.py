"""
The Monte Carlo campaign's statistics, figure and report (see :mod:`.montecarlo`).

Per profile, controller and line: median, 10th and 90th percentiles of the
RMSE (uL/s) over the rigs; the MPC-over-PI win rate (the share of
(rig, profile, line) cells in which the MPC's RMSE is below the PI's, and of
(rig, profile) runs in which it is below on every line); the failure rate of
each controller (a run that stopped, or whose RMSE on some line is above
:data:`~.montecarlo.FAIL_FACTOR` x the nominal bench's).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import rigs  # noqa: E402
from .montecarlo import FAIL_FACTOR, Campaign, failed  # noqa: E402


def _rmse(runs: dict, rig: int, profile: str, ctrl: str) -> dict | None:
    r = runs.get((rig, profile, ctrl))
    return r["rmse_ul_s"] if r and r.get("ok") else None


def summarise(c: Campaign, nominal: dict, runs: dict) -> dict:
    """The statistics (JSON-friendly)."""
    lines = next((list(r["rmse_ul_s"]) for r in nominal.values() if r.get("ok")), [])
    out = {"seed": c.seed, "rigs": c.n_rigs, "runs_found": len(runs),
           "distributions": list(rigs.DISTRIBUTIONS), "profiles": {}}
    wins = cells = run_wins = run_cells = 0
    for p in c.profiles:
        entry = {"nominal": {k: nominal.get((p, k), {}).get("rmse_ul_s") for k in c.controllers}}
        for k in c.controllers:
            values = {n: [v[n] for i in range(c.n_rigs)
                          if (v := _rmse(runs, i, p, k)) is not None] for n in lines}
            entry[k] = {n: {"median": _pct(v, 50), "p10": _pct(v, 10), "p90": _pct(v, 90),
                            "n": len(v)} for n, v in values.items()}
            fails = [failed(runs[(i, p, k)], nominal.get((p, k), {}))
                     for i in range(c.n_rigs) if (i, p, k) in runs]
            entry[k]["failure_rate"] = float(np.mean(fails)) if fails else math.nan
        if {"mpc", "pi"} <= set(c.controllers):
            pw = pc = 0
            for i in range(c.n_rigs):
                m, q = _rmse(runs, i, p, "mpc"), _rmse(runs, i, p, "pi")
                if m is None or q is None:
                    continue
                better = [m[n] < q[n] for n in lines]
                pw, pc = pw + sum(better), pc + len(better)
                run_wins, run_cells = run_wins + all(better), run_cells + 1
            entry["win_rate_cells"] = pw / pc if pc else math.nan
            wins, cells = wins + pw, cells + pc
        out["profiles"][p] = entry
    out["win_rate_cells"] = wins / cells if cells else math.nan
    out["win_rate_runs_all_lines"] = run_wins / run_cells if run_cells else math.nan
    out["cells_compared"], out["runs_compared"] = cells, run_cells
    out["stopped"] = _stopped(runs)
    return out


def _stopped(runs: dict) -> dict:
    """
    Runs that stopped, counted by profile, controller and reason (its
    first sentence).
    """
    out: dict = {}
    for (_, p, k), r in sorted(runs.items()):
        if not r.get("ok"):
            why = r.get("error", "?").split(" (")[0].split(";")[0]
            key = f"{p} / {k.upper()}: {why}"
            out[key] = out.get(key, 0) + 1
    return out


def _pct(v, q) -> float:
    return float(np.percentile(v, q)) if len(v) else math.nan


def figure(c: Campaign, runs: dict, nominal: dict, path: Path) -> Path:
    """
    Per profile: histograms of the line-mean RMSE of each controller (the
    nominal bench's as a vertical line); last panel: log2(MPC / PI) per cell.
    """
    fig, axes = plt.subplots(1, len(c.profiles) + 1, figsize=(5 * (len(c.profiles) + 1), 4))
    ratios = []
    for ax, p in zip(axes, c.profiles):
        for j, k in enumerate(c.controllers):
            vals = [np.mean(list(v.values())) for i in range(c.n_rigs)
                    if (v := _rmse(runs, i, p, k)) is not None]
            if vals:
                ax.hist(vals, bins=25, alpha=0.55, color=f"C{j}", label=k.upper())
            nom = nominal.get((p, k), {}).get("rmse_ul_s")
            if nom:
                ax.axvline(np.mean(list(nom.values())), color=f"C{j}", ls="--", lw=1.2)
        stopped = {k: sum(1 for i in range(c.n_rigs) if (r := runs.get((i, p, k)))
                          and not r.get("ok")) for k in c.controllers}
        gone = ", ".join(f"{k.upper()} {v}" for k, v in stopped.items())
        ax.set(title=f"{p} (stopped: {gone})",
               xlabel="RMSE, mean of the lines (uL/s)", ylabel="rigs")
        ax.legend(fontsize=8)
        for i in range(c.n_rigs):
            m, q = _rmse(runs, i, p, "mpc"), _rmse(runs, i, p, "pi")
            if m and q:
                ratios += [math.log2(m[n] / q[n]) for n in m if m[n] > 0 and q[n] > 0]
    ax = axes[-1]
    if ratios:
        win = float(np.mean(np.asarray(ratios) < 0))
        ax.hist(ratios, bins=40, color="C2")
        ax.axvline(0.0, color="k", lw=1)
        ax.set(title=f"MPC over PI: wins {100 * win:.0f} % of cells",
               xlabel="log2(RMSE MPC / RMSE PI) per rig, profile, line", ylabel="cells")
    fig.suptitle(f"Monte Carlo: {c.n_rigs} rigs, seed {c.seed} (dashed: nominal bench)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def markdown(c: Campaign, s: dict, wall_s: float, figure_path: Path) -> str:
    out = [f"# Monte Carlo robustness campaign: {c.n_rigs} rigs, seed {c.seed}", "",
           f"{s['runs_found']} runs ({len(c.profiles)} profiles x {len(c.controllers)} "
           f"controllers per rig) in {wall_s:.0f} s wall.  The estimator and the controllers "
           "keep the nominal bench file; the plant is the rig.  Rigs drawn around "
           "`bench.yaml`:", ""]
    out += [f"- {d}" for d in s["distributions"]] + [""]
    if c.overrides:
        out += ["Parameters set for every run: " + ", ".join(
            f"`{n}.{k}={v}`" for n, k, v in c.overrides) + ".", ""]
    out += [f"**MPC beats PI in {100 * s['win_rate_cells']:.1f} % of the (rig, profile, line) "
            f"cells** and on every line in {100 * s['win_rate_runs_all_lines']:.1f} % of the "
            f"(rig, profile) runs ({s['cells_compared']} cells of {s['runs_compared']} runs "
            f"that both controllers completed).  Failure = the run stopped or an RMSE above "
            f"{FAIL_FACTOR:g}x the nominal bench's.", ""]
    if s["stopped"]:
        out += ["Runs that stopped:", ""] + [f"- {k}: {v}" for k, v in s["stopped"].items()]
        out += [""]
    out += [
            f"![Monte Carlo]({figure_path.name})", "",
            "| profile | controller | line | nominal | median | p10 | p90 | failure rate |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for p, e in s["profiles"].items():
        for k in c.controllers:
            nom = e["nominal"].get(k) or {}
            for n, v in e[k].items():
                if n == "failure_rate":
                    continue
                out.append(f"| {p} | {k.upper()} | {n} | {nom.get(n, math.nan):.3f} | "
                           f"{v['median']:.3f} | {v['p10']:.3f} | {v['p90']:.3f} | "
                           f"{100 * e[k]['failure_rate']:.1f} % |")
    return "\n".join(out) + "\n"


def write(c: Campaign, nominal: dict, runs: dict, wall_s: float) -> tuple[Path, dict]:
    s = summarise(c, nominal, runs)
    fig = figure(c, runs, nominal, c.out_dir / "montecarlo.png")
    (c.out_dir / "summary.json").write_text(json.dumps(s, indent=2))
    path = c.out_dir / "report.md"
    path.write_text(markdown(c, s, wall_s, fig))
    return path, s
