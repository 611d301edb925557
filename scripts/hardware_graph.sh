#!/usr/bin/env bash
# The hardware graph, started node by node as on the lab bench, in the order of the graph
# description (python -m microflu_common.graph start hardware); with the MPC:
#   1. fluigent  (scripts/fluigent.sh: owns the Fluigent SDK session; holds the safe
#                 pressure until the first command; must come up before anything else)
#   2. kalman    (scripts/kalman.sh: state estimate from flow_rates + pressure_commands)
#   3. mpc       (scripts/mpc.sh: pressure_commands from the estimate)
#   4. recorder  (scripts/recorder.sh: MCAP bag of every topic, in the run folder)
# Wall clock throughout (no use_sim_time): this is the real bench.
#
# Usage: scripts/hardware_graph.sh [--controller mpc|pi | --identification [--no-fit]]
#                                  [--no-recorder] [--run-dir DIR]
#   --controller picks the controller of the graph (default mpc; pi runs without the filter).
#   --identification runs the rig's identification experiment instead: fluigent, recorder,
#     then excitation (scripts/excitation.sh: open-loop steps and PRBS on pressure_commands,
#     config/excitation.yaml); when the excitation has played its schedule the graph stops
#     and identify_fit fits the bag against config/bench.yaml into DIR/identified
#     (bench_identified.yaml, identification_report.md, validation.png); --no-fit skips that.
#   Extra --ros-args per node (whitespace-separated words) in <NODE>_ARGS: FLUIGENT_ARGS,
#   KALMAN_ARGS, MPC_ARGS, PI_ARGS, RECORDER_ARGS, e.g.
#     MPC_ARGS='-p flow_setpoints_ul_s:=[1.0,2.0,3.0]' scripts/hardware_graph.sh
#   Logs go to DIR/<node>.log and to the console with a [node] prefix; DIR defaults to
#   results/hardware/<date-time>, and the recorder writes its bag there too.
#
# Ctrl-C or SIGTERM stops the driver first (every pressure to the safe value, fgt_close),
# then the controller, the estimator and last the recorder, so the bag holds the shutdown.
# If a node exits by itself (e.g. the driver finds no SDK or no instrument), the others are
# stopped the same way and the script exits non-zero.
set -uo pipefail
DIR="$(cd "$(dirname "$0")" && pwd)"
ROOT="$(cd "$DIR/.." && pwd)"
with_recorder=1
run_dir=""
controller=mpc
identification=0
fit=1
while [ $# -gt 0 ]; do
  case "$1" in
    --no-recorder) with_recorder=0 ;;
    --run-dir) run_dir="${2:?--run-dir needs a folder}"; shift ;;
    --controller) controller="${2:?--controller needs a name}"; shift ;;
    --identification) identification=1 ;;
    --no-fit) fit=0 ;;
    -h|--help) sed -n '2,28p' "$0"; exit 0 ;;
    *) echo "hardware_graph: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done
# shellcheck disable=SC1091
. "$DIR/env.sh"

# the graph description: start order (name, role, ready line) and stop order
graph_args=(hardware --controller "$controller")
if [ "$identification" = 1 ]; then
  if [ "$with_recorder" = 0 ]; then
    echo "hardware_graph: --identification needs the recorder (the fit reads its bag)" >&2
    exit 2
  fi
  graph_args=(identification)
  # the excitation ends the experiment: it exits 0 once its schedule is played
  EXCITATION_ARGS="-p exit_when_done:=true ${EXCITATION_ARGS:-}"
fi
[ "$with_recorder" = 0 ] && graph_args+=(--no-recorder)
starts="$(python -m microflu_common.graph start "${graph_args[@]}")" || exit 2
stops="$(python -m microflu_common.graph stop "${graph_args[@]}")" || exit 2
names=(); roles=(); ready=()
while IFS=$'\t' read -r n r l; do names+=("$n"); roles+=("$r"); ready+=("$l"); done <<< "$starts"
mapfile -t stop_order <<< "$stops"

run_dir="${run_dir:-$ROOT/results/hardware/$(date +%Y%m%d-%H%M%S)}"
mkdir -p "$run_dir" || exit 2
for s in "${names[@]}"; do
  if [ ! -x "$DIR/$s.sh" ]; then
    echo "hardware_graph: $DIR/$s.sh is missing" >&2
    exit 2
  fi
done

# Every node in its own session (setsid), so the terminal's Ctrl-C reaches only this
# script, which then stops the nodes in a safe order.  Node output goes to its log file;
# the console shows it through one `tail -F` per log, with a [node] prefix.
declare -A pid=()
order=()
stopping=0
detach=(); command -v setsid >/dev/null 2>&1 && detach=(setsid)

start() {  # start <name> <extra-args-variable>
  local name="$1" words=()
  read -r -a words <<< "${!2:-}"
  : >> "$run_dir/$name.log"
  "${detach[@]}" "$DIR/$name.sh" "${words[@]}" >> "$run_dir/$name.log" 2>&1 < /dev/null &
  pid[$name]=$!
  order+=("$name")
  tail -n +1 -F --pid=$$ "$run_dir/$name.log" 2>/dev/null | sed -u "s/^/[$name] /" &
  echo "[hardware_graph] started $name (pid ${pid[$name]}, log $run_dir/$name.log)"
}

alive() { kill -0 "${pid[$1]}" 2>/dev/null; }

stop_all() {
  stopping=1
  local name
  for name in "${stop_order[@]}"; do
    [ -n "${pid[$name]:-}" ] || continue
    alive "$name" || continue
    echo "[hardware_graph] stopping $name"
    kill -INT -- "-${pid[$name]}" 2>/dev/null || kill -INT "${pid[$name]}" 2>/dev/null
    for _ in $(seq 100); do alive "$name" || break; sleep 0.1; done
    if alive "$name"; then
      echo "[hardware_graph] $name did not stop within 10 s: killing it" >&2
      kill -KILL -- "-${pid[$name]}" 2>/dev/null || kill -KILL "${pid[$name]}" 2>/dev/null
    fi
    wait "${pid[$name]}" 2>/dev/null
  done
}

on_signal() { echo "[hardware_graph] stop requested"; stop_all; exit 0; }
trap on_signal INT TERM

wait_for_line() {  # wait_for_line <name> <pattern> <seconds>
  local name="$1" pattern="$2" deadline=$((SECONDS + $3))
  while [ $SECONDS -lt $deadline ]; do
    grep -q -- "$pattern" "$run_dir/$name.log" 2>/dev/null && return 0
    alive "$name" || return 1
    sleep 0.2
  done
  return 1
}

for k in "${!names[@]}"; do
  name="${names[$k]}"
  var="${name^^}_ARGS"
  if [ "${roles[$k]}" = recorder ]; then
    printf -v "$var" '%s' "-p bag_root:=$run_dir ${!var:-}"
  fi
  start "$name" "$var"
  if [ -n "${ready[$k]}" ] && ! wait_for_line "$name" "${ready[$k]}" 60; then
    echo "[hardware_graph] $name did not come up (see $run_dir/$name.log); stopping" >&2
    stop_all
    exit 1
  fi
  # the controller starts once the estimate flows
  [ "${roles[$k]}" = estimator ] && sleep 1
done
echo "[hardware_graph] running: ${order[*]} (Ctrl-C stops)"

fit_bag() {  # the identification bag of this run, fitted into $run_dir/identified
  local bags=()
  mapfile -t bags < <(find "$run_dir" -name metadata.yaml -printf '%h\n')
  if [ "${#bags[@]}" != 1 ]; then
    echo "hardware_graph: expected one bag in $run_dir, found ${#bags[@]}" >&2
    return 2
  fi
  echo "[hardware_graph] fitting ${bags[0]} (identify_fit, previous bench config/bench.yaml)"
  python -m microflu_experiments.identification.cli "${bags[0]}" \
    --bench "$ROOT/config/bench.yaml" --out "$run_dir/identified"
}

# until a node exits by itself (or a signal arrives: on_signal exits)
wait -n "${pid[@]}"
code=$?
[ "$stopping" = 1 ] && exit 0
if [ "$identification" = 1 ] && ! alive excitation && [ "$code" = 0 ]; then
  echo "[hardware_graph] excitation done; stopping the graph"
  stop_all
  [ "$fit" = 1 ] || exit 0
  fit_bag
  exit $?
fi
for name in "${order[@]}"; do
  alive "$name" || echo "[hardware_graph] $name exited (status $code); stopping the others" >&2
done
stop_all
exit 1
