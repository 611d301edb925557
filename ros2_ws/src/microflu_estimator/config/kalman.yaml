# kalman_node parameters (the paper's simulation tuning, section "State observer")
# scripts/kalman.sh, or: ros2 run microflu_estimator kalman_node --ros-args --params-file config/kalman.yaml
# Explicit Q_KF diagonals replace the beta form of their block; the paper's real-rig tuning:
# q_flow_diag_m6_s2: [50.0e-20, 1.0e-20, 10.0e-20, 100.0e-20]   # Q_1..Q_3, Q_out
# q_pressure_diag: [10.0e+5, 10.0e+5, 10.0e+5, 10.0e+5, 1.0e+5, 1.0e+5, 1.0e+5, 1.0e+5, 1.0e+5]
/**:
  ros__parameters:
    sample_time_s: 0.1                   # s, = flow-meter period (plant sensor_rate_hz 10)
    beta: 1.0e-4                         # Q_Q = beta*diag(1,..,1,N^2)*1e-18, Q_P = beta*I*1e8
    r_diag_m6_s2: [1.0e-20, 1.0e-20, 1.0e-20] # (m^3/s)^2, R_KF = I*1e-20 (+-0.3 uL/s at 3 sigma)
    use_pressure_measurements: false     # flow_rates.effort as measurements (false: the paper's flows only)
    r_pressure_diag_pa2: [2500.0, 2500.0, 2500.0] # Pa^2, read-back noise (bench pressure_sensor.noise_std^2)
    adopt_regulator_models: true         # adopt models from regulator_model
    # q_flow_diag_m6_s2: []              # (m^3/s)^2, empty = beta form
    # q_pressure_diag: []                # Pa^2, (Pa/s^k)^2, empty = beta form
    initial_flow_variance_m6_s2: 1.0e-18 # (m^3/s)^2, P0 flows ((1 uL/s)^2)
    initial_pressure_variance: 1.0e+8    # Pa^2 / (Pa/s^k)^2, P0 pressures ((10 kPa)^2)
    measurement_timeout_warn_s: 0.5      # s wall without flow_rates -> WARN
    measurement_timeout_error_s: 2.0     # s wall without flow_rates -> ERROR
    startup_grace_s: 10.0                # s wall, start-up without flow_rates -> ERROR
    command_wait_s: 0.02                 # s wall; the experiment runner passes 1.0
    initial_command_pa: [0.0, 0.0, 0.0]  # Pa gauge, assumed until the first command
    flow_range_ul_s: 16.666666666666668  # uL/s, meter range (Flow Unit L: 1 mL/min)
    flow_tolerance_ul_s: 1.0             # uL/s, most negative plausible reading
    pressure_margin_pa: 30000.0          # Pa beyond the bench's limits -> read-back rejected
    nis_gate_quantile: 0.999999          # chi-square quantile of the NIS gate (1 = off)
    stamp_tolerance_s: 1.0               # s, |stamp - clock| accepted
    rejection_error_count: 10            # consecutive rejections -> ERROR, no estimate
    nis_resync_count: 6                  # innovation-only rejections -> re-synchronise (0 off)
    nis_window_samples: 50               # mean-NIS window -> re-synchronise (0 off)
