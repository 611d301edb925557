"""A ROS node for the driver's graph tests: publishes pressure commands (or,
for ``regulation:=vendor_flow``, flow setpoints) and records what
``fluigent_node`` publishes."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc


class Probe:
    """A node that publishes pressure commands at 10 Hz while ``command`` is set
    (flow setpoints, m^3/s, while ``setpoint`` is set) and records
    ``flow_rates`` and the driver's diagnostics."""

    def __init__(self, harness, line_names, name="probe"):
        self.node = harness.node(name)
        self.line_names = list(line_names)
        self.command = None
        self.setpoint = None
        self.flows: list = []
        self.diags: list = []
        self.pub = self.node.create_publisher(JointState, rc.PRESSURE_COMMANDS, rc.COMMAND_QOS)
        self.setpoint_pub = self.node.create_publisher(JointState, rc.FLOW_SETPOINTS,
                                                       rc.COMMAND_QOS)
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
        if self.setpoint is not None:
            self.setpoint_pub.publish(rc.joint_state(self.node.get_clock().now().to_msg(),
                                                     self.line_names, velocity=self.setpoint))

    def publish(self, values, names=None):
        msg = rc.joint_state(self.node.get_clock().now().to_msg(),
                             self.line_names if names is None else names, effort=values)
        self.pub.publish(msg)

    def last_diag(self):
        return self.diags[-1] if self.diags else (None, "", {})
