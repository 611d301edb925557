#!/usr/bin/env bash
# CSV files of recorded runs (time series per sample and line in uL/s and kPa,
# the metrics table, the setpoint changes): scripts/bag2csv.sh BAG [BAG ...]
# e.g. scripts/bag2csv.sh results/*/bag --out-dir results/csv
#      scripts/bag2csv.sh bags/run1 --source plant_state
# (scripts/bag2csv.sh --help; analysis options are those of scripts/analyze.sh)
DIR="$(cd "$(dirname "$0")" && pwd)"
exec "$DIR/run_node.sh" microflu_experiments bag2csv "$@"
