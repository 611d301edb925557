# plant_node: the simulated bench (full nonlinear model, noisy flow meters) in place
# scripts/plant.sh, or: ros2 run microflu_plant plant_node --ros-args --params-file config/plant.yaml
# of the regulators and flow meters; in sim mode it owns time (/clock) and, in
# lockstep, steps only when the loop has answered each sample.
/**:
  ros__parameters:
    sensor_rate_hz: 10.0                 # Hz, flow-meter sample rate (= controller sample time)
    noise_std_m3_s: 1.0e-10              # m^3/s, flow-meter noise (bench: 0.1 uL/s)
    seed: 0
    clock_mode: wall                     # wall | sim (publishes /clock; others use_sim_time)
    lockstep: true                       # sim: wait for the controller's answer each sample
    start_wait_s: 0.5                    # s (wall)
    min_listeners: 1                     # sim lockstep: flow_rates subscribers before time starts
    min_state_listeners: 0               # sim lockstep: plant_state subscribers before time starts
    # lockstep_ack_topics: []            # sim lockstep: also wait for these acks, e.g. [reference_ack]
    lockstep_timeout_s: 2.0              # s (wall)
    real_time_factor: 0.0                # sim: simulated s per wall s at most (1 = real time; 0 = no cap)
    sim_duration_s: 0.0                  # s
    max_substep_s: 0.02                  # s, integrator sub-step
    command_timeout_s: 0.5               # s (wall) without a command -> WARN, last command held
    initial_command_pa: [0.0, 0.0, 0.0]  # Pa gauge
