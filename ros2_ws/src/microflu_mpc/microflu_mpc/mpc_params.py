"""``mpc_node``'s parameters: the shared controller ones and the MPC's own.

Defaults are the paper's tuning (N = 10, alpha = 1e-7, T = 0.1 s) and
:class:`~microflu_mpc.mpc.MPCSettings`' defaults for the soft-bound penalty
and the offset filter.  This module is rclpy-free.
"""

from __future__ import annotations

import math

from microflu_common.params import Param, ParamTable

from .controller_params import SHARED
from .mpc import MPCSettings
from .qp import BACKENDS

#: the QP back-end mpc_node uses unless told otherwise (README: DAQP is 2-8x
#: faster per step on this QP, exact, and gives the same commands as OSQP)
DEFAULT_QP_SOLVER = "daqp"

#: parameters whose change rebuilds the prediction matrices and the QP
STRUCTURAL = ("horizon", "alpha", "flow_bound_penalty", "sample_time_s")

OWN = ParamTable(
    "mpc",
    "mpc_node parameters: the paper's MPC (section \"MPC controller\") and its tuning\n"
    "Cost scaling: tracking error in uL/s, moves dU in Pa; the paper's alpha = 1e-7 means that.\n"
    "The shared controller parameters have the same names and meaning as in pi.yaml, so an\n"
    "experiment swaps the controllers without other changes.  Per-line defaults follow the\n"
    "bench's line count (setpoints 0, flows >= 0, no upper flow bound); uncomment to override.\n"
    "Changing horizon, alpha, flow_bound_penalty or sample_time_s rebuilds the QP.", [
        Param("horizon", "int", 10, "steps",
              "Prediction = control horizon N; a change rebuilds the QP", range=(1, 200)),
        Param("alpha", "float", 1.0e-7, "(uL/s)^2/Pa^2",
              "Move weight W_u = alpha I, with the tracking error in uL/s and the moves in Pa "
              "(the paper's 1e-7); a change rebuilds the QP", range=(1.0e-15, 1.0e6)),
        Param("flow_bound_penalty", "float", MPCSettings.soft_penalty, "cost/(uL/s)",
              "Exact penalty of the soft flow bounds (cost per uL/s of violation per line "
              "and step); must exceed the bound multipliers", range=(1.0e-3, 1.0e9)),
        Param("offset_filter_time_s", "float", MPCSettings.offset_filter_time_s, "s",
              "Time constant of the output-disturbance filter on the measured flows "
              "(flow_rates) that removes steady-state offset from model mismatch; .inf = "
              "off (the paper's y(k) = H x_hat)", range=(1.0e-3, math.inf), allow_inf=True),
        Param("qp_solver", "str", DEFAULT_QP_SOLVER, "-",
              "QP back-end of the MPC step: 'daqp' (dense active set, exact) or 'osqp' "
              "(ADMM + polish); the same commands to 1e-6 Pa", read_only=True,
              choices=tuple(sorted(BACKENDS)), yaml_comment=" | ".join(sorted(BACKENDS))),
        Param("use_preview", "bool", False, "-",
              "Track the coming setpoints published on setpoint_preview (reference_node's "
              "preview_steps) over the horizon instead of holding the current setpoint: "
              "the MPC anticipates steps and ramps; false = the paper's MPC"),
    ])

#: every mpc_node parameter (bench_file aside)
TABLE = SHARED + OWN
