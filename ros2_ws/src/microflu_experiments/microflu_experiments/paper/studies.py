"""
The paper's design studies: their cases, metrics and the claims they check.

Section "State observer" and "Controller simulation and tuning" of the paper:

* ``observer``: the complete loop (plant -> Kalman filter -> MPC) on
  ``different_steps`` with flow-meter noise (std 0.1 uL/s, variance 1e-20
  (m^3/s)^2), for several filter factors beta; estimated against true states;
* ``horizon``: steps to 1 / 2 / 3 uL/s from rest, alpha = 1e-7, no
  constraints, for several horizons N, with the controller's computation time;
* ``alpha``: the same steps at N = 10 for several alpha;
* ``pressure_cap``: the steps with and without a 9.5 kPa pressure cap;
* ``rate_limit``: the steps, and a slow ramp, with and without a 2 kPa/s
  limit on the variation of the inputs;
* ``flow_limits``: the steps with an upper flow bound per line.

Differences from the paper, on purpose: its controller studies feed the MPC
the true state; here every study is the complete loop (the Kalman filter
between plant and MPC, flow-meter noise off except in ``observer``), so that
the node graph can run the same case and give the same result
(:func:`microflu_experiments.paper.cli` checks it on one case).  "No
constraints" is a rate limit of 1e8 Pa/s (the table's largest); the
regulators' range (0..150 kPa) and the lower flow bound 0 (the paper's "flows
positive", which a step up from rest never meets) stay.

Settling is the 2 % band of the step (no floor: the runs are noise-free),
overshoot in % of the step, both from
:func:`microflu_experiments.analysis.step_response`.  No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from microflu_common.topics import PLANT_STATE, PRESSURE_COMMANDS, STATE_ESTIMATE
from microflu_common.units import M3_S_PER_UL_S as UL

from .runs import LoopResult

STEPS_UL_S = (1.0, 2.0, 3.0)
#: the pressure-cap case: on this bench line 2 needs ~11.5 kPa for 2 uL/s, beyond
#: the cap, so the setpoints are those whose steady pressures (4.3 / 7.8 / 8.3 kPa)
#: are below it while line 3's step peaks above it
CAP_STEPS_UL_S = (1.0, 1.2, 3.2)
PRESSURE_CAP_PA = 9500.0
RATE_LIMIT_PA_S = 2000.0
FLOW_MAX_UL_S = (0.8, 1.5, 2.5)
BETAS = (1.0e-6, 1.0e-4, 1.0e-2)
HORIZONS = (3, 5, 10, 20, 40)
ALPHAS = (1.0e-9, 1.0e-8, 1.0e-7, 1.0e-6, 1.0e-5)
PAPER_BETA, PAPER_N, PAPER_ALPHA = 1.0e-4, 10, 1.0e-7
#: the rate limit of "no constraints" (the parameter table's largest value)
FREE_RATE_PA_S = 1.0e8
#: a flow sample counts as a violation above its bound by more than this (uL/s)
FLOW_VIOLATION_TOL_UL_S = 1.0e-3


def _steps_profile(values, duration: float) -> dict:
    return {"kind": "steps", "duration": duration, "lines": [[[0.0, v]] for v in values]}


def study_profiles(n_lines: int, duration_s: float = 8.0) -> dict:
    """The study profiles (profile-file form), written beside the config's."""
    def per_line(values):
        return [values[i % len(values)] for i in range(n_lines)]
    ramp_end = max(duration_s * 2.5, 5.0)
    return {
        "study_steps": _steps_profile(per_line(STEPS_UL_S), duration_s),
        "study_cap_steps": _steps_profile(per_line(CAP_STEPS_UL_S), duration_s),
        "study_ramp": {"kind": "ramp", "duration": ramp_end + duration_s / 2,
                       "lines": [[[0.0, 0.0], [ramp_end, v]] for v in per_line(STEPS_UL_S)]},
    }


@dataclass(frozen=True)
class Case:
    """One run of a study: a label, a profile and its ``--set`` overrides."""

    study: str
    label: str
    profile: str
    overrides: dict
    noise: bool = False

    @property
    def key(self) -> str:
        return f"{self.study}/{self.label}"


@dataclass
class Claim:
    """A claim of the paper, the number measured and whether it holds."""

    study: str
    paper: str
    measured: str
    confirmed: bool

    def line(self) -> str:
        return (f"[{'CONFIRMED' if self.confirmed else 'NOT CONFIRMED'}] {self.study}: "
                f"{self.paper} -- {self.measured}")


@dataclass
class StudyOutcome:
    """A study's table (header + rows of text cells) and claims."""

    study: str
    header: list[str]
    rows: list[list[str]] = field(default_factory=list)
    claims: list[Claim] = field(default_factory=list)
    text: list[str] = field(default_factory=list)       # preformatted (e.g. Table 1)


def free_overrides(n_lines: int, **mpc) -> dict:
    """
    ``--set`` overrides of the controller studies: no noise, no rate limit,
    plus ``mpc``'s (``n_lines``: for per-line values).
    """
    return {"plant": {"noise_std_m3_s": 0.0},
            "mpc": {"pressure_rate_max_pa_s": FREE_RATE_PA_S, **mpc}}


def cases(n_lines: int, quick: bool = False) -> list[Case]:
    """Every case of every study (``quick``: two per sweep, for tests)."""
    betas = (BETAS[0], PAPER_BETA) if quick else BETAS
    horizons = (5, PAPER_N) if quick else HORIZONS
    alphas = (PAPER_ALPHA, 1.0e-6) if quick else ALPHAS
    out = [Case("observer", f"beta={b:g}", "different_steps", {"kalman": {"beta": b}}, True)
           for b in betas]
    out += [Case("horizon", f"N={n}", "study_steps",
                 free_overrides(n_lines, horizon=n, alpha=PAPER_ALPHA)) for n in horizons]
    out += [Case("alpha", f"alpha={a:g}", "study_steps",
                 free_overrides(n_lines, alpha=a)) for a in alphas]
    out += [Case("pressure_cap", "free", "study_cap_steps", free_overrides(n_lines)),
            Case("pressure_cap", "capped", "study_cap_steps",
                 free_overrides(n_lines, pressure_max_pa=PRESSURE_CAP_PA))]
    for profile in ("study_steps", "study_ramp"):
        kind = profile.split("_")[1]
        out += [Case("rate_limit", f"{kind} free", profile, free_overrides(n_lines)),
                Case("rate_limit", f"{kind} limited", profile,
                     free_overrides(n_lines, pressure_rate_max_pa_s=RATE_LIMIT_PA_S))]
    bounds = [FLOW_MAX_UL_S[i % len(FLOW_MAX_UL_S)] for i in range(n_lines)]
    out += [Case("flow_limits", "free", "study_steps", free_overrides(n_lines)),
            Case("flow_limits", "bounded", "study_steps",
                 free_overrides(n_lines, flow_min_ul_s=[0.0] * n_lines, flow_max_ul_s=bounds))]
    return out


# ------------------------------------------------------------------ metrics
def commands(res: LoopResult) -> tuple[np.ndarray, np.ndarray]:
    """Pressure commands as (t, u) in (s, Pa), times from the analysis start."""
    a = res.analysis
    cmd = a.data.series(PRESSURE_COMMANDS)
    return cmd.t - a.t_start, cmd.columns("effort", a.line_names)


def flows(res: LoopResult) -> tuple[np.ndarray, np.ndarray]:
    """(t, true flows in uL/s) of the analysis window, times from its start."""
    a = res.analysis
    return a.flow_t - a.t_start, a.flows / UL


def settling(res: LoopResult) -> list[float]:
    """2 % settling time of each line's first step (s; inf: not settled)."""
    out = []
    for m in res.analysis.lines.values():
        s = m.steps[0].settling_time_s if m.steps else math.nan
        out.append(s if math.isfinite(s) else math.inf)
    return out


def overshoot(res: LoopResult) -> list[float]:
    """Overshoot of each line's first step (% of the step)."""
    return [m.steps[0].overshoot_pct if m.steps else math.nan
            for m in res.analysis.lines.values()]


def rise_and_iae(res: LoopResult, targets) -> tuple[list[float], list[float]]:
    """
    Time to first reach 90 % of ``targets`` (s) and the integral of the
    absolute error (uL) per line.
    """
    t, y = flows(res)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    rise = [float(t[np.argmax(y[:, i] >= 0.9 * v)]) if np.any(y[:, i] >= 0.9 * v) else math.inf
            for i, v in enumerate(targets)]
    return rise, list(np.sum(np.abs(y - np.asarray(targets)), axis=0) * dt)


def estimate_errors(res: LoopResult) -> dict[str, float]:
    """
    RMS error of every estimated state against the plant's (SI units):
    a line flow ``<line>.q`` against the flow the meter sees (``<line>.q_line``),
    the other states against the full-model state of the same name.
    """
    data = res.analysis.data
    est, true = data.series(STATE_ESTIMATE), data.series(PLANT_STATE)
    n = min(len(est.t), len(true.t))
    out = {}
    for name in est.names:
        line, _, what = name.rpartition(".")
        twin = f"{line}.q_line" if what == "q" else name
        if twin in true.names:
            e = est.columns("position", [name])[:n, 0] - true.columns("position", [twin])[:n, 0]
            out[name] = float(np.sqrt(np.mean(e[1:] ** 2)))
    return out


def measurement_noise_rms(res: LoopResult) -> dict[str, float]:
    """RMS of measured minus true flow per line (m^3/s): the meters' noise."""
    from microflu_common.topics import FLOW_RATES
    data, names = res.analysis.data, res.analysis.line_names
    meas, true = data.series(FLOW_RATES), data.series(PLANT_STATE)
    n = min(len(meas.t), len(true.t))
    q = meas.columns("velocity", names)[:n]
    q_true = true.columns("position", [f"{m}.q_line" for m in names])[:n]
    return dict(zip(names, np.sqrt(np.mean((q - q_true) ** 2, axis=0)).tolist()))


def _fmt(values, digits: int = 2) -> str:
    return " / ".join("-" if not math.isfinite(v) else f"{v:.{digits}f}" for v in values)
