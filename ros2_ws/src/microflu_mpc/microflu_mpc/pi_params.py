"""``pi_node``'s parameters: the shared controller ones and the PI gains.

The table default of each gain is the paper's line-1 gain on every line;
``config/pi.yaml`` (generated with ``TABLE.yaml(PAPER_GAINS, bench=...)``)
carries the paper's per-line gains, :data:`PAPER_GAINS` (Matlab PID Tuner on
the real rig), which the experiments use.  This module is rclpy-free.
"""

from __future__ import annotations

from microflu_common.params import Param, ParamTable, PerLine
from microflu_common.plausibility import FLOW_RANGE_UL_S, FLOW_TOLERANCE_UL_S, STAMP_TOLERANCE_S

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
        Param("flow_range_ul_s", "float", FLOW_RANGE_UL_S, "uL/s",
              "Plausibility: a line reading more than the flow meter's range (either sign) "
              "makes the sample rejected (like a missing one: hold, then ramp down)",
              range=(1.0e-3, 1.0e6), yaml_comment="uL/s, meter range (Flow Unit L: 1 mL/min)"),
        Param("flow_tolerance_ul_s", "float", FLOW_TOLERANCE_UL_S, "uL/s",
              "Plausibility: a line reading below -flow_tolerance_ul_s makes the sample "
              "rejected (the bench's flows go forward)",
              range=(0.0, 1.0e6), yaml_comment="uL/s, most negative plausible reading"),
        Param("stamp_tolerance_s", "float", STAMP_TOLERANCE_S, "s",
              "Plausibility: a sample stamped further than this in the future or the past of "
              "the node's clock is rejected (not checked while the clock reads 0)",
              range=(1.0e-3, 1.0e6), yaml_comment="s, |stamp - clock| accepted"),
    ])

#: every pi_node parameter (bench_file aside)
TABLE = SHARED + OWN
