# excitation_node parameters: the open-loop identification experiment (issue 12)
# scripts/excitation.sh, or: ros2 run microflu_experiments excitation --ros-args --params-file config/excitation.yaml
# Multi-level steps, then a PRBS around operating points, then the safe pressure;
# published on pressure_commands in place of a controller, recorded with the bench's
# flows and regulator pressures, and fitted with identify_fit.  The node reports done on
# /diagnostics and exits 0 once the schedule is played.
/**:
  ros__parameters:
    sample_time_s: 0.1                   # s
    pressure_min_pa: 0.0                 # Pa gauge
    pressure_max_pa: 150000.0            # Pa gauge
    pressure_rate_max_pa_s: 100000.0     # Pa/s
    step_levels_pa: [0.0, 28000.0, 56000.0, 84000.0, 112000.0, 140000.0] # Pa
    hold_s: 3.0                          # s
    step_cycles: 2
    operating_points_pa: [40000.0, 100000.0] # Pa
    prbs_amplitude_pa: 10000.0           # Pa
    prbs_switch_s: 0.1                   # s
    prbs_duration_s: 20.0                # s
    mode: together
    safe_pressure_pa: 0.0                # Pa gauge
    seed: 0
    lockstep: false
    exit_when_done: true
