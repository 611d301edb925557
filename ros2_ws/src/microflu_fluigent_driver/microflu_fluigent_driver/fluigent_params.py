"""``fluigent_node``'s parameters: the one table (rclpy-free).

The node declares its descriptors from :data:`TABLE`
(``ros_edge.declare_table``) and checks every proposed value with it;
the rules that tie several parameters together (distinct channels, the safe
pressure inside the bounds, the reconnect back-off) live in
:class:`microflu_fluigent_driver.config.DriverConfig`.  ``config/fluigent.yaml``
is ``TABLE.yaml(values, bench=load_bench("config/bench.yaml"))``.
"""

from __future__ import annotations

from microflu_common.params import FromBench, Param, ParamTable

def _line_order(bench) -> list[int]:
    return list(range(bench.n_lines))


#: who closes the flow loop: the graph's controller (pressure commands) or the
#: instrument's firmware (flow setpoints, fgt_set_sensorRegulation; rig only)
REGULATIONS = ("pressure", "vendor_flow")

TABLE = ParamTable("fluigent", (
    "fluigent_node parameters (scripts/fluigent.sh; ros2 run microflu_fluigent_driver "
    "fluigent_node\n"
    "  --ros-args --params-file config/fluigent.yaml -p bench_file:=config/bench.yaml)\n"
    "Line k of the bench file <-> SDK pressure channel pressure_channels[k] and SDK sensor\n"
    "channel sensor_channels[k] (indices as listed by fgt_get_pressureChannelsInfo /\n"
    "fgt_get_sensorChannelsInfo, i.e. the order of instrument_serials if given)."), [
    Param("pressure_channels", "ints", FromBench(_line_order, "line order: 0, 1, ..."), "-",
          "SDK pressure channel index (order of fgt_get_pressureChannelsInfo) that drives "
          "each bench line, in line order; structural",
          read_only=True, per_line=True,
          yaml_comment="SDK pressure channel per line (read-only)"),
    Param("sensor_channels", "ints", FromBench(_line_order, "line order: 0, 1, ..."), "-",
          "SDK sensor channel index (order of fgt_get_sensorChannelsInfo) of the flow unit "
          "on each bench line, in line order; structural",
          read_only=True, per_line=True,
          yaml_comment="SDK flow-unit channel per line (read-only)"),
    Param("instrument_serials", "ints", [], "-",
          "Serial numbers of the instruments to initialise, in this order "
          "(fgt_init(serials)); empty: every detected instrument", read_only=True,
          in_yaml=False, yaml_comment="e.g. [1234]: initialise only these, in this order"),
    Param("simulated_instruments", "strs", [], "-",
          "Instruments the SDK should simulate (smoke test without hardware), each "
          "'TYPE:SERIAL:VERSION:c1,c2,...' passed to fgt_create_simulated_instr; empty: real "
          "instruments only", read_only=True, in_yaml=False,
          yaml_comment="e.g. ['LineUP:1001:0:c1,c2'] (config ints: vendor manual)"),
    Param("regulation", "str", "pressure", "-",
          "pressure: follow pressure_commands (MPC, PI); vendor_flow: the instrument's own "
          "flow loop (fgt_set_sensorRegulation) follows flow_setpoints -- the vendor "
          "baseline, rig only; structural", read_only=True, choices=REGULATIONS,
          yaml_comment="pressure | vendor_flow (Fluigent's own loop, rig only)"),
    Param("sensor_rate_hz", "float", 10.0, "Hz",
          "Read/publish/set-point rate; the MFCS refreshes its data about every 100 ms",
          range=(0.1, 1000.0), read_only=True,
          yaml_comment="Hz, read / publish / set-point rate (read-only)"),
    Param("pressure_max_pa", "float", 150000.0, "Pa",
          "Hard maximum of every pressure set point (gauge); commands above are clamped and "
          "counted; also programmed with fgt_set_pressureLimit (glass reservoirs: 150 kPa)",
          range=(0.0, 1.0e6), read_only=True,
          yaml_comment="Pa gauge, hard maximum, also fgt_set_pressureLimit (read-only)"),
    Param("pressure_min_pa", "float", 0.0, "Pa",
          "Hard minimum of every pressure set point (gauge)", range=(-1.0e5, 1.0e6),
          read_only=True, yaml_comment="Pa gauge, hard minimum (read-only)"),
    Param("pressure_rate_max_pa_s", "float",
          FromBench(lambda b: b.limits.pressure_rate_max_pa_s, "limits.pressure_rate_max"),
          "Pa/s", "Largest set-point slope, also for the watchdog ramp", range=(1.0, 1.0e7),
          yaml_comment="Pa/s, set-point slope limit (also the watchdog ramp)"),
    Param("watchdog_timeout_s", "float", 0.5, "s",
          "No valid pressure command for this long -> ramp to safe_pressure_pa and report "
          "ERROR", range=(0.01, 60.0),
          yaml_comment="s without a valid command -> ramp to safe_pressure_pa"),
    Param("safe_pressure_pa", "float", 0.0, "Pa",
          "Pressure (gauge) held before the first command, on watchdog, on a lost connection "
          "and at shutdown", range=(-1.0e5, 1.0e6), read_only=True,
          yaml_comment="Pa gauge, before the first command / watchdog / USB loss / exit"),
    Param("reconnect_initial_s", "float", 0.5, "s",
          "First wait before reconnecting after a USB loss; doubles each failure",
          range=(0.01, 60.0), read_only=True,
          yaml_comment="s, first wait before reconnecting after a USB loss"),
    Param("reconnect_max_s", "float", 10.0, "s",
          "Longest wait between reconnect attempts", range=(0.01, 3600.0), read_only=True,
          yaml_comment="s, longest wait between reconnect attempts"),
])
