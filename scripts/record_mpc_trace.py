#!/usr/bin/env python3
"""Record a closed-loop MPC trace: what the controller got and what it answered.

The loop is the one of ``scripts/bench_mpc_step.py`` (full nonlinear plant with
flow-meter noise, the paper's Kalman filter, the ``different_steps`` profile,
mpc_node's default tuning, the offset filter fed the measured flows), at the
horizons asked.  Stored per horizon: the estimates ``x_hat``, the setpoints,
the measured flows, the previous commands ``u_prev`` and the commands ``u``.
A test replays the inputs into a fresh controller and compares its commands
with the stored ones (``test_mpc_trace.py``), so a change of the QP code or of
the back-end that moves a command by more than 1e-6 Pa is seen.

Usage:  . scripts/env.sh && python scripts/record_mpc_trace.py OUT.npz
        [--seconds 20] [--horizons 10 20 50] [--solver osqp]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def record(horizon: int, seconds: float, solver: str, seed: int = 0) -> dict:
    """One closed-loop run at ``horizon``; arrays of inputs and commands."""
    from microflu_common.units import M3_S_PER_UL_S
    from microflu_estimator.kalman import (KalmanFilter, paper_measurement_noise,
                                           paper_process_noise)
    from microflu_mpc.mpc import MPCController, MPCSettings
    from microflu_mpc.mpc_params import TABLE
    from microflu_mpc.profiles import load_profile
    from microflu_plant.bench import load_bench
    from microflu_plant.full_model import FullModel
    from microflu_plant.simplified_model import SimplifiedModel
    from microflu_plant.simulator import SimulatedBench

    bench = load_bench(ROOT / "config" / "bench.yaml")
    tune, lim = TABLE.defaults(bench), bench.limits
    dt = tune["sample_time_s"]
    model = SimplifiedModel(bench)
    discrete = model.discretize(dt)
    profile = load_profile(ROOT / "config" / "profiles.yaml", "different_steps", bench.n_lines)
    k_total = int(round(seconds / dt))
    setpoints = (profile.setpoints_ul_s(np.arange(k_total) * dt % profile.duration_s)
                 * M3_S_PER_UL_S)
    settings = MPCSettings(horizon=horizon, alpha=tune["alpha"], u_min=lim.pressure_min_pa,
                           u_max=lim.pressure_max_pa, du_max=lim.pressure_rate_max_pa_s * dt,
                           soft_penalty=tune["flow_bound_penalty"],
                           offset_filter_time_s=tune["offset_filter_time_s"], solver=solver)
    mpc = MPCController(discrete, settings)
    kf = KalmanFilter(discrete, paper_process_noise(model), paper_measurement_noise(model))
    sim = SimulatedBench(FullModel(bench), bench.flowmeter_noise_std_m3_s, seed=seed)
    u = np.full(bench.n_lines, lim.pressure_min_pa)
    out = {k: [] for k in ("x_hat", "setpoints", "y_meas", "u_prev", "u")}
    for k in range(k_total):
        y, _ = sim.measure()
        x_hat = kf.step(u, y)
        for key, v in (("x_hat", x_hat), ("setpoints", setpoints[k]), ("y_meas", y),
                       ("u_prev", u)):
            out[key].append(np.array(v, dtype=float))
        u = mpc.step(x_hat, setpoints[k], u, y_meas=y)
        out["u"].append(u.copy())
        sim.advance(u, dt)
    arrays = {k: np.array(v) for k, v in out.items()}
    arrays["settings"] = np.array([horizon, settings.alpha, settings.u_min, settings.u_max,
                                   settings.du_max, settings.soft_penalty,
                                   settings.offset_filter_time_s, dt])
    return arrays


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the .npz to write")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 50])
    ap.add_argument("--solver", default="osqp", help="QP back-end (default osqp)")
    args = ap.parse_args()
    data = {}
    for horizon in args.horizons:
        for key, v in record(horizon, args.seconds, args.solver).items():
            data[f"n{horizon}_{key}"] = v
    np.savez_compressed(args.out, **data)
    print(f"wrote {args.out}: horizons {args.horizons}, {args.seconds:g} s each, "
          f"{args.solver}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
