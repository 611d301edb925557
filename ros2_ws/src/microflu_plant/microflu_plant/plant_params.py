"""
The parameters of ``plant_node``: one table for the descriptors, the
per-value checks, the README section and ``config/plant.yaml``.

``bench_file`` (read-only, the bench YAML) is declared before the table,
by :func:`microflu_common.ros_edge.declare_bench_file`, because the
defaults below are read from that bench.  The lockstep parameters are those
of the protocol in :mod:`microflu_common.lockstep`.  rclpy-free.
"""

from __future__ import annotations

from microflu_common.params import FromBench, Param, ParamTable, PerLine

from .simulator import DEFAULT_MAX_SUBSTEP_S

CLOCK_MODES = ("wall", "sim")


def _bench_noise(bench) -> float:
    return bench.flowmeter_noise_std_m3_s


TABLE = ParamTable("plant", (
    "plant_node: the simulated bench (full nonlinear model, noisy flow meters) in place\n"
    "of the regulators and flow meters; in sim mode it owns time (/clock) and, in\n"
    "lockstep, steps only when the loop has answered each sample."), [
    Param("sensor_rate_hz", "float", 10.0, "Hz",
          "Flow-meter sample rate; also the lockstep period in sim mode",
          range=(0.1, 1000.0), read_only=True,
          yaml_comment="Hz, flow-meter sample rate (= controller sample time)"),
    Param("noise_std_m3_s", "float", FromBench(_bench_noise, "flow_meter.noise_std"), "m^3/s",
          "Standard deviation of the flow-meter noise; bench default",
          range=(0.0, 1.0e-6), yaml_comment="m^3/s, flow-meter noise (bench: 0.1 uL/s)"),
    Param("seed", "int", 0, "-", "Seed of the measurement noise",
          range=(0, 2**31 - 1), read_only=True),
    Param("clock_mode", "str", "wall", "-",
          "'wall': real time; 'sim': publish /clock and run as fast as the graph allows",
          read_only=True, choices=CLOCK_MODES,
          yaml_comment="wall | sim (publishes /clock; others use_sim_time)"),
    Param("lockstep", "bool", True, "-",
          "sim mode: wait for the command answering each measurement", read_only=True,
          yaml_comment="sim: wait for the controller's answer each sample"),
    Param("start_wait_s", "float", 0.5, "s",
          "sim lockstep: wall seconds to wait, once a controller is seen, for discovery to "
          "settle before time starts", range=(0.0, 60.0), read_only=True,
          yaml_comment="s (wall)"),
    Param("min_listeners", "int", 1, "-",
          "sim lockstep: subscribers of flow_rates required before time starts, e.g. 3 for "
          "the estimator, the MPC and a recorder", range=(1, 100), read_only=True,
          yaml_comment="sim lockstep: flow_rates subscribers before time starts"),
    Param("min_state_listeners", "int", 0, "-",
          "sim lockstep: subscribers of plant_state required before time starts (1 for a "
          "recorder)", range=(0, 100), read_only=True,
          yaml_comment="sim lockstep: plant_state subscribers before time starts"),
    Param("lockstep_ack_topics", "strs", [], "-",
          "sim lockstep: topics (std_msgs/Header) on which other nodes confirm they are "
          "done with sample t; the plant also waits for these, e.g. reference_ack",
          read_only=True, in_yaml=False,  # an empty list has no type in a ROS params file
          yaml_comment="sim lockstep: also wait for these acks, e.g. [reference_ack]"),
    Param("lockstep_timeout_s", "float", 2.0, "s",
          "sim mode: wall seconds to wait for a command before going on with the last one",
          range=(0.001, 60.0), yaml_comment="s (wall)"),
    Param("real_time_factor", "float", 0.0, "-",
          "sim mode: at most this many simulated seconds per wall second (1 = real time, "
          "e.g. to watch a lockstep run live); 0 = as fast as the graph allows",
          range=(0.0, 1.0e6),
          yaml_comment="sim: simulated s per wall s at most (1 = real time; 0 = no cap)"),
    Param("sim_duration_s", "float", 0.0, "s",
          "sim mode: stop stepping after this simulated time; 0 = run forever",
          range=(0.0, 1.0e7)),
    Param("max_substep_s", "float", DEFAULT_MAX_SUBSTEP_S, "s", "Longest integrator sub-step",
          range=(1.0e-5, 1.0), read_only=True, yaml_comment="s, integrator sub-step"),
    Param("command_timeout_s", "float", 0.5, "s",
          "Wall seconds without a pressure command (after the first) before the plant "
          "reports WARN at once (the controller died or hangs); it holds the last command, "
          "as the instruments do", range=(0.01, 3600.0), read_only=True,
          yaml_comment="s (wall) without a command -> WARN, last command held"),
    Param("initial_command_pa", "floats", PerLine(0.0), "Pa gauge",
          "Pressure references held until the first command arrives; one per line",
          per_line=True),
])
