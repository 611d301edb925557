"""
The Markdown report of the paper's studies: each figure beside the
paper's caption, the numbers measured and each claim confirmed or not; and
``claims.json`` with the same claims for scripts.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

#: study -> (title, the paper's figure label, the paper's caption)
CAPTIONS = {
    "observer": ("Observer validation with noise", "graficaKalman",
                 "Simulation results of the Kalman filter performance in the presence of "
                 "noise."),
    "horizon": ("Horizon study", "fig:ComparacionHorizontes",
                "Simulated response of the flow rate Q_1 for T = 0.1 s and different values "
                "of the horizon N. The setpoint is 1 µl/s and α = 10^-7."),
    "alpha": ("Alpha study", "fig:RespuestaDiferentesR",
              "Simulated system response for T = 0.1 s, horizon N = 10, and different values "
              "of the parameter α."),
    "pressure_cap": ("Pressure cap (9 500 Pa)", "fig:ResPresion",
                     "Simulation under constraints on the inputs."),
    "rate_limit": ("Input-rate limit (2 000 Pa/s)", "fig:ResDelta",
                   "Simulation under constraints on the variation of the inputs."),
    "flow_limits": ("Flow limits", "fig:ResCaudalesSalida",
                    "Simulation under constraints on the flow rates."),
    "preview": ("Beyond the paper: setpoint preview", "tab:comparativaPIMPC",
                "Table 1 (tracking errors of each flow for the three references and each "
                "controller) with an MPC + preview row, in Table 1's conditions (flow-meter "
                "noise on, seed 0); the figure: different_steps with the paper's MPC (solid) "
                "and with preview (dashed)."),
}
SETUP = ("Every case runs the complete loop in process (the full nonlinear plant, the "
         "Kalman filter, the MPC with the project's defaults: N = 10, α = 1e-7, "
         "offset filter 1 s), in lockstep at T = 0.1 s.  The paper's controller studies "
         "feed the true state and use no noise; here the filter stays in the loop (so the "
         "node graph can run the same case) and the flow-meter noise is off except in the "
         "observer study.  \"No constraints\" = a rate limit of 1e8 Pa/s; the regulators' "
         "0..150 kPa and flows >= 0 stay.")


def _table(header, rows) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)] + \
        ["| " + " | ".join(r) + " |" for r in rows]


def markdown(run, command: str = "") -> str:
    claims = run.claims
    ok = sum(c.confirmed for c in claims)
    out = ["# The paper's design studies, measured", "",
           f"{ok} of {len(claims)} claims confirmed; {len(run.errors)} failed runs; "
           f"{run.wall_s:.0f} s wall (the node-graph check included)."
           + (f"  Command: `{command}`." if command else ""),
           "", SETUP, ""]
    if run.graph_check:
        verdict = {True: "same result", False: "DIFFERENT", None: "not checked"}
        out += [f"**Node graph against in process** ({verdict[run.graph_check_ok]}): "
                f"{run.graph_check}", ""]
    for study, outcome in run.outcomes.items():
        title, label, caption = CAPTIONS[study]
        fig = run.figures.get(study)
        out += [f"## {title}", "", f"> Paper, Fig. `{label}`: *{caption}*", ""]
        if fig is not None:
            out += [f"![{title}]({Path(fig).relative_to(run.out_dir)})", ""]
        out += _table(outcome.header, outcome.rows) + [""]
        if outcome.text:
            out += ["```"] + outcome.text + ["```", ""]
        out += [f"- {'✅ confirmed' if c.confirmed else '❌ not confirmed'}: {c.paper}. "
                f"Measured: {c.measured}." for c in outcome.claims] + [""]
    if run.errors:
        out += ["## Failed runs", ""] + [f"- {k}: {why}" for k, why in run.errors] + [""]
    return "\n".join(out)


def write(run, command: str = "") -> Path:
    """``report.md`` and ``claims.json`` in the run's folder; the report's path."""
    path = run.out_dir / "report.md"
    path.write_text(markdown(run, command))
    (run.out_dir / "claims.json").write_text(json.dumps({
        "claims": [asdict(c) for c in run.claims],
        "graph_check": {"ok": run.graph_check_ok, "text": run.graph_check},
        "errors": run.errors, "wall_s": run.wall_s}, indent=2))
    return path
