#!/usr/bin/env bash
# Start the adaptive MPC (online regulator identification): scripts/adaptive.sh [extra --ros-args ...]
# e.g. scripts/adaptive.sh -p use_sim_time:=true   (with scripts/plant.sh -p clock_mode:=sim
#      and scripts/kalman.sh -p use_sim_time:=true)
DIR="$(cd "$(dirname "$0")" && pwd)"
exec "$DIR/run_node.sh" microflu_mpc adaptive_node --ros-args \
  --params-file "$DIR/../config/adaptive.yaml" -p bench_file:="$DIR/../config/bench.yaml" "$@"
