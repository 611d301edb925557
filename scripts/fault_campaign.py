#!/usr/bin/env python3
"""Fault campaign on the simulated MPC loop (issue 15): implausible flow
readings injected into a running lockstep loop, measured.

The graph, in one process and executor: ``plant_node`` (full nonlinear
plant, noisy meters, ``clock_mode:=sim`` lockstep, its ``flow_rates``
remapped to ``flow_rates_raw``) -> :class:`FaultRelay` (republishes on
``flow_rates``, corrupting the samples stamped inside a fault window, as a
faulty meter or driver would) -> ``kalman_node`` -> ``mpc_node`` (setpoints
1, 2, 3 uL/s); a probe records the true flows (``plant_state``), every
``pressure_commands`` and ``/diagnostics``.

Faults (each ``--fault-s`` long, default 2 s, separated by ``--gap-s``):

* ``absurd``: every line reads 1e3 m^3/s;
* ``backward``: every line reads -5 uL/s;
* ``future_stamp``: the samples are stamped 1e6 s in the future;
* ``in_range_spike``: line 1 reads 5 uL/s more (inside the meter's range: only
  the innovation gate sees it; after ``rejection_error_count`` samples the
  filter re-acquires on it, see :mod:`microflu_estimator.gate`).

Per fault the table gives the largest true tracking error during the fault
and after it (until the next one), the recovery time (from the end of the
fault until the 1 s trailing mean of the true flows stays within ``--band``
uL/s of the setpoints), the worst level of the
filter's and the MPC's diagnostics while the fault lasts and how long after
the first corrupted sample the filter's first WARN/ERROR came (wall ms and
simulated s), and whether every command stayed inside the bench's pressure
bounds.

**Kill -9** (``--kill mpc kalman plant recorder``, the default): the
wall-clock loop as separate processes started from the graph description
(plant, kalman, mpc, recorder), the setpoints set live through
``/mpc/set_parameters``; each victim is killed with SIGKILL and restarted
with the same command line 0.5 s later.  Per kill the second table gives how
long the node was gone, the time from its restart until the 1 s mean of the
measured flows is back within the band, the largest ``|du|/dt`` between
consecutive ``pressure_commands`` on their stamps (against the rate limit),
the commands' range, whether the controller's ``flow_setpoints`` after it are
the live ones, and the first WARN/ERROR on ``/diagnostics`` after the kill.

Usage:  . scripts/env.sh && python scripts/fault_campaign.py
        [--faults absurd backward future_stamp in_range_spike] [--seed 0]
        [--real-time] [--rejection-error-count N] [--domain-id D]
        [--kill mpc kalman plant recorder] [--no-readings]
Runs in a ROS domain of its own (``--domain-id``; localhost discovery).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BENCH_FILE = str(ROOT / "config" / "bench.yaml")
RAW_TOPIC = "flow_rates_raw"
SETPOINTS_UL_S = (1.0, 2.0, 3.0)
FUTURE_S = 1.0e6
LEVELS = ("OK", "WARN", "ERROR", "STALE")
#: recovery is judged on the 1 s trailing mean of the true flows: the meter
#: noise (0.1 uL/s) alone moves the true flows of the fault-free loop up to
#: 0.16 uL/s off the setpoints; their 1 s mean stays within 0.093 uL/s
#: (1200 s simulated, seed 5)
MEAN_SAMPLES = 10


def _corrupt(kind: str, msg, start_stamp_ns: int):
    """``msg`` (a JointState) as the fault ``kind`` makes it."""
    from microflu_common import ros_edge as rc
    n = len(msg.velocity)
    if kind == "absurd":
        msg.velocity = [1.0e3] * n
    elif kind == "backward":
        msg.velocity = [-5.0e-9] * n
    elif kind == "future_stamp":
        msg.header.stamp = rc.ns_to_stamp(rc.stamp_to_ns(msg.header.stamp)
                                          + int(FUTURE_S * 1e9))
    elif kind == "in_range_spike":
        msg.velocity = [msg.velocity[0] + 5.0e-9] + list(msg.velocity[1:])
    else:
        raise ValueError(f"unknown fault '{kind}', expected one of {FAULT_KINDS}")
    return msg


FAULT_KINDS = ("absurd", "backward", "future_stamp", "in_range_spike")


@dataclass
class Fault:
    """One fault window: samples stamped in ``[start_s, end_s)`` (sim s)."""
    kind: str
    start_s: float
    end_s: float
    first_wall_s: float | None = None    # wall time the first corrupted sample went out


def make_relay(node_cls, faults: list[Fault]):
    """A node republishing ``flow_rates_raw`` on ``flow_rates``, corrupted
    inside the fault windows (``node_cls`` = rclpy's Node)."""
    from microflu_common import ros_edge as rc
    from sensor_msgs.msg import JointState

    class FaultRelay(node_cls):
        def __init__(self, **kwargs):
            super().__init__("fault_relay", **kwargs)
            self.pub = self.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
            self.create_subscription(JointState, RAW_TOPIC, self._on_sample, rc.SENSOR_QOS)

        def _on_sample(self, msg) -> None:
            t = rc.stamp_to_seconds(msg.header.stamp)
            for fault in faults:
                if fault.start_s <= t < fault.end_s:
                    msg = _corrupt(fault.kind, msg, int(fault.start_s * 1e9))
                    if fault.first_wall_s is None:
                        fault.first_wall_s = time.monotonic()
            self.pub.publish(msg)

    return FaultRelay


def _probe(harness):
    """Records true flows, commands and diagnostics; returns its lists."""
    from diagnostic_msgs.msg import DiagnosticArray
    from microflu_common import ros_edge as rc
    from microflu_plant.bench import load_bench
    from microflu_plant.full_model import FullModel
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    full = FullModel(load_bench(BENCH_FILE))
    rec = {"truth": [], "commands": [], "diagnostics": []}
    probe = harness.node("fault_probe")
    probe.set_parameters([Parameter("use_sim_time", value=True)])
    sub = probe.create_subscription
    sub(JointState, rc.PLANT_STATE, lambda m: rec["truth"].append(
        (rc.stamp_to_seconds(m.header.stamp), full.measured_flows(np.array(m.position)))),
        rc.COMMAND_QOS)
    sub(JointState, rc.PRESSURE_COMMANDS, lambda m: rec["commands"].append(
        (rc.stamp_to_seconds(m.header.stamp), np.array(m.effort))), rc.COMMAND_QOS)
    sub(DiagnosticArray, rc.DIAGNOSTICS, lambda m: rec["diagnostics"].extend(
        (time.monotonic(), rc.stamp_to_seconds(m.header.stamp), s.name,
         int.from_bytes(s.level, "little"), s.message) for s in m.status), 100)
    return rec


def run_loop(faults: list[Fault], duration_s: float, seed: int = 0,
             lockstep_timeout_s: float = 1.0, real_time_factor: float = 0.0,
             kalman: dict | None = None) -> dict:
    """Run the loop with ``faults`` for ``duration_s`` simulated seconds
    (paced at ``real_time_factor``, 0 = as fast as it goes; ``kalman``: extra
    filter parameters); returns the probe's records (lists of tuples, SI)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from microflu_estimator.kalman_node import KalmanNode
    from microflu_mpc.mpc_node import MPCNode
    from microflu_plant.plant_node import PlantNode
    from rclpy.node import Node
    from ros_harness import RosHarness

    with RosHarness() as h:
        rec = _probe(h)
        h.add(make_relay(Node, faults), parameters={"use_sim_time": True})
        kf = h.add(KalmanNode, parameters={"bench_file": BENCH_FILE, "use_sim_time": True,
                                      **(kalman or {})})
        mpc = h.add(MPCNode, parameters={"bench_file": BENCH_FILE, "use_sim_time": True,
                                   "flow_setpoints_ul_s": list(SETPOINTS_UL_S)})
        h.spin_for(0.3)
        plant = h.add(PlantNode, parameters={
            "bench_file": BENCH_FILE, "clock_mode": "sim", "lockstep": True,
            "seed": seed, "start_wait_s": 0.5, "sim_duration_s": float(duration_s),
            "lockstep_timeout_s": lockstep_timeout_s, "real_time_factor": real_time_factor},
            cli_args=["--ros-args", "-r", f"flow_rates:={RAW_TOPIC}"])
        h.spin_until(lambda: plant.sim_time_ns >= duration_s * 1e9 - 1,
                     timeout_s=60 + 10 * duration_s, what=f"{duration_s} s of loop")
        h.spin_for(0.3)
        rec["clamped_commands"] = plant.envelope.clamped_commands
        rec["lockstep_timeouts"] = plant.lockstep_timeouts
        rec["rejected"] = dict(kf.gate.rejected)
        rec["matcher_rejected"] = mpc.matcher.rejected
        rec["output_disturbance_m3_s"] = mpc.controller.output_disturbance
        rec["measurements"] = kf.timeline.measurements
    return rec


def schedule(kinds, settle_s: float, fault_s: float, gap_s: float) -> list[Fault]:
    """The faults one after another: the first at ``settle_s``."""
    return [Fault(kind, settle_s + k * (fault_s + gap_s), settle_s + k * (fault_s + gap_s)
                  + fault_s) for k, kind in enumerate(kinds)]


@dataclass
class Row:
    """The measured figures of one fault (uL/s, s, diagnostic levels)."""
    fault: str
    max_err_during_ul_s: float
    max_err_after_ul_s: float
    recovery_s: float
    kalman_level: int
    mpc_level: int
    detect_wall_ms: float
    detect_sim_s: float
    commands_in_bounds: bool


def trailing_mean(q: np.ndarray, n: int) -> np.ndarray:
    """Row ``k``: the mean of rows ``k - n + 1 .. k`` (fewer at the start)."""
    c = np.cumsum(np.vstack([np.zeros((1, q.shape[1])), q]), axis=0)
    k = np.arange(1, len(q) + 1)
    lo = np.maximum(k - n, 0)
    return (c[k] - c[lo]) / (k - lo)[:, None]


def _recovery(t: np.ndarray, err: np.ndarray, t_end: float, t_next: float, band: float):
    """Seconds from ``t_end`` until ``err`` stays within ``band`` up to ``t_next``."""
    sel = (t >= t_end) & (t < t_next)
    ts, es = t[sel], err[sel]
    outside = np.flatnonzero(es > band)
    if not len(outside):
        return 0.0
    if outside[-1] + 1 >= len(ts):
        return float("inf")
    return float(ts[outside[-1] + 1] - t_end)



def _node(status_name: str) -> str:
    """``/kalman`` for diagnostic_updater's ``kalman: kalman filter`` (a topic
    status, ``kalman: /flow_rates topic status``, is not the node's own)."""
    head, sep, task = status_name.partition(": ")
    return "/" + head if sep and not task.endswith("topic status") else status_name

def evaluate(rec: dict, faults: list[Fault], duration_s: float, band_ul_s: float = 0.1,
             p_bounds=(0.0, 150_000.0)) -> list[Row]:
    """One :class:`Row` per fault from the records of :func:`run_loop`."""
    t = np.array([r[0] for r in rec["truth"]])
    q = np.array([r[1] for r in rec["truth"]]) * 1e9
    err = np.max(np.abs(q - np.array(SETPOINTS_UL_S)), axis=1)
    mean_err = np.max(np.abs(trailing_mean(q, MEAN_SAMPLES) - np.array(SETPOINTS_UL_S)), axis=1)
    ct = np.array([c[0] for c in rec["commands"]])
    cu = np.array([c[1] for c in rec["commands"]])
    rows = []
    for k, f in enumerate(faults):
        t_next = faults[k + 1].start_s if k + 1 < len(faults) else duration_s + 1.0
        during, after = (t >= f.start_s) & (t < f.end_s), (t >= f.end_s) & (t < t_next)
        diag = [d for d in rec["diagnostics"] if f.start_s <= d[1] < t_next]
        levels = {name: max([d[3] for d in diag if _node(d[2]) == name], default=0)
                  for name in ("/kalman", "/mpc")}
        first = next((d for d in rec["diagnostics"] if _node(d[2]) == "/kalman" and d[3] >= 1
                      and d[1] >= f.start_s and f.first_wall_s is not None
                      and d[0] >= f.first_wall_s), None)
        window = (ct >= f.start_s) & (ct < t_next)
        rows.append(Row(
            f.kind, float(np.max(err[during])), float(np.max(err[after])),
            _recovery(t, mean_err, f.end_s, t_next, band_ul_s), levels["/kalman"], levels["/mpc"],
            float("inf") if first is None else (first[0] - f.first_wall_s) * 1e3,
            float("inf") if first is None else first[1] - f.start_s,
            bool(np.all((cu[window] >= p_bounds[0]) & (cu[window] <= p_bounds[1])))))
    return rows


def table(rows: list[Row]) -> str:
    """The rows as a markdown table."""
    out = ["| fault | max err during (uL/s) | max err after (uL/s) | recovery (s) | "
           "kalman diag | mpc diag (until next) | first WARN/ERROR after (wall ms / sim s) | "
           "commands in bounds |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.fault} | {r.max_err_during_ul_s:.3g} | {r.max_err_after_ul_s:.3g} | "
                   f"{r.recovery_s:.1f} | {LEVELS[r.kalman_level]} | {LEVELS[r.mpc_level]} | "
                   f"{r.detect_wall_ms:.0f} / {r.detect_sim_s:.1f} | "
                   f"{'yes' if r.commands_in_bounds else 'NO'} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--faults", nargs="+", default=list(FAULT_KINDS), choices=FAULT_KINDS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--settle-s", type=float, default=6.0)
    ap.add_argument("--fault-s", type=float, default=2.0)
    ap.add_argument("--gap-s", type=float, default=6.0)
    ap.add_argument("--band", type=float, default=0.1, help="uL/s recovery band")
    ap.add_argument("--real-time", action="store_true",
                    help="pace the plant at real time (the 1 Hz diagnostics then see "
                         "the MPC's hold / ramp)")
    ap.add_argument("--domain-id", type=int, default=1 + os.getpid() % 100,
                    help="ROS_DOMAIN_ID of the run (default: from the process id; "
                         "another graph on the same domain would drive this plant too)")
    ap.add_argument("--rejection-error-count", type=int, default=None,
                    help="the filter's rejection_error_count (default: its params)")
    ap.add_argument("--kill", nargs="*", default=list(KILL_VICTIMS), choices=KILL_VICTIMS,
                    help="nodes to kill -9 and restart in the wall-clock loop (processes), "
                         "in order; give none to skip")
    ap.add_argument("--no-readings", action="store_true",
                    help="skip the implausible-readings faults (only the kills)")
    ap.add_argument("--default-discovery", action="store_true",
                    help="kill campaign: the nodes on Fast DDS's default discovery timing, "
                         "not the experiments' fast-discovery profile")
    args = ap.parse_args(argv)
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)      # before rclpy starts
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not args.no_readings:
        _readings(args)
    if args.kill:
        import tempfile
        with tempfile.TemporaryDirectory(prefix="kill_campaign_") as tmp:
            wall = time.monotonic()
            rec, events = run_kill_campaign(args.kill, Path(tmp),
                                            fast_discovery=not args.default_discovery)
            print("\n" + kill_table(evaluate_kills(rec, events, args.band)))
            print(f"\nkill -9 campaign: {time.monotonic() - wall:.1f} s wall; rates from "
                  f"consecutive pressure_commands stamps from 1 s before each kill to the "
                  f"next; recovery from the restarted node publishing again (1 s mean of "
                  f"the measured flows)")
    return 0


def _readings(args) -> None:
    """The implausible-readings faults in the lockstep loop, printed as a table."""
    faults = schedule(args.faults, args.settle_s, args.fault_s, args.gap_s)
    duration = faults[-1].end_s + args.gap_s
    wall = time.monotonic()
    kalman = ({} if args.rejection_error_count is None
              else {"rejection_error_count": args.rejection_error_count})
    rec = run_loop(faults, duration, args.seed, real_time_factor=1.0 if args.real_time else 0.0,
                   kalman=kalman)
    rows = evaluate(rec, faults, duration, args.band)
    print(table(rows))
    print(f"\n{duration:g} s simulated in {time.monotonic() - wall:.1f} s wall; seed "
          f"{args.seed}; plant clamped {rec['clamped_commands']} commands, "
          f"{rec['lockstep_timeouts']} lockstep timeouts (the filter's ERROR stops the "
          f"answers until the MPC's hold); recovery band "
          f"{args.band} uL/s of the setpoints {list(SETPOINTS_UL_S)} uL/s (true flows)")


# =============================================================================== kill -9
#: the nodes the kill campaign kills and restarts, in this order
KILL_VICTIMS = ("mpc", "kalman", "plant", "recorder")


@dataclass
class KillRow:
    """What one kill -9 and restart did to the wall-clock loop."""
    victim: str
    down_s: float                 # kill -> restarted process publishing again
    recovery_s: float             # restart -> 1 s mean of the flows within the band (inf: not)
    max_rate_pa_s: float          # largest |du|/dt between consecutive commands (stamps)
    rate_limit_pa_s: float
    min_command_pa: float
    max_command_pa: float
    setpoints_kept: bool          # the controller's flow_setpoints after the fault
    diag_delay_s: float           # kill -> first WARN/ERROR on /diagnostics (inf: none)


def _specs(workdir: Path) -> dict:
    from microflu_common.graph import GRAPH
    from microflu_experiments.process_graph import NodeSpec
    bench = {"bench_file": BENCH_FILE}
    params = {"plant": {**bench, "clock_mode": "wall"}, "kalman": bench, "mpc": bench,
              "recorder": {"bag_path": str(workdir / "kill_campaign_bag")}}
    specs = {}
    for name, values in params.items():
        entry = GRAPH.node(name)
        pfile = ROOT / "config" / entry.params_file if entry.params_file else None
        specs[name] = NodeSpec.of(entry, pfile, values)
    return specs


def _kill_probe(harness, rec: dict):
    from diagnostic_msgs.msg import DiagnosticArray
    from microflu_common import ros_edge as rc
    from sensor_msgs.msg import JointState
    probe = harness.node("kill_probe")
    sub = probe.create_subscription
    sub(JointState, rc.PRESSURE_COMMANDS, lambda m: rec["commands"].append(
        (time.time(), np.array(m.effort), rc.stamp_to_ns(m.header.stamp))), rc.COMMAND_QOS)
    sub(JointState, rc.FLOW_RATES, lambda m: rec["flows"].append(
        (time.time(), np.array(m.velocity) * 1e9)), rc.SENSOR_QOS)
    sub(JointState, rc.STATE_ESTIMATE, lambda m: rec["estimates"].append(time.time()),
        rc.COMMAND_QOS)
    sub(JointState, rc.FLOW_SETPOINTS, lambda m: rec["setpoints"].append(
        (time.time(), np.array(m.velocity) * 1e9)), rc.COMMAND_QOS)
    sub(DiagnosticArray, rc.DIAGNOSTICS, lambda m: rec["diagnostics"].extend(
        (time.time(), s.name, int.from_bytes(s.level, "little")) for s in m.status), 100)
    return probe


def _set_setpoints(harness, probe, values) -> None:
    """``ros2 param set /mpc flow_setpoints_ul_s [...]``, from the probe."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = probe.create_client(SetParameters, "/mpc/set_parameters")
    harness.spin_until(client.service_is_ready, timeout_s=60, what="/mpc/set_parameters")
    future = client.call_async(SetParameters.Request(parameters=[Parameter(
        "flow_setpoints_ul_s", value=[float(v) for v in values]).to_parameter_msg()]))
    harness.spin_until(future.done, timeout_s=30, what="the setpoints answer")
    result = future.result().results[0]
    if not result.successful:
        raise RuntimeError(f"/mpc refused the setpoints: {result.reason}")


def _published_since(records: list, t_wall: float, name: str | None = None) -> bool:
    """A record of ``records`` (wall time first; with ``name``: a diagnostic
    status of that name) at or after ``t_wall``."""
    for r in reversed(records[-50:]):
        t = r[0] if isinstance(r, tuple) else r
        if t < t_wall:
            return False
        if name is None or name in r[1]:
            return True
    return False


def run_kill_campaign(victims, workdir: Path, settle_s: float = 8.0, after_s: float = 6.0,
                      down_s: float = 0.5, fast_discovery: bool = True) -> tuple[dict, dict]:
    """The wall-clock loop (plant, kalman, mpc, recorder: separate processes
    from the graph description, as the scripts start them) at the setpoints
    set live; each victim killed with SIGKILL, restarted ``down_s`` later
    with the same command line, ``after_s`` of loop after it comes back.
    With ``fast_discovery`` the nodes run on the experiments' Fast DDS
    discovery profile (:mod:`microflu_experiments.dds_profile`: announcements
    every 0.25 s): with the defaults (every 3 s after the first burst) a
    restarted node and its peers found each other 1.5-2.8 s after it published
    again.  Returns the probe's records and ``{victim: (t_kill, t_back)}`` (wall s)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from microflu_experiments.dds_profile import discovery_env, without_ours
    from microflu_experiments.process_graph import spawn as spawn_env
    from microflu_experiments.process_graph import stop_process
    from ros_harness import RosHarness
    env = dict(os.environ)
    if fast_discovery:
        discovery_env(workdir, env)        # the nodes' environment, not this process's
    else:
        without_ours(env)                  # scripts/env.sh's profile too: Fast DDS's timing

    def spawn(cmd, log, header):
        return spawn_env(cmd, log, env, header=header)
    specs, procs, events = _specs(workdir), {}, {}
    rec = {"commands": [], "flows": [], "estimates": [], "setpoints": [], "diagnostics": []}
    #: what the restarted victim publishes: it is back when that grows again
    back = {"mpc": "commands", "kalman": "estimates", "plant": "flows",
            "recorder": "diagnostics"}
    try:
        with RosHarness() as h:
            probe = _kill_probe(h, rec)
            for name in ("recorder", "kalman", "mpc", "plant"):
                procs[name] = spawn(specs[name].command(), workdir / f"{name}.log", header=True)
            h.spin_until(lambda: len(rec["commands"]) > 5, timeout_s=120, what="the loop")
            h.spin_for(1.0)
            _set_setpoints(h, probe, SETPOINTS_UL_S)
            h.spin_for(settle_s)
            for victim in victims:
                t_kill = time.time()
                os.killpg(procs[victim].pid, 9)
                procs[victim].wait()
                h.spin_for(down_s)
                log = workdir / f"{victim}.restart.log"
                procs[victim] = spawn(specs[victim].command(), log, header=True)
                t_restart = time.time()
                name = victim if victim == "recorder" else None
                h.spin_until(lambda: _published_since(rec[back[victim]], t_restart, name),
                             timeout_s=120, what=f"{victim} back")
                events[victim] = (t_kill, time.time())
                h.spin_for(after_s)
    finally:
        for proc in procs.values():
            stop_process(proc)
    return rec, events


def evaluate_kills(rec: dict, events: dict, band_ul_s: float = 0.1,
                   limits=None) -> list[KillRow]:
    """One :class:`KillRow` per victim (times in wall s; commands on their stamps)."""
    from microflu_plant.bench import load_bench
    lim = limits or load_bench(BENCH_FILE).limits
    ct = np.array([c[2] for c in rec["commands"]]) * 1e-9
    cu = np.array([c[1] for c in rec["commands"]])
    ft = np.array([f[0] for f in rec["flows"]])
    fq = trailing_mean(np.array([f[1] for f in rec["flows"]]), MEAN_SAMPLES)
    err = np.max(np.abs(fq - np.array(SETPOINTS_UL_S)), axis=1)
    names = list(events)
    rows = []
    for k, (victim, (t_kill, t_back)) in enumerate(events.items()):
        t_next = events[names[k + 1]][0] if k + 1 < len(names) else math.inf
        sel = (ct >= t_kill - 1.0) & (ct < t_next)
        du = np.abs(np.diff(cu[sel], axis=0)).max(axis=1)
        dt = np.diff(ct[sel])
        rate = float(np.max(du / np.maximum(dt, 1e-9))) if len(dt) else 0.0
        sp = [v for t, v in rec["setpoints"] if t_back <= t < t_next]
        diag = [t - t_kill for t, _, level in rec["diagnostics"]
                if t_kill <= t < t_next and level >= 1]
        rows.append(KillRow(
            victim, t_back - t_kill, _recovery(ft, err, t_back, t_next, band_ul_s),
            rate, lim.pressure_rate_max_pa_s, float(cu[sel].min()), float(cu[sel].max()),
            bool(sp) and all(np.allclose(v, SETPOINTS_UL_S) for v in sp),
            min(diag, default=math.inf)))
    return rows


def kill_table(rows: list[KillRow]) -> str:
    """The kill rows as a markdown table."""
    out = ["| killed (-9) | down (s) | back within 0.1 uL/s after restart (s) | max rate on "
           "stamps (kPa/s) | limit (kPa/s) | commands min / max (kPa) | setpoints kept | "
           "first WARN/ERROR after kill (s) |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.victim} | {r.down_s:.1f} | {r.recovery_s:.1f} | "
                   f"{r.max_rate_pa_s / 1e3:.1f} | {r.rate_limit_pa_s / 1e3:.0f} | "
                   f"{r.min_command_pa / 1e3:.1f} / {r.max_command_pa / 1e3:.1f} | "
                   f"{'yes' if r.setpoints_kept else 'NO'} | {r.diag_delay_s:.2f} |")
    return "\n".join(out)


if __name__ == "__main__":
    raise SystemExit(main())
