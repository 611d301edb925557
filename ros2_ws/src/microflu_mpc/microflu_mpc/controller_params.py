"""
The parameters every flow controller shares (``mpc_node``, ``pi_node``).

``SHARED`` is the part of each controller's parameter table that is the same
for all of them, so an experiment swaps controllers without other changes.  A
node's table is ``SHARED + <own table>`` (see :mod:`microflu_mpc.mpc_params`,
:mod:`microflu_mpc.pi_params`).  The per-value checks are the table's; the
rules that tie several values together are
:func:`microflu_mpc.controller_config.config_from_values`.

``bench_file`` (read-only, the bench YAML that lists the lines) is declared by
:func:`microflu_common.ros_edge.declare_bench_file` before the table, since the
table's per-line and bench defaults depend on it.

This module is rclpy-free.
"""

from __future__ import annotations

import math

from microflu_common.params import FromBench, Param, ParamTable, PerLine

#: the parameter a setpoint change goes through (``ros2 param set``, reference_node)
FLOW_SETPOINTS_PARAM = "flow_setpoints_ul_s"
#: the pressure cap a profile may set (reference_node)
PRESSURE_MAX_PARAM = "pressure_max_pa"

_PRESSURE_RANGE = (-1.0e5, 1.0e7)
_PERIODS_RANGE = (1.0, 1.0e6)

SHARED = ParamTable("controller", "The parameters every flow controller shares.", [
    Param(FLOW_SETPOINTS_PARAM, "floats", PerLine(0.0), "uL/s",
          "Flow setpoint per line, in the bench's line order", per_line=True, in_yaml=False),
    Param("pressure_min_pa", "float",
          FromBench(lambda b: b.limits.pressure_min_pa, "limits.pressure_min"), "Pa",
          "Lowest pressure reference (Pa gauge); below pressure_max_pa",
          range=_PRESSURE_RANGE, yaml_comment="Pa gauge"),
    Param(PRESSURE_MAX_PARAM, "float",
          FromBench(lambda b: b.limits.pressure_max_pa, "limits.pressure_max"), "Pa",
          "Highest pressure reference (Pa gauge); above pressure_min_pa",
          range=_PRESSURE_RANGE, yaml_comment="Pa gauge"),
    Param("pressure_rate_max_pa_s", "float",
          FromBench(lambda b: b.limits.pressure_rate_max_pa_s, "limits.pressure_rate_max"),
          "Pa/s", "Largest slope of the pressure references; the move per step is this times "
          "sample_time_s", range=(1.0e-3, 1.0e8)),
    Param("flow_min_ul_s", "floats", PerLine(0.0), "uL/s",
          "Lowest flow per line; -.inf for none", per_line=True, allow_inf=True,
          in_yaml=False),
    Param("flow_max_ul_s", "floats", PerLine(math.inf), "uL/s",
          "Highest flow per line; .inf for none", per_line=True, allow_inf=True,
          in_yaml=False),
    Param("sample_time_s", "float", 0.1, "s", "Control period on the node clock",
          range=(1.0e-3, 10.0)),
    Param("stale_periods_warn", "float", 3.0, "periods",
          "Input older than this many periods: hold the last command (WARN)",
          range=_PERIODS_RANGE),
    Param("stale_periods_error", "float", 10.0, "periods",
          "Input older than this many periods: ramp down to pressure_min_pa at the rate "
          "limit (ERROR); above stale_periods_warn", range=_PERIODS_RANGE),
    Param("resume_window_s", "float", 60.0, "s",
          "A controller that died without a clean stop (kill -9, crash) less than this long "
          "ago left its live settings in a state file: a restart resumes them (0 = never; "
          "wall clock only, not with use_sim_time); see microflu_mpc.controller_state",
          range=(0.0, 1.0e9), read_only=True),
])
