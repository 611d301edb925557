#!/usr/bin/env python3
"""The paper's beta trade-off of the Kalman filter (section "State observer",
figure "Kalman filter performance in the presence of noise"), on the full
nonlinear simulated plant, plus (--long-run) 24 h of operation through the core.

For each plant scenario and beta the filter (the simplified model, paper
tuning) tracks the line flows under stepped pressure references with flow-meter
noise of variance 1e-20 (m^3/s)^2.  Reported for Q_1, after the first second:

* ``rms``:   RMS error of the estimate against the true flow;
* ``noise``: RMS of the part caused by the measurement noise (estimate with
  noise minus estimate of the same run without noise: exact, the filter is
  linear in y);
* ``model``: RMS error of the noise-free estimate (lag and bias from the
  model mismatch);

averaged (in the RMS sense) over several noise seeds.  Small beta trusts the
model (little noise, but lag and bias where the model is wrong); large beta
trusts the meters (no bias, but their noise).  The scenarios:

* ``nominal``: the full model of the reference bench.  It differs from the
  simplified model only by the air ducts and the small line compliances, which
  settle far below one sample, so the filter's model is almost exact here and
  the smallest beta wins: no trade-off to reproduce;
* ``regulators +20 % slower`` / ``-20 % faster``: the regulators' black-box
  dynamics identified 20 % off (time constants scaled, ``c_k -> c_k a^k``);
* ``viscosity +3 %``: the fluid ~1 K colder than the bench file says.

Usage: scripts/kalman_beta_study.py [--seeds N] [--betas 1e-6,1e-4,1e-2] [--long-run]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("microflu_plant", "microflu_estimator"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

from microflu_estimator.kalman import (KalmanFilter, initial_covariance,  # noqa: E402
                                       is_symmetric_positive_definite,
                                       paper_measurement_noise, paper_process_noise)
from microflu_estimator.kalman_params import TABLE as KALMAN_TABLE  # noqa: E402
from microflu_plant.bench import Bench, load_bench  # noqa: E402
from microflu_plant.full_model import FullModel  # noqa: E402
from microflu_plant.simplified_model import SimplifiedModel  # noqa: E402
from microflu_plant.simulator import SimulatedBench  # noqa: E402

NOISE_STD = 1.0e-10          # m^3/s: variance 1e-20, the paper's
PAPER_BETA = 1.0e-4
DURATION_S = 30.0
STEP_EVERY_S = 2.0


def regulators_scaled(bench: Bench, a: float) -> Bench:
    """Regulator time constants scaled by ``a``: ``c_k -> c_k a^k``."""
    regs = tuple(tuple(c * a ** (k + 1) for k, c in enumerate(r)) for r in bench.regulators)
    return dataclasses.replace(bench, regulators=regs)


def viscosity_scaled(bench: Bench, a: float) -> Bench:
    fluid = dataclasses.replace(bench.fluid, viscosity_pa_s=bench.fluid.viscosity_pa_s * a)
    return dataclasses.replace(bench, fluid=fluid)


def references(n_lines: int, steps: int, dt: float, seed: int = 11) -> np.ndarray:
    """Stepped references (Pa gauge), a new random level every STEP_EVERY_S."""
    rng = np.random.default_rng(seed)
    hold = int(round(STEP_EVERY_S / dt))
    levels = rng.uniform(3000.0, 10000.0, (steps // hold + 1, n_lines))
    return np.repeat(levels, hold, axis=0)[:steps]


def run(plant: FullModel, model: SimplifiedModel, dt: float, beta: float,
        u: np.ndarray, noise_std: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Estimated and true Q_1 at every sample."""
    sim = SimulatedBench(plant, noise_std, seed)
    kf = KalmanFilter(model.discretize(dt), paper_process_noise(model, beta),
                      paper_measurement_noise(model), p0=initial_covariance(model))
    y, _ = sim.measure()
    kf.update(y)
    est, true = [kf.x[0]], [plant.measured_flows(sim.state)[0]]
    for k in range(1, len(u)):
        sim.advance(u[k - 1], dt)
        y, _ = sim.measure()
        kf.step(u[k - 1], y)
        est.append(kf.x[0])
        true.append(plant.measured_flows(sim.state)[0])
    return np.array(est), np.array(true)


def study(bench: Bench, betas: list[float], seeds: int) -> bool:
    model = SimplifiedModel(bench)
    dt = KALMAN_TABLE.defaults(bench)["sample_time_s"]
    steps = int(round(DURATION_S / dt))
    u = references(bench.n_lines, steps, dt)
    skip = int(round(1.0 / dt))
    scenarios = {
        "nominal (full model of the bench)": bench,
        "regulators 20 % slower than modelled": regulators_scaled(bench, 1.2),
        "regulators 20 % faster than modelled": regulators_scaled(bench, 0.8),
        "viscosity 3 % above the bench file": viscosity_scaled(bench, 1.03),
    }
    print(f"Q_1 tracking, {DURATION_S:g} s of steps every {STEP_EVERY_S:g} s, meter noise "
          f"std {NOISE_STD:.1e} m^3/s (variance {NOISE_STD ** 2:.0e}), {seeds} noise seeds; "
          f"RMS after 1 s in uL/s (1 uL/s = 1e-9 m^3/s)")
    ok_mismatch = True
    for name, plant_bench in scenarios.items():
        plant = FullModel(plant_bench)
        print(f"\n{name}")
        print(f"  {'beta':>8} {'rms':>8} {'noise':>8} {'model':>8}   (raw meter noise "
              f"{NOISE_STD * 1e9:.3f})")
        totals = {}
        for beta in betas:
            clean, true = run(plant, model, dt, beta, u, 0.0, 0)
            rms2 = noise2 = 0.0
            for seed in range(seeds):
                noisy, _ = run(plant, model, dt, beta, u, NOISE_STD, seed)
                rms2 += np.mean((noisy[skip:] - true[skip:]) ** 2) / seeds
                noise2 += np.mean((noisy[skip:] - clean[skip:]) ** 2) / seeds
            model_rms = np.sqrt(np.mean((clean[skip:] - true[skip:]) ** 2))
            totals[beta] = np.sqrt(rms2)
            print(f"  {beta:8.0e} {np.sqrt(rms2) * 1e9:8.3g} {np.sqrt(noise2) * 1e9:8.3g} "
                  f"{model_rms * 1e9:8.3g}")
        best = min(totals, key=totals.get)
        ratio = totals[PAPER_BETA] / totals[best] if PAPER_BETA in totals else float("nan")
        verdict = ("beta = 1e-4 is the best" if best == PAPER_BETA else
                   f"best beta = {best:.0e}; beta = 1e-4 is {100 * (ratio - 1):.1f} % above it")
        within = ratio <= 1.10
        if not name.startswith("nominal"):
            ok_mismatch &= within
        print(f"  -> {verdict} ({'within' if within else 'NOT within'} 10 %)"
              + ("; no model mismatch, so no trade-off" if name.startswith("nominal") else ""))
    print(f"\nWith a model mismatch, beta = 1e-4 best or within 10 % of the best: "
          f"{'yes' if ok_mismatch else 'NO'}")
    return ok_mismatch


def long_run(bench: Bench, hours: float = 24.0) -> bool:
    """24 h at the sample rate through the core: data from the filter's own
    model with process and measurement noise, one measurement in 37 missing,
    a retune (beta 1e-4 -> 1e-2 -> 1e-4) every 6 h; P checked every 1000 steps."""
    model = SimplifiedModel(bench)
    dt = KALMAN_TABLE.defaults(bench)["sample_time_s"]
    disc = model.discretize(dt)
    steps = int(round(hours * 3600.0 / dt))
    q = {b: paper_process_noise(model, b) for b in (1e-4, 1e-2)}
    r = paper_measurement_noise(model)
    kf = KalmanFilter(disc, q[1e-4], r, p0=initial_covariance(model))
    rng = np.random.default_rng(0)
    x = np.zeros(model.n_states)
    q_std = np.sqrt(np.diag(q[1e-4]))
    u = np.zeros(model.n_inputs)
    checks = bad = 0
    nis_sum, nis_n = 0.0, 0
    max_flow_std = max_trace = 0.0
    retune_every = int(round(6 * 3600.0 / dt))
    beta = 1e-4
    t0 = time.perf_counter()
    for k in range(steps):
        if k % 50 == 0:
            u = rng.uniform(0.0, 1.0e4, model.n_inputs)
        if k and k % retune_every == 0:
            beta = 1e-2 if beta == 1e-4 else 1e-4
            kf.set_noise(q[beta], r)
        x = disc.f @ x + disc.g @ u + q_std * rng.standard_normal(model.n_states)
        y = None if k % 37 == 36 else disc.h_meas @ x + NOISE_STD * rng.standard_normal(
            model.n_outputs)
        kf.step(u, y)
        if y is not None and beta == 1e-4:
            nis_sum += kf.last_nis
            nis_n += 1
        if k % 1000 == 0 or k == steps - 1:
            checks += 1
            bad += not is_symmetric_positive_definite(kf.p)
            if k * dt >= 60.0:      # after the first minute (P0 is deliberately wide)
                max_flow_std = max(max_flow_std, float(np.max(kf.std()[:model.n_outputs])))
                max_trace = max(max_trace, float(np.trace(kf.p)))
    elapsed = time.perf_counter() - t0
    print(f"\n{hours:g} h = {steps} steps through KalmanFilter.step in {elapsed:.1f} s "
          f"({elapsed / steps * 1e6:.0f} us/step)")
    print(f"  P symmetric positive definite at {checks - bad}/{checks} checks; "
          f"after the first minute: largest line-flow std (missing samples included) "
          f"{max_flow_std:.3e} m^3/s (meter std {NOISE_STD:.1e}), largest trace(P) {max_trace:.4g}, final {np.trace(kf.p):.4g}; "
          f"mean NIS (beta 1e-4 periods, data from "
          f"the filter's own model) {nis_sum / max(nis_n, 1):.3f} (expected "
          f"{model.n_outputs})")
    return bad == 0 and np.isfinite(np.trace(kf.p))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bench", default=str(ROOT / "config" / "bench.yaml"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--betas", default="1e-6,1e-4,1e-2")
    ap.add_argument("--long-run", action="store_true",
                    help="also run 24 h of simulated operation through the core (~1-2 min)")
    args = ap.parse_args(argv)
    bench = load_bench(args.bench)
    betas = [float(b) for b in args.betas.split(",")]
    ok = study(bench, betas, args.seeds)
    if args.long_run:
        ok &= long_run(bench)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
