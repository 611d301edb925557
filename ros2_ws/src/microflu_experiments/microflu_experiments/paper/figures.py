"""
Each study's figure in the paper's layout (matplotlib, PNG).

* observer: Q_1 true, measured and estimated for each beta (left), and the
  estimated against the true junction and regulator pressures (right);
* horizon: Q_1 for each N with the setpoint (one panel, as the paper's);
* alpha, pressure cap, rate limit, flow limits: pressures (left) and flows
  (right), one colour per line, one line style per case, setpoints dashed
  grey; the rate-limit figure has a second row for the ramp.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from microflu_common.topics import FLOW_RATES, PLANT_STATE, STATE_ESTIMATE  # noqa: E402
from microflu_common.units import M3_S_PER_UL_S as UL  # noqa: E402
from microflu_common.units import PA_PER_KPA  # noqa: E402

from . import studies as st  # noqa: E402

STYLES = ("-", "--", ":", "-.", (0, (5, 1)))
DPI = 100


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _setpoints(ax, res, i: int) -> None:
    a = res.analysis
    ax.plot(a.flow_t - a.t_start, a.setpoints_held[:, i] / UL, color="0.4", lw=0.9,
            ls=(0, (4, 2)))


def observer(runs: dict, path: Path) -> Path:
    fig, (ax_q, ax_p) = plt.subplots(1, 2, figsize=(14, 4.5))
    first = next(iter(runs.values()))
    paper_run = runs.get(f"beta={st.PAPER_BETA:g}", first)
    data = paper_run.analysis.data
    true = data.series(PLANT_STATE)
    meas = data.series(FLOW_RATES)
    line = first.analysis.line_names[0]
    ax_q.plot(meas.t, meas.columns("velocity", [line])[:, 0] / UL, color="0.75", lw=0.8,
              label=f"measured (beta={st.PAPER_BETA:g} run)")
    ax_q.plot(true.t, true.columns("position", [f"{line}.q_line"])[:, 0] / UL, "k", lw=1.6,
              label=f"true (beta={st.PAPER_BETA:g} run)")
    for label, res in runs.items():
        est = res.analysis.data.series(STATE_ESTIMATE)
        ax_q.plot(est.t, est.columns("position", [f"{line}.q"])[:, 0] / UL, lw=1.0,
                  label=f"estimate {label}")
    est = data.series(STATE_ESTIMATE)
    names = ["p_junction"] + [n for n in est.names if n.endswith(".p_reg")]
    for k, name in enumerate(names):
        c = f"C{k}"
        ax_p.plot(true.t, true.columns("position", [name])[:, 0] / PA_PER_KPA, color=c, lw=1.6,
                  label=f"{name} true")
        ax_p.plot(est.t, est.columns("position", [name])[:, 0] / PA_PER_KPA, color=c, lw=1.0,
                  ls="--", label=f"{name} estimate")
    ax_q.set(xlabel="time (s)", ylabel="flow rate (uL/s)", title=f"Q_1 ({line}) for each beta")
    ax_p.set(xlabel="time (s)", ylabel="pressure (kPa gauge)",
             title=f"pressures, beta = {st.PAPER_BETA:g}")
    for ax in (ax_q, ax_p):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def horizon(runs: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for label, res in runs.items():
        t, y = st.flows(res)
        ax.plot(t, y[:, 0], lw=1.3, label=label)
    _setpoints(ax, next(iter(runs.values())), 0)
    ax.set(xlabel="time (s)", ylabel="Q_1 (uL/s)",
           title="Q_1 for each horizon N (alpha = 1e-7, T = 0.1 s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _pressure_flow_row(ax_p, ax_q, runs: dict, bounds=None) -> None:
    for k, (label, res) in enumerate(runs.items()):
        ls = STYLES[k % len(STYLES)]
        t, u = st.commands(res)
        tq, y = st.flows(res)
        for i, name in enumerate(res.analysis.line_names):
            lab = f"{name} {label}"
            ax_p.step(t, u[:, i] / PA_PER_KPA, where="post", color=f"C{i}", ls=ls, lw=1.1,
                      label=lab)
            ax_q.plot(tq, y[:, i], color=f"C{i}", ls=ls, lw=1.1, label=lab)
    first = next(iter(runs.values()))
    for i in range(len(first.analysis.line_names)):
        _setpoints(ax_q, first, i)
        if bounds is not None:
            ax_q.axhline(bounds[i], color=f"C{i}", lw=0.8, alpha=0.6)
    ax_p.set(xlabel="time (s)", ylabel="pressure command (kPa gauge)", title="Pressures")
    ax_q.set(xlabel="time (s)", ylabel="flow rate (uL/s)", title="Flow rates")
    for ax in (ax_p, ax_q):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=2)


def pressures_and_flows(runs: dict, path: Path, bounds=None, extra_line=None) -> Path:
    fig, (ax_p, ax_q) = plt.subplots(1, 2, figsize=(14, 4.5))
    _pressure_flow_row(ax_p, ax_q, runs, bounds)
    if extra_line is not None:
        ax_p.axhline(extra_line / PA_PER_KPA, color="k", lw=0.8, ls=":")
    return _save(fig, path)


def rate_limit(runs: dict, path: Path) -> Path:
    fig, axes = plt.subplots(2, 2, figsize=(14, 8))
    for row, kind in zip(axes, ("steps", "ramp")):
        sub = {k: v for k, v in runs.items() if k.startswith(kind)}
        if sub:
            _pressure_flow_row(row[0], row[1], sub)
            row[0].set_title(f"Pressures ({kind})")
            row[1].set_title(f"Flow rates ({kind})")
    return _save(fig, path)


def draw(study: str, runs: dict, path: Path, n_lines: int) -> Path:
    """The figure of ``study`` from its runs."""
    if study == "observer":
        return observer(runs, path)
    if study == "horizon":
        return horizon(runs, path)
    if study == "rate_limit":
        return rate_limit(runs, path)
    if study == "flow_limits":
        bounds = np.array([st.FLOW_MAX_UL_S[i % 3] for i in range(n_lines)])
        return pressures_and_flows(runs, path, bounds=bounds)
    if study == "pressure_cap":
        return pressures_and_flows(runs, path, extra_line=st.PRESSURE_CAP_PA)
    return pressures_and_flows(runs, path)
