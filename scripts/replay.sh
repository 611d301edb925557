#!/usr/bin/env bash
# Replay a bag on its original topics: scripts/replay.sh BAG [extra --ros-args ...]
# e.g. scripts/replay.sh bags/run1 -p rate:=10.0 -p topics:="['/flow_rates','/pressure_commands']"
#      scripts/replay.sh bags/run1 -p publish_clock:=true -p loop:=true
set -euo pipefail
DIR="$(cd "$(dirname "$0")" && pwd)"
if [ $# -lt 1 ] || [ "${1#-}" != "$1" ]; then
  echo "usage: scripts/replay.sh BAG [-p rate:=10.0 -p start_offset_s:=0.0 -p loop:=true" \
       "-p publish_clock:=true -p topics:=\"['/flow_rates']\" ...]" >&2
  exit 2
fi
bag="$1"; shift
exec "$DIR/run_node.sh" microflu_experiments replay --ros-args \
  --params-file "$DIR/../config/replay.yaml" -p bag_path:="$bag" "$@"
