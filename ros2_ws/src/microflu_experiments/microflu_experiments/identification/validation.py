"""
Validation of an identified bench: the simplified model the filter and
the MPC use (``microflu_plant.simplified_model``), built from the written
bench, simulated from the recorded commands and compared with the measured
pressures and flows on the held-out samples, per channel, as Matlab
``compare``'s NRMSE fit ``100 (1 - |y - yhat| / |y - mean y|)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microflu_plant.simplified_model import SimplifiedModel

from .regulator import nrmse_fit


@dataclass
class ValidationSeries:
    """
    Measured and simulated series of one record's validation samples
    (measured NaN where a sample was dropped).
    """

    source: str
    t: np.ndarray
    p: np.ndarray
    p_model: np.ndarray
    q: np.ndarray
    q_model: np.ndarray


def simulate_record(model: SimplifiedModel, rec, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Regulator pressures and line flows ``(K, N)`` of ``model`` under the
    record's held commands (its sub-sample grid), from rest at the record's
    first measured pressures.
    """
    m = rec.substeps
    disc = model.discretize(dt / m)
    x = model.steady_state(rec.p[0])
    states = np.empty((len(rec), model.n_states))
    f, g = disc.f, disc.g
    for j, u in enumerate(rec.u_sub):
        if j % m == 0:
            states[j // m] = x
        x = f @ x + g @ u
    return states[:, model.regulator_pressure_indices], states @ model.h_ctrl.T


def validate(bench, records, splits, dt: float) -> tuple[dict, list[ValidationSeries]]:
    """
    Per-channel fit (%) on the validation samples of ``records``.

    Returns
    -------
    fits : dict
        ``'<line>.pressure'`` and ``'<line>.flow'`` -> NRMSE fit (%), over the
        validation samples of all records together.
    series : list of ValidationSeries

    """
    model = SimplifiedModel(bench)
    series = []
    for rec, split in zip(records, splits):
        p_sim, q_sim = simulate_record(model, rec, dt)
        series.append(ValidationSeries(rec.source, rec.t[split:], rec.p[split:],
                                       p_sim[split:], rec.q[split:], q_sim[split:]))
    fits = {}
    for i, name in enumerate(bench.line_names):
        for label, meas, sim in (("pressure", "p", "p_model"), ("flow", "q", "q_model")):
            y = np.concatenate([getattr(s, meas)[:, i] for s in series])
            yhat = np.concatenate([getattr(s, sim)[:, i] for s in series])
            here = np.isfinite(y)
            fits[f"{name}.{label}"] = nrmse_fit(y[here], yhat[here])
    return fits, series
