# reference_node parameters: plays a profile of profiles.yaml into a controller
# scripts/reference.sh, or: ros2 run microflu_mpc reference_node --ros-args --params-file config/reference.yaml
# profile_file defaults to the installed profiles.yaml (scripts/reference.sh passes
# config/profiles.yaml).
# It sets <controller_node>'s flow_setpoints_ul_s (and pressure_max_pa if the profile has
# pressure_max) through <controller_node>/set_parameters, like `ros2 param set`.
/**:
  ros__parameters:
    # profile_file: ''
    profile_name: different_steps        # different_steps | equal_steps | triangle
    controller_node: mpc                 # mpc or pi
    ramp_update_period_s: 0.1            # s
    start_time_s: 0.0                    # s
    response_timeout_s: 5.0              # s
    lockstep: false
    sample_time_s: 0.1                   # s
    preview_steps: 0                     # steps
