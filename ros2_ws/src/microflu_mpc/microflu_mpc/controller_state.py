"""
A controller's live settings kept across a crash: a small state file.

What a person or the reference node changed through the parameter services
(setpoints, limits, tuning) lives only in the controller process.  So that a
controller killed mid-run (kill -9, a crash, an OOM kill) and started again
carries on where it was, every accepted live change is written to a state
file (atomically: written aside, then renamed), the file is touched once a
second while the node runs, and it is removed when the node is destroyed
(a clean stop, the end of an experiment, a test).  A controller starting
finds a file only if its predecessor died; it resumes those values (over its
params file and command line, which the predecessor had already been started
with) when

* the file was last touched less than ``resume_window_s`` ago (wall clock; 0
  = never resume), so a crash yesterday does not steer today's run, and
* the process that wrote it is gone (a second controller of the same name
  alive on the same domain is a different problem: not resumed, said so).

Why a file rather than the reference node re-asserting what it sent: it
also keeps what a person set with ``ros2 param set`` when no reference node
runs, it is in force before the first command (no step with the default
setpoints while a re-assert is on its way), and it needs no other node.

Only on the wall clock: a controller with ``use_sim_time`` (a simulated
experiment) keeps no file and resumes nothing, so a simulated run always
starts from its params and stays reproducible, whatever a previous run on
the same domain left behind.

The file is ``$ROS_HOME/microflu/controller_state/domain_<id>/<node>.yaml``
(``ROS_HOME`` defaults to ``~/.ros``, as for ROS logs), keyed by ROS domain
and fully qualified node name, so benches in other namespaces or domains
never share one.  This module is rclpy-free.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable

import yaml


def state_path(node_fqn: str, domain_id: int, ros_home: str | None = None) -> Path:
    """
    Where the controller ``node_fqn`` (e.g. ``/bench_a/mpc``) on
    ``domain_id`` keeps its state.

    >>> state_path("/bench_a/mpc", 7, "/tmp/rh").as_posix()
    '/tmp/rh/microflu/controller_state/domain_7/bench_a__mpc.yaml'
    """
    home = ros_home or os.environ.get("ROS_HOME") or os.path.expanduser("~/.ros")
    name = node_fqn.strip("/").replace("/", "__") or "controller"
    return Path(home) / "microflu" / "controller_state" / f"domain_{domain_id}" / f"{name}.yaml"


def _plain(value):
    """A parameter value as YAML writes it (arrays as lists of floats)."""
    if isinstance(value, (str, bool, int, float)):
        return value
    return [v if isinstance(v, (str, bool, int)) else float(v) for v in value]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class ControllerState:
    """
    The state file of one controller.

    Parameters
    ----------
    path : Path or None
        None: no state kept (simulated time).
    resume_window_s : float
        Resume a predecessor's values only if it was alive this recently (s).
    clock : callable
        Wall time in s (tests pass their own).
    pid : int
        This process (default ``os.getpid()``).

    Attributes
    ----------
    live : dict
        The live changes of this run (name -> value), as saved.

    """

    def __init__(self, path: Path | None, resume_window_s: float,
                 clock: Callable[[], float] = time.time, pid: int | None = None):
        self.path = None if path is None else Path(path)
        self.resume_window_s, self.clock = float(resume_window_s), clock
        self.pid = os.getpid() if pid is None else pid
        self.live: dict = {}

    def load(self, names=None) -> tuple[dict, str]:
        """
        The predecessor's live values to resume (those in ``names`` if
        given, never ``resume_window_s``) and a sentence saying what was found
        (``({}, '')`` if there is no file).  An unreadable file is not resumed
        (the sentence says why).
        """
        if self.path is None or not self.path.exists():
            return {}, ""
        try:
            data = yaml.safe_load(self.path.read_text()) or {}
            values, seen, pid = dict(data["parameters"]), float(data["alive_wall_s"]), int(
                data["pid"])
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            return {}, f"state file {self.path} unreadable ({exc!r}): not resumed"
        age = self.clock() - seen
        if pid != self.pid and _alive(pid):
            return {}, (f"state file {self.path} belongs to process {pid}, still running: "
                        f"another controller of this name on this domain? not resumed")
        if not 0 < self.resume_window_s or age > self.resume_window_s:
            return {}, (f"state file {self.path} of a controller gone {age:.0f} s ago: older "
                        f"than resume_window_s = {self.resume_window_s:g} s, not resumed")
        self.live = {k: v for k, v in values.items() if k != "resume_window_s"
                     and (names is None or k in names)}
        values = self.live
        return dict(values), (f"resuming the live settings of the previous controller, gone "
                              f"{age:.1f} s ago without a clean stop ({self.path}): "
                              + ", ".join(f"{k}={v}" for k, v in sorted(values.items())))

    def save(self, changes: dict) -> None:
        """
        Record accepted live ``changes`` (name -> plain value) and write
        the file (atomically).
        """
        self.live.update({k: _plain(v) for k, v in changes.items()})
        if self.path is not None:
            self._write()

    def touch(self) -> None:
        """Mark this controller alive now (only once there is something kept)."""
        if self.live and self.path is not None:
            self._write()

    def remove(self) -> None:
        """A clean stop: nothing to resume."""
        self.live = {}
        if self.path is not None:
            self.path.unlink(missing_ok=True)

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(f".{self.pid}.tmp")
        tmp.write_text(yaml.safe_dump({"pid": self.pid, "alive_wall_s": self.clock(),
                                       "parameters": self.live}, sort_keys=True))
        os.replace(tmp, self.path)
