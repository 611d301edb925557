"""The start scripts, as a user runs them: scripts/plant.sh (simulated time),
scripts/pi.sh and scripts/reference.sh as separate processes with the
params files of config/.  The setpoints pi_node publishes follow the profile,
and every process stops cleanly on SIGINT."""

from __future__ import annotations

import os
import subprocess

import numpy as np
from microflu_common import ros_edge as rc
from ros_harness import ROOT, RosHarness, stop_node
from sensor_msgs.msg import JointState


def _script(name: str, *args: str, log) -> subprocess.Popen:
    return subprocess.Popen(["bash", str(ROOT / "scripts" / name), *args], stdout=log,
                            stderr=subprocess.STDOUT, env=os.environ.copy(),
                            start_new_session=True)


def test_plant_pi_and_reference_scripts_play_a_profile(tmp_path):
    procs = {}
    logs = {name: open(tmp_path / f"{name}.log", "w") for name in ("plant", "pi", "reference")}
    try:
        with RosHarness() as h:
            probe = h.node("probe")
            setpoints = {}
            sub = probe.create_subscription(
                JointState, rc.FLOW_SETPOINTS,
                lambda m: setpoints.setdefault(rc.stamp_to_ns(m.header.stamp),
                                               np.array(m.velocity) / rc.M3_S_PER_UL_S),
                rc.COMMAND_QOS)
            # lockstep: the reference answers each controller step and the plant
            # waits for it, so the changes land exactly on their samples however
            # loaded the machine is (the timer mode is tested in test_reference_node)
            procs["reference"] = _script("reference.sh", "-p", "controller_node:=/pi",
                                         "-p", "use_sim_time:=true", "-p", "lockstep:=true",
                                         log=logs["reference"])
            procs["pi"] = _script("pi.sh", "-p", "use_sim_time:=true", log=logs["pi"])
            # the plant starts time as soon as the loop exists: listen first
            h.spin_until(lambda: sub.get_publisher_count() > 0, timeout_s=60,
                         what="pi_node's flow_setpoints publisher")
            procs["plant"] = _script("plant.sh", "-p", "clock_mode:=sim", "-p",
                                     "sim_duration_s:=21.0", "-p", "start_wait_s:=1.0",
                                     "-p", "lockstep_ack_topics:=[reference_ack]",
                                     log=logs["plant"])
            h.spin_until(lambda: setpoints and max(setpoints) >= 20_500_000_000,
                         timeout_s=90, what="21 s of simulated time through the scripts")
        codes = {name: stop_node(p) for name, p in procs.items()}
    finally:
        for p in procs.values():
            stop_node(p)
        for f in logs.values():
            f.close()
    text = {name: (tmp_path / f"{name}.log").read_text() for name in logs}
    assert codes == {"reference": 0, "pi": 0, "plant": 0}, text
    stamps = sorted(setpoints)
    values = [tuple(np.round(setpoints[s], 9)) for s in stamps]
    # the distinct setpoints in order, and the sim time each took effect
    changes = [(stamps[0], values[0])] + [(s, v) for s, v, prev in
                                          zip(stamps[1:], values[1:], values) if v != prev]
    played = [v for _, v in changes if v != (0.0, 0.0, 0.0)]
    assert played == [(1.0, 2.0, 3.0), (3.0, 1.0, 2.0), (2.0, 3.0, 1.0)], text["reference"]
    times = [s * 1e-9 for s, v in changes if v != (0.0, 0.0, 0.0)]
    np.testing.assert_allclose(times, [0.0, 10.0, 20.0], atol=1e-9)
    assert "profile time 0" in text["reference"]
