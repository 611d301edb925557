"""A node that only subscribes, killed with SIGKILL, shows on /diagnostics
(issue 15): the plant watches the other nodes' liveliness beacons
(:mod:`microflu_common.liveliness`).

The plant (wall clock) and the recorder as processes started from the graph
description, as ``scripts/fault_campaign.py --no-readings`` starts them; the
recorder is killed with SIGKILL: the plant's status goes WARN naming
``/recorder`` (within the beacon's 0.5 s lease; asserted with a generous
bound only, well under the 20 s the DDS participant lease took before); the
recorder restarted with the same command line clears it; a clean stop
(SIGINT) of the restarted one is no loss.
"""

from __future__ import annotations

import os
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from microflu_common import ros_edge as rc
from microflu_experiments.process_graph import spawn, stop_process
from ros_harness import ROOT, RosHarness

sys.path.insert(0, str(ROOT / "scripts"))
import fault_campaign as fc  # noqa: E402

LOST = "/recorder lost"


def _plant_statuses(rec: list):
    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == "plant: simulated bench":      # not its topic statuses
                rec.append((time.monotonic(), int.from_bytes(s.level, "little"), s.message,
                            {v.key: v.value for v in s.values}))
    return on_diag


def _since(rec: list, t: float) -> list:
    return [r for r in rec if r[0] >= t]


@pytest.mark.slow
def test_a_killed_recorder_is_reported_by_name_and_cleared_by_its_restart(tmp_path):
    specs = fc._specs(tmp_path)
    rec: list = []
    procs = {}
    try:
        with RosHarness() as h:
            probe = h.node("liveliness_probe")
            probe.create_subscription(DiagnosticArray, rc.DIAGNOSTICS, _plant_statuses(rec), 100)
            for name in ("recorder", "plant"):
                procs[name] = spawn(specs[name].command(), tmp_path / f"{name}.log", header=True)
            h.spin_until(lambda: any("/recorder" in r[3].get("peers_alive", "") for r in rec),
                         timeout_s=60, what="the plant watching the recorder")
            t_kill = time.monotonic()
            os.killpg(procs["recorder"].pid, 9)
            procs["recorder"].wait()
            h.spin_until(lambda: any(LOST in r[2] for r in _since(rec, t_kill)),
                         timeout_s=10, what="the plant's WARN naming the recorder")
            first = next(r for r in _since(rec, t_kill) if LOST in r[2])
            print(f"\nplant WARN \"{first[2]}\" {first[0] - t_kill:.2f} s after the kill")
            assert first[1] == rc.WARN[0], first
            assert first[0] - t_kill < 5.0, first          # generous: the lease is 0.5 s
            assert "killed, frozen or cut off" in first[2]

            procs["recorder"] = spawn(specs["recorder"].command(),
                                      tmp_path / "recorder.restart.log", header=True)
            t_restart = time.monotonic()
            h.spin_until(lambda: any(LOST not in r[2] and "/recorder" in r[3]["peers_alive"]
                                     for r in _since(rec, t_restart)),
                         timeout_s=60, what="the restarted recorder clearing the WARN")
            assert stop_process(procs.pop("recorder")) == 0
            t_stop = time.monotonic()
            h.spin_for(2.5)               # a clean stop is no loss
            after = _since(rec, t_stop)
            assert after and not any(LOST in r[2] for r in after), after[-1]
            assert all(r[3]["peers_lost"] == "1" for r in after), after[-1]
    finally:
        for proc in procs.values():
            stop_process(proc)
    for log in tmp_path.glob("*.log"):
        assert "incompatible QoS" not in log.read_text(), log.name
