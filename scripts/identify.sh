#!/usr/bin/env bash
# The one identification command (issue 12): set up (idempotent), run the excitation
# experiment on the simulated bench through the graph (recorder, excitation, plant in
# lockstep), fit the model to the bag, write the identified bench file, the validation
# report and the bags under the results folder, then rerun the paper's experiments with
# the estimator and the MPC on the identified file and print Table 1 for the MPC on the
# nominal file, the MPC on the identified file and the PI side by side.
#   scripts/identify.sh [--plant-bench FILE] [--results DIR] [--set node.param=value ...]
# e.g.  scripts/identify.sh --plant-bench config/rigs/fast_underdamped.yaml --results /tmp/id
# Other options (see --help): --profiles, --duration, --seed, --no-experiments.
# Exit status: 0 done, 2 the fit refuses the data (one line says why, no bench file), 1 else.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
start=$(date +%s)
bash "$ROOT/scripts/setup.sh" >/dev/null
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
set +e
"$ROOT/scripts/run_node.sh" microflu_experiments identify --config-dir "$ROOT/config" "$@"
code=$?
set -e
echo "[identify] whole command (set-up included) took $(( $(date +%s) - start )) s"
exit $code
