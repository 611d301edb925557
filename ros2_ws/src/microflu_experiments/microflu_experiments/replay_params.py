"""
The parameters of ``replay``: one table for the descriptors, the per-value
checks, the README section and ``config/replay.yaml``.

Every parameter is read-only: the bag is opened and the schedule set up with
them.  ``bag_path`` is required (``scripts/replay.sh BAG`` passes it).
rclpy-free.
"""

from __future__ import annotations

from microflu_common.params import Param, ParamTable

TABLE = ParamTable("replay", (
    "replay: republishes a bag with its original timing (like ros2 bag play)\n"
    "E.g. to rerun the estimator offline against recorded flows."), [
    Param("bag_path", "str", "", "-", "Bag directory or .mcap file to play", read_only=True,
          yaml_comment="required: scripts/replay.sh BAG passes it"),
    Param("rate", "float", 1.0, "-", "Playback speed factor (10 = ten times faster)",
          range=(1.0e-3, 1.0e4), read_only=True, yaml_comment="x real time"),
    Param("start_offset_s", "float", 0.0, "s", "Skip this many seconds of the bag (bag time)",
          range=(0.0, 1.0e9), read_only=True, yaml_comment="s (bag time) skipped"),
    Param("topics", "strs", [], "-", "Bag topics to play (fully qualified); empty = all",
          read_only=True, in_yaml=False, yaml_comment="empty: every topic of the bag"),
    Param("loop", "bool", False, "-", "Restart at the end", read_only=True),
    Param("publish_clock", "bool", False, "-", "Publish /clock with the bag time",
          read_only=True, yaml_comment="/clock = bag time (for use_sim_time nodes)"),
    Param("clock_rate_hz", "float", 100.0, "Hz", "Rate of /clock between messages (wall)",
          range=(0.1, 10000.0), read_only=True, yaml_comment="Hz (wall)"),
    Param("start_delay_s", "float", 1.0, "s", "Wall seconds to wait before playing (discovery)",
          range=(0.0, 3600.0), read_only=True, yaml_comment="s (wall), for discovery"),
    Param("wait_for_topics", "strs", [], "-",
          "Topics that must have a subscriber before playing", read_only=True, in_yaml=False,
          yaml_comment="e.g. ['/flow_rates']"),
    Param("wait_timeout_s", "float", 10.0, "s",
          "Longest wall wait for those subscribers; then play anyway (logged)",
          range=(0.0, 3600.0), read_only=True, yaml_comment="s (wall)"),
    Param("exit_when_done", "bool", True, "-",
          "Shut the node down after the last message (not with loop)", read_only=True),
    Param("progress_period_s", "float", 5.0, "s", "Wall seconds between progress lines "
          "(0 = none)", range=(0.0, 3600.0), read_only=True, yaml_comment="s (wall), 0: none"),
    Param("qos_depth", "int", 100, "messages", "History depth of the publishers",
          range=(1, 100000), read_only=True),
])
