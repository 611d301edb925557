#!/usr/bin/env bash
# run_node.sh <node> [args...]                  a node of the graph (microflu_common.graph), e.g. mpc
# run_node.sh <package> <executable> [args...]  any installed executable
# `ros2 run` when the ROS 2 CLI is on PATH; otherwise exec the same installed
# executable directly, which is exactly what `ros2 run` does.  The command line
# comes from the one process launcher (microflu_experiments.process_graph).
set -euo pipefail
# shellcheck disable=SC1091
. "$(cd "$(dirname "$0")" && pwd)/env.sh"
if [ $# -lt 1 ]; then
  echo "usage: run_node.sh <node> | <package> <executable> [args...]" >&2
  exit 2
fi
out=()
while IFS= read -r word; do out+=("$word"); done \
  < <(python -m microflu_experiments.process_graph command -- "$1" "${2:-}" || echo "__failed__")
if [ "${#out[@]}" -lt 2 ] || [ "${out[-1]}" = "__failed__" ]; then
  exit 1     # process_graph said why on stderr
fi
shift "${out[0]}"
exec "${out[@]:1}" "$@"
