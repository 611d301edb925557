#!/usr/bin/env bash
# Live view of the running graph: flows vs setpoints (uL/s), commands vs
# regulator pressures (kPa): scripts/live.sh [extra --ros-args ...]
# A matplotlib window when there is a display; otherwise (or with
# -p output:=png) a PNG rewritten at every refresh, e.g.
#   scripts/live.sh -p output:=png -p png_path:=/tmp/live.png -p window_s:=30.0
# In a simulation add -p use_sim_time:=true (times are the message stamps either way).
# See config/live.yaml for the parameters; close the window or Ctrl-C to stop.
DIR="$(cd "$(dirname "$0")" && pwd)"
exec "$DIR/run_node.sh" microflu_experiments live --ros-args \
  --params-file "$DIR/../config/live.yaml" "$@"
