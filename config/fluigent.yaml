# fluigent_node parameters (scripts/fluigent.sh; ros2 run microflu_fluigent_driver fluigent_node
# scripts/fluigent.sh, or: ros2 run microflu_fluigent_driver fluigent_node --ros-args --params-file config/fluigent.yaml
#   --ros-args --params-file config/fluigent.yaml -p bench_file:=config/bench.yaml)
# Line k of the bench file <-> SDK pressure channel pressure_channels[k] and SDK sensor
# channel sensor_channels[k] (indices as listed by fgt_get_pressureChannelsInfo /
# fgt_get_sensorChannelsInfo, i.e. the order of instrument_serials if given).
/**:
  ros__parameters:
    pressure_channels: [0, 1, 2]         # SDK pressure channel per line (read-only)
    sensor_channels: [0, 1, 2]           # SDK flow-unit channel per line (read-only)
    # instrument_serials: []             # e.g. [1234]: initialise only these, in this order
    # simulated_instruments: []          # e.g. ['LineUP:1001:0:c1,c2'] (config ints: vendor manual)
    regulation: pressure                 # pressure | vendor_flow (Fluigent's own loop, rig only)
    sensor_rate_hz: 10.0                 # Hz, read / publish / set-point rate (read-only)
    pressure_max_pa: 150000.0            # Pa gauge, hard maximum, also fgt_set_pressureLimit (read-only)
    pressure_min_pa: 0.0                 # Pa gauge, hard minimum (read-only)
    pressure_rate_max_pa_s: 100000.0     # Pa/s, set-point slope limit (also the watchdog ramp)
    watchdog_timeout_s: 0.5              # s without a valid command -> ramp to safe_pressure_pa
    safe_pressure_pa: 0.0                # Pa gauge, before the first command / watchdog / USB loss / exit
    reconnect_initial_s: 0.5             # s, first wait before reconnecting after a USB loss
    reconnect_max_s: 10.0                # s, longest wait between reconnect attempts
