"""
The parameters of ``recorder``: one table for the descriptors, the
per-value checks, the README section and ``config/recorder.yaml``.

Every parameter is read-only (structural: the bag is opened with them).  The
rules that tie several together (``wake_topics`` must be recorded topics,
``custom_data`` entries are ``key=value``) live in
:class:`microflu_experiments.recording.RecorderConfig`.  rclpy-free.
"""

from __future__ import annotations

from microflu_common.params import Param, ParamTable
from microflu_common.topics import (DIAGNOSTICS, FLOW_ESTIMATE, FLOW_RATES, FLOW_SETPOINTS,
                                    PARAMETER_EVENTS, PLANT_STATE, PRESSURE_COMMANDS,
                                    REGULATOR_MODEL, ROSOUT, SETPOINT_PREVIEW, STATE_ESTIMATE)

from .bag import COMPRESSIONS, DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S

#: the whole contract, in the order the recorder subscribes (and the bag lists) them
DEFAULT_TOPICS = [FLOW_RATES, PRESSURE_COMMANDS, PLANT_STATE, STATE_ESTIMATE, FLOW_ESTIMATE,
                  FLOW_SETPOINTS, SETPOINT_PREVIEW, REGULATOR_MODEL, DIAGNOSTICS, ROSOUT,
                  PARAMETER_EVENTS]
#: the end of a control step: the controller has answered
DEFAULT_WAKE_TOPICS = [PRESSURE_COMMANDS]

TABLE = ParamTable("recorder", (
    "recorder: records the project's topics into a rosbag2-layout MCAP bag\n"
    "As ros2 bag record -s mcap does; the parameters of every node it discovers go into the\n"
    "bag too (a snapshot through their parameter services), whenever it is started."), [
    Param("topics", "strs", DEFAULT_TOPICS, "-",
          "Topics to record (relative names resolve in the node namespace)", read_only=True,
          yaml_comment="relative names resolve in the node's namespace"),
    Param("bag_path", "str", "", "-",
          "Bag directory to create (must not exist); empty = "
          "<bag_root>/<bag_prefix>_<YYYY_MM_DD-HH_MM_SS>", read_only=True,
          yaml_comment="empty: <bag_root>/<bag_prefix>_<YYYY_MM_DD-HH_MM_SS>"),
    Param("bag_root", "str", ".", "-", "Folder of automatically named bags", read_only=True),
    Param("bag_prefix", "str", "microflu", "-", "Name prefix of automatically named bags",
          read_only=True),
    Param("chunk_size_bytes", "int", DEFAULT_CHUNK_SIZE, "bytes",
          "MCAP chunk size (uncompressed) at which a chunk is closed",
          range=(1024, 1 << 30), read_only=True,
          yaml_comment="bytes (uncompressed), rosbag2's MCAP default"),
    Param("compression", "str", "none", "-", "MCAP chunk compression", read_only=True,
          choices=tuple(COMPRESSIONS), yaml_comment=" | ".join(COMPRESSIONS)),
    Param("flush_period_s", "float", DEFAULT_FLUSH_PERIOD_S, "s",
          "Longest wall time a message waits in memory before its chunk is written: "
          "what a crash (kill -9) can lose", range=(0.01, 1.0), read_only=True,
          yaml_comment="s (wall): the most a kill -9 can lose"),
    Param("fsync", "bool", False, "-", "Also fsync the file at every flush (power-cut safety)",
          read_only=True, yaml_comment="fsync at every flush (power-cut safety)"),
    Param("qos_depth", "int", 100, "messages",
          "History depth of the recording subscriptions", range=(1, 100000), read_only=True,
          yaml_comment="messages, history of the recording subscriptions"),
    Param("discovery_period_s", "float", 0.5, "s",
          "Wall period of the check for new publishers", range=(0.05, 60.0), read_only=True,
          yaml_comment="s (wall), check for new publishers"),
    Param("wake_topics", "strs", DEFAULT_WAKE_TOPICS, "-",
          "Recorded topics whose messages start a batch (take everything queued): the end "
          "of a control step, so the recorder works while the loop is idle; [''] = on the "
          "idle timer only", read_only=True,
          yaml_comment="a message here (end of a control step) starts a batch"),
    Param("idle_drain_period_s", "float", 0.25, "s",
          "Longest wall time messages wait in the subscription queues when no wake-topic "
          "message comes; qos_depth / this bounds the rate per topic",
          range=(0.01, 1.0), read_only=True,
          yaml_comment="s (wall), batch at least this often without wake messages"),
    Param("custom_data", "strs", [], "-",
          "Entries 'key=value' stored in the bag metadata's custom_data", read_only=True,
          in_yaml=False, yaml_comment="e.g. ['experiment=steps', 'controller=mpc']"),
])
