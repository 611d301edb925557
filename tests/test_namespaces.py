"""Two simulated benches side by side on one ROS domain, each under its own
namespace through the one documented switch (``MICROFLU_NAMESPACE``: the
start scripts add ``-r __ns:=<ns> -r /clock:=<ns>/clock`` to every node,
:func:`microflu_experiments.process_graph.namespace_remaps`).

Per bench: ``plant.sh`` (simulated time, lockstep), ``pi.sh`` and
``reference.sh`` with its default, relative ``controller_node`` (issue 16
item 1: it must find ``<ns>/pi/set_parameters``, not ``/pi``).  Each bench
plays its own profile on its own clock: the setpoints its controller publishes
change exactly at that profile's breakpoints (a shared ``/clock`` would step
both loops on both plants' times), nothing is published on the global
``/clock``, and every process stops cleanly."""

from __future__ import annotations

import os
import subprocess

import numpy as np
from microflu_common import ros_edge as rc
from ros_harness import ROOT, RosHarness, stop_node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

BENCHES = {"/bench_a": ("different_steps", [(1.0, 2.0, 3.0), (3.0, 1.0, 2.0)], [0.0, 10.0]),
           "/bench_b": ("equal_steps", [(1.0, 1.0, 1.0), (2.0, 2.0, 2.0)], [0.0, 8.0])}
DURATION_S = 11.0


def _script(name: str, namespace: str, *args: str, log) -> subprocess.Popen:
    env = {**os.environ, "MICROFLU_NAMESPACE": namespace}
    return subprocess.Popen(["bash", str(ROOT / "scripts" / name), *args], stdout=log,
                            stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _changes(setpoints: dict) -> list:
    stamps = sorted(setpoints)
    values = [tuple(np.round(setpoints[s], 9)) for s in stamps]
    return [(stamps[0], values[0])] + [(s, v) for s, v, prev in
                                       zip(stamps[1:], values[1:], values) if v != prev]


def test_two_namespaced_sim_benches_keep_their_own_clock_and_controller(tmp_path):
    procs, logs = {}, {}
    try:
        with RosHarness() as h:
            probe = h.node("probe")
            setpoints = {ns: {} for ns in BENCHES}
            subs, global_clock = {}, []
            for ns in BENCHES:
                subs[ns] = probe.create_subscription(
                    JointState, f"{ns}/{rc.FLOW_SETPOINTS}",
                    lambda m, ns=ns: setpoints[ns].setdefault(
                        rc.stamp_to_ns(m.header.stamp), np.array(m.velocity) / rc.M3_S_PER_UL_S),
                    rc.COMMAND_QOS)
            probe.create_subscription(Clock, "/clock", global_clock.append, rc.CLOCK_QOS)
            for ns, (profile, _, _) in BENCHES.items():
                for node in ("reference", "pi", "plant"):
                    logs[ns + node] = open(tmp_path / f"{ns[1:]}_{node}.log", "w")
                procs[ns + "reference"] = _script(
                    "reference.sh", ns, "-p", "controller_node:=pi", "-p", "use_sim_time:=true",
                    "-p", "lockstep:=true", "-p", f"profile_name:={profile}",
                    log=logs[ns + "reference"])
                procs[ns + "pi"] = _script("pi.sh", ns, "-p", "use_sim_time:=true",
                                           log=logs[ns + "pi"])
            for ns in BENCHES:     # the plant starts time as soon as its loop exists
                h.spin_until(lambda ns=ns: subs[ns].get_publisher_count() > 0, timeout_s=60,
                             what=f"{ns}/pi's flow_setpoints publisher")
                procs[ns + "plant"] = _script(
                    "plant.sh", ns, "-p", "clock_mode:=sim", "-p",
                    f"sim_duration_s:={DURATION_S}", "-p", "start_wait_s:=1.0",
                    "-p", "lockstep_ack_topics:=[reference_ack]", log=logs[ns + "plant"])
            h.spin_until(lambda: all(s and max(s) >= (DURATION_S - 0.5) * 1e9
                                     for s in setpoints.values()),
                         timeout_s=90, what=f"{DURATION_S} s of both benches")
            clock_publishers = probe.count_publishers("/clock")
        codes = {name: stop_node(p) for name, p in procs.items()}
    finally:
        for p in procs.values():
            stop_node(p)
        for f in logs.values():
            f.close()
    text = {p.name: p.read_text() for p in tmp_path.glob("*.log")}
    assert set(codes.values()) == {0}, (codes, text)
    assert clock_publishers == 0 and not global_clock
    for ns, (_, played, times) in BENCHES.items():
        changes = [(s, v) for s, v in _changes(setpoints[ns]) if v != (0.0, 0.0, 0.0)]
        assert [v for _, v in changes] == played, (ns, changes)
        np.testing.assert_allclose([s * 1e-9 for s, _ in changes], times, atol=1e-9)
        stamps = np.array(sorted(setpoints[ns]))
        assert np.all(np.diff(stamps) == 100_000_000), ns     # one clock: every step once
        assert f"{ns}/pi/set_parameters found" in text[f"{ns[1:]}_reference.log"]
