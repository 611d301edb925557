#!/usr/bin/env python3
"""Time one MPC step (estimate in, command out) at N = 10, 20, 50.

The step timed is ``MPCController.step``: augmented state, reference and
bounds vectors, OSQP update + warm-started solve + polish, status checks and
the safety clamp.  The estimates are realistic: the full nonlinear plant with
flow-meter noise, the paper's Kalman filter, the ``different_steps`` profile
(setpoint changes every 10 s) with the default limits, so the timings include
the transients after each step, not only the quiet steady state.  Set-up
(matrix build, QP back-end set-up and factorisation) is timed separately.
Tuning: the defaults of mpc_node's parameter table (T, alpha) and the paper's
filter tuning; limits from the bench file.  ``--solver`` picks the QP
back-end (a key of ``microflu_mpc.qp.BACKENDS``).

Usage:  . scripts/env.sh && python scripts/bench_mpc_step.py [--seconds 30] [--repeat 3]
Prints p50 / p99 / max (ms), the OSQP iterations, and the p99 as a fraction of
the 100 ms sample period.  The machine is shared: read the figures side by
side (same run), not as absolute truths.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _time_horizon(horizon: int, args, bench, model, discrete, setpoints, dt, alpha) -> str:
    """``args.repeat`` closed-loop runs at one horizon; one table row."""
    from microflu_estimator.kalman import (KalmanFilter, paper_measurement_noise,
                                           paper_process_noise)
    from microflu_mpc.mpc import MPCController, MPCSettings
    from microflu_plant.full_model import FullModel
    from microflu_plant.simulator import SimulatedBench

    lim = bench.limits
    times, iters, fallbacks, setups = [], [], 0, []
    for rep in range(args.repeat):
        settings = MPCSettings(horizon=horizon, alpha=alpha, u_min=lim.pressure_min_pa,
                               u_max=lim.pressure_max_pa,
                               du_max=lim.pressure_rate_max_pa_s * dt, solver=args.solver)
        t0 = time.perf_counter()
        mpc = MPCController(discrete, settings)
        setups.append(time.perf_counter() - t0)
        kf = KalmanFilter(discrete, paper_process_noise(model), paper_measurement_noise(model))
        sim = SimulatedBench(FullModel(bench), bench.flowmeter_noise_std_m3_s, seed=rep)
        u = np.full(bench.n_lines, lim.pressure_min_pa)
        for k in range(len(setpoints)):
            y, _ = sim.measure()
            x_hat = kf.step(u, y)
            t0 = time.perf_counter()
            u = mpc.step(x_hat, setpoints[k], u)
            times.append(time.perf_counter() - t0)
            iters.append(mpc.last_status.iterations)
            sim.advance(u, dt)
        fallbacks += mpc.last_status.fallbacks
    ms = np.array(times) * 1e3
    p50, p99 = np.percentile(ms, [50, 99])
    return (f"{horizon:>4} {np.median(setups) * 1e3:>9.2f} {p50:>8.3f} {p99:>8.3f} "
            f"{ms.max():>8.3f} {np.percentile(iters, 50):>9.0f} "
            f"{np.percentile(iters, 99):>9.0f} {p99 / (dt * 1e3):>7.3f} {fallbacks:>9d}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs per horizon (pooled)")
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 50])
    ap.add_argument("--solver", default="osqp", help="QP back-end (default osqp)")
    args = ap.parse_args()

    from microflu_common.units import M3_S_PER_UL_S
    from microflu_mpc.mpc_params import TABLE
    from microflu_mpc.profiles import load_profile
    from microflu_plant.bench import load_bench
    from microflu_plant.simplified_model import SimplifiedModel

    bench = load_bench(ROOT / "config" / "bench.yaml")
    tune = TABLE.defaults(bench)
    dt, alpha = tune["sample_time_s"], tune["alpha"]
    model = SimplifiedModel(bench)
    discrete = model.discretize(dt)
    profile = load_profile(ROOT / "config" / "profiles.yaml", "different_steps", bench.n_lines)
    k_total = int(round(args.seconds / dt))
    setpoints = (profile.setpoints_ul_s(np.arange(k_total) * dt % profile.duration_s)
                 * M3_S_PER_UL_S)

    print(f"one MPC step on {bench.n_lines} lines, {model.n_states} states, T = {dt:g} s, "
          f"alpha = {alpha:g}, {args.solver}; {args.repeat} x {k_total} steps per horizon "
          f"(different_steps profile, noise {bench.flowmeter_noise_std_m3_s:g} m^3/s)")
    print(f"{'N':>4} {'setup ms':>9} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} "
          f"{'iter p50':>9} {'iter p99':>9} {'p99/T':>7} {'fallbacks':>9}")
    for horizon in args.horizons:
        print(_time_horizon(horizon, args, bench, model, discrete, setpoints, dt, alpha))
    return 0


if __name__ == "__main__":
    sys.exit(main())
