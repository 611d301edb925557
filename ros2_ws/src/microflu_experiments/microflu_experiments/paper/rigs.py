"""
Random rigs around a bench file, for the Monte Carlo campaign.

Rig ``i`` of a campaign with seed ``s`` is drawn from
``numpy.random.default_rng([s, i])``: the same rig whatever the order, the
number of workers or the number of rigs.  Each draw (independent per line or
channel, factors on the bench file's values; :data:`DISTRIBUTIONS` is the
text the report prints):

* chip channel resistances: each inlet's and the outlet's length x
  lognormal(0, 0.10) (the resistance is proportional to it);
* tubing: each line's length x uniform(0.75, 1.25) (resistance and inertance);
* viscosity x lognormal(0, 0.05) (about +-1.5 K of the glycerol mix);
* regulators, per line: time scale a ~ lognormal(0, 0.20) (``c_k -> c_k a^k``),
  damping: ``c_1`` x lognormal(0, 0.10) (kept only if the polynomial stays
  Hurwitz); order: with probability 0.15 a third-order regulator loses its
  fastest part (``c_3`` dropped) and a second-order one gains a pole at
  1/(0.02 a) s^-1 (multiplied by ``1 + 0.02 a s``);
* flow-meter noise std x uniform(0.5, 2) (0.05..0.2 uL/s on the bench file),
  pressure read-back noise x uniform(0.5, 2).

The plant gets the rig; the estimator and the controllers keep the nominal
bench file.  No rclpy.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import yaml

DISTRIBUTIONS = (
    "chip channel lengths (resistances) x lognormal(0, 0.10) each",
    "tubing lengths x uniform(0.75, 1.25) each line",
    "viscosity x lognormal(0, 0.05)",
    "regulator time scale a ~ lognormal(0, 0.20) per line (c_k -> c_k a^k), "
    "c_1 x lognormal(0, 0.10) if still stable",
    "regulator order changed with probability 0.15 per line (3rd: c_3 dropped; "
    "2nd: times 1 + 0.02 a s)",
    "flow-meter noise and pressure read-back noise x uniform(0.5, 2)",
)
ORDER_CHANGE_P = 0.15
EXTRA_POLE_S = 0.02


def hurwitz(coeffs) -> bool:
    """Whether ``1 + c1 s + c2 s^2 + ...`` has all its roots in the open left half-plane."""
    poly = np.r_[list(coeffs)[::-1], 1.0]
    return bool(np.all(np.real(np.roots(poly)) < 0))


def _regulator(coeffs: list[float], rng) -> tuple[list[float], str]:
    a = float(rng.lognormal(0.0, 0.20))
    c = [ck * a ** (k + 1) for k, ck in enumerate(coeffs)]
    damp = float(rng.lognormal(0.0, 0.10))
    trial = [c[0] * damp] + c[1:]
    if hurwitz(trial):
        c = trial
    change = rng.random() < ORDER_CHANGE_P
    note = f"a={a:.2f}"
    if change and len(c) >= 3:
        c, note = c[:-1], note + ", order -1"
    elif change:
        tau = EXTRA_POLE_S * a
        c = [c[0] + tau] + [c[k] + tau * c[k - 1] for k in range(1, len(c))] + [tau * c[-1]]
        note += ", order +1"
    return c, note


def draw_rig(base: dict, seed: int, index: int) -> tuple[dict, dict]:
    """
    Rig ``index`` of campaign ``seed``: ``(bench dict, summary)``; the
    summary holds the noise stds the plant node must be given and a short
    description of the draw.
    """
    rng = np.random.default_rng([int(seed), int(index)])
    rig = copy.deepcopy(base)
    chip = rig["chip"]
    for ch in chip["inlets"] + [chip["outlet"]]:
        ch["length"] = float(ch["length"] * rng.lognormal(0.0, 0.10))
    for line in rig["lines"]:
        line["length"] = float(line["length"] * rng.uniform(0.75, 1.25))
    rig["fluid"]["viscosity"] = float(rig["fluid"]["viscosity"] * rng.lognormal(0.0, 0.05))
    notes = []
    regs = []
    for coeffs in rig["regulators"]:
        c, note = _regulator([float(x) for x in coeffs], rng)
        regs.append(c)
        notes.append(note)
    rig["regulators"] = regs
    flow_noise = float(rig["flow_meter"]["noise_std"] * rng.uniform(0.5, 2.0))
    rig["flow_meter"]["noise_std"] = flow_noise
    if "pressure_sensor" in rig:
        rig["pressure_sensor"]["noise_std"] = float(rig["pressure_sensor"]["noise_std"]
                                                    * rng.uniform(0.5, 2.0))
    summary = {"index": int(index), "flow_noise_std_m3_s": flow_noise,
               "viscosity_pa_s": rig["fluid"]["viscosity"], "regulators": notes,
               "plant_seed": plant_seed(seed, index)}
    return rig, summary


def plant_seed(seed: int, index: int) -> int:
    """The plant's noise seed for rig ``index`` (a valid ROS int parameter)."""
    return int((int(seed) * 1_000_003 + int(index) + 1) % 2_147_483_647)


def write_rig(rig: dict, path) -> None:
    text = yaml.safe_dump(rig, sort_keys=False)
    if not all(math.isfinite(float(x)) for r in rig["regulators"] for x in r):
        raise ValueError("rig regulator coefficients must be finite")
    with open(path, "w") as fh:
        fh.write("# a random rig of the Monte Carlo campaign (microflu_experiments.paper.rigs)\n")
        fh.write(text)
