"""Shared helpers of the driver tests (test-only): the fake SDK on the path, a
probe node that commands and listens, journal reading, process start-up."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

FAKE_DIR = Path(__file__).resolve().parent
if str(FAKE_DIR) not in sys.path:
    sys.path.insert(0, str(FAKE_DIR))

import Fluigent.SDK as fake_sdk  # noqa: E402  (the fake, from FAKE_DIR)

assert getattr(fake_sdk, "IS_FAKE", False), f"expected the fake SDK, got {fake_sdk.__file__}"
rig = fake_sdk.fake_rig


def fake_env(config: dict) -> dict:
    """Environment for a subprocess that must import the fake SDK with ``config``."""
    env = os.environ.copy()
    env["PYTHONPATH"] = str(FAKE_DIR) + os.pathsep + env.get("PYTHONPATH", "")
    env["FAKE_FLUIGENT_CONFIG"] = json.dumps(config)
    return env


def read_journal(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def last_set_points(journal: list[dict]) -> dict[int, float]:
    out = {}
    for e in journal:
        if e["call"] == "fgt_set_pressure":
            out[e["index"]] = e["value"]
    return out


class Probe:
    """A node that publishes pressure commands at 10 Hz while ``command`` is set
    and records ``flow_rates`` and the driver's diagnostics."""

    def __init__(self, harness, line_names, name="probe"):
        from diagnostic_msgs.msg import DiagnosticArray
        from microflu_common import ros_edge as rc
        from rclpy.clock import Clock, ClockType
        from sensor_msgs.msg import JointState
        self.rc = rc
        self.node = harness.node(name)
        self.line_names = list(line_names)
        self.command = None
        self.flows: list = []
        self.diags: list = []
        self.pub = self.node.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        self.node.create_subscription(JointState, rc.FLOW_RATES, self.flows.append,
                                      rc.SENSOR_QOS)
        self.node.create_subscription(DiagnosticArray, rc.DIAGNOSTICS, self._on_diag, 10)
        self.node.create_timer(0.1, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_diag(self, msg):
        for s in msg.status:
            if s.name.endswith("fluigent"):
                level = int.from_bytes(s.level, "little") if isinstance(s.level, bytes) \
                    else int(s.level)
                self.diags.append((level, s.message, {kv.key: kv.value for kv in s.values}))

    def _tick(self):
        if self.command is not None:
            self.publish(self.command)

    def publish(self, values, names=None):
        msg = self.rc.joint_state(self.node.get_clock().now().to_msg(),
                                  self.line_names if names is None else names, effort=values)
        self.pub.publish(msg)

    def last_diag(self):
        return self.diags[-1] if self.diags else (None, "", {})
