"""Run microflu nodes inside pytest: a private rclpy context, an executor and
helpers to spin until something happened.  Also starts node executables as
separate processes, exactly as ``ros2 run`` (or the scripts) would, through the
product's one process launcher (:mod:`microflu_experiments.process_graph`)."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path
from typing import Callable

import rclpy
from microflu_experiments.process_graph import (executable_command, installed_executable,
                                                spawn, stop_process)
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
INSTALL = ROOT / "ros2_ws" / "install"


class RosHarness:
    """A private context with an executor; use as a context manager."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []

    def add(self, node_cls, *, parameters: dict | None = None, **kwargs) -> Node:
        params = [Parameter(k, value=v) for k, v in (parameters or {}).items()]
        node = node_cls(context=self.context, parameter_overrides=params, **kwargs)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def node(self, name: str) -> Node:
        node = Node(name, context=self.context)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float = 10.0,
                   what: str = "condition") -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "RosHarness":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def runner_domain_id() -> int:
    """A ROS domain for the experiment runner's graphs other than this test
    session's: nodes that tests keep alive in this process (harnesses,
    module fixtures) carry the names the runner waits to see leave.  Taken
    from 102..232 (test sessions use 1..100), free on this host if one is."""
    import os

    from microflu_common.domains import MAX_DOMAIN_ID, free_domain_id
    own = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    return free_domain_id(range(102, MAX_DOMAIN_ID + 1), own + os.getpid())


def executable(package: str, name: str) -> Path:
    """The installed executable ``name`` of ``package`` (RuntimeError if absent)."""
    return installed_executable(package, name)


def start_node(package: str, name: str, *ros_args: str, log: Path | None = None
               ) -> subprocess.Popen:
    """Start an installed node executable in its own process group."""
    return spawn(executable_command(package, name) + ["--ros-args", *ros_args], log)


def stop_node(proc: subprocess.Popen, sig=signal.SIGINT, timeout_s: float = 10.0) -> int:
    """Signal the process group of ``proc``, wait; SIGKILL after ``timeout_s``."""
    return stop_process(proc, sig, timeout_s)
