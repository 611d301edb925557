"""
The controllers' state file: live changes kept across a crash, resumed
only from a dead predecessor and only recently, removed on a clean stop.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import yaml

from microflu_mpc.controller_state import ControllerState, state_path


class Clock:
    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_crashed_controllers_live_changes_are_resumed(tmp_path):
    path = state_path("/bench_a/mpc", 3, str(tmp_path))
    assert path == tmp_path / "microflu/controller_state/domain_3/bench_a__mpc.yaml"
    clock, dead = Clock(), _dead_pid()
    old = ControllerState(path, 60.0, clock, pid=dead)
    old.touch()
    assert not path.exists()                          # nothing changed live: no file
    old.save({"flow_setpoints_ul_s": (1.0, 2, 3.5), "alpha": 1e-6})
    old.save({"flow_max_ul_s": [math.inf, 4.0, 5.0], "resume_window_s": 5.0})
    clock.t += 20.0
    new = ControllerState(path, 60.0, clock)
    values, note = new.load({"flow_setpoints_ul_s", "alpha", "flow_max_ul_s"})
    assert values == {"flow_setpoints_ul_s": [1.0, 2, 3.5], "alpha": 1e-6,
                      "flow_max_ul_s": [math.inf, 4.0, 5.0]}
    assert note.startswith("resuming the live settings of the previous controller, gone "
                           "20.0 s ago without a clean stop")
    clock.t += 1.0
    new.touch()                                       # the new one keeps them alive
    kept = yaml.safe_load(path.read_text())
    assert kept["pid"] == os.getpid() and kept["alive_wall_s"] == clock.t
    assert kept["parameters"] == values
    new.remove()
    assert not path.exists() and ControllerState(path, 60.0, clock).load() == ({}, "")


def test_old_unreadable_or_living_owners_state_is_not_resumed(tmp_path):
    path = tmp_path / "s.yaml"
    clock = Clock()
    ControllerState(path, 60.0, clock, pid=_dead_pid()).save({"alpha": 2e-7})
    clock.t += 61.0
    values, note = ControllerState(path, 60.0, clock).load()
    assert values == {} and "older than resume_window_s = 60 s, not resumed" in note
    assert ControllerState(path, 0.0, Clock(1000.0)).load()[0] == {}     # 0 = never
    ControllerState(path, 60.0, clock, pid=1).save({"alpha": 2e-7})      # pid 1 is alive
    values, note = ControllerState(path, 60.0, clock, pid=2).load()
    assert values == {} and "still running: another controller of this name" in note
    path.write_text("parameters: [")
    values, note = ControllerState(path, 60.0, clock).load()
    assert values == {} and "unreadable" in note


def test_in_simulated_time_nothing_is_kept(tmp_path):
    state = ControllerState(None, 60.0, Clock())
    state.save({"alpha": 1e-6})
    state.touch()
    assert state.load() == ({}, "") and not any(tmp_path.iterdir())
    state.remove()
