#!/usr/bin/env bash
# The Monte Carlo robustness campaign: random rigs around config/bench.yaml
# (distributions in microflu_experiments/paper/rigs.py), each run through the
# three profiles with the MPC and the PI on the in-process loop, on every core.
# Resumable (one result file per run; rerun the same command) and reproducible
# per seed.  Writes results/montecarlo_seed<seed>/report.md, summary.json and
# montecarlo.png (RMSE distributions, MPC-over-PI win rate, failure rate).
#   scripts/montecarlo.sh [--rigs 200] [--seed 0] [--workers N] [--out DIR]
#                         [--set kalman.nis_gate_quantile=1.0 ...]
set -euo pipefail
exec bash "$(cd "$(dirname "$0")" && pwd)/paper.sh" montecarlo "$@"
