# recorder: records the project's topics into a rosbag2-layout MCAP bag
# scripts/recorder.sh, or: ros2 run microflu_experiments recorder --ros-args --params-file config/recorder.yaml
# As ros2 bag record -s mcap does; the parameters of every node it discovers go into the
# bag too (a snapshot through their parameter services), whenever it is started.
/**:
  ros__parameters:
    topics: [flow_rates, pressure_commands, plant_state, state_estimate, flow_estimate, flow_setpoints, setpoint_preview, regulator_model, /diagnostics, /rosout, /parameter_events] # relative names resolve in the node's namespace
    bag_path: ''                         # empty: <bag_root>/<bag_prefix>_<YYYY_MM_DD-HH_MM_SS>
    bag_root: .
    bag_prefix: microflu
    chunk_size_bytes: 786432             # bytes (uncompressed), rosbag2's MCAP default
    compression: none                    # none | lz4 | zstd
    flush_period_s: 0.5                  # s (wall): the most a kill -9 can lose
    fsync: false                         # fsync at every flush (power-cut safety)
    qos_depth: 100                       # messages, history of the recording subscriptions
    discovery_period_s: 0.5              # s (wall), check for new publishers
    wake_topics: [pressure_commands]     # a message here (end of a control step) starts a batch
    idle_drain_period_s: 0.25            # s (wall), batch at least this often without wake messages
    # custom_data: []                    # e.g. ['experiment=steps', 'controller=mpc']
