"""
``kalman_node``'s parameters, listed once (:data:`TABLE`), and the
cross-parameter rules that turn checked values into the filter's tuning
(:func:`tuning`).  No rclpy.

The defaults are the paper's simulation tuning (section "State observer");
its real-rig tuning is in :data:`REAL_RIG_TUNING` and in the params file's
header.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from microflu_common.params import FromBench, Param, ParamTable, PerLine
from microflu_common.units import s_to_ns, ul_s_to_m3_s

from .kalman import (DEFAULT_INITIAL_FLOW_VARIANCE_M6_S2, DEFAULT_INITIAL_PRESSURE_VARIANCE,
                     PAPER_BETA, PAPER_R_M6_S2, KalmanFilter, initial_covariance,
                     measured_model, measurement_noise, paper_measurement_noise,
                     paper_process_noise)
from .gate import GateSettings, nis_threshold

#: Fluigent Flow Unit L (the meter that covers the paper's 1-3 uL/s with
#: margin): +-1000 uL/min = +-16.7 uL/s; the gate's defaults are shared with
#: the PI baseline (microflu_common.plausibility)
from microflu_common.plausibility import FLOW_RANGE_UL_S, plausibility_params  # noqa: E402,F401

#: the gate's bounds and stamp parameters: the rule shared with the PI baseline
_GATE = plausibility_params("Measurement gate: ", "rejected (predicted over)")

#: smallest pressure read-back noise std the filter assumes, Pa: a bench
#: without a ``pressure_sensor`` section (or with noise_std 0: an exact
#: simulated read-back) still gets a finite R, or the regulator states' variance
#: would collapse to rounding; 10 Pa = 0.1 mbar, about an MFCS read-back's
#: resolution
PRESSURE_NOISE_FLOOR_PA = 10.0
#: default margin of the pressure gate beyond the bench's limits, Pa
PRESSURE_MARGIN_PA = 30000.0


def _bench_pressure_variance(bench) -> list[float]:
    """The bench's read-back noise variance (Pa^2) per line, floored."""
    std = max(float(bench.pressure_noise_std_pa), PRESSURE_NOISE_FLOOR_PA)
    return [std ** 2] * bench.n_lines


#: the paper's real-rig Q_KF (three lines), as the params file's header shows it
REAL_RIG_TUNING = (
    "q_flow_diag_m6_s2: [50.0e-20, 1.0e-20, 10.0e-20, 100.0e-20]   # Q_1..Q_3, Q_out\n"
    "q_pressure_diag: [10.0e+5, 10.0e+5, 10.0e+5, 10.0e+5, 1.0e+5, 1.0e+5, 1.0e+5, 1.0e+5, "
    "1.0e+5]")

TABLE = ParamTable("kalman", (
    "kalman_node parameters (the paper's simulation tuning, section \"State observer\")\n"
    "Explicit Q_KF diagonals replace the beta form of their block; the paper's real-rig "
    "tuning:\n" + REAL_RIG_TUNING), [
    Param("sample_time_s", "float", 0.1, "s",
          "Filter sample time; must equal the flow-meter period of flow_rates; structural",
          range=(1.0e-4, 100.0), read_only=True,
          yaml_comment="s, = flow-meter period (plant sensor_rate_hz 10)"),
    Param("beta", "float", PAPER_BETA, "-",
          "Process-noise factor of the paper: Q_Q = beta*diag(1,..,1,N^2)*1e-18 (m^3/s)^2, "
          "Q_P = beta*1e8; > 0; not applied to a block given explicitly",
          range=(0.0, 1.0e6), yaml_comment="Q_Q = beta*diag(1,..,1,N^2)*1e-18, Q_P = beta*I*1e8"),
    Param("r_diag_m6_s2", "floats", PerLine(PAPER_R_M6_S2), "(m^3/s)^2",
          "R_KF diagonal: flow-meter noise variances, > 0, in line order", per_line=True,
          yaml_comment="(m^3/s)^2, R_KF = I*1e-20 (+-0.3 uL/s at 3 sigma)"),
    Param("use_pressure_measurements", "bool", False, "-",
          "Use the regulators' pressure read-back (flow_rates.effort, where finite) as "
          "measurements besides the flows (the adaptive setup); false = the paper's filter on "
          "the flow meters only; structural", read_only=True,
          yaml_comment="flow_rates.effort as measurements (false: the paper's flows only)"),
    Param("r_pressure_diag_pa2", "floats",
          FromBench(_bench_pressure_variance, "pressure_sensor.noise_std squared, "
                    f"at least ({PRESSURE_NOISE_FLOOR_PA:g} Pa)^2"), "Pa^2",
          "Measurement noise variances of the regulator pressure read-backs, in line order "
          f"(>= ({PRESSURE_NOISE_FLOOR_PA:g} Pa)^2: a floor for a bench without read-back noise)",
          range=(PRESSURE_NOISE_FLOOR_PA ** 2, 1.0e12), per_line=True,
          yaml_comment="Pa^2, read-back noise (bench pressure_sensor.noise_std^2)"),
    Param("adopt_regulator_models", "bool", True, "-",
          "Rebuild the filter's model with the regulator models published on regulator_model "
          "(the adaptive controller); false = ignore them and keep the model in use",
          yaml_comment="adopt models from regulator_model"),
    Param("q_flow_diag_m6_s2", "floats", [], "(m^3/s)^2",
          "Explicit Q_KF flow-block diagonal: N + 1 values >= 0 (the line flows, then q_out); "
          "empty = the paper's beta form (paper real rig: [50, 1, 10, 100]*1e-20)",
          in_yaml=False, yaml_comment="(m^3/s)^2, empty = beta form"),
    Param("q_pressure_diag", "floats", [], "Pa^2, (Pa/s^k)^2",
          "Explicit Q_KF pressure-block diagonal: values >= 0 for p_junction and the regulator "
          "states in state order (Pa^2 for pressures, (Pa/s^k)^2 for k-th derivatives); "
          "empty = the paper's beta form (paper real rig: [10, 10, 10, 10, 1, 1, 1, 1, 1]*1e5)",
          in_yaml=False, yaml_comment="Pa^2, (Pa/s^k)^2, empty = beta form"),
    Param("initial_flow_variance_m6_s2", "float", DEFAULT_INITIAL_FLOW_VARIANCE_M6_S2,
          "(m^3/s)^2", "Initial covariance P0 of each flow state (> 0); used at start and at "
          "every reset", yaml_comment="(m^3/s)^2, P0 flows ((1 uL/s)^2)"),
    Param("initial_pressure_variance", "float", DEFAULT_INITIAL_PRESSURE_VARIANCE,
          "Pa^2, (Pa/s^k)^2", "Initial covariance P0 of each pressure state (> 0; (Pa/s^k)^2 "
          "for k-th derivatives); used at start and at every reset",
          yaml_comment="Pa^2 / (Pa/s^k)^2, P0 pressures ((10 kPa)^2)"),
    Param("measurement_timeout_warn_s", "float", 0.5, "s",
          "Wall seconds without a measurement before diagnostics go WARN (> 0)",
          range=(1.0e-3, 3600.0), yaml_comment="s wall without flow_rates -> WARN"),
    Param("measurement_timeout_error_s", "float", 2.0, "s",
          "Wall seconds without a measurement before diagnostics go ERROR "
          "(>= measurement_timeout_warn_s)",
          range=(1.0e-3, 3600.0), yaml_comment="s wall without flow_rates -> ERROR"),
    Param("startup_grace_s", "float", 10.0, "s",
          "Wall seconds after the start during which no measurement yet is not an error: "
          "OK 'waiting for first measurement' until measurement_timeout_warn_s, then WARN, "
          "ERROR after this (>= measurement_timeout_warn_s)",
          range=(1.0e-3, 3600.0), yaml_comment="s wall, start-up without flow_rates -> ERROR"),
    Param("command_wait_s", "float", 0.02, "s",
          "Wall seconds a measurement may wait for the command answering the previous one "
          "once a controller has answered every sample (lockstep simulation, see "
          "microflu_common.lockstep); then the previous command is held. 0 = never wait. "
          "On the wall clock keep it well below half the control period: at half a period "
          "(0.05 s) it and the controllers' half-period command spacing lock each other "
          "into 50-100 ms latencies; structural", range=(0.0, 10.0), read_only=True,
          yaml_comment="s wall; the experiment runner passes 1.0"),
    Param("initial_command_pa", "floats", PerLine(0.0), "Pa",
          "Pressure references (Pa gauge) assumed applied before the first pressure_commands "
          "message (and after a reset)", per_line=True,
          yaml_comment="Pa gauge, assumed until the first command"),
    _GATE["flow_range_ul_s"],
    _GATE["flow_tolerance_ul_s"],
    Param("pressure_margin_pa", "float", PRESSURE_MARGIN_PA, "Pa",
          "Measurement gate: a pressure read-back outside the bench's limits "
          "[pressure_min - margin, pressure_max + margin] is rejected (the pressure part only: "
          "the flows of the sample are still used)", range=(0.0, 1.0e7),
          yaml_comment="Pa beyond the bench's limits -> read-back rejected"),
    Param("nis_gate_quantile", "float", 0.999999, "-",
          "Measurement gate: chi-square quantile of the NIS above which a sample is rejected "
          "(flows: degrees of freedom = flow meters, the whole sample; pressures: = read-backs "
          "of the sample, the pressure part only); 1 = no innovation test",
          range=(0.5, 1.0), yaml_comment="chi-square quantile of the NIS gate (1 = off)"),
    _GATE["stamp_tolerance_s"],
    Param("rejection_error_count", "int", 10, "samples",
          "Measurement gate: this many consecutive rejected samples make the ERROR state, "
          "in which the filter publishes no estimate (the MPC's staleness supervisor holds)",
          range=(1, 100000), yaml_comment="consecutive rejections -> ERROR, no estimate"),
    Param("nis_resync_count", "int", 6, "samples",
          "Measurement gate: after this many consecutive samples rejected by the innovation "
          "test alone (bounds and stamps plausible), the next such sample is used with the "
          "covariance widened (WARN 'model mismatch'): a model that no longer fits the rig "
          "re-synchronises instead of locking the filter out; 0 = off (the run reaches "
          "ERROR); must be below rejection_error_count",
          range=(0, 100000), yaml_comment="innovation-only rejections -> re-synchronise (0 off)"),
    Param("nis_window_samples", "int", 50, "samples",
          "Measurement gate: the mean flow NIS of the last this-many tested samples is checked "
          "against its own chi-square quantile (nis_gate_quantile, flow meters x window "
          "degrees of freedom); above it the filter is inconsistent with the rig and the next "
          "sample the innovation test rejects re-synchronises, as after nis_resync_count in a "
          "row; mismatch lasts until the window is consistent again. A model that is a little "
          "off fails the test only now and then, and rejecting just those samples (the tail on "
          "one side) biases the filter and the MPC's offset filter; 0 = off",
          range=(0, 100000), yaml_comment="mean-NIS window -> re-synchronise (0 off)"),
])

#: the parameters that retune the running filter (the rest are structural)
TUNING_PARAMETERS = tuple(p.name for p in TABLE if not p.read_only)


@dataclass(frozen=True, eq=False)
class KalmanTuning:
    """
    The filter's tuning built from one consistent set of parameter values.

    Attributes
    ----------
    q, r, p0 : ndarray
        ``Q_KF`` (n, n), ``R_KF`` (p, p), ``P0`` (n, n); ``R_KF`` covers the
        flow meters, then (``pressures``) the pressure read-backs.
    pressures : bool
        Whether the read-backs are measurements (``use_pressure_measurements``).
    timeout_warn_s, timeout_error_s : float
        Wall seconds without a measurement before WARN / ERROR.
    startup_grace_s : float
        Wall seconds after the start before no measurement yet is ERROR.
    gate : GateSettings
        The measurement gate's limits (SI).
    initial_command : (m,) ndarray
        Pressure references (Pa gauge) assumed before the first command.

    """

    q: np.ndarray
    r: np.ndarray
    p0: np.ndarray
    timeout_warn_s: float
    timeout_error_s: float
    initial_command: np.ndarray
    gate: GateSettings
    pressures: bool = False
    startup_grace_s: float = 10.0


def tuning(model, values: Mapping) -> KalmanTuning:
    """
    Build :class:`KalmanTuning` from values checked by :data:`TABLE`.

    Parameters
    ----------
    model : SimplifiedModel
        Gives the block sizes (lines, regulator orders).
    values : mapping
        Every parameter of :data:`TABLE` (``TABLE.check`` output).

    Raises
    ------
    ValueError
        A rule across values or against the model: ``beta`` > 0, block
        lengths of the explicit diagonals, variances > 0, ``0 <
        measurement_timeout_warn_s <= measurement_timeout_error_s``,
        ``nis_resync_count`` 0 or below ``rejection_error_count``, one
        initial command per input; the message names the key and the
        expected value.

    """
    q = paper_process_noise(model, values["beta"], values["q_flow_diag_m6_s2"],
                            values["q_pressure_diag"])
    pressures = bool(values["use_pressure_measurements"])
    r = measurement_noise(model, paper_measurement_noise(model, values["r_diag_m6_s2"]),
                          values["r_pressure_diag_pa2"] if pressures else None)
    p0 = initial_covariance(model, float(values["initial_flow_variance_m6_s2"]),
                            float(values["initial_pressure_variance"]))
    warn = float(values["measurement_timeout_warn_s"])
    error = float(values["measurement_timeout_error_s"])
    if not (warn > 0 and error >= warn):
        raise ValueError(f"need 0 < measurement_timeout_warn_s ({warn}) <= "
                         f"measurement_timeout_error_s ({error})")
    grace = float(values["startup_grace_s"])
    if not grace >= warn:
        raise ValueError(f"need measurement_timeout_warn_s ({warn}) <= startup_grace_s ({grace})")
    u0 = np.asarray(values["initial_command_pa"], dtype=float)
    if u0.shape != (model.n_inputs,) or not np.all(np.isfinite(u0)):
        raise ValueError(f"initial_command_pa must be {model.n_inputs} finite pressures "
                         f"(Pa gauge), one per line, got {u0.tolist()}")
    return KalmanTuning(q, r, p0, warn, error, u0, gate_settings(model, values), pressures,
                        grace)


def gate_settings(model, values: Mapping) -> GateSettings:
    """The measurement gate's limits (SI) from the checked ``values``."""
    limits, margin = model.bench.limits, float(values["pressure_margin_pa"])
    resync, error = int(values["nis_resync_count"]), int(values["rejection_error_count"])
    if not GateSettings.resync_ok(resync, error):
        raise ValueError(f"nis_resync_count ({resync}) must be 0 (off) or below "
                         f"rejection_error_count ({error}): a run of rejections reaches ERROR "
                         "at rejection_error_count")
    return GateSettings(
        flow_range_m3_s=ul_s_to_m3_s(float(values["flow_range_ul_s"])),
        flow_tolerance_m3_s=ul_s_to_m3_s(float(values["flow_tolerance_ul_s"])),
        nis_max=nis_threshold(float(values["nis_gate_quantile"]), model.n_outputs),
        stamp_tolerance_ns=s_to_ns(float(values["stamp_tolerance_s"])),
        error_run=int(values["rejection_error_count"]),
        n_flows=model.n_outputs,
        pressure_range_pa=(limits.pressure_min_pa - margin, limits.pressure_max_pa + margin),
        nis_quantile=float(values["nis_gate_quantile"]),
        resync_run=int(values["nis_resync_count"]),
        consistency_window=int(values["nis_window_samples"]))


def build_filter(model, cfg: KalmanTuning, dt: float, x0: np.ndarray | None = None,
                 p0: np.ndarray | None = None) -> KalmanFilter:
    """
    The filter of ``cfg`` on ``model`` at sample time ``dt``: measured
    output the flows, then (``cfg.pressures``) the regulator pressures; with
    read-backs every row is optional (NaN = not measured this sample: a
    read-back missing, or the flows rejected by the gate while the read-backs
    are used); prior ``x0`` (zeros) and ``p0`` (``cfg.p0``).
    """
    n = model.n_outputs
    return KalmanFilter(measured_model(model, dt, cfg.pressures), cfg.q, cfg.r, x0=x0,
                        p0=cfg.p0 if p0 is None else p0,
                        optional_outputs=range(2 * n) if cfg.pressures else ())
