"""
The shared controller parameters, validated together, in SI.

Per value (type, finiteness, range, one value per line) the checks are those
of :data:`microflu_mpc.controller_params.SHARED`; this module adds the rules
that tie several values together and converts to SI:

* ``flow_min_ul_s < flow_max_ul_s`` on every line (``flow_min`` may be
  ``-.inf`` and ``flow_max`` ``.inf``, not the other way round);
* ``pressure_min_pa < pressure_max_pa``, both inside the bench's hard
  limits (``limits.pressure_min`` .. ``limits.pressure_max`` of the bench
  file: what the reservoirs and regulators are rated to) when they are given;
* ``1 <= stale_periods_warn < stale_periods_error``.

A setpoint outside the flow bounds is valid (the MPC then holds the flow at
the bound); :meth:`ControllerConfig.setpoint_problems` says so in words.

This module is rclpy-free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from microflu_common.units import M3_S_PER_UL_S, UL_S_PER_M3_S

from .controller_params import FLOW_SETPOINTS_PARAM, SHARED

_SCALARS = ("pressure_min_pa", "pressure_max_pa", "pressure_rate_max_pa_s", "sample_time_s",
            "stale_periods_warn", "stale_periods_error")


@dataclass(frozen=True)
class ControllerConfig:
    """The shared parameters, validated, in SI (flows m^3/s, pressures Pa)."""

    setpoints_m3_s: np.ndarray
    pressure_min_pa: float
    pressure_max_pa: float
    pressure_rate_max_pa_s: float
    flow_min_m3_s: np.ndarray
    flow_max_m3_s: np.ndarray
    sample_time_s: float
    stale_periods_warn: float
    stale_periods_error: float

    @property
    def du_max_pa(self) -> float:
        """Largest move per control step (Pa): rate limit x sample time."""
        return self.pressure_rate_max_pa_s * self.sample_time_s

    def setpoint_problems(self, line_names) -> list[str]:
        """Setpoints outside the flow bounds, as readable sentences (may be empty)."""
        out = []
        ul = UL_S_PER_M3_S
        for name, sp, lo, hi in zip(line_names, self.setpoints_m3_s, self.flow_min_m3_s,
                                    self.flow_max_m3_s):
            if sp < lo:
                out.append(f"{name}: setpoint {sp * ul:g} uL/s below flow_min {lo * ul:g} uL/s")
            elif sp > hi:
                out.append(f"{name}: setpoint {sp * ul:g} uL/s above flow_max {hi * ul:g} uL/s")
        return out


def config_from_values(values: dict, n_lines: int, hard_limits=None) -> ControllerConfig:
    """
    Check the shared parameters one by one (:data:`SHARED`), then together.

    Parameters
    ----------
    values : dict
        At least every name of :data:`SHARED` (other names are ignored), as
        ROS gives them (integers accepted for numbers).
    n_lines : int
        Number of bench lines (the length of every per-line value).
    hard_limits : Bench, optional
        The bench whose ``limits`` bound ``pressure_min_pa`` and
        ``pressure_max_pa`` (not checked if None).

    Returns
    -------
    ControllerConfig

    Raises
    ------
    ValueError
        With a reason naming the parameter(s) and what is expected.

    Examples
    --------
    >>> v = SHARED.defaults(n_lines=2)
    >>> v.update(pressure_min_pa=0.0, pressure_max_pa=1.0e5, pressure_rate_max_pa_s=1.0e4)
    >>> config_from_values(v, 2).du_max_pa
    1000.0

    """
    v = SHARED.check({name: values[name] for name in SHARED.names}, n_lines)
    sp = np.asarray(v[FLOW_SETPOINTS_PARAM], dtype=float)
    fmin = np.asarray(v["flow_min_ul_s"], dtype=float)
    fmax = np.asarray(v["flow_max_ul_s"], dtype=float)
    if np.any(fmin == math.inf) or np.any(fmax == -math.inf) or np.any(fmin >= fmax):
        raise ValueError(f"flow_min_ul_s {fmin.tolist()} must be below flow_max_ul_s "
                         f"{fmax.tolist()} on every line")
    s = {key: v[key] for key in _SCALARS}
    if s["pressure_min_pa"] >= s["pressure_max_pa"]:
        raise ValueError(f"pressure_min_pa ({s['pressure_min_pa']:g}) must be below "
                         f"pressure_max_pa ({s['pressure_max_pa']:g})")
    if hard_limits is not None:
        check_hard_limits(s["pressure_min_pa"], s["pressure_max_pa"], hard_limits)
    if not 1.0 <= s["stale_periods_warn"] < s["stale_periods_error"]:
        raise ValueError(f"need 1 <= stale_periods_warn ({s['stale_periods_warn']:g})"
                         f" < stale_periods_error ({s['stale_periods_error']:g})")
    m3 = M3_S_PER_UL_S
    return ControllerConfig(setpoints_m3_s=sp * m3, flow_min_m3_s=fmin * m3,
                            flow_max_m3_s=fmax * m3, **s)


def check_hard_limits(pressure_min_pa: float, pressure_max_pa: float, bench) -> None:
    """
    Raise ValueError if the pressure bounds leave the bench's hard limits.

    >>> from types import SimpleNamespace as NS
    >>> bench = NS(limits=NS(pressure_min_pa=0.0, pressure_max_pa=1.5e5), source="bench.yaml")
    >>> try:
    ...     check_hard_limits(0.0, 1.0e6, bench)
    ... except ValueError as exc:
    ...     print(str(exc)[:80])
    pressure_max_pa (1e+06 Pa) is above the bench's hard limit limits.pressure_max =
    """
    lim, where = bench.limits, getattr(bench, "source", "the bench file")
    why = f"({where}: what the reservoirs and regulators are rated to)"
    if pressure_max_pa > lim.pressure_max_pa:
        raise ValueError(f"pressure_max_pa ({pressure_max_pa:g} Pa) is above the bench's hard "
                         f"limit limits.pressure_max = {lim.pressure_max_pa:g} Pa {why}; "
                         f"give at most {lim.pressure_max_pa:g}")
    if pressure_min_pa < lim.pressure_min_pa:
        raise ValueError(f"pressure_min_pa ({pressure_min_pa:g} Pa) is below the bench's hard "
                         f"limit limits.pressure_min = {lim.pressure_min_pa:g} Pa {why}; "
                         f"give at least {lim.pressure_min_pa:g}")
