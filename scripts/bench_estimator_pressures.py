#!/usr/bin/env python3
"""How much do the regulators' measured pressures help the Kalman filter on a
mismatched rig?  Flows-only against flows + read-backs, side by side.

Runs the in-process lockstep loop (:mod:`microflu_experiments.inprocess`)
once, the plant on the *rig* file and a controller (default PI, robust to the
mismatch; ``--controller mpc``: the paper's MPC with the flows-only filter)
on the *nominal* file, and records it.  Then two filters -- ``kalman_node``'s
filter, gate and timeline on ``config/bench.yaml``, one flows-only (the
paper's, ``use_pressure_measurements=false``), one with the read-backs --
run over the same recorded ``flow_rates`` (flows and ``effort``) and
``pressure_commands``, and their regulator-pressure estimates are compared
with the plant's true regulator pressures (``plant_state``,
``<line>.p_reg``) sample by sample.  Same data for both, so the difference is
the filter's alone.

Usage:  . scripts/env.sh && python scripts/bench_estimator_pressures.py
        [--rig config/rigs/fast_underdamped.yaml] [--profile triangle]
        [--duration 40] [--seed 0] [--controller pi|mpc] [--set nis_gate_quantile=1.0]
Prints per line the RMS pressure-estimate error (Pa) of each filter and the
ratio flows-only / with read-backs, the same for the flow estimates, and the
gates' counts; exits 1 unless the ratio is >= 5 on every line whose regulator
differs between the rig and the file (on a well-modelled line both filters
are near the read-back noise already).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


def record(rig: Path, profile: str, duration: float | None, seed: int, controller: str,
           bag: Path):
    """One in-process closed-loop run on ``rig``; its bag (loaded)."""
    from microflu_common.graph import GRAPH
    from microflu_experiments.bagdata import load_bag
    from microflu_experiments.inprocess import Loop
    from microflu_experiments.sim_graph import SimRun
    from microflu_mpc.profiles import load_profile
    full = load_profile(CONFIG / "profiles.yaml", profile).duration_s
    sim = SimRun(bag, min(duration or full, full), seed, CONFIG / "bench.yaml", rig,
                 CONFIG / "profiles.yaml", profile)
    overrides = {"kalman": {"use_pressure_measurements": False}} if controller == "mpc" else {}
    Loop(GRAPH.sim(controller), sim,
         lambda e: None if e.params_file is None else CONFIG / e.params_file,
         overrides).execute()
    return load_bag(bag)


class Filter:
    """``kalman_node``'s filter, gate and timeline, events carried out as the
    node carries them out (the ERROR state included: the node keeps
    filtering, and re-acquires, while it publishes nothing)."""

    def __init__(self, values: dict):
        from microflu_estimator import gate as gt
        from microflu_estimator import timeline as tl
        from microflu_estimator.kalman_params import TABLE, build_filter, tuning
        from microflu_plant.bench import load_bench
        from microflu_plant.simplified_model import SimplifiedModel
        from microflu_common.units import s_to_ns
        self.bench = bench = load_bench(CONFIG / "bench.yaml")
        v = TABLE.defaults(bench)
        v.update(values)
        v = TABLE.check(v, bench.n_lines)
        self.model = m = SimplifiedModel(bench)
        cfg = tuning(m, v)
        self.kf, self.pressures, self.p0 = build_filter(m, cfg, v["sample_time_s"]), \
            cfg.pressures, cfg.p0
        self.gate, self.tl = gt.MeasurementGate(cfg.gate), tl
        self.timeline = tl.FilterTimeline(s_to_ns(v["sample_time_s"]), cfg.initial_command, 0.0)
        self.read_back = gt.read_back
        self.estimates_withheld = 0

    def measurement(self, t_ns: int, q: np.ndarray, p: np.ndarray) -> None:
        t = self.timeline
        y = np.concatenate((q, self.read_back(p, (), self.bench.line_names)[0])) \
            if self.pressures else q
        y, stamp_ns, kind, why = self.gate.screen(y, t_ns, t_ns, t.last_stamp_ns, t.period_ns)
        self._run(t.measurement(self.tl.Measurement(stamp_ns, y, why, (kind, why))))

    def command(self, t_ns: int, u: np.ndarray) -> None:
        self._run(self.timeline.command(t_ns, u))

    def _run(self, events) -> None:
        for ev in events:
            if not self.gate.carry_out(self.kf, ev, self.p0) and ev.kind == self.tl.ESTIMATE:
                self.gate.settle(*ev.tag)
                self.estimates_withheld += int(self.gate.in_error)


def estimate(data, values: dict) -> dict:
    """:class:`Filter` on the recorded flow_rates and pressure_commands,
    against plant_state: per-line RMS errors (SI) and the gate's counts."""
    from microflu_common.units import s_to_ns
    est = Filter(values)
    meas, cmd, truth = (data.series(n) for n in ("flow_rates", "pressure_commands", "plant_state"))
    lines = meas.names
    q, p = meas.columns("velocity", lines), meas.columns("effort", lines)
    u = cmd.columns("effort", lines)
    p_true = truth.columns("position", [f"{n}.p_reg" for n in lines])
    q_true = truth.columns("position", [f"{n}.q_line" for n in lines])
    cmd_at = {int(round(s_to_ns(t))): k for k, t in enumerate(cmd.t)}
    flow_idx = est.model.flow_indices[:len(lines)]
    reg_idx = est.model.regulator_pressure_indices
    p_err, q_err = [], []
    for k, t in enumerate(meas.t):
        t_ns = int(round(s_to_ns(t)))
        est.measurement(t_ns, q[k], p[k])
        x = est.kf.x
        p_err.append(x[reg_idx] - p_true[k])
        q_err.append(x[flow_idx] - q_true[k])
        if t_ns in cmd_at:
            est.command(t_ns, u[cmd_at[t_ns]])
    return {"lines": lines, "samples": len(p_err),
            "p_rms": np.sqrt(np.mean(np.square(p_err), axis=0)),
            "q_rms": np.sqrt(np.mean(np.square(q_err), axis=0)),
            "rejected": dict(est.gate.rejected), "pressure_rejected": dict(est.gate.pressure_rejected),
            "withheld": est.estimates_withheld}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rig", type=Path, default=CONFIG / "rigs" / "fast_underdamped.yaml",
                    help="bench file the plant simulates (the filter keeps config/bench.yaml)")
    ap.add_argument("--profile", default="triangle", help="profile of config/profiles.yaml")
    ap.add_argument("--duration", type=float, default=None, help="simulated s (default: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--controller", default="pi", choices=("pi", "mpc"),
                    help="closed loop that makes the data (mpc: the paper's, flows-only filter)")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="kalman parameter for both filters (e.g. nis_gate_quantile=1.0)")
    args = ap.parse_args(argv)
    common = {}
    for text in args.set:
        key, _, value = text.partition("=")
        common[key] = yaml.safe_load(value)
    with tempfile.TemporaryDirectory(prefix="bench_estimator_") as tmp:
        data = record(args.rig, args.profile, args.duration, args.seed, args.controller,
                      Path(tmp) / "bag")
    flows = estimate(data, {**common, "use_pressure_measurements": False})
    both = estimate(data, {**common, "use_pressure_measurements": True})
    print(f"rig {args.rig.name}, profile {args.profile}, {flows['samples']} samples, "
          f"seed {args.seed}, {args.controller} in the loop; the filters on config/bench.yaml")
    print(f"{'line':<8} {'P_reg RMS flows-only':>21} {'with read-backs':>16} {'ratio':>7}"
          f"   {'Q RMS flows-only':>17} {'with read-backs':>16} {'ratio':>7}")
    for i, name in enumerate(flows["lines"]):
        pf, pb = flows["p_rms"][i], both["p_rms"][i]
        qf, qb = flows["q_rms"][i] * 1e9, both["q_rms"][i] * 1e9
        print(f"{name:<8} {pf:>18.1f} Pa {pb:>13.1f} Pa {pf / pb:>6.1f}x"
              f"   {qf:>11.4f} uL/s {qb:>11.4f} uL/s {qf / qb:>6.2f}x")
    from microflu_plant.bench import load_bench
    nominal, rig = load_bench(CONFIG / "bench.yaml"), load_bench(args.rig)
    mismatched = [i for i, (a, b) in enumerate(zip(nominal.regulators, rig.regulators)) if a != b]
    ratios = flows["p_rms"] / both["p_rms"]
    worst = float(np.min(ratios[mismatched])) if mismatched else float(np.min(ratios))
    for label, r in (("flows-only", flows), ("with read-backs", both)):
        print(f"{label}: samples rejected {r['rejected']}, pressure parts dropped "
              f"{r['pressure_rejected']}, estimates the node would withhold (gate ERROR) "
              f"{r['withheld']}")
    print(f"smallest pressure ratio on the lines whose regulator differs from the file "
          f"{[flows['lines'][i] for i in mismatched]}: {worst:.1f}x (acceptance: >= 5x)")
    return 0 if worst >= 5.0 else 1


if __name__ == "__main__":
    sys.exit(main())
