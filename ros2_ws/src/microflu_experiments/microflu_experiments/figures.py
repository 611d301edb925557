"""
The paper's experiment figure from a bag: pressures left, flows right,
setpoints dashed (one colour per line), time from the analysis start.

Left: the pressure references sent (``pressure_commands``, solid) and, where
the bench reports them, the regulator pressures (``flow_rates`` effort,
dotted), in kPa.  Right: the analysed flows (the chosen source, solid) and the
setpoints (``flow_setpoints``, dashed, drawn as steps), in uL/s.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from microflu_common.topics import FLOW_RATES, FLOW_SETPOINTS, PRESSURE_COMMANDS  # noqa: E402
from microflu_common.units import PA_PER_KPA  # noqa: E402

from .analysis import UL, BagAnalysis  # noqa: E402

DEFAULT_SIZE_PX = (1400, 500)
DEFAULT_DPI = 100


def plot_analysis(analysis: BagAnalysis, path, *, size_px: tuple[int, int] = DEFAULT_SIZE_PX,
                  dpi: int = DEFAULT_DPI, title: str | None = None) -> Path:
    """
    Write the figure of ``analysis`` as a PNG of exactly ``size_px`` pixels.

    Raises
    ------
    ValueError
        If ``size_px`` is not two positive integers.

    """
    w, h = size_px
    if w <= 0 or h <= 0:
        raise ValueError(f"size_px must be two positive pixel counts, got {size_px}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = analysis.data
    t0, t1 = analysis.t_start, analysis.t_end
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, (ax_p, ax_q) = plt.subplots(1, 2, figsize=(w / dpi, h / dpi), dpi=dpi)
    cmd = data.series(PRESSURE_COMMANDS)
    meas = data.series(FLOW_RATES)
    sp = data.series(FLOW_SETPOINTS)
    for i, name in enumerate(analysis.line_names):
        c = colors[i % len(colors)]
        if cmd is not None and len(cmd) and name in cmd.names:
            sel = (cmd.t >= t0) & (cmd.t <= t1)
            ax_p.step(cmd.t[sel] - t0, cmd.columns("effort", [name])[sel, 0] / PA_PER_KPA,
                      where="post", color=c, lw=1.4, label=f"{name} command")
        if meas is not None and len(meas) and name in meas.names:
            p = meas.columns("effort", [name])[:, 0]
            sel = (meas.t >= t0) & (meas.t <= t1) & np.isfinite(p)
            if sel.any():
                ax_p.plot(meas.t[sel] - t0, p[sel] / PA_PER_KPA, ":", color=c, lw=1.0,
                          label=f"{name} regulator")
        ax_q.plot(analysis.flow_t - t0, analysis.flows[:, i] / UL, color=c, lw=1.2,
                  label=name)
        if sp is not None and len(sp):
            sel = (sp.t >= t0) & (sp.t <= t1)
            ts = np.r_[sp.t[sel] - t0, t1 - t0]
            rs = np.r_[sp.velocity[sel, i], sp.velocity[sel, i][-1:]] / UL
            ax_q.step(ts, rs, where="post", ls="--", color=c, lw=1.2,
                      label=f"{name} setpoint")
    ax_p.set(xlabel="time (s)", ylabel="pressure (kPa gauge)", title="Pressures")
    ax_q.set(xlabel="time (s)", ylabel="flow rate (uL/s)",
             title=f"Flow rates ({analysis.source})")
    for ax in (ax_p, ax_q):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(0, max(t1 - t0, 1e-9))
        if ax.lines:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title or Path(analysis.bag).name, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
