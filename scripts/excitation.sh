#!/usr/bin/env bash
# Start the identification excitation (open loop on pressure_commands):
#   scripts/excitation.sh [extra --ros-args ...]
# e.g. scripts/excitation.sh -p mode:=one_at_a_time   (on the rig, after scripts/fluigent.sh
# and scripts/recorder.sh); in simulation scripts/identify.sh starts it with lockstep:=true.
DIR="$(cd "$(dirname "$0")" && pwd)"
exec "$DIR/run_node.sh" microflu_experiments excitation --ros-args \
  --params-file "$DIR/../config/excitation.yaml" -p bench_file:="$DIR/../config/bench.yaml" "$@"
