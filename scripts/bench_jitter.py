#!/usr/bin/env python3
"""``flow_rates`` at 10 Hz on the wall clock: inter-arrival jitter, before/after.

Three publishers of the plant's ``flow_rates`` (same model, noise and
message), each in a process of its own, one after the other in every repeat:

* ``timer``: the old pacing, an rclpy timer at the sensor period on the
  node's executor, that advances the simulation and publishes (what
  ``plant_node`` did before issue 14);
* ``deadline``: the new pacing, :class:`microflu_plant.plant_core.DeadlineLoop`
  (absolute deadlines, a thread of its own), same work;
* ``plant_node``: the product, ``plant_node`` with ``clock_mode:=wall``.

A subscriber in this process records the arrival time (monotonic clock) and
the stamp of every sample; printed per variant: p50 / p99 / max of
``|inter-arrival - T|`` for arrivals and for stamps (ms), and the mean period.
Each run gets a ROS domain of its own.

Usage:  . scripts/env.sh && python scripts/bench_jitter.py [--samples 300] [--repeat 3]
The machine's load average is printed; read the variants side by side.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
T_S = 0.1
VARIANTS = ("timer", "deadline", "plant_node")


def publisher(mode: str) -> int:
    """The ``timer`` / ``deadline`` publisher process (runs until SIGINT)."""
    import rclpy
    from microflu_common import ros_edge as rc
    from microflu_plant.bench import load_bench
    from microflu_plant.full_model import FullModel
    from microflu_plant.plant_core import DeadlineLoop
    from microflu_plant.simulator import SimulatedBench
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("jitter_publisher")
    bench = load_bench(ROOT / "config" / "bench.yaml")
    sim = SimulatedBench(FullModel(bench), bench.flowmeter_noise_std_m3_s, 0)
    pub = node.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
    u = np.full(bench.n_lines, 20000.0)

    def step():
        sim.advance(u, T_S)
        q, p = sim.measure()
        pub.publish(rc.joint_state(node.get_clock().now().to_msg(), bench.line_names,
                                   velocity=q, effort=p))

    loop = None
    if mode == "timer":
        node.create_timer(T_S, step)
    else:
        loop = DeadlineLoop(T_S, step, "jitter")
        loop.start()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        if loop is not None:
            loop.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def command(variant: str) -> list[str]:
    if variant == "plant_node":
        from microflu_experiments.process_graph import executable_command
        return executable_command("microflu_plant", "plant_node") + [
            "--ros-args", "--params-file", str(ROOT / "config" / "plant.yaml"),
            "-p", f"bench_file:={ROOT / 'config' / 'bench.yaml'}", "-p", "clock_mode:=wall"]
    return [sys.executable, str(Path(__file__).resolve()), "--publisher", variant]


def measure(variant: str, samples: int, domain: int) -> tuple[np.ndarray, np.ndarray]:
    """Arrival times (s) and stamps (s) of ``samples`` samples of one publisher."""
    import rclpy
    from microflu_common import ros_edge as rc
    from microflu_experiments.process_graph import spawn, stop_process
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = spawn(command(variant), None, env)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("jitter_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    arrivals, stamps = [], []

    def got(msg):
        arrivals.append(time.monotonic())
        stamps.append(rc.stamp_to_ns(msg.header.stamp) * 1e-9)

    node.create_subscription(JointState, rc.FLOW_RATES, got,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        deadline = time.monotonic() + samples * T_S * 2 + 30
        while len(arrivals) < samples + 10 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
    finally:
        stop_process(proc)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return np.array(arrivals[10:]), np.array(stamps[10:])     # past start-up


def row(rep: int, variant: str, arrivals: np.ndarray, stamps: np.ndarray) -> str:
    def dev(t):
        d = np.abs(np.diff(t) - T_S) * 1e3
        return np.percentile(d, 50), np.percentile(d, 99), d.max()
    a50, a99, amax = dev(arrivals)
    s50, s99, smax = dev(stamps)
    return (f"{rep:>3} {variant:>10} {len(arrivals):>7d} {a50:>7.3f} {a99:>7.3f} {amax:>7.2f} "
            f"{s50:>7.3f} {s99:>7.3f} {smax:>7.2f} {np.mean(np.diff(stamps)) * 1e3:>9.4f} "
            f"{os.getloadavg()[0]:>5.2f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--publisher", choices=("timer", "deadline"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publisher:
        return publisher(args.publisher)
    print(f"flow_rates inter-arrival |deviation from {T_S * 1e3:g} ms| (ms), {args.samples} "
          f"samples per run; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}",
          flush=True)
    print(f"{'rep':>3} {'variant':>10} {'samples':>7} {'arr p50':>7} {'arr p99':>7} "
          f"{'arr max':>7} {'stp p50':>7} {'stp p99':>7} {'stp max':>7} {'period ms':>9} "
          f"{'load':>5}", flush=True)
    for rep in range(1, args.repeat + 1):
        for k, variant in enumerate(args.variants):
            domain = 120 + (os.getpid() + 3 * rep + k) % 20
            print(row(rep, variant, *measure(variant, args.samples, domain)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
