# adaptive_node parameters: the paper's MPC with online identification of the regulator
# scripts/adaptive.sh, or: ros2 run microflu_mpc adaptive_node --ros-args --params-file config/adaptive.yaml
# models (microflu_mpc.adaptation): recursive least squares per line on the measured
# regulator pressures (flow_rates.effort), with forgetting, an excitation check, bounds on
# how far (relative to the bench file) and how fast the model moves, and a rebuild of the
# prediction model when it moved enough and is stable; the models go out on the latched
# regulator_model topic (the filter adopts them).  Every mpc_node parameter applies.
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
    adaptation_enabled: true
    adaptation_forgetting: 0.99
    adaptation_prior_covariance: 2.0
    adaptation_window_s: 2.0             # s
    adaptation_min_command_variation_pa: 200.0 # Pa
    adaptation_min_information: 0.001    # kPa^2
    adaptation_max_ratio: 10.0
    adaptation_max_ratio_gain: 1.5
    adaptation_max_rate_per_s: 5.0       # 1/s
    adaptation_rebuild_threshold: 0.05
    adaptation_min_rebuild_interval_s: 0.3 # s
    adaptation_estimate_gain: false
    adaptation_fit_tolerance_pa: 1000.0  # Pa
    adaptation_cautious_rate_fraction: 0.3
