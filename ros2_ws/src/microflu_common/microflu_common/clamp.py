"""
The one command clamp: what every controller and the driver apply last.

Precedence, written once:

1. a non-finite entry holds the last command on that line;
2. the move from the last command is limited to ``du_max_pa`` (the rate limit
   times the time since that command);
3. the value is bounded to ``[u_min_pa, u_max_pa]`` -- **the bounds win**: if
   the bounds were just moved past the last command, the command jumps onto
   them rather than staying outside.
"""

from __future__ import annotations

import numpy as np


def clamp_command(u, last, *, u_min_pa: float, u_max_pa: float, du_max_pa) -> np.ndarray:
    """
    Clamp a pressure command (Pa gauge, one per line) against the last one.

    Parameters
    ----------
    u : (n,) array_like
        Proposed command (Pa); NaN or infinite entries hold ``last``.
    last : (n,) array_like
        Last command applied (Pa), finite.
    u_min_pa, u_max_pa : float
        Pressure bounds (Pa gauge), ``u_min_pa <= u_max_pa``.
    du_max_pa : float or (n,) array_like
        Largest move from ``last`` (Pa), >= 0.

    Returns
    -------
    (n,) ndarray
        The clamped command.

    Examples
    --------
    >>> clamp_command([5.0, float("nan"), -3.0], [0.0, 1.0, 0.0],
    ...               u_min_pa=0.0, u_max_pa=10.0, du_max_pa=2.0).tolist()
    [2.0, 1.0, 0.0]

    """
    last = np.asarray(last, dtype=float)
    u = np.asarray(u, dtype=float)
    finite = np.isfinite(u)
    if not finite.all():
        u = np.where(finite, u, last)
    # np.clip(u, lo, hi) is minimum(maximum(u, lo), hi); the ufuncs skip its
    # Python wrapper (a controller calls this every step)
    u = np.minimum(np.maximum(u, last - du_max_pa), last + du_max_pa)
    return np.minimum(np.maximum(u, u_min_pa), u_max_pa)


def jumped_bounds(out, last, du_max_pa, rtol: float = 1e-9) -> bool:
    """
    True if ``out`` moved further than ``du_max_pa`` from ``last`` (the bounds
    were moved past the last command and won, see the module docstring).
    """
    out, last = np.asarray(out, dtype=float), np.asarray(last, dtype=float)
    return bool((np.abs(out - last) > np.asarray(du_max_pa) * (1 + rtol)).any())
