"""
``reference_node``'s parameters.  This module is rclpy-free.

``profile_file`` defaults to '' = microflu_mpc's installed
``share/config/profiles.yaml`` (resolved by the node); ``controller_node`` is
relative (``mpc``), so a namespaced graph finds its own controller.
"""

from __future__ import annotations

from microflu_common.params import Param, ParamTable

TABLE = ParamTable(
    "reference",
    "reference_node parameters: plays a profile of profiles.yaml into a controller\n"
    "profile_file defaults to the installed profiles.yaml (scripts/reference.sh passes\n"
    "config/profiles.yaml).\n"
    "It sets <controller_node>'s flow_setpoints_ul_s (and pressure_max_pa if the profile has\n"
    "pressure_max) through <controller_node>/set_parameters, like `ros2 param set`.", [
        Param("profile_file", "str", "", "-",
              "Path of the setpoint profile YAML (times in s, flows in uL/s); '' = "
              "microflu_mpc's installed share/config/profiles.yaml", read_only=True,
              in_yaml=False),
        Param("profile_name", "str", "different_steps", "-",
              "Name of the profile to play (a key of profile_file)", read_only=True,
              yaml_comment="different_steps | equal_steps | triangle"),
        Param("controller_node", "str", "mpc", "-",
              "Controller whose flow_setpoints_ul_s is set (its <name>/set_parameters "
              "service), e.g. mpc or pi (relative: namespaces work), or /pi", read_only=True,
              yaml_comment="mpc or pi"),
        Param("ramp_update_period_s", "float", 0.1, "s",
              "ramp profiles: time between two setpoint updates (node clock)",
              range=(0.001, 60.0), read_only=True),
        Param("start_time_s", "float", 0.0, "s",
              "Node-clock time of profile time 0; if the controller's parameter service "
              "appears later, the profile starts when it does (with use_sim_time, 0.0 = the "
              "simulation start)", range=(0.0, 1.0e10), read_only=True),
        Param("response_timeout_s", "float", 5.0, "s",
              "Wall seconds to wait for the controller's answer before counting a request "
              "as failed", range=(0.01, 600.0)),
        Param("lockstep", "bool", False, "-",
              "Play in step with the controller (sim experiments): on its flow_setpoints for "
              "time t, set those due at t + sample_time_s and acknowledge on reference_ack",
              read_only=True),
        Param("sample_time_s", "float", 0.1, "s",
              "lockstep: the controller's sample time, the preview of one step",
              range=(1.0e-4, 60.0), read_only=True),
        Param("preview_steps", "int", 0, "steps",
              "Publish the setpoints of the coming controller steps on setpoint_preview, this "
              "many rows (>= the MPC's horizon + 1 for a full preview; the MPC reads it with "
              "use_preview); 0 = no preview", range=(0, 10000), read_only=True),
    ])
