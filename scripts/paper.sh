#!/usr/bin/env bash
# The paper's design studies, every figure from one command: the observer with
# noise, the horizon study (N at alpha = 1e-7, steps 1/2/3 uL/s), the alpha study
# (N = 10), the pressure cap (9.5 kPa), the input-rate limit (2 kPa/s) and the
# flow limits, on the in-process loop, plus one case through the node graph to
# check that both give the same result.  Prints each claim of the paper measured
# and confirmed or not; writes results/paper_<time>/report.md with the figures.
#   scripts/paper.sh [--out DIR] [--no-graph-check] [--quick] [--seed N]
# Also: scripts/run.sh --paper [the same options]
#   scripts/paper.sh montecarlo [...]   is scripts/montecarlo.sh
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
start=$(date +%s)
bash "$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
. "$ROOT/scripts/env.sh"
command=paper
if [ "${1:-}" = "montecarlo" ]; then command=montecarlo; shift; fi
set +e
python -m microflu_experiments.paper.cli "$command" --config-dir "$ROOT/config" "$@"
code=$?
set -e
echo "[$command] whole command (set-up included) took $(( $(date +%s) - start )) s"
exit $code
