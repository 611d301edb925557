# replay: republishes a bag with its original timing (like ros2 bag play)
# scripts/replay.sh, or: ros2 run microflu_experiments replay --ros-args --params-file config/replay.yaml
# E.g. to rerun the estimator offline against recorded flows.
/**:
  ros__parameters:
    bag_path: ''                         # required: scripts/replay.sh BAG passes it
    rate: 1.0                            # x real time
    start_offset_s: 0.0                  # s (bag time) skipped
    # topics: []                         # empty: every topic of the bag
    loop: false
    publish_clock: false                 # /clock = bag time (for use_sim_time nodes)
    clock_rate_hz: 100.0                 # Hz (wall)
    start_delay_s: 1.0                   # s (wall), for discovery
    # wait_for_topics: []                # e.g. ['/flow_rates']
    wait_timeout_s: 10.0                 # s (wall)
    exit_when_done: true
    progress_period_s: 5.0               # s (wall), 0: none
    qos_depth: 100                       # messages
