# pi_node parameters: the PI baseline (paper, "Comparison with a classical controller")
# scripts/pi.sh, or: ros2 run microflu_mpc pi_node --ros-args --params-file config/pi.yaml
# One loop per line on the measured flow (flow_rates).
# The shared controller parameters have the same names and meaning as in mpc.yaml, so an
# experiment swaps the controllers without other changes.  A PI cannot hold a flow bound:
# it tracks the setpoint clipped to [flow_min_ul_s, flow_max_ul_s].  Gains are the paper's
# per line; the table default is the line-1 gains on every line.
# The PI reads flow_rates directly, so it screens each sample as the Kalman filter's
# measurement gate does (same rule and defaults as kalman.yaml's flow_range_ul_s,
# flow_tolerance_ul_s, stamp_tolerance_s): a rejected sample counts as missing.
/**:
  ros__parameters:
    # flow_setpoints_ul_s: [0.0, 0.0, 0.0] # uL/s
    pressure_min_pa: 0.0                 # Pa gauge
    pressure_max_pa: 150000.0            # Pa gauge
    pressure_rate_max_pa_s: 100000.0     # Pa/s
    # flow_min_ul_s: [0.0, 0.0, 0.0]     # uL/s
    # flow_max_ul_s: [.inf, .inf, .inf]  # uL/s
    sample_time_s: 0.1                   # s
    stale_periods_warn: 3.0              # periods
    stale_periods_error: 10.0            # periods
    resume_window_s: 60.0                # s
    kp_pa_s_m3: [5.0e+11, 8.5e+10, 5.0e+11] # Pa/(m^3/s)
    ki_pa_m3: [2.5e+12, 1.5e+12, 2.5e+12] # Pa/m^3
    flow_range_ul_s: 16.7                # uL/s, meter range (Flow Unit L: 1 mL/min)
    flow_tolerance_ul_s: 2.0             # uL/s, most negative plausible reading
    stamp_tolerance_s: 1.0               # s, |stamp - clock| accepted
