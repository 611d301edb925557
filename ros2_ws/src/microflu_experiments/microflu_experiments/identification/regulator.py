r"""
Regulator black boxes ``u -> P`` in the bench file's continuous-time form

.. math:: u = P + c_1 \dot P + \dots + c_n P^{(n)}, \qquad
          \frac{P(s)}{u(s)} = \frac{1}{1 + c_1 s + \dots + c_n s^n},

fitted by output error: the model is discretised by zero-order hold at the
sample time (exact for a held command), simulated from the commands, and
``log c`` is adjusted by ``scipy.optimize.least_squares`` so the simulated
pressure matches the measured one.  Starts: a grid of ``(1 + tau s)^n``
models, the previous bench's coefficients when the order matches, and the
next-lower order's fit extended by a small term; the best start is refined.

Standard errors are the usual least-squares ones,
``s^2 (J^T J)^{-1}`` with ``s^2`` the residual variance, mapped from
``log c`` to ``c`` (``se_c = c se_log c``): right for white measurement
noise on the pressure, which is the rig's case.

The order is chosen on the held-out validation samples: the lowest order
whose validation mean-square error is within ``ORDER_MARGIN`` of the best
order's (a parsimony margin, as the paper chose 2nd and 3rd order).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import comb

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import cont2discrete, lfilter, lfilter_zi

#: a higher order must lower the validation mean-square error by more than this
ORDER_MARGIN = 0.01
#: samples at the start of a record left out of the cost (initial transient)
BURN_IN_SAMPLES = 10
_TAU_GRID_S = np.geomspace(0.003, 3.0, 16)


@dataclass
class RegulatorFit:
    """
    The chosen model of one line's regulator.

    Attributes
    ----------
    order : int
    coefficients, std_errors : tuple of float
        ``c1..cn`` (s^k) and their standard errors.
    validation_fit_pct : dict
        Order -> validation NRMSE fit (%) of that order's best model.
    validation_mse : dict
        Order -> validation mean-square error (Pa^2).
    candidates : dict
        Order -> ``(coefficients, std_errors)``.

    """

    order: int
    coefficients: tuple[float, ...]
    std_errors: tuple[float, ...]
    validation_fit_pct: dict = field(default_factory=dict)
    validation_mse: dict = field(default_factory=dict)
    candidates: dict = field(default_factory=dict)


def discrete_tf(coeffs, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation ``(b, a)`` of ``1 / (1 + c1 s + ... + cn s^n)``."""
    den = np.r_[np.asarray(coeffs, float)[::-1], 1.0]
    b, a, _ = cont2discrete(([1.0], den), dt, method="zoh")
    b = np.atleast_1d(np.squeeze(b))
    return b / a[0], a / a[0]


def simulate(coeffs, u: np.ndarray, p0: float, dt: float, substeps: int = 1) -> np.ndarray:
    """
    Pressures at the samples under held commands ``u`` from rest at ``p0``.

    ``u`` holds ``substeps`` commands per sample (sub-intervals of
    ``dt / substeps``); ``out[k]`` is the pressure at sample ``k``, and
    ``u[k * substeps + j]`` acts over sub-interval ``j`` after it.
    """
    b, a = discrete_tf(coeffs, dt / substeps)
    if np.any(np.abs(np.roots(a)) >= 1.0):
        return np.full(len(u) // substeps, np.inf)
    zi = lfilter_zi(b, a) * p0
    out, _ = lfilter(b, a, u, zi=zi)
    return out[::substeps]


def nrmse_fit(y: np.ndarray, yhat: np.ndarray) -> float:
    """Matlab ``compare``'s fit: ``100 (1 - |y - yhat| / |y - mean y|)`` (%)."""
    y, yhat = np.asarray(y, float), np.asarray(yhat, float)
    den = np.linalg.norm(y - np.mean(y))
    if den == 0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def _starts(order: int, previous, lower) -> list[np.ndarray]:
    starts = [np.array([comb(order, k) * tau**k for k in range(1, order + 1)])
              for tau in _TAU_GRID_S / order]
    if previous is not None and len(previous) == order:
        starts.append(np.asarray(previous, float))
    if lower is not None and len(lower) == order - 1:
        last = lower[-1] * min(_TAU_GRID_S[0], lower[-1] / max(lower[0], 1e-12))
        starts.append(np.r_[np.asarray(lower, float), max(last, 1e-12)])
    return starts


class _Problem:
    """Estimation residuals of one line over several records."""

    def __init__(self, segments, dt: float):
        self.segments, self.dt = segments, dt      # [(u_sub, substeps, p, mask), ...]

    def residuals(self, log_c: np.ndarray) -> np.ndarray:
        c = np.exp(log_c)
        out = []
        for u, m, p, mask in self.segments:
            r = simulate(c, u, p[0], self.dt, m)[mask] - p[mask]
            out.append(np.where(np.isfinite(r), r, 1e12))
        return np.concatenate(out)

    def cost(self, c: np.ndarray) -> float:
        r = self.residuals(np.log(c))
        return float(r @ r)


def fit_order(problem: _Problem, order: int, previous=None, lower=None
              ) -> tuple[np.ndarray, np.ndarray]:
    """Best ``c`` of one order and its standard errors (see module doc)."""
    starts = _starts(order, previous, lower)
    costs = [problem.cost(s) for s in starts]
    best = None
    for k in np.argsort(costs)[:3]:
        res = least_squares(problem.residuals, np.log(starts[k]), method="trf",
                            x_scale=1.0, xtol=1e-12, ftol=1e-14, gtol=1e-14, max_nfev=120)
        if best is None or res.cost < best.cost:
            best = res
    c = np.exp(best.x)
    m, n = best.fun.size, best.x.size
    s2 = 2.0 * best.cost / max(m - n, 1)
    jtj = best.jac.T @ best.jac
    try:
        cov = s2 * np.linalg.inv(jtj)
        se = c * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        se = np.full(n, np.inf)
    return c, se


def _estimation_segments(records, line: int, splits) -> list:
    segs = []
    for rec, split in zip(records, splits):
        m = rec.substeps
        u, p = rec.u_sub[:split * m, line], rec.p[:split, line]
        mask = rec.present[:split].copy()
        mask[:BURN_IN_SAMPLES] = False
        segs.append((u, m, p, mask))
    return segs


def validation_error(coeffs, records, line: int, splits, dt: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """
    Measured and simulated pressures of ``line`` on the validation samples
    (each record simulated whole from rest at its first measurement).
    """
    ys, yh = [], []
    for rec, split in zip(records, splits):
        sim = simulate(coeffs, rec.u_sub[:, line], rec.p[0, line], dt, rec.substeps)
        here = rec.present[split:]
        ys.append(rec.p[split:, line][here])
        yh.append(sim[split:][here])
    return np.concatenate(ys), np.concatenate(yh)


def choose_order(mse: dict, margin: float = ORDER_MARGIN) -> int:
    """The lowest order whose validation MSE is within ``margin`` of the best."""
    best = min(mse.values())
    return min(n for n, v in mse.items() if v <= best * (1.0 + margin))


def fit_regulator(records, line: int, splits, dt: float, *, max_order: int = 3,
                  previous=None) -> RegulatorFit:
    """
    Fit orders 1..``max_order`` of one line's regulator and choose one.

    Parameters
    ----------
    records : list of Record
        The identification records.
    line : int
        Line index.
    splits : list of int
        Per record, the first validation sample; earlier ones are estimation.
    dt : float
        Sample period (s).
    max_order : int
        Highest order tried.
    previous : sequence of float, optional
        The previous bench's coefficients (a start when the order matches).

    """
    problem = _Problem(_estimation_segments(records, line, splits), dt)
    cands, fits, mses = {}, {}, {}
    lower = None
    for order in range(1, max_order + 1):
        c, se = fit_order(problem, order, previous, lower)
        y, yhat = validation_error(c, records, line, splits, dt)
        cands[order] = (tuple(float(x) for x in c), tuple(float(x) for x in se))
        mses[order] = float(np.mean((y - yhat) ** 2))
        fits[order] = nrmse_fit(y, yhat)
        lower = c
    order = choose_order(mses)
    c, se = cands[order]
    return RegulatorFit(order, c, se, fits, mses, cands)
