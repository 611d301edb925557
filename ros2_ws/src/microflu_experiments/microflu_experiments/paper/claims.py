"""
Each study's table and the paper's claims, measured (see :mod:`.studies`).

Every evaluator takes the study's runs (label -> :class:`~.runs.LoopResult`)
and returns a :class:`~.studies.StudyOutcome`; a claim is confirmed or not by
a criterion stated in its text, with the numbers.  No rclpy.
"""

from __future__ import annotations

import math

import numpy as np

from microflu_common.units import M3_S_PER_UL_S as UL

from . import studies as st
from .studies import Claim, StudyOutcome

#: one control period (s): two settling times closer than this are the same
SAMPLE_S = 0.1
#: the overshoot a step response may have to count as "without overshoot" (%)
OVERSHOOT_SPEC_PCT = 5.0


def _mean(values) -> float:
    v = [x for x in values if math.isfinite(x)]
    return float(np.mean(v)) if len(v) == len(values) and v else math.inf


def observer(runs: dict) -> StudyOutcome:
    out = StudyOutcome("observer", ["beta", "estimate RMSE per line (uL/s)",
                                    "meter noise RMS (uL/s)", "p_junction RMSE (Pa)"])
    errors = {}
    for label, res in runs.items():
        err = st.estimate_errors(res)
        noise = st.measurement_noise_rms(res)
        names = res.analysis.line_names
        flows = [err[f"{n}.q"] / UL for n in names]
        errors[label] = (flows, [noise[n] / UL for n in names])
        out.rows.append([label, st._fmt(flows, 3), st._fmt(errors[label][1], 3),
                         f"{err.get('p_junction', math.nan):.1f}"])
    paper = f"beta={st.PAPER_BETA:g}"
    if paper in errors:
        est, noise = errors[paper]
        out.claims.append(Claim(
            "observer", "the observer is valid with measurement noise (estimate closer to "
            "the true flows than the meters are)",
            f"beta = 1e-4: estimate RMSE {st._fmt(est, 3)} uL/s against meter noise "
            f"{st._fmt(noise, 3)} uL/s", all(e < n for e, n in zip(est, noise))))
        best = min(errors, key=lambda k: errors[k][0][0])
        out.claims.append(Claim(
            "observer", "beta = 1e-4 is the best trade-off (lowest Q_1 estimate error of "
            "the betas tried)",
            "Q_1 estimate RMSE " + ", ".join(f"{k}: {v[0][0]:.3f}" for k, v in errors.items())
            + f" uL/s; best {best} (on the nominal bench the filter's model is almost "
            "exact, so the smallest beta wins; scripts/kalman_beta_study.py shows the "
            "trade-off on mismatched regulators)", best == paper))
    return out


def _response_rows(runs: dict, out: StudyOutcome, with_time: bool) -> dict:
    table = {}
    for label, res in runs.items():
        s, o = st.settling(res), st.overshoot(res)
        ms = 1e3 * float(np.median(res.step_times_s)) if res.step_times_s else math.nan
        table[label] = (s, o, ms)
        row = [label, st._fmt(s), st._fmt(o, 1)]
        out.rows.append(row + ([f"{ms:.3f}"] if with_time else []))
    return table


def horizon(runs: dict) -> StudyOutcome:
    out = StudyOutcome("horizon", ["N", "settling 2 % per line (s)", "overshoot per line (%)",
                                   "controller step, median CPU (ms)"])
    table = _response_rows(runs, out, True)
    paper = f"N={st.PAPER_N}"
    if paper not in table:
        return out
    s10, _, ms10 = table[paper]
    longer = {k: v for k, v in table.items() if int(k[2:]) > st.PAPER_N}
    shorter = {k: v for k, v in table.items() if int(k[2:]) < st.PAPER_N}
    best_long = min((_mean(v[0]) for v in longer.values()), default=math.inf)
    gain = _mean(s10) - best_long
    text = (f"mean settling N=10 {_mean(s10):.2f} s; longer horizons best "
            f"{best_long:.2f} s (gain {gain:+.2f} s, criterion < one sample); "
            + ", ".join(f"{k} {100 * (_mean(v[0]) / _mean(s10) - 1):+.0f} %"
                        for k, v in shorter.items()) + " vs N=10")
    out.claims.append(Claim("horizon", "N = 10 is best: a longer horizon does not settle "
                            "faster (by a sample or more)", text,
                            not longer or gain < SAMPLE_S))
    if shorter:
        out.claims.append(Claim(
            "horizon", "a shorter horizon than N = 10 settles later (by a sample or more)",
            ", ".join(f"{k} {_mean(v[0]):.2f} s" for k, v in shorter.items())
            + f" against {_mean(s10):.2f} s",
            all(_mean(v[0]) - _mean(s10) >= SAMPLE_S - 1e-9 for v in shorter.values())))
    if longer:
        costs = ", ".join(f"{k} {v[2]:.3f} ms ({v[2] / ms10:.1f}x)" for k, v in longer.items())
        out.claims.append(Claim("horizon", "a longer horizon only costs computation",
                                f"N=10 {ms10:.3f} ms per step; {costs}",
                                all(v[2] > ms10 for v in longer.values())))
    return out


def alpha(runs: dict) -> StudyOutcome:
    out = StudyOutcome("alpha", ["alpha", "settling 2 % per line (s)",
                                 "overshoot per line (%)", "command peak (Pa)"])
    table = _response_rows(runs, out, False)
    for row, res in zip(out.rows, runs.values()):
        row.append(f"{st.commands(res)[1].max():.0f}")
    paper = f"alpha={st.PAPER_ALPHA:g}"
    if paper not in table:
        return out
    score = {k: _mean(v[0]) for k, v in table.items()}
    calm = [k for k in table if max(table[k][1]) <= OVERSHOOT_SPEC_PCT]
    best = min(calm, key=score.get) if calm else None
    out.claims.append(Claim(
        "alpha", "alpha = 1e-7 is the best trade-off between response time and overshoot "
        f"(the fastest mean 2 % settling among the alphas with overshoot <= "
        f"{OVERSHOOT_SPEC_PCT:g} % on every line)",
        ", ".join(f"{k}: {score[k]:.2f} s, overshoot max {max(table[k][1]):.1f} %"
                  for k in table) + f"; best {best}", best == paper))
    return out


def pressure_cap(runs: dict) -> StudyOutcome:
    out = StudyOutcome("pressure_cap", ["case", "command peak per line (Pa)",
                                        "rise 90 % (s)", "IAE (uL)", "final flow (uL/s)"])
    targets = np.array([st.CAP_STEPS_UL_S[i % 3] for i in
                        range(len(next(iter(runs.values())).analysis.line_names))])
    m = {}
    for label, res in runs.items():
        peak = st.commands(res)[1].max(axis=0)
        rise, iae = st.rise_and_iae(res, targets)
        final = st.flows(res)[1][-1]
        m[label] = (peak, rise, iae, final)
        out.rows.append([label, st._fmt(peak, 0), st._fmt(rise), st._fmt(iae, 3),
                         st._fmt(final, 3)])
    if {"free", "capped"} <= set(m):
        (pf, rf, ef, _), (pc, rc, ec, fc) = m["free"], m["capped"]
        reach = bool(np.all(np.abs(fc - targets) <= 0.02 * targets))
        ok = bool(pf.max() > st.PRESSURE_CAP_PA and pc.max() <= st.PRESSURE_CAP_PA + 1e-6
                  and sum(ec) >= sum(ef) and reach)
        out.claims.append(Claim(
            "pressure_cap", "a 9 500 Pa cap removes the peak of the control action; the "
            "response is slightly slower but still reaches the setpoints",
            f"peak {pf.max():.0f} -> {pc.max():.0f} Pa; total IAE {sum(ef):.3f} -> "
            f"{sum(ec):.3f} uL; rise {st._fmt(rf)} -> {st._fmt(rc)} s; final within 2 %: "
            f"{reach}", ok))
    return out


def _largest_move(res) -> tuple[float, float]:
    t, u = st.commands(res)
    step = float(np.max(np.abs(np.diff(u, axis=0)))) if len(u) > 1 else 0.0
    return step, step / float(np.median(np.diff(t)))


def rate_limit(runs: dict) -> StudyOutcome:
    out = StudyOutcome("rate_limit", ["case", "largest command step (Pa per sample)",
                                      "largest slope (Pa/s)", "settling 2 % per line (s)"])
    m = {}
    for label, res in runs.items():
        step, slope = _largest_move(res)
        m[label] = (step, slope, st.settling(res), res)
        out.rows.append([label, f"{step:.1f}", f"{slope:.0f}",
                         st._fmt(m[label][2]) if label.startswith("steps") else "(ramp)"])
    if {"steps free", "steps limited"} <= set(m):
        sf, sl = m["steps free"][2], m["steps limited"][2]
        ok = (m["steps limited"][1] <= st.RATE_LIMIT_PA_S * (1 + 1e-9)
              and all(math.isfinite(x) for x in sl) and _mean(sl) > _mean(sf))
        out.claims.append(Claim(
            "rate_limit", "with the input variation limited to 2 000 Pa/s a step response "
            "is slower but reaches the reference",
            f"largest step {m['steps free'][0]:.0f} -> {m['steps limited'][0]:.0f} Pa per "
            f"sample; settling {st._fmt(sf)} -> {st._fmt(sl)} s", ok))
    if {"ramp free", "ramp limited"} <= set(m):
        (_, yf), (_, yl) = st.flows(m["ramp free"][3]), st.flows(m["ramp limited"][3])
        n = min(len(yf), len(yl))
        diff = float(np.max(np.abs(yf[:n] - yl[:n])))
        out.claims.append(Claim(
            "rate_limit", "with a ramp (slope not steep enough) the behaviour is identical "
            "to the case without limitation",
            f"largest slope free {m['ramp free'][1]:.0f} Pa/s; largest flow difference "
            f"{diff:.4f} uL/s (criterion < 0.02)", diff < 0.02))
    return out


def flow_limits(runs: dict) -> StudyOutcome:
    out = StudyOutcome("flow_limits", ["case", "largest flow per line (uL/s)",
                                       "samples above the bound", "final flow (uL/s)"])
    n = len(next(iter(runs.values())).analysis.line_names)
    bounds = np.array([st.FLOW_MAX_UL_S[i % 3] for i in range(n)])
    m = {}
    for label, res in runs.items():
        y = st.flows(res)[1]
        over = int(np.sum(y > bounds + st.FLOW_VIOLATION_TOL_UL_S))
        m[label] = (y.max(axis=0), over, y[-1])
        out.rows.append([label, st._fmt(y.max(axis=0), 3), str(over), st._fmt(y[-1], 3)])
    if "bounded" in m:
        peak, over, final = m["bounded"]
        held = bool(np.all(np.abs(final - bounds) <= 0.01 * bounds))
        out.claims.append(Claim(
            "flow_limits", "with a different upper bound per line the controller adjusts the "
            "pressures so that the flows meet them",
            f"bounds {st._fmt(bounds)} uL/s: largest flows {st._fmt(peak, 3)}, "
            f"{over} samples above a bound (+{st.FLOW_VIOLATION_TOL_UL_S:g}), final "
            f"{st._fmt(final, 3)} (held at the bound: {held})", over == 0 and held))
    return out


EVALUATORS = {"observer": observer, "horizon": horizon, "alpha": alpha,
              "pressure_cap": pressure_cap, "rate_limit": rate_limit,
              "flow_limits": flow_limits}
