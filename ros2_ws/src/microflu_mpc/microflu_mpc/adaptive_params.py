"""
``adaptive_node``'s parameters: every ``mpc_node`` parameter (same names,
same meaning, so an experiment swaps the controllers) and the online
identification's own (:class:`~microflu_mpc.adaptation.AdaptationSettings`).
This module is rclpy-free.
"""

from __future__ import annotations

import math

from microflu_common.params import Param, ParamTable

from . import mpc_params
from .adaptation import AdaptationSettings

_D = AdaptationSettings()

OWN = ParamTable(
    "adaptive",
    "adaptive_node parameters: the paper's MPC with online identification of the regulator\n"
    "models (microflu_mpc.adaptation): recursive least squares per line on the measured\n"
    "regulator pressures (flow_rates.effort), with forgetting, an excitation check, bounds on\n"
    "how far (relative to the bench file) and how fast the model moves, and a rebuild of the\n"
    "prediction model when it moved enough and is stable; the models go out on the latched\n"
    "regulator_model topic (the filter adopts them).  Every mpc_node parameter applies.", [
        Param("adaptation_enabled", "bool", True, "-",
              "Identify the regulators online; false = the paper's MPC"),
        Param("adaptation_forgetting", "float", _D.forgetting, "-",
              "RLS forgetting factor lambda (memory ~ 1/(1 - lambda) excited samples)",
              range=(0.5, 1.0)),
        Param("adaptation_prior_covariance", "float", _D.prior_covariance, "-",
              "Prior covariance of ln(time scale) around the bench file's model, and the cap "
              "on the estimate's covariance", range=(1.0e-6, 1.0e3)),
        Param("adaptation_window_s", "float", _D.window_s, "s",
              "Window of the excitation check", range=(0.2, 60.0)),
        Param("adaptation_min_command_variation_pa", "float", _D.min_command_variation_pa,
              "Pa", "Excitation check: RMS of the command moves over the window needed "
              "for an update", range=(0.0, 1.0e5)),
        Param("adaptation_min_information", "float", _D.min_information, "kPa^2",
              "Excitation check: mean squared sensitivity of the predicted pressure to "
              "the parameters over the window needed for an update", range=(0.0, 1.0e6)),
        Param("adaptation_max_ratio", "float", _D.max_ratio, "-",
              "How far: each time scale c_k^(1/k) within the bench file's divided or "
              "multiplied by this", range=(1.0, 1.0e3)),
        Param("adaptation_max_ratio_gain", "float", _D.max_ratio_gain, "-",
              "How far: the DC gain within [1/this, this]", range=(1.0, 10.0)),
        Param("adaptation_max_rate_per_s", "float", _D.max_rate_per_s, "1/s",
              "How fast: largest change of ln(time scale) or ln(gain) per second",
              range=(1.0e-3, 100.0)),
        Param("adaptation_rebuild_threshold", "float", _D.rebuild_threshold, "-",
              "Rebuild the prediction model when a time scale or the gain moved by this "
              "fraction since the last rebuild", range=(0.0, 10.0)),
        Param("adaptation_min_rebuild_interval_s", "float", _D.min_rebuild_interval_s, "s",
              "Shortest time between two rebuilds", range=(0.0, 3600.0)),
        Param("adaptation_estimate_gain", "bool", _D.estimate_gain, "-",
              "Estimate each regulator's DC gain too (false: 1, a pressure controller's)"),
        Param("adaptation_fit_tolerance_pa", "float", 1000.0, "Pa",
              "Caution: while a line's one-step pressure prediction error (RMS over the "
              "window) exceeds this, the MPC moves at most adaptation_cautious_rate_fraction "
              "of the rate limit; .inf = never. Keep it well above the fit error of a model "
              "that fits (diagnostics <line>.fit_error_pa; 100-200 Pa on the reference bench "
              "with 50 Pa of sensor noise)", range=(1.0, math.inf), allow_inf=True),
        Param("adaptation_cautious_rate_fraction", "float", 0.3, "-",
              "Caution: fraction of the rate limit the MPC may use while the model does not "
              "fit", range=(0.01, 1.0)),
    ])

#: every adaptive_node parameter (bench_file aside)
TABLE = mpc_params.TABLE + OWN


def core_options(values: dict) -> dict:
    """
    The :class:`~microflu_mpc.adaptive.AdaptiveMPC` keyword options of the
    node's values (``enabled``, ``fit_tolerance_pa``, ``cautious_rate_fraction``).
    """
    return {"enabled": bool(values["adaptation_enabled"]),
            "fit_tolerance_pa": float(values["adaptation_fit_tolerance_pa"]),
            "cautious_rate_fraction": float(values["adaptation_cautious_rate_fraction"])}


def adaptation_settings(values: dict) -> AdaptationSettings:
    """The :class:`AdaptationSettings` of the node's parameter values (ValueError)."""
    return AdaptationSettings(
        forgetting=float(values["adaptation_forgetting"]),
        prior_covariance=float(values["adaptation_prior_covariance"]),
        window_s=float(values["adaptation_window_s"]),
        min_command_variation_pa=float(values["adaptation_min_command_variation_pa"]),
        min_information=float(values["adaptation_min_information"]),
        max_ratio=float(values["adaptation_max_ratio"]),
        max_ratio_gain=float(values["adaptation_max_ratio_gain"]),
        max_rate_per_s=float(values["adaptation_max_rate_per_s"]),
        rebuild_threshold=float(values["adaptation_rebuild_threshold"]),
        min_rebuild_interval_s=float(values["adaptation_min_rebuild_interval_s"]),
        estimate_gain=bool(values["adaptation_estimate_gain"]))
