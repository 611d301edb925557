#!/usr/bin/env python3
"""Time one MPC step (estimate in, command out): QP back-ends side by side.

The step timed is ``MPCController.step``: augmented state, reference and
bounds vectors, QP update + hot/warm-started solve, status checks and the
safety clamp.  The estimates are realistic: the full nonlinear plant with
flow-meter noise, the paper's Kalman filter, the ``different_steps`` profile
(setpoint changes every 10 s) with the default limits, and the measured flows
go to the offset filter as in ``mpc_node``; so the timings include the
transients after each step, not only the quiet steady state.  Set-up (matrix
build, back-end set-up) is timed separately.  Tuning: the defaults of
mpc_node's parameter table; limits from the bench file.

Every repeat runs every horizon with every solver, one after the other, so the
solvers are compared in the same minute of a shared machine; the ratio column
is OSQP's p50 over the other solver's, in that repeat.

With ``--baseline REV`` every repeat, horizon and solver runs twice, with
today's code and with the packages of git revision ``REV`` (e.g. ``main``),
one after the other in fresh processes; the ratio is then the baseline's p50
over today's, and the command difference is today's against the baseline's
on the same estimates (the "same commands to 1e-6 Pa" check of a speed-up).

With ``--adaptive`` every run is repeated with the adaptive controller
(:class:`microflu_mpc.adaptive.AdaptiveMPC` with ``adaptive_node``'s defaults:
the same MPC plus the per-line regulator estimators' prediction errors and
caution inside the timed step, ``AdaptiveMPC.control``), and a second table
puts the two side by side: p50, mean, p99 and max, the adaptive / paper
ratios of p50, mean and p99 in the same repeat, and apart what the node runs
once the command is out (``AdaptiveMPC.adapt``: the estimators' updates and
the prediction-model rebuilds; CPU time in the period, not latency).  ``--plant-bench`` runs the
plant on another rig (e.g. ``config/rigs/fast_barely_damped.yaml``, where the
estimates move and the model is rebuilt several times).

Usage:  . scripts/env.sh && python scripts/bench_mpc_step.py [--seconds 30]
        [--repeat 3] [--horizons 10 20 50] [--solvers osqp daqp] [--baseline REV]
        [--adaptive] [--plant-bench FILE]
Prints per repeat, horizon and solver: set-up (ms), p50 / p99 / max (ms),
iterations p50 / p99, fallbacks, and the largest command difference to the
first solver (Pa) on the same estimates.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def context(seconds: float, plant_bench: Path | None = None) -> dict:
    """Bench, models, tuning and the setpoint sequence."""
    from microflu_common.units import M3_S_PER_UL_S
    from microflu_mpc.mpc_params import TABLE
    from microflu_mpc.profiles import load_profile
    from microflu_plant.bench import load_bench
    from microflu_plant.simplified_model import SimplifiedModel

    bench = load_bench(ROOT / "config" / "bench.yaml")
    tune = TABLE.defaults(bench)
    dt = tune["sample_time_s"]
    model = SimplifiedModel(bench)
    profile = load_profile(ROOT / "config" / "profiles.yaml", "different_steps", bench.n_lines)
    k_total = int(round(seconds / dt))
    setpoints = (profile.setpoints_ul_s(np.arange(k_total) * dt % profile.duration_s)
                 * M3_S_PER_UL_S)
    plant = load_bench(plant_bench) if plant_bench else bench
    return {"bench": bench, "plant": plant, "tune": tune, "dt": dt, "model": model,
            "discrete": model.discretize(dt), "setpoints": setpoints}


def closed_loop(ctx: dict, horizon: int, solver: str, seed: int,
                adaptive: bool = False) -> dict:
    """One closed-loop run; step times (s), iterations, commands, set-up time
    (``adaptive``: the adaptive controller's step, estimators and rebuilds in it)."""
    from microflu_estimator.kalman import (KalmanFilter, paper_measurement_noise,
                                           paper_process_noise)
    from microflu_mpc.mpc import MPCController, MPCSettings
    from microflu_plant.full_model import FullModel
    from microflu_plant.simulator import SimulatedBench

    bench, tune, dt = ctx["bench"], ctx["tune"], ctx["dt"]
    lim = bench.limits
    settings = MPCSettings(horizon=horizon, alpha=tune["alpha"], u_min=lim.pressure_min_pa,
                           u_max=lim.pressure_max_pa, du_max=lim.pressure_rate_max_pa_s * dt,
                           soft_penalty=tune["flow_bound_penalty"],
                           offset_filter_time_s=tune["offset_filter_time_s"], solver=solver)
    t0 = time.perf_counter()
    if adaptive:
        from microflu_mpc import adaptive_params
        from microflu_mpc.adaptive import AdaptiveMPC
        defaults = adaptive_params.TABLE.defaults(bench)
        core = AdaptiveMPC(bench, dt, settings, adaptive_params.adaptation_settings(defaults),
                           **adaptive_params.core_options(defaults))
        mpc = core.controller
    else:
        mpc = MPCController(ctx["discrete"], settings)
    setup_s = time.perf_counter() - t0
    kf = KalmanFilter(ctx["discrete"], paper_process_noise(ctx["model"]),
                      paper_measurement_noise(ctx["model"]))
    plant = ctx["plant"]
    sim = SimulatedBench(FullModel(plant), plant.flowmeter_noise_std_m3_s, seed=seed,
                         pressure_noise_std_pa=plant.pressure_noise_std_pa)
    u = np.full(bench.n_lines, lim.pressure_min_pa)
    times, iters, commands, after_s = [], [], [], []
    for ref in ctx["setpoints"]:
        y, p = sim.measure()
        x_hat = kf.step(u, y)
        t0 = time.perf_counter()
        if adaptive:
            u = core.control(x_hat, ref, u, y_meas=y, p_meas=p)
        else:
            u = mpc.step(x_hat, ref, u, y_meas=y)
        times.append(time.perf_counter() - t0)
        if adaptive:                              # after the command, as adaptive_node
            t0 = time.perf_counter()
            core.adapt()
            after_s.append(time.perf_counter() - t0)
        iters.append(mpc.last_status.iterations)
        commands.append(u)
        sim.advance(u, dt)
    return {"times": np.array(times), "iters": np.array(iters), "u": np.array(commands),
            "setup_s": setup_s, "fallbacks": mpc.last_status.fallbacks,
            "rebuilds": core.adaptation.rebuilds if adaptive else 0,
            "after_s": np.array(after_s)}


def adaptive_row(rep: int, horizon: int, solver: str, paper: dict, adaptive: dict) -> str:
    """Paper MPC and adaptive MPC side by side (ms) and their ratios."""
    a, b = paper["times"] * 1e3, adaptive["times"] * 1e3
    pa, pb = np.percentile(a, [50, 99]), np.percentile(b, [50, 99])
    r = adaptive["after_s"] * 1e3
    rb = f"{np.percentile(r, 50):>6.2f} {r.max():>6.1f}"
    return (f"{rep:>3} {horizon:>4} {solver:>6} {pa[0]:>8.4f} {a.mean():>8.4f} {pa[1]:>8.4f} "
            f"{a.max():>8.3f} | {pb[0]:>8.4f} {b.mean():>8.4f} {pb[1]:>8.4f} {b.max():>8.3f} | "
            f"{adaptive['rebuilds']:>8d} {rb} | {pb[0] / pa[0]:>6.2f} {b.mean() / a.mean():>6.2f} "
            f"{pb[1] / pa[1]:>6.2f}")


def row(rep: int, horizon: int, solver: str, run: dict, first: dict, dt: float) -> str:
    """One table row (times in ms)."""
    ms = run["times"] * 1e3
    p50, p99 = np.percentile(ms, [50, 99])
    f50 = np.percentile(first["times"] * 1e3, 50)
    du = np.max(np.abs(run["u"] - first["u"]))
    return (f"{rep:>3} {horizon:>4} {solver:>6} {run['setup_s'] * 1e3:>9.2f} {p50:>8.4f} "
            f"{p99:>8.4f} {ms.max():>8.3f} {np.percentile(run['iters'], 50):>8.0f} "
            f"{np.percentile(run['iters'], 99):>8.0f} {run['fallbacks']:>9d} "
            f"{f50 / p50:>7.2f} {du:>10.2e}")


def worker(args) -> int:
    """``--worker``: the runs of one repeat as JSON on stdout (for --baseline)."""
    ctx = context(args.seconds)
    out = {}
    for horizon in args.horizons:
        for solver in args.solvers:
            run = closed_loop(ctx, horizon, solver, seed=args.seed)
            out[f"{horizon}/{solver}"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                          for k, v in run.items()}
    json.dump(out, sys.stdout)
    return 0


def _worker_runs(args, rep: int, env: dict) -> dict:
    cmd = [sys.executable, __file__, "--worker", "--seed", str(rep), "--seconds",
           str(args.seconds), "--horizons", *map(str, args.horizons), "--solvers", *args.solvers]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"bench_mpc_step: worker failed:\n{proc.stderr[-3000:]}")
    return {k: {n: np.asarray(v) if isinstance(v, list) else v for n, v in run.items()}
            for k, run in json.loads(proc.stdout).items()}


def against_baseline(args, ctx: dict) -> None:
    """Every repeat: today's code and the baseline's, side by side (module doc)."""
    from bench_baseline import baseline_env, current_env, export_revision
    tree = export_revision(args.baseline)
    try:
        print(f"{'rep':>3} {'N':>4} {'solver':>6} {'code':>8} {'setup ms':>9} {'p50 ms':>8} "
              f"{'p99 ms':>8} {'max ms':>8} {'it p50':>8} {'fallbacks':>9} {'base/now':>8} "
              f"{'max |du| Pa':>11}")
        for rep in range(1, args.repeat + 1):
            now = _worker_runs(args, rep, current_env())
            base = _worker_runs(args, rep, baseline_env(tree))
            for key in now:
                horizon, solver = key.split("/")
                n50 = np.percentile(now[key]["times"], 50)
                for label, run in (("now", now[key]), (args.baseline[:8], base[key])):
                    ms = run["times"] * 1e3
                    p50, p99 = np.percentile(ms, [50, 99])
                    ratio = np.percentile(base[key]["times"], 50) / n50
                    du = np.max(np.abs(now[key]["u"] - base[key]["u"]))
                    print(f"{rep:>3} {horizon:>4} {solver:>6} {label:>8} "
                          f"{run['setup_s'] * 1e3:>9.2f} {p50:>8.4f} {p99:>8.4f} {ms.max():>8.3f} "
                          f"{np.percentile(run['iters'], 50):>8.0f} {run['fallbacks']:>9d} "
                          f"{ratio:>8.2f} {du:>11.2e}", flush=True)
    finally:
        shutil.rmtree(tree, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of the whole table")
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 50])
    ap.add_argument("--solvers", nargs="+", default=["osqp", "daqp"],
                    help="QP back-ends (keys of microflu_mpc.qp.BACKENDS); the first is "
                         "the reference of the ratio and the command difference")
    ap.add_argument("--adaptive", action="store_true",
                    help="also time the adaptive controller's step, side by side")
    ap.add_argument("--plant-bench", type=Path, default=None,
                    help="bench file of the plant (default: the nominal config/bench.yaml)")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also run the packages of this git revision, side by side")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--seed", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args)
    ctx = context(args.seconds, args.plant_bench)
    bench = ctx["bench"]
    print(f"one MPC step on {bench.n_lines} lines, {ctx['model'].n_states} states, "
          f"T = {ctx['dt']:g} s, alpha = {ctx['tune']['alpha']:g}; {len(ctx['setpoints'])} "
          f"steps per run (different_steps, noise {bench.flowmeter_noise_std_m3_s:g} m^3/s); "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if args.baseline:
        against_baseline(args, ctx)
        print(f"load average after: {os.getloadavg()[0]:.2f}")
        return 0
    print(f"{'rep':>3} {'N':>4} {'solver':>6} {'setup ms':>9} {'p50 ms':>8} {'p99 ms':>8} "
          f"{'max ms':>8} {'it p50':>8} {'it p99':>8} {'fallbacks':>9} "
          f"{args.solvers[0] + '/':>7} {'max |du| Pa':>10}")
    side = []
    for rep in range(1, args.repeat + 1):
        for horizon in args.horizons:
            runs = {s: closed_loop(ctx, horizon, s, seed=rep) for s in args.solvers}
            first = runs[args.solvers[0]]
            for solver, run in runs.items():
                print(row(rep, horizon, solver, run, first, ctx["dt"]), flush=True)
                if args.adaptive:
                    side.append(adaptive_row(rep, horizon, solver, run, closed_loop(
                        ctx, horizon, solver, seed=rep, adaptive=True)))
    if side:
        print(f"\npaper MPC step | adaptive MPC step | after the command: estimator updates "
              f"and rebuilds (ms; plant: {args.plant_bench or 'config/bench.yaml'}):")
        print(f"{'rep':>3} {'N':>4} {'solver':>6} {'p50':>8} {'mean':>8} {'p99':>8} {'max':>8} | "
              f"{'p50':>8} {'mean':>8} {'p99':>8} {'max':>8} | {'rebuilds':>8} {'p50':>6} "
              f"{'max':>6} | {'p50 x':>6} {'mean x':>6} {'p99 x':>6}")
        print("\n".join(side))
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
