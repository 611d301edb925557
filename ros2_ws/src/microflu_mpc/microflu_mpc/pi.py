r"""
The PI baseline: one independent discrete PI loop per line on the measured flow.

For line ``i`` at sample ``k`` (sample time ``T``), with the setpoint ``r`` and
the measured flow ``y`` in m^3/s and the command ``u`` in Pa gauge:

.. math::

    e_k &= r_k - y_k \\
    I_k &= \operatorname{clip}(I_{k-1} + k_i T e_k,\; u_{min},\; u_{max}) \\
    v_k &= k_p e_k + I_k \\
    u_k &= \operatorname{clip}(v_k,\; \max(u_{min}, u_{k-1} - \dot u_{max} T),\;
                                 \min(u_{max}, u_{k-1} + \dot u_{max} T))

(the integral is discretised by backward Euler, so the current error acts at
once).  Anti-windup limits the integral term, as the paper's controllers do:
it never leaves the pressure range, and whenever the command is clamped
(pressure or rate limit) it is set back to what the applied command leaves for
it, ``I_k = clip(u_k - k_p e_k, u_min, u_max)``, so the loop comes off a limit
as soon as the error changes sign.

The rate-limit-then-bound window is :func:`microflu_common.clamp.clamp_command`
(the bounds win when the last command lies outside bounds just moved).

Gains are SI: ``kp`` in Pa/(m^3/s), ``ki`` in Pa/m^3 (= Pa/(m^3/s)/s).  The
paper's gains (Matlab PID Tuner on the real rig) are
:data:`microflu_mpc.pi_params.PAPER_GAINS` (``config/pi.yaml``).  Everything
is vectorised over the N lines of the bench.

This is a core module: no rclpy.
"""

from __future__ import annotations

import math

import numpy as np
from microflu_common.checks import finite_vector, per_line_array
from microflu_common.clamp import clamp_command
from microflu_plant.bench import Bench

from . import pi_params


class PIController:
    """
    N independent discrete PI controllers with anti-windup and limits.

    Parameters
    ----------
    kp_pa_s_m3 : array_like, shape (N,)
        Proportional gains, Pa/(m^3/s), >= 0.
    ki_pa_m3 : array_like, shape (N,)
        Integral gains, Pa/m^3, >= 0.
    sample_time_s : float
        T, s.
    pressure_min_pa, pressure_max_pa : float or array_like (N,)
        Command limits, Pa gauge, min < max.
    pressure_rate_max_pa_s : float or array_like (N,), optional
        Rate limit of the command, Pa/s (> 0; ``inf`` = none).
    initial_command_pa : array_like (N,), optional
        ``u_{-1}``, the command in force before the first step (for the rate
        limit); default ``pressure_min_pa``.  The integral starts there too, so
        a controller started on a running plant is bumpless.

    Notes
    -----
    Changing gains or limits keeps the integral (it is stored in Pa, not as
    the integral of the error), so a change is bumpless in the integral part.

    """

    def __init__(self, kp_pa_s_m3, ki_pa_m3, sample_time_s: float,
                 pressure_min_pa, pressure_max_pa, pressure_rate_max_pa_s=math.inf,
                 initial_command_pa=None):
        kp = np.asarray(kp_pa_s_m3, dtype=float)
        if kp.ndim != 1 or kp.size == 0:
            raise ValueError(f"kp_pa_s_m3 must be a 1-D array with one gain per line, "
                             f"got shape {kp.shape}")
        self.n_lines = kp.size
        self.set_gains(kp_pa_s_m3, ki_pa_m3)
        self.set_sample_time(sample_time_s)
        self.set_limits(pressure_min_pa, pressure_max_pa, pressure_rate_max_pa_s)
        self.reset(initial_command_pa)

    @classmethod
    def from_bench(cls, bench: Bench, kp_pa_s_m3=None, ki_pa_m3=None,
                   sample_time_s: float | None = None, **kwargs) -> "PIController":
        """
        A PI on ``bench``: what ``pi_node`` runs without overrides.

        Gains and sample time default to :data:`microflu_mpc.pi_params.TABLE`'s
        defaults (pass ``**PAPER_GAINS`` for the paper's per-line gains), the
        limits to the bench's ``limits`` unless given in ``kwargs``.
        """
        defaults = pi_params.TABLE.defaults(bench)
        kp = defaults["kp_pa_s_m3"] if kp_pa_s_m3 is None else kp_pa_s_m3
        ki = defaults["ki_pa_m3"] if ki_pa_m3 is None else ki_pa_m3
        if sample_time_s is None:
            sample_time_s = defaults["sample_time_s"]
        kwargs.setdefault("pressure_min_pa", bench.limits.pressure_min_pa)
        kwargs.setdefault("pressure_max_pa", bench.limits.pressure_max_pa)
        kwargs.setdefault("pressure_rate_max_pa_s", bench.limits.pressure_rate_max_pa_s)
        return cls(kp, ki, sample_time_s, **kwargs)

    # ------------------------------------------------------------ settings
    def set_gains(self, kp_pa_s_m3, ki_pa_m3) -> None:
        """Replace the gains (checked first: on error nothing changes)."""
        kp = per_line_array(kp_pa_s_m3, self.n_lines, "kp_pa_s_m3", unit="Pa/(m^3/s)")
        ki = per_line_array(ki_pa_m3, self.n_lines, "ki_pa_m3", unit="Pa/m^3")
        for name, arr in (("kp_pa_s_m3", kp), ("ki_pa_m3", ki)):
            if np.any(arr < 0):
                raise ValueError(f"{name} must be >= 0 (a negative gain would destabilise "
                                 f"the loop), got {arr.tolist()}")
        self.kp, self.ki = kp, ki

    def set_sample_time(self, sample_time_s: float) -> None:
        if not (isinstance(sample_time_s, (int, float)) and math.isfinite(sample_time_s)
                and sample_time_s > 0):
            raise ValueError(f"sample_time_s must be a finite number > 0 (s), "
                             f"got {sample_time_s!r}")
        self.sample_time_s = float(sample_time_s)

    def set_limits(self, pressure_min_pa, pressure_max_pa,
                   pressure_rate_max_pa_s=math.inf) -> None:
        """
        Replace the limits (checked first: on error nothing changes).  The
        integral is brought inside the new pressure range.
        """
        lo = per_line_array(pressure_min_pa, self.n_lines, "pressure_min_pa", unit="Pa")
        hi = per_line_array(pressure_max_pa, self.n_lines, "pressure_max_pa", unit="Pa")
        rate = per_line_array(pressure_rate_max_pa_s, self.n_lines, "pressure_rate_max_pa_s",
                              unit="Pa/s", positive=True, allow_inf=True)
        if np.any(lo >= hi):
            raise ValueError(f"pressure_min_pa {lo.tolist()} must be below pressure_max_pa "
                             f"{hi.tolist()} on every line")
        self.u_min, self.u_max, self.rate_max = lo, hi, rate
        if hasattr(self, "integral"):
            self.integral = np.clip(self.integral, lo, hi)

    def reset(self, initial_command_pa=None) -> None:
        """Restart from ``initial_command_pa`` (default: the minimum pressure)."""
        if initial_command_pa is None:
            u0 = self.u_min.copy()
        else:
            u0 = per_line_array(initial_command_pa, self.n_lines, "initial_command_pa", unit="Pa")
        self.last_command = u0
        self.integral = np.clip(u0, self.u_min, self.u_max)
        self.limited = np.zeros(self.n_lines, dtype=bool)

    # ------------------------------------------------------------ step
    def step(self, flow_m3_s, setpoint_m3_s) -> np.ndarray:
        """
        One sample: measured flows and setpoints in, pressure command out.

        Parameters
        ----------
        flow_m3_s, setpoint_m3_s : array_like, shape (N,)
            Measured flows and setpoints, m^3/s.

        Returns
        -------
        ndarray, shape (N,)
            Pressure command, Pa gauge, within the pressure limits and the rate
            limit around the previous command.  ``self.limited`` tells which
            lines were clamped.

        """
        y = finite_vector(flow_m3_s, self.n_lines, "flow_m3_s", "one flow per line, m^3/s")
        r = finite_vector(setpoint_m3_s, self.n_lines, "setpoint_m3_s",
                          "one flow per line, m^3/s")
        t = self.sample_time_s
        e = r - y
        proportional = self.kp * e
        integral = np.clip(self.integral + self.ki * t * e, self.u_min, self.u_max)
        raw = proportional + integral
        u = clamp_command(raw, self.last_command, u_min_pa=self.u_min, u_max_pa=self.u_max,
                          du_max_pa=self.rate_max * t)
        self.limited = u != raw
        integral = np.where(self.limited, np.clip(u - proportional, self.u_min, self.u_max),
                            integral)
        self.integral = integral
        self.last_command = u
        return u.copy()
