"""
``pi_node``'s parameters: the shared controller ones and the PI gains.

The table default of each gain is the paper's line-1 gain on every line;
``config/pi.yaml`` (generated with ``TABLE.yaml(PAPER_GAINS, bench=...)``)
carries the paper's per-line gains, :data:`PAPER_GAINS` (Matlab PID Tuner on
the real rig), which the experiments use.  This module is rclpy-free.
"""

from __future__ import annotations

from microflu_common.params import Param, ParamTable, PerLine
from microflu_common.plausibility import plausibility_params

from .controller_params import SHARED

#: the paper's PI gains per line of the reference bench (config/pi.yaml)
PAPER_GAINS = {"kp_pa_s_m3": [5.0e11, 8.5e10, 5.0e11],
               "ki_pa_m3": [2.5e12, 1.5e12, 2.5e12]}

OWN = ParamTable(
    "pi",
    "pi_node parameters: the PI baseline (paper, \"Comparison with a classical controller\")\n"
    "One loop per line on the measured flow (flow_rates).\n"
    "The shared controller parameters have the same names and meaning as in mpc.yaml, so an\n"
    "experiment swaps the controllers without other changes.  A PI cannot hold a flow bound:\n"
    "it tracks the setpoint clipped to [flow_min_ul_s, flow_max_ul_s].  Gains are the paper's\n"
    "per line; the table default is the line-1 gains on every line.\n"
    "The PI reads flow_rates directly, so it screens each sample as the Kalman filter's\n"
    "measurement gate does (same rule and defaults as kalman.yaml's flow_range_ul_s,\n"
    "flow_tolerance_ul_s, stamp_tolerance_s): a rejected sample counts as missing.", [
        Param("kp_pa_s_m3", "floats", PerLine(PAPER_GAINS["kp_pa_s_m3"][0]), "Pa/(m^3/s)",
              "Proportional gain per line, >= 0, in the bench's line order",
              range=(0.0, float("inf")), per_line=True),
        Param("ki_pa_m3", "floats", PerLine(PAPER_GAINS["ki_pa_m3"][0]), "Pa/m^3",
              "Integral gain per line (Pa/(m^3/s)/s), >= 0, in the bench's line order",
              range=(0.0, float("inf")), per_line=True),
        *plausibility_params("Plausibility: ", "rejected (like a missing sample: hold, then "
                             "ramp down)").values(),
    ])

#: every pi_node parameter (bench_file aside)
TABLE = SHARED + OWN
