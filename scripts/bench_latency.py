#!/usr/bin/env python3
"""Measurement -> command latency at the bench pace (issue 14).

The graph of the bench on the wall clock, each node its own process as on the
rig: ``plant_node`` (``clock_mode:=wall``, 10 Hz) in place of the hardware,
``kalman_node`` and ``mpc_node`` (or ``pi_node`` with ``--controller pi``),
each with its params file from config/.  The controller is started a random
fraction of a sample period after the plant (a random phase of its timer), in
a ROS domain of its own per run.  A probe in this process records the stamps
of ``flow_rates`` and ``pressure_commands``; the latency of a command is its
stamp minus the stamp of the latest measurement at or before it (every node
stamps with the system clock of this machine).  The first ``--skip`` commands
(start-up) are left out.

Usage:  . scripts/env.sh && python scripts/bench_latency.py [--runs 5]
        [--steps 3000] [--controller mpc|pi] [--set mpc.qp_solver=osqp]
Prints per run: commands, p50 / p99 / max (ms), the start phase, the load
average; then the targets of issue 14 (p50 <= 2 ms, p99 <= 3 ms, max <= 10 ms).
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
T_S = 0.1


def latencies_s(flows, commands) -> np.ndarray:
    """Each command's seconds since the latest measurement stamp at or before it."""
    f, c = np.sort(np.asarray(flows)), np.asarray(commands)
    idx = np.searchsorted(f, c, side="right") - 1
    return (c[idx >= 0] - f[idx[idx >= 0]]) * 1e-9


def specs(controller: str, overrides: list[str]):
    """The node processes: plant (wall clock), estimator (MPC only), controller."""
    from microflu_common.graph import GRAPH
    from microflu_experiments.process_graph import NodeSpec, parse_override

    extra: dict[str, dict] = {}
    for text in overrides:
        node, key, value = parse_override(text)
        extra.setdefault(node, {})[key] = value
    bench = {"bench_file": str(ROOT / "config" / "bench.yaml")}
    names = ["plant"] + (["kalman"] if controller == "mpc" else []) + [controller]
    out = []
    for name in names:
        entry = GRAPH.node(name)
        params = dict(bench, **extra.get(name, {}))
        if name == "plant":
            params.update(clock_mode="wall", sensor_rate_hz=1.0 / T_S)
        if name == controller:
            params["flow_setpoints_ul_s"] = [1.0, 2.0, 3.0]
        out.append(NodeSpec.of(entry, ROOT / "config" / entry.params_file, params))
    return out


def probe_run(steps: int, domain: int, start_graph) -> tuple[list, list, float]:
    """Spin a probe until ``steps`` commands came; (flow stamps, command stamps, phase)."""
    import rclpy
    from microflu_common import ros_edge as rc
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("latency_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    flows, commands = [], []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_subscription(JointState, rc.FLOW_RATES,
                             lambda m: flows.append(rc.stamp_to_ns(m.header.stamp)), qos)
    node.create_subscription(JointState, rc.PRESSURE_COMMANDS,
                             lambda m: commands.append(rc.stamp_to_ns(m.header.stamp)),
                             QoSProfile(depth=100))
    try:
        phase = start_graph(lambda: len(flows), lambda: ex.spin_once(timeout_sec=0.01))
        deadline = time.monotonic() + steps * T_S * 1.5 + 60
        while len(commands) < steps and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return flows, commands, phase


def one_run(run: int, args, log_dir: Path) -> str:
    """One run in its own ROS domain; one table row."""
    from microflu_experiments.process_graph import ProcessGraph

    domain = 150 + (os.getpid() + run) % 80
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    graph = ProcessGraph(log_dir / f"run{run}", env=env)
    nodes = specs(args.controller, args.overrides)
    phase = random.Random(args.seed + run).random()

    def start(n_flows, spin) -> float:
        graph.start(nodes[0])
        while n_flows() < 3:                      # the plant samples
            spin()
        n = n_flows()
        while n_flows() == n:                     # just after a sample ...
            spin()
        time.sleep(phase * T_S)                   # ... plus the random phase
        for spec in nodes[1:]:
            graph.start(spec)
        return phase

    try:
        flows, commands, _ = probe_run(args.steps + args.skip, domain, start)
    finally:
        graph.stop()
        graph.close()
    lat = latencies_s(flows, commands[args.skip:]) * 1e3
    if len(lat) == 0:
        return f"{run:>3}  no commands (logs in {log_dir / f'run{run}'})"
    p50, p99 = np.percentile(lat, [50, 99])
    ok = p50 <= 2.0 and p99 <= 3.0 and lat.max() <= 10.0
    return (f"{run:>3} {len(lat):>8d} {phase:>6.2f} {p50:>8.2f} {p99:>8.2f} {lat.max():>8.2f} "
            f"{os.getloadavg()[0]:>6.2f}  {'ok' if ok else 'MISSED'}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3000, help="commands measured per run")
    ap.add_argument("--skip", type=int, default=20, help="start-up commands left out")
    ap.add_argument("--controller", choices=("mpc", "pi"), default="mpc")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="NODE.PARAM=VALUE", help="a parameter of a node, e.g. "
                    "mpc.qp_solver=osqp")
    ap.add_argument("--seed", type=int, default=int(time.time()), help="start phases")
    ap.add_argument("--logs", type=Path, default=Path("/tmp/bench_latency"))
    args = ap.parse_args()
    args.logs.mkdir(parents=True, exist_ok=True)
    print(f"measurement -> command latency, {args.controller} on the wall clock at "
          f"{1 / T_S:g} Hz, {args.runs} runs x {args.steps} commands, overrides "
          f"{args.overrides or 'none'}; {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f} at start", flush=True)
    print(f"{'run':>3} {'commands':>8} {'phase':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} "
          f"{'load':>6}  targets p50 <= 2, p99 <= 3, max <= 10 ms", flush=True)
    for run in range(1, args.runs + 1):
        print(one_run(run, args, args.logs), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
