# mpc_node parameters: the paper's MPC (section "MPC controller") and its tuning
# scripts/mpc.sh, or: ros2 run microflu_mpc mpc_node --ros-args --params-file config/mpc.yaml
# Cost scaling: tracking error in uL/s, moves dU in Pa; the paper's alpha = 1e-7 means that.
# The shared controller parameters have the same names and meaning as in pi.yaml, so an
# experiment swaps the controllers without other changes.  Per-line defaults follow the
# bench's line count (setpoints 0, flows >= 0, no upper flow bound); uncomment to override.
# Changing horizon, alpha, flow_bound_penalty or sample_time_s rebuilds the QP.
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
    loop_monitor_enabled: true
    loop_monitor_window_s: 4.0           # s
    loop_monitor_amplitude_ul_s: 0.3     # uL/s
    loop_monitor_crossings: 6
    loop_monitor_command_swing_pa: 3000.0 # Pa
    loop_monitor_growth_ratio: 3.0
    loop_monitor_settle_s: 3.0           # s
    loop_monitor_innovation_ratio: 25.0
    loop_monitor_reset: false
    fallback_enabled: false
    fallback_hold_s: 10.0                # s
    # fallback_kp_pa_s_m3: [5.0e+11, 8.5e+10, 5.0e+11] # Pa/(m^3/s)
    # fallback_ki_pa_m3: [2.5e+12, 1.5e+12, 2.5e+12] # Pa/m^3
    horizon: 10                          # steps
    alpha: 1.0e-7                        # (uL/s)^2/Pa^2
    flow_bound_penalty: 1000.0           # cost/(uL/s)
    offset_filter_time_s: 1.0            # s
    qp_solver: daqp                      # daqp | osqp
    use_preview: false
