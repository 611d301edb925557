"""
``mpc_node``'s parameters: the shared controller ones and the MPC's own.

Defaults are the paper's tuning (N = 10, alpha = 1e-7, T = 0.1 s) and
:class:`~microflu_mpc.mpc.MPCSettings`' defaults for the soft-bound penalty
and the offset filter.  This module is rclpy-free.
"""

from __future__ import annotations

import math

from microflu_common.params import FromBench, Param, ParamTable
from microflu_common.units import M3_S_PER_UL_S

from .controller_params import SHARED
from .loop_monitor import MonitorSettings
from .mpc import MPCSettings
from .pi_params import PAPER_GAINS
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

_M = MonitorSettings()


def _paper_gains(key: str):
    """The paper's PI gains per line on a three-line bench, else its line-1 gain."""
    gains = PAPER_GAINS[key]
    return lambda b: list(gains) if b.n_lines == len(gains) else [gains[0]] * b.n_lines


#: the loop monitor and the safe-mode switch (microflu_mpc.loop_monitor)
MONITOR = ParamTable("loop_monitor", "Loop monitor and PI fallback of the MPC controllers.", [
    Param("loop_monitor_enabled", "bool", True, "-",
          "Watch the loop (oscillation, growing error, innovation) and report on /diagnostics"),
    Param("loop_monitor_window_s", "float", _M.window_s, "s", "Window of every check",
          range=(0.5, 600.0)),
    Param("loop_monitor_amplitude_ul_s", "float", _M.amplitude_m3_s / M3_S_PER_UL_S, "uL/s",
          "Oscillation: hysteresis band of the tracking error; growth: smallest error that "
          "counts", range=(1.0e-3, 100.0)),
    Param("loop_monitor_crossings", "int", _M.crossings, "-",
          "Oscillation: swings across the band (or command-move sign changes) within the "
          "window", range=(2, 1000)),
    Param("loop_monitor_command_swing_pa", "float", _M.command_swing_pa, "Pa",
          "Oscillation: smallest swing of the command moves that counts", range=(1.0, 1.0e6)),
    Param("loop_monitor_growth_ratio", "float", _M.growth_ratio, "-",
          "Growing error: ratio of the mean |error| of the window's second half to its first",
          range=(1.01, 1.0e3)),
    Param("loop_monitor_settle_s", "float", _M.settle_s, "s",
          "Growing error: checked this long after a setpoint change (plus a window)",
          range=(0.0, 600.0)),
    Param("loop_monitor_innovation_ratio", "float", _M.innovation_ratio, "-",
          "Innovation: WARN when the mean squared (flow - estimate) / flow-meter noise over "
          "the window exceeds this", range=(1.0, 1.0e9)),
    Param("loop_monitor_reset", "bool", False, "-",
          "Set true to reset the monitor (operator reset: the fallback may return after "
          "fallback_hold_s); set back to false to arm the next reset"),
    Param("fallback_enabled", "bool", False, "-",
          "On a monitor ERROR, switch bumplessly to the PI law on the same lines"),
    Param("fallback_hold_s", "float", 10.0, "s",
          "Back to the MPC after this long with a clean monitor, once the model was "
          "re-identified (adaptive) or the operator set loop_monitor_reset",
          range=(0.0, 3600.0)),
    Param("fallback_kp_pa_s_m3", "floats",
          FromBench(_paper_gains("kp_pa_s_m3"), "the paper's PI gains (pi.yaml)"),
          "Pa/(m^3/s)", "Fallback PI proportional gain per line", range=(0.0, math.inf),
          per_line=True, in_yaml=False),
    Param("fallback_ki_pa_m3", "floats",
          FromBench(_paper_gains("ki_pa_m3"), "the paper's PI gains (pi.yaml)"),
          "Pa/m^3", "Fallback PI integral gain per line", range=(0.0, math.inf),
          per_line=True, in_yaml=False),
])

#: every mpc_node parameter (bench_file aside)
TABLE = SHARED + MONITOR + OWN


def monitor_settings(values: dict, bench) -> MonitorSettings:
    """The :class:`MonitorSettings` of the node's values (ValueError)."""
    return MonitorSettings(
        window_s=float(values["loop_monitor_window_s"]),
        amplitude_m3_s=float(values["loop_monitor_amplitude_ul_s"]) * M3_S_PER_UL_S,
        crossings=int(values["loop_monitor_crossings"]),
        command_swing_pa=float(values["loop_monitor_command_swing_pa"]),
        growth_ratio=float(values["loop_monitor_growth_ratio"]),
        settle_s=float(values["loop_monitor_settle_s"]),
        innovation_ratio=float(values["loop_monitor_innovation_ratio"]),
        flow_noise_std_m3_s=max(bench.flowmeter_noise_std_m3_s, 1.0e-12))
