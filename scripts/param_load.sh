#!/usr/bin/env bash
# All-or-nothing `ros2 param load`: scripts/param_load.sh /mpc tuning.yaml
# Checks every value against the node's descriptors first, then sets them in one
# set_parameters_atomically call (ros2 param load sets one by one, and turns
# 2.0e-07, 1.0e-20 and .inf into strings).
# shellcheck disable=SC1091
. "$(cd "$(dirname "$0")" && pwd)/env.sh"
exec python -m microflu_common.param_load_node "$@"
