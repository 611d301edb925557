#!/usr/bin/env bash
# The main job: set up (idempotent) and reproduce the paper's experiments on the
# simulated bench through the real ROS nodes: every profile of config/profiles.yaml
# with the MPC and with the PI baseline, recorded to MCAP, analysed into the
# paper's Table 1 and figures.  Extra arguments go to run_experiments
# (see --help), e.g.  scripts/run.sh --profiles triangle --set mpc.alpha=1.0e-6
# or, for studies, scripts/run.sh --in-process --seed 3 (the same cores in one
# process, no DDS: the same bags and flows per seed, in a few seconds).
# scripts/run.sh --paper [options] runs the paper's design studies instead
# (scripts/paper.sh: every figure of the paper, each claim measured).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
if [ "${1:-}" = "--paper" ]; then
  shift
  exec bash "$ROOT/scripts/paper.sh" "$@"
fi
start=$(date +%s)
bash "$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
set +e
"$ROOT/scripts/run_node.sh" microflu_experiments run_experiments --config-dir "$ROOT/config" "$@"
code=$?
set -e
echo "[run] whole command (set-up included) took $(( $(date +%s) - start )) s"
exit $code
