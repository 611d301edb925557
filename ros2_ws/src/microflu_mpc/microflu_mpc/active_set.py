"""
Which constraints the MPC's solution has active (for diagnostics).

A constraint counts as active when the solution is at it within a small
tolerance (``1e-6`` of the pressure span, of the move bound, or ``1e-6`` uL/s);
an output bound counts when the predicted flow is at or beyond it (the soft
bounds may be violated).
"""

from __future__ import annotations

import numpy as np

from microflu_common.units import UL_S_PER_M3_S

#: the kinds, in the order they are reported
KINDS = ("u_min", "u_max", "du_min", "du_max", "y_min", "y_max")


def active_masks(u_traj: np.ndarray, du: np.ndarray, y_pred: np.ndarray, b: dict) -> dict:
    """
    Boolean masks ``kind -> (N, lines)`` of the active constraints.

    Parameters
    ----------
    u_traj, du : (N, m) ndarray
        Planned commands and moves (Pa).
    y_pred : (N, p) ndarray
        Predicted flows (uL/s).
    b : dict
        Per-line ``u_min, u_max, du_max`` (Pa), ``y_min, y_max`` (m^3/s).

    """
    tol_u = 1e-6 * np.maximum(1.0, b["u_max"] - b["u_min"])
    tol_du = 1e-6 * b["du_max"]
    tol_y = 1e-6
    y_lo = b["y_min"] * UL_S_PER_M3_S
    y_hi = b["y_max"] * UL_S_PER_M3_S
    return {
        "u_min": u_traj <= b["u_min"] + tol_u,
        "u_max": u_traj >= b["u_max"] - tol_u,
        "du_min": du <= -b["du_max"] + tol_du,
        "du_max": du >= b["du_max"] - tol_du,
        "y_min": y_pred <= y_lo + tol_y,
        "y_max": y_pred >= y_hi - tol_y,
    }


def summarize(masks: dict) -> tuple[dict, tuple]:
    """
    ``(counts, now)``: active constraints over the horizon by kind, and
    those acting on the first step, e.g. ``'u_max[1]'``.
    """
    counts = {k: int(np.count_nonzero(masks[k])) for k in KINDS}
    now = tuple(f"{k}[{i}]" for k in KINDS for i in np.flatnonzero(masks[k][0]))
    return counts, now
