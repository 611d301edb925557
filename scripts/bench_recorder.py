#!/usr/bin/env python3
"""Recording overhead, measured side by side on the simulated loop.

The loop: plant_node (sim time, lockstep) + kalman_node + mpc_node, each a
separate process, with the setpoints changed every ``--setpoint-period``
seconds (through ``/mpc/set_parameters``, as ``ros2 param set`` does) so
the MPC works through transients and constraints, not only a steady state.
While the loop runs, the recorder (default topic set) is started and stopped
every ``--toggle-period`` seconds, so that steps with and without it are
interleaved in time and share whatever else the machine is doing; the first
``--settle`` seconds after each start or stop are not counted.

1. **Step time at the bench pace** (the acceptance figure): the plant capped
   at real time (``real_time_factor:=1``, 10 Hz), as on the bench.  A step
   is the wall time from the plant publishing the measurement stamped ``t``
   to the MPC publishing the command stamped ``t`` that answers it (filter +
   MPC + both transports), from the DDS source timestamps of the two
   messages (one clock: this machine).
2. **Saturated stress** (``--saturated-seconds``; 0 skips): the same with no
   pace cap, every process computing back to back on the 2 cores, so any
   extra process competes with the loop for CPU.  Same step definition.
3. **Recorder CPU** at the bench pace: utime + stime of the recorder process
   (/proc) over its counted windows, in % of one core.

    scripts/bench_recorder.py [--paced-seconds 240] [--saturated-seconds 60]

Run it on a quiet machine: the loop shares the cores with everything else.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from microflu_common.graph import GRAPH
from microflu_common.topics import FLOW_RATES
from microflu_common.units import ns_to_s
from microflu_experiments.process_graph import NodeSpec, ProcessGraph, parse_override

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
BENCH = CONFIG / "bench.yaml"
SETPOINTS_UL_S = ([1.0, 2.0, 3.0], [3.0, 1.0, 2.0], [2.0, 3.0, 1.0], [0.5, 0.5, 0.5])
CLK_TCK = os.sysconf("SC_CLK_TCK")
#: the loop: the MPC's simulated graph without the recorder (toggled here) and
#: without the reference player (this probe changes the setpoints)
LOOP = GRAPH.sim("mpc", recorder=False, reference=False)
(RECORDER,) = GRAPH.role("recorder")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK      # utime + stime


class Probe:
    """A node in this process that notes when each measurement and each
    command was published (DDS source timestamps: what the loop did, not
    when this probe happened to be scheduled) and changes the setpoints."""

    def __init__(self):
        import rclpy
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from microflu_common import ros_edge as rc
        rclpy.init()
        self.rclpy, self.rc, self.Parameter = rclpy, rc, Parameter
        self.node = rclpy.create_node("bench_probe")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.flows: dict[int, float] = {}
        self.commands: dict[int, float] = {}
        best_effort = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, FLOW_RATES,
                                      lambda m, i: self._note(self.flows, m, i), best_effort)
        self.node.create_subscription(JointState, rc.PRESSURE_COMMANDS,
                                      lambda m, i: self._note(self.commands, m, i), reliable)
        self.SetParameters = SetParameters
        self.mpc = self.node.create_client(SetParameters,
                                           f"/{LOOP.controller}/set_parameters")

    def _note(self, into: dict, msg, info) -> None:
        into.setdefault(self.rc.stamp_to_ns(msg.header.stamp), ns_to_s(info["source_timestamp"]))

    def set_setpoints(self, values) -> None:
        p = self.Parameter("flow_setpoints_ul_s", value=[float(v) for v in values])
        self.mpc.call_async(self.SetParameters.Request(parameters=[p.to_parameter_msg()]))

    def reset(self) -> None:
        self.flows, self.commands = {}, {}

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(end - time.monotonic(), 0)))

    def spin_until(self, pred, timeout):
        end = time.monotonic() + timeout
        while not pred() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        return pred()

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def spec(entry, args, name: str | None = None, **params) -> NodeSpec:
    """The process of a graph entry with its params file from config/ and
    the ``--set`` overrides of its name last."""
    params.update(args.overrides.get(entry.name, {}))
    return NodeSpec.of(entry, CONFIG / entry.params_file, params, name=name)


def loop_parameters(entry, real_time_factor: float) -> dict:
    """What each loop node gets, by role (the filter, the MPC, the plant)."""
    common = {"bench_file": str(BENCH), "use_sim_time": True}
    if entry.role == "estimator":
        return {"command_wait_s": 1.0, **common}
    if entry.role == "controller":
        return {"flow_setpoints_ul_s": list(SETPOINTS_UL_S[0]), **common}
    # flow_rates listeners before time starts: the loop's and this probe
    return {"bench_file": str(BENCH), "clock_mode": "sim", "start_wait_s": 1.0,
            "real_time_factor": real_time_factor,
            "min_listeners": LOOP.listeners(FLOW_RATES) + 1}


def start_loop(graph: ProcessGraph, args, real_time_factor: float) -> None:
    """Filter and MPC, then (3 s later) the plant, in the graph's order."""
    for entry in LOOP.nodes:
        if entry.role == "plant":
            time.sleep(3.0)
        graph.start(spec(entry, args, **loop_parameters(entry, real_time_factor)))


def loop_run(probe: Probe, args, wall_s: float, real_time_factor: float, work: Path,
             tag: str) -> dict:
    """One loop run of ``wall_s`` wall seconds with the recorder toggled;
    step times (ms) with and without it, and the recorder's CPU share."""
    probe.reset()
    graph = ProcessGraph(work / f"logs_{tag}")
    start_loop(graph, args, real_time_factor)
    if not probe.spin_until(lambda: len(probe.flows) > 20, timeout=60):
        graph.close()
        raise SystemExit(f"run {tag}: the loop did not start (logs in {graph.log_dir})")
    windows = []              # (recording, counted from, counted to) in wall s
    cpu = [0.0, 0.0]          # recorder CPU s, wall s counted
    t0 = time.monotonic()
    setpoints = [t0 + args.setpoint_period, 1]        # next change (wall), next index
    try:
        while time.monotonic() - t0 < wall_s:
            windows.append(toggle_window(probe, graph, args, work, tag, len(windows),
                                         t0 + wall_s, setpoints, cpu))
            print(f"    {tag}: {time.monotonic() - t0:5.0f} / {wall_s:.0f} s wall, "
                  f"{len(probe.flows)} steps", end="\r", flush=True)
        probe.spin_for(0.3)                             # the last commands
    finally:
        graph.close()
    print(" " * 60, end="\r")
    out = step_times(probe, windows)
    return {"with": out[True], "without": out[False],
            "windows": sum(1 for w in windows if w[0]),
            "unanswered": len(set(probe.flows) - set(probe.commands)),
            "rec_cpu_pct": 100 * cpu[0] / cpu[1] if cpu[1] else float("nan"),
            "steps": len(probe.flows), "bag": work / f"bag_{tag}_1"}


def toggle_window(probe: Probe, graph: ProcessGraph, args, work: Path, tag: str, k: int,
                  t_stop: float, setpoints: list, cpu: list) -> tuple[bool, float, float]:
    """One window of ``--toggle-period`` (at most until ``t_stop``): with the
    recorder on odd ``k``; changes the setpoints when due; adds the
    recorder's CPU and counted wall time to ``cpu``.  Returns (recording,
    counted from, counted to)."""
    recording = k % 2 == 1
    rec = None
    if recording:
        rec = graph.start(spec(RECORDER, args, name=f"recorder_{k}",     # its own log
                               bag_path=str(work / f"bag_{tag}_{k}"), use_sim_time=True))
    end = min(time.monotonic() + args.toggle_period, t_stop)
    counted_from = time.monotonic() + args.settle
    cpu0 = None
    while time.monotonic() < end:
        if rec is not None and cpu0 is None and time.monotonic() >= counted_from:
            cpu0, w0 = cpu_seconds(rec.pid), time.monotonic()
        if time.monotonic() >= setpoints[0]:
            probe.set_setpoints(SETPOINTS_UL_S[setpoints[1] % len(SETPOINTS_UL_S)])
            setpoints[1] += 1
            setpoints[0] += args.setpoint_period
        probe.spin_for(0.05)
    if rec is not None:
        if cpu0 is not None:
            cpu[0] += cpu_seconds(rec.pid) - cpu0
            cpu[1] += time.monotonic() - w0
        graph.stop([f"recorder_{k}"])
    return recording, counted_from, end


def step_times(probe: Probe, windows) -> dict[bool, np.ndarray]:
    """Step times (ms) of the counted samples, with (True) and without the
    recorder: measurement published -> its command published."""
    out = {True: [], False: []}
    for s in sorted(set(probe.flows) & set(probe.commands)):
        t = probe.flows[s] - time.time() + time.monotonic()    # source time -> monotonic
        for recording, a, b in windows:
            if a <= t < b:
                out[recording].append((probe.commands[s] - probe.flows[s]) * 1e3)
    return {k: np.array(v) for k, v in out.items()}


def report(label: str, r: dict) -> None:
    off, on = r["without"], r["with"]
    if len(off) < 100 or len(on) < 100:
        raise SystemExit(f"{label}: too few counted steps ({len(off)} without, {len(on)} "
                         "with): make the run longer")
    p_off, p_on = np.percentile(off, 99), np.percentile(on, 99)
    print(f"{label}:\n"
          f"  without the recorder: {len(off):5d} steps, median {np.median(off):6.2f} ms, "
          f"p90 {np.percentile(off, 90):6.2f} ms, p99 {p_off:6.2f} ms\n"
          f"  with the recorder:    {len(on):5d} steps, median {np.median(on):6.2f} ms, "
          f"p90 {np.percentile(on, 90):6.2f} ms, p99 {p_on:6.2f} ms\n"
          f"  p99 x{p_on / p_off:.3f} ({100 * (p_on / p_off - 1):+.1f} %, target < +10 %); "
          f"median x{np.median(on) / np.median(off):.3f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--paced-seconds", type=float, default=240.0,
                    help="wall s of the run at the bench pace")
    ap.add_argument("--saturated-seconds", type=float, default=60.0,
                    help="wall s of the unpaced stress run; 0 skips it")
    ap.add_argument("--toggle-period", type=float, default=20.0,
                    help="wall s between starting and stopping the recorder")
    ap.add_argument("--settle", type=float, default=4.0,
                    help="wall s not counted after each start / stop of the recorder")
    ap.add_argument("--setpoint-period", type=float, default=5.0,
                    help="wall s between setpoint changes")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override a parameter of a loop node or the recorder (repeatable), "
                    "e.g. recorder.flush_period_s=1.0, as run_experiments --set")
    ap.add_argument("--keep", action="store_true", help="keep the bags and logs")
    args = ap.parse_args()
    args.overrides = {}
    for text in args.set:
        try:
            node, param, value = parse_override(text)
        except ValueError as exc:
            ap.error(str(exc))
        nodes = LOOP.start_order + (RECORDER.name,)
        if node not in nodes:
            ap.error(f"--set {text}: the node must be one of {', '.join(nodes)}")
        args.overrides.setdefault(node, {})[param] = value
    if args.settle >= args.toggle_period:
        ap.error("--settle must be shorter than --toggle-period")
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    work = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    probe = Probe()
    try:
        print(f"loop: {' + '.join(LOOP.start_order)} (sim lockstep), setpoints changed every "
              f"{args.setpoint_period:g} s; recorder started / stopped every "
              f"{args.toggle_period:g} s ({args.settle:g} s settle not counted); "
              f"{os.cpu_count()} cores; step = measurement published -> its command "
              "published", flush=True)
        paced = loop_run(probe, args, args.paced_seconds, 1.0, work, "paced")
        report(f"1. at the bench pace (real time, 10 Hz), {args.paced_seconds:g} s", paced)
        if args.saturated_seconds > 0:
            sat = loop_run(probe, args, args.saturated_seconds, 0.0, work, "saturated")
            report(f"2. saturated stress (no pace cap, {sat['steps']} steps in "
                   f"{args.saturated_seconds:g} s)", sat)
        from microflu_experiments.bag import BagReader
        bag = BagReader(paced["bag"])
        print(f"3. recorder CPU at the bench pace: {paced['rec_cpu_pct']:.2f} % of one core "
              f"(target < 10 %); default topics, {len(bag.topics)} recorded, "
              f"{bag.message_count / max(bag.duration_s, 1e-9):.0f} msg/s; "
              f"{paced['unanswered']} measurements without a command")
    finally:
        probe.close()
        if args.keep:
            print(f"bags and logs in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
