"""
Beyond the paper: setpoint preview (:mod:`microflu_mpc.preview`).

Table 1 (RMSE per line and profile, true flows, the project's default runs:
noise on, seed 0) with a third row, *MPC + preview*: the same MPC with
``use_preview`` and the reference publishing ``preview_steps`` =
:data:`PREVIEW_STEPS` coming setpoints.  The acceptance is an RMSE at most
0.8x the paper's MPC in every cell of the step profiles with no constraint
violation.  Where a cell misses it, the report gives the bound causality
puts on it: the preview MPC cannot act on a change it does not see, so until
the first change enters its horizon (``t1 - N T``) it runs exactly as the
paper's MPC -- including the start-up step from rest at t = 0, which no
preview can anticipate -- and

    RMSE_preview >= sqrt(sum of the paper MPC's squared error before t1 - N T / samples)

which is printed beside the ratio.  No rclpy.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from microflu_common.units import M3_S_PER_UL_S as UL

from .runs import run_loop
from .studies import Claim, StudyOutcome

PREVIEW_STEPS = 30
TARGET_RATIO = 0.8
#: a true flow below -this (uL/s) violates the lower flow bound 0
FLOW_MIN_TOL_UL_S = 0.01
ROWS = (("MPC", "mpc", {}),
        ("MPC + preview", "mpc", {"mpc": {"use_preview": True},
                                  "reference": {"preview_steps": PREVIEW_STEPS}}),
        ("PI", "pi", {}))


def _violations(res) -> int:
    a = res.analysis
    commands = sum(m.violations.total for m in a.lines.values() if m.violations)
    return int(commands + np.sum(a.flows / UL < -FLOW_MIN_TOL_UL_S))


def _causal_bound(res, t_free_s: float) -> list[float]:
    """Per line: the RMSE a run would have with zero error from ``t_free_s`` on."""
    a = res.analysis
    t = a.flow_t - a.t_start
    err = (a.flows - a.setpoints_held) / UL
    early = np.where((t < t_free_s)[:, None], err, 0.0)
    return np.sqrt(np.mean(early ** 2, axis=0)).tolist()


def run(out_dir: Path, config_dir: Path, profiles, seed: int = 0, log=print,
        duration_s: float | None = None) -> tuple[dict, StudyOutcome]:
    """The runs (``(profile, row label) -> LoopResult``) and the outcome."""
    from microflu_mpc.profiles import load_profiles
    cfg = Path(config_dir)
    all_profiles = load_profiles(cfg / "profiles.yaml")
    runs = {}
    for p in profiles:
        for label, controller, overrides in ROWS:
            bag = Path(out_dir) / "runs" / "preview" / f"{p}_{label.replace(' + ', '_')}" / "bag"
            if bag.exists():
                shutil.rmtree(bag)
            bag.parent.mkdir(parents=True, exist_ok=True)
            runs[(p, label)] = run_loop(bag, controller=controller, config_dir=cfg,
                                        profile_file=cfg / "profiles.yaml", profile_name=p,
                                        seed=seed, overrides=overrides, duration_s=duration_s,
                                        time_steps=False)
            log(f"preview: {p} / {label}: RMSE "
                + " / ".join(f"{v:.3f}" for v in runs[(p, label)].rmse_ul_s.values()))
    outcome = evaluate(runs, {p: all_profiles[p] for p in profiles}, horizon=10)
    outcome.text = table1(runs, profiles)
    return runs, outcome


def evaluate(runs: dict, profiles: dict, horizon: int, sample_time_s: float = 0.1
             ) -> StudyOutcome:
    out = StudyOutcome("preview", ["profile", "controller", "RMSE per line (uL/s)",
                                   "preview / MPC", "causal bound / MPC", "violations"])
    for p, prof in profiles.items():
        base = runs.get((p, "MPC"))
        for label, _, _ in ROWS:
            res = runs.get((p, label))
            if res is None:
                continue
            rmse = list(res.rmse_ul_s.values())
            ratio = bound = ""
            if label == "MPC + preview" and base is not None:
                b = list(base.rmse_ul_s.values())
                ratio = " / ".join(f"{x / y:.2f}" for x, y in zip(rmse, b))
                bound = " / ".join(f"{x:.2f}" for x in
                                   _bound_ratios(base, prof, horizon * sample_time_s))
            out.rows.append([p, label, " / ".join(f"{v:.3f}" for v in rmse), ratio, bound,
                             str(_violations(res))])
    out.claims += _claims(runs, profiles, horizon * sample_time_s)
    return out


def _bound_ratios(base, prof, horizon_s: float) -> list[float]:
    """Per line: the causal bound over the paper MPC's RMSE (see the module docstring)."""
    changes = [t for t in prof.change_times() if t > 0]
    t_free = (changes[0] if changes else prof.duration_s) - horizon_s
    return [x / y for x, y in zip(_causal_bound(base, t_free), base.rmse_ul_s.values())]


def _claims(runs: dict, profiles: dict, horizon_s: float) -> list[Claim]:
    cells, worst, viol = [], 0.0, 0
    for p, prof in profiles.items():
        m, q = runs.get((p, "MPC")), runs.get((p, "MPC + preview"))
        if m is None or q is None:
            continue
        viol += _violations(q)
        if prof.kind != "steps":
            continue
        bounds = _bound_ratios(m, prof, horizon_s)
        for n, b in zip(m.rmse_ul_s, bounds):
            r = q.rmse_ul_s[n] / m.rmse_ul_s[n]
            cells.append((p, n, r, b))
            worst = max(worst, r)
    ok = [c for c in cells if c[2] <= TARGET_RATIO]
    text = (f"{len(ok)} of {len(cells)} step-profile cells at or below {TARGET_RATIO}x "
            f"(worst {worst:.2f}x); " + "; ".join(
                f"{p}/{n} {r:.2f}x where causality alone allows no less than {b:.2f}x (its "
                f"error before the first change can enter the horizon: the start-up from "
                f"rest)" for p, n, r, b in cells if r > TARGET_RATIO)
            + f"; {viol} constraint violations with preview")
    return [Claim("preview", f"with preview the MPC's RMSE is at most {TARGET_RATIO}x the "
                  "paper's MPC in every cell of the step profiles, without constraint "
                  "violations", text, bool(cells) and len(ok) == len(cells) and viol == 0)]


def table1(runs: dict, profiles) -> list[str]:
    """Table 1 with the preview row, as text."""
    lines = next(iter(runs.values())).analysis.line_names
    head = f"{'Reference':<18}{'':<15}" + "".join(f"{'RMSE ' + n:>14}" for n in lines)
    out = [head, "-" * len(head)]
    for p in profiles:
        for k, (label, _, _) in enumerate(ROWS):
            res = runs.get((p, label))
            if res is not None:
                out.append(f"{p if k == 0 else '':<18}{label:<15}" + "".join(
                    f"{res.rmse_ul_s[n]:>14.3f}" if math.isfinite(res.rmse_ul_s[n])
                    else f"{'-':>14}" for n in lines))
    return out
