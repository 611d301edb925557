"""
``excitation_node``'s parameters, and the design they describe.

Every value shapes the schedule, which is designed once at start-up, so all
are read-only.  The pressure bounds and the rate limit default to the bench's
hard limits; the step levels to the paper's 0-150 kPa.  This module is
rclpy-free.
"""

from __future__ import annotations

from microflu_common.params import FromBench, Param, ParamTable

from .excitation import MODES, PAPER_LEVELS_PA, ExcitationDesign

_PRESSURE_RANGE = (-1.0e5, 1.0e7)

TABLE = ParamTable(
    "excitation",
    "excitation_node parameters: the open-loop identification experiment (issue 12)\n"
    "Multi-level steps, then a PRBS around operating points, then the safe pressure;\n"
    "published on pressure_commands in place of a controller, recorded with the bench's\n"
    "flows and regulator pressures, and fitted with identify_fit.  The node reports done on\n"
    "/diagnostics and exits 0 once the schedule is played.", [
        Param("sample_time_s", "float", 0.1, "s",
              "Command period; equals the flow-meter period of flow_rates",
              range=(1.0e-3, 10.0), read_only=True),
        Param("pressure_min_pa", "float",
              FromBench(lambda b: b.limits.pressure_min_pa, "limits.pressure_min"), "Pa",
              "Lowest command (Pa gauge); below pressure_max_pa", range=_PRESSURE_RANGE,
              read_only=True, yaml_comment="Pa gauge"),
        Param("pressure_max_pa", "float",
              FromBench(lambda b: b.limits.pressure_max_pa, "limits.pressure_max"), "Pa",
              "Highest command (Pa gauge); above pressure_min_pa", range=_PRESSURE_RANGE,
              read_only=True, yaml_comment="Pa gauge"),
        Param("pressure_rate_max_pa_s", "float",
              FromBench(lambda b: b.limits.pressure_rate_max_pa_s, "limits.pressure_rate_max"),
              "Pa/s", "Largest slope of the commands", range=(1.0e-3, 1.0e8), read_only=True),
        Param("step_levels_pa", "floats", list(PAPER_LEVELS_PA), "Pa",
              "Step levels (Pa gauge), at least two distinct, within the pressure bounds; "
              "each line visits each one step_cycles times in a seeded order of its own",
              range=_PRESSURE_RANGE, read_only=True),
        Param("hold_s", "float", 3.0, "s",
              "Hold of each step after its ramp at the rate limit (the flows settle), and of "
              "the safe pressure at the end", range=(1.0e-3, 3600.0), read_only=True),
        Param("step_cycles", "int", 2, "-", "Visits of every level per line",
              range=(1, 100), read_only=True),
        Param("operating_points_pa", "floats", [40.0e3, 100.0e3], "Pa",
              "Centres of the PRBS segments (Pa gauge); [] = no PRBS phase",
              range=_PRESSURE_RANGE, read_only=True),
        Param("prbs_amplitude_pa", "float", 10.0e3, "Pa",
              "Half the PRBS swing; operating point +- this within the pressure bounds",
              range=(1.0, 1.0e7), read_only=True),
        Param("prbs_switch_s", "float", 0.1, "s",
              "PRBS switching interval, a whole number of samples (power up to about "
              "1/(2 prbs_switch_s) Hz; one sample: up to the Nyquist frequency, shaped by "
              "the rate limit)", range=(1.0e-3, 60.0), read_only=True),
        Param("prbs_duration_s", "float", 20.0, "s",
              "Length of one PRBS segment (per operating point; one_at_a_time: per line too)",
              range=(0.1, 3600.0), read_only=True),
        Param("mode", "str", "together", "-",
              "'together': all lines at once, uncorrelated; 'one_at_a_time': one line moves, "
              "the others hold pressure_min_pa", choices=MODES, read_only=True),
        Param("safe_pressure_pa", "float", 0.0, "Pa",
              "Pressure (Pa gauge) commanded at the end and on shutdown", range=_PRESSURE_RANGE,
              read_only=True, yaml_comment="Pa gauge"),
        Param("seed", "int", 0, "-", "Seed of the level orders and the PRBS",
              range=(0, 2147483647), read_only=True),
        Param("lockstep", "bool", False, "-",
              "Simulated lockstep (see microflu_common.lockstep): answer each flow_rates "
              "sample stamped t with the command for t; false = play on the node's timer "
              "(the rig)", read_only=True),
        Param("exit_when_done", "bool", True, "-",
              "Shut the node down (status 0) once the schedule is played",
              read_only=True),
    ])


def design_from_values(values: dict, n_lines: int) -> ExcitationDesign:
    """
    The :class:`ExcitationDesign` of checked table ``values``.

    Raises
    ------
    ValueError
        The values do not make a valid design; the message names the parameter.

    """
    return ExcitationDesign(
        n_lines=n_lines, sample_time_s=values["sample_time_s"],
        pressure_min_pa=values["pressure_min_pa"], pressure_max_pa=values["pressure_max_pa"],
        pressure_rate_max_pa_s=values["pressure_rate_max_pa_s"],
        step_levels_pa=tuple(values["step_levels_pa"]), hold_s=values["hold_s"],
        step_cycles=values["step_cycles"],
        operating_points_pa=tuple(values["operating_points_pa"]),
        prbs_amplitude_pa=values["prbs_amplitude_pa"], prbs_switch_s=values["prbs_switch_s"],
        prbs_duration_s=values["prbs_duration_s"], mode=values["mode"],
        safe_pressure_pa=values["safe_pressure_pa"], seed=values["seed"])
