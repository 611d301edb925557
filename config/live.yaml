# live: flows vs setpoints and commands vs regulator pressures while the graph runs
# scripts/live.sh, or: ros2 run microflu_experiments live --ros-args --params-file config/live.yaml
# A matplotlib window (uL/s, kPa), or PNG frames rewritten in place without a display.
/**:
  ros__parameters:
    output: auto                         # auto | window | png
    png_path: live.png
    window_s: 60.0                       # s of the newest samples shown
    refresh_period_s: 0.5                # s (wall) between frames
    width_px: 1400                       # px
    height_px: 700                       # px
    qos_depth: 1000                      # messages queued while a frame is drawn
