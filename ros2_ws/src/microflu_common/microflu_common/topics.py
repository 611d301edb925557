"""
The topic contract: every topic name of the graph, written once.

Relative names (namespaces work) except ``/diagnostics`` and ``/clock``.  The
hydraulic-electric analogy maps onto ``sensor_msgs/JointState``: flow is
``velocity``, pressure is ``effort``; ``name`` holds the bench's line names.
SI units, gauge pressures.  ``TOPICS`` is the table the README, the recorder's
defaults and the bag readers use; ``qos`` names a profile of
:mod:`microflu_common.ros_edge` (``sensor``, ``command``, ``clock``,
``default``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FLOW_RATES = "flow_rates"
PRESSURE_COMMANDS = "pressure_commands"
PLANT_STATE = "plant_state"
STATE_ESTIMATE = "state_estimate"
FLOW_ESTIMATE = "flow_estimate"
FLOW_SETPOINTS = "flow_setpoints"
#: std_msgs/Float64MultiArray: the setpoints of the coming controller steps
#: (microflu_mpc.preview describes the layout)
SETPOINT_PREVIEW = "setpoint_preview"
#: std_msgs/Header stamped t: "my work for sample t is done" (sim lockstep)
REFERENCE_ACK = "reference_ack"
#: std_msgs/Float64MultiArray: identified regulator models, see
#: :mod:`microflu_common.regulator_model`
REGULATOR_MODEL = "regulator_model"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"
PARAMETER_EVENTS = "/parameter_events"
#: every node's log lines (rcl_interfaces/msg/Log, latched)
ROSOUT = "/rosout"
#: ``header.frame_id`` of a ``state_estimate`` / ``flow_estimate`` made
#: without its measurement (rejected by the filter's gate, predicted over):
#: nothing downstream uses that stamp's raw reading
REJECTED_FRAME_ID = "measurement_rejected"


@dataclass(frozen=True)
class Topic:
    name: str
    type: str
    content: str
    qos: str


TOPICS: tuple[Topic, ...] = (
    Topic(FLOW_RATES, "sensor_msgs/msg/JointState",
          "header stamp = measurement time; `velocity` = line flows (m³/s); `effort` = "
          "regulator pressures (Pa gauge) where known; `position` = the set points the "
          "regulators held over the interval that ends at the sample (Pa gauge, after the "
          "actuator's envelope: what was applied, not what was asked), empty where unknown",
          "sensor"),
    Topic(PRESSURE_COMMANDS, "sensor_msgs/msg/JointState",
          "`effort` = pressure references (Pa gauge); stamp = controller clock", "command"),
    Topic(STATE_ESTIMATE, "sensor_msgs/msg/JointState",
          "`name` = simplified-model state names, `position` = estimate (SI), `velocity` = "
          "its standard deviation, `effort` = the set points its measurement said the "
          "regulators held (`flow_rates.position`, line order, Pa gauge; empty if not "
          "reported); stamp = measurement's", "command"),
    Topic(FLOW_ESTIMATE, "sensor_msgs/msg/JointState", "as `flow_rates`, from the filter",
          "command"),
    Topic(FLOW_SETPOINTS, "sensor_msgs/msg/JointState",
          "`velocity` = setpoints being tracked (m³/s)", "command"),
    Topic(SETPOINT_PREVIEW, "std_msgs/msg/Float64MultiArray",
          "reference with `preview_steps` > 0: the setpoints of the coming controller "
          "steps, a row `[t (node-clock s), q_1 .. q_n (m³/s)]` per step "
          "(layout: `microflu_mpc.preview`)", "command"),
    Topic(PLANT_STATE, "sensor_msgs/msg/JointState",
          "simulator only: full-model state names and true values (`position`)", "command"),
    Topic(REFERENCE_ACK, "std_msgs/msg/Header",
          "sim lockstep only: the reference has set the setpoints of the step stamped t",
          "command"),
    Topic(REGULATOR_MODEL, "std_msgs/msg/Float64MultiArray",
          "online-identified regulator model per line: rows `[gain, c1_s, c2_s2, c3_s3]` "
          "(see `microflu_common.regulator_model`); latched", "latched"),
    Topic(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "each node's health, ~1 Hz",
          "default"),
    Topic(CLOCK, "rosgraph_msgs/msg/Clock", "simulated time (plant in sim mode)", "clock"),
)

#: the per-line JointState topics (bag readers, analysis)
JOINT_TOPICS: tuple[str, ...] = tuple(t.name for t in TOPICS
                                      if t.type == "sensor_msgs/msg/JointState")


def applied_setpoints(position, n: int):
    """
    The set points a ``flow_rates`` message says the regulators held (its
    ``position``, Pa gauge): ``n`` finite values as an array, else None (not
    reported: an older bag, a driver that does not know them).

    >>> applied_setpoints([1.0, 2.0], 2).tolist(), applied_setpoints([], 2)
    ([1.0, 2.0], None)
    >>> applied_setpoints([1.0, float("nan")], 2) is None
    True
    """
    u = np.asarray(position, dtype=float)
    return u if u.shape == (n,) and np.isfinite(u).all() else None


def topic(name: str) -> Topic:
    """
    The :class:`Topic` entry of ``name``.

    Raises
    ------
    KeyError
        ``name`` is not a topic of the contract; the message lists them.

    """
    for t in TOPICS:
        if t.name == name:
            return t
    raise KeyError(f"unknown topic '{name}'; the contract has {[t.name for t in TOPICS]}")
