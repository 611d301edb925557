"""
Linear-system helpers shared by the models: regulator blocks and exact
discretisation.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.linalg import expm, matrix_balance

_DERIVATIVE_PREFIX = ["p_reg", "dp_reg", "d2p_reg", "d3p_reg", "d4p_reg"]


def regulator_state_names(line_name: str, order: int) -> list[str]:
    """Names of a regulator's states: pressure and its derivatives."""
    return [f"{line_name}.{_DERIVATIVE_PREFIX[k]}" if k < len(_DERIVATIVE_PREFIX)
            else f"{line_name}.d{k}p_reg" for k in range(order)]


def regulator_block(coefficients: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """
    State space of the regulator black box ``u = P + c1 P' + ... + cn P^(n)``.

    States ``z = [P, P', ..., P^(n-1)]`` (controllable canonical form):
    ``z_k' = z_{k+1}`` and ``P^(n) = (u - P - c1 P' - ... - c_{n-1} P^(n-1)) / c_n``.

    Returns
    -------
    a : (n, n) ndarray
    b : (n, 1) ndarray

    """
    c = np.asarray(coefficients, dtype=float)
    if c.ndim != 1 or c.size < 1:
        raise ValueError("a regulator needs at least one coefficient c1")
    if c[-1] <= 0:
        raise ValueError(f"the highest-order regulator coefficient must be > 0, got {c[-1]}")
    n = c.size
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1, :] = -np.concatenate(([1.0], c[:-1])) / c[-1]
    b = np.zeros((n, 1))
    b[-1, 0] = 1.0 / c[-1]
    return a, b


def balanced_expm(m: np.ndarray) -> np.ndarray:
    """
    ``expm(m)`` through a diagonal similarity that balances ``m``.

    Hydraulic matrices mix entries from 1e-9 to 1e18 (1/C of a nanolitre
    chip); the plain Pade scaling-and-squaring then sees a huge norm and loses
    about six digits of the steady-state gain.  Balancing (``D^-1 m D``) keeps
    the result exact to rounding: ``expm(m) = D expm(D^-1 m D) D^-1``.
    """
    mb, (scale, _) = matrix_balance(m, permute=False, separate=True)
    return (scale[:, None] * expm(mb)) / scale[None, :]


def zoh_discretize(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Exact zero-order-hold discretisation.

    ``F = e^{A T}``, ``G = int_0^T e^{A s} ds B``, both read off one matrix
    exponential of the augmented matrix ``[[A, B], [0, 0]] T``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = b.shape
    if a.shape != (n, n):
        raise ValueError(f"A must be {n}x{n} to match B {b.shape}, got {a.shape}")
    if not dt > 0:
        raise ValueError(f"sample time must be > 0, got {dt}")
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt
    aug[:n, n:] = b * dt
    e = balanced_expm(aug)
    return e[:n, :n], e[:n, n:]


def foh_discretize(a: np.ndarray, b_hold: np.ndarray, b_ramp: np.ndarray,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    Exact discretisation with a held input ``u`` and a ramped input ``d``.

    Over one step, ``x' = A x + B_hold u + B_ramp (d_0 + (d_1 - d_0) s / T)``, so

    ``x_1 = F x_0 + G_hold u + G_ramp0 d_0 + G_ramp1 (d_1 - d_0)``.

    Returns
    -------
    f, g_hold, g_ramp0, g_ramp1 : ndarray

    """
    n = a.shape[0]
    m, r = b_hold.shape[1], b_ramp.shape[1]
    size = n + m + 2 * r
    aug = np.zeros((size, size))
    aug[:n, :n] = a * dt
    aug[:n, n:n + m] = b_hold * dt
    aug[:n, n + m:n + m + r] = b_ramp * dt
    aug[n + m:n + m + r, n + m + r:] = np.eye(r)
    e = balanced_expm(aug)
    return (e[:n, :n], e[:n, n:n + m], e[:n, n + m:n + m + r], e[:n, n + m + r:])
