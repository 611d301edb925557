r"""
The joint steady hydraulic fit of the coupled lines.

At rest the simplified model (``microflu_plant.simplified_model``) gives,
for regulator pressures ``P`` and line flows ``Q``,

.. math::

    P_i = R_i Q_i + R_{out} \textstyle\sum_j Q_j
    \quad\Longleftrightarrow\quad
    Q = K P, \quad K = (\mathrm{diag}(R) + R_{out} \mathbf{1}\mathbf{1}^T)^{-1},

so every line's flow depends on every line's pressure through the junction,
and the ``N + 1`` lumped resistances are fitted jointly to all lines at
once.  The line's time constants ``I_i / R_i`` (milliseconds on the paper's
rig) are far below a 10 Hz sample period, so every sample is at rest for the
liquid and all samples enter the fit; the inertances and the compliance
cannot be seen at that rate (:func:`dynamics_identifiability` says when) and
keep the previous bench's values.

Method: the linear least-squares estimate of ``P = M(R) Q`` starts a
nonlinear least-squares fit of ``Q = K(R) P`` on ``log R`` (the flow is the
noisier measurement), whose Jacobian gives the standard errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

#: a time constant below this fraction of the sample period is not identifiable
IDENTIFIABLE_FRACTION = 0.2


@dataclass
class HydraulicFit:
    """Fitted lumped resistances (Pa s/m^3) with standard errors."""

    r_line: tuple[float, ...]
    r_line_se: tuple[float, ...]
    r_out: float
    r_out_se: float
    residual_std_m3_s: float
    n_samples: int
    dynamics_note: str = ""


def flows(r_line: np.ndarray, r_out: float, p: np.ndarray) -> np.ndarray:
    """Steady flows ``(K, N)`` for pressures ``p`` ``(K, N)`` (module doc)."""
    r_line = np.asarray(r_line, float)
    m = np.diag(r_line) + r_out * np.ones((len(r_line), len(r_line)))
    return np.linalg.solve(m, np.asarray(p, float).T).T


def linear_start(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Least-squares ``[R_1..R_N, R_out]`` of ``P_i = R_i Q_i + R_out sum Q``."""
    k, n = q.shape
    a = np.zeros((k * n, n + 1))
    for i in range(n):
        a[i * k:(i + 1) * k, i] = q[:, i]
        a[i * k:(i + 1) * k, n] = q.sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, p.T.reshape(-1), rcond=None)
    return sol


def fit_resistances(p: np.ndarray, q: np.ndarray, fallback=None) -> HydraulicFit:
    """
    Joint fit of ``R_1..R_N, R_out`` from pressures and flows ``(K, N)``.

    Parameters
    ----------
    p, q : ndarray
        Measured regulator pressures (Pa) and line flows (m^3/s).
    fallback : sequence of float, optional
        ``[R_1..R_N, R_out]`` to start from when the linear estimate has a
        non-positive entry (e.g. the previous bench's).

    """
    n = p.shape[1]
    x0 = linear_start(p, q)
    if np.any(x0 <= 0):
        x0 = np.asarray(fallback, float) if fallback is not None else np.abs(x0) + 1.0

    def resid(log_r):
        r = np.exp(log_r)
        return (flows(r[:n], r[n], p) - q).T.reshape(-1)

    res = least_squares(resid, np.log(x0), method="lm", xtol=1e-14, ftol=1e-14)
    r = np.exp(res.x)
    dof = max(res.fun.size - res.x.size, 1)
    s2 = 2.0 * res.cost / dof
    try:
        se = r * np.sqrt(np.clip(np.diag(s2 * np.linalg.inv(res.jac.T @ res.jac)), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(n + 1, np.inf)
    return HydraulicFit(tuple(float(x) for x in r[:n]), tuple(float(x) for x in se[:n]),
                        float(r[n]), float(se[n]), float(np.sqrt(s2)), int(p.shape[0]))


def dynamics_identifiability(lumped, dt: float) -> tuple[bool, str]:
    """
    Whether the line/outlet inertances and the chip compliance of
    ``lumped`` (a ``LumpedBench``) act slowly enough to be seen at sample
    period ``dt``; and a sentence saying why (for the report).
    """
    tau_l = [i / r for i, r in zip(lumped.l_total, lumped.r_total)]
    tau_out = lumped.l_out / lumped.r_out
    r_par = 1.0 / (sum(1.0 / r for r in lumped.r_total) + 1.0 / lumped.r_out)
    tau_c = lumped.c_chip * r_par
    longest = max(tau_l + [tau_out, tau_c])
    seen = longest >= IDENTIFIABLE_FRACTION * dt
    text = (f"hydraulic time constants: inertance I/R {', '.join(f'{1e3 * t:.3g}' for t in tau_l)}"
            f" ms (lines), {1e3 * tau_out:.3g} ms (outlet); compliance C R {1e3 * tau_c:.3g} ms; "
            f"sample period {1e3 * dt:.3g} ms")
    if seen:
        return True, text + ": long enough to be seen, but this fit keeps the previous values"
    return False, (text + f": all below {IDENTIFIABLE_FRACTION:g} of the sample period, not "
                   "identifiable from these data; the previous bench's values are kept")
