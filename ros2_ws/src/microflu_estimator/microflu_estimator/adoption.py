"""
Adopting published regulator models (``regulator_model``): the filter's
model rebuilt with new per-line regulators, and its estimate mapped across
(a pure core, no rclpy).

A :class:`~microflu_common.regulator_model.RegulatorModel` of line ``i`` is
``g u = P + c_1 P' + ... + c_n P^(n)``: the bench file's regulator with a DC
gain ``g`` (1 in a file).  :func:`adapted_model` is the bench's
:class:`~microflu_plant.simplified_model.SimplifiedModel` with those
regulators; the gain multiplies the regulator block's input column (``B``
entry ``g / c_n``), so the filter predicts a steady regulator pressure
``g u``.  The hydraulics (lines, chip, junction) are the bench file's.

The regulator states are ``z_i = [P_i, P_i', ..., P_i^(n-1)]``: physical
derivatives whatever the coefficients, so an estimate maps across a change of
order (:func:`map_estimate`): the flows, ``q_out``, ``p_junction`` and every
derivative both models have keep their estimate and covariance (a principal
sub-matrix of a positive definite matrix is positive definite); a derivative
only the new model has starts at 0 with the initial variance, uncorrelated; a
line whose regulator changed and whose pressure is measured restarts its
``P_i`` from the measurement with the read-back's variance, uncorrelated.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from microflu_common.regulator_model import RegulatorModel
from microflu_plant.bench import Bench
from microflu_plant.simplified_model import (SimplifiedModel,  # noqa: F401 (re-export)
                                             adapted_model)

from .kalman import KalmanFilter
from .kalman_params import KalmanTuning, build_filter, tuning


def bench_regulator_models(bench: Bench) -> list[RegulatorModel]:
    """The bench file's regulators as models (gain 1)."""
    return [RegulatorModel(1.0, tuple(float(c) for c in coefs)) for coefs in bench.regulators]


def regulator_blocks(model: SimplifiedModel) -> list[np.ndarray]:
    """The state indices of each line's regulator block ``[P, P', ...]``."""
    orders = model.bench.regulator_orders
    return [np.arange(s, s + k) for s, k in zip(model.regulator_pressure_indices, orders)]


def map_estimate(old: SimplifiedModel, new: SimplifiedModel, x: np.ndarray, p: np.ndarray,
                 p0_new: np.ndarray, changed: Sequence[bool],
                 measured_pa: np.ndarray | None = None, r_pressure_pa2: Sequence[float] = ()
                 ) -> tuple[np.ndarray, np.ndarray]:
    """
    The estimate ``x``, ``p`` of ``old`` as an estimate of ``new`` (see the
    module doc).

    Parameters
    ----------
    old, new : SimplifiedModel
        Same bench lines; regulator orders may differ.
    x, p : ndarray
        Estimate and covariance in ``old``'s states.
    p0_new : ndarray
        ``new``'s initial covariance (its diagonal starts the new states).
    changed : sequence of bool
        Per line: its regulator model changed (only those restart ``P_i``
        from ``measured_pa``).
    measured_pa : (N,) ndarray, optional
        The last pressure read-backs, Pa (NaN: not measured).
    r_pressure_pa2 : sequence of float
        Their noise variances (the restarted ``P_i``'s variance).

    Returns
    -------
    x_new, p_new : ndarray

    """
    n_lines = old.n_inputs
    old_idx, new_idx = list(range(n_lines + 2)), list(range(n_lines + 2))
    for zo, zn in zip(regulator_blocks(old), regulator_blocks(new)):
        k = min(zo.size, zn.size)
        old_idx += zo[:k].tolist()
        new_idx += zn[:k].tolist()
    x_new = np.zeros(new.n_states)
    p_new = np.diag(np.diag(p0_new)).astype(float)
    x_new[new_idx] = x[old_idx]
    p_new[np.ix_(new_idx, new_idx)] = p[np.ix_(old_idx, old_idx)]
    measured = np.full(n_lines, np.nan) if measured_pa is None else np.asarray(measured_pa, float)
    for i, j in enumerate(new.regulator_pressure_indices):
        if changed[i] and np.isfinite(measured[i]):
            x_new[j] = measured[i]
            p_new[j, :] = p_new[:, j] = 0.0
            p_new[j, j] = float(r_pressure_pa2[i])
    return x_new, 0.5 * (p_new + p_new.T)


def changed_lines(current: Sequence[RegulatorModel], proposed: Sequence[RegulatorModel]
                  ) -> list[bool]:
    """Per line: whether ``proposed`` differs from ``current``."""
    return [a != b for a, b in zip(current, proposed)]


def describe(line_names: Sequence[str], models: Sequence[RegulatorModel]) -> str:
    """``line_1: g=1 c=[0.35, 0.035, 0.001]; ...`` for the log."""
    return "; ".join(f"{n}: g={m.gain:.4g} c={[float(f'{c:.4g}') for c in m.coefficients]}"
                     for n, m in zip(line_names, models))


@dataclasses.dataclass(frozen=True, eq=False)
class Adoption:
    """A rebuilt filter, ready to replace the running one."""

    model: SimplifiedModel
    tuning: KalmanTuning
    kf: KalmanFilter
    models: tuple[RegulatorModel, ...]
    changed: tuple[bool, ...]


def rebuild(kf: KalmanFilter, model: SimplifiedModel, current: Sequence[RegulatorModel],
            proposed: Sequence[RegulatorModel], values, measured_pa: np.ndarray | None,
            started: bool) -> Adoption:
    """
    The filter of ``proposed`` (same tuning ``values``), carrying on
    from ``kf`` (on ``model``, regulators ``current``): the estimate mapped
    by :func:`map_estimate` if the filter has ``started`` (else its prior);
    nothing of ``kf`` changes.

    Raises
    ------
    ValueError
        A bad model (:func:`adapted_model`), or tuning the new model cannot
        take (an explicit ``q_pressure_diag`` sized for other orders); the
        message says which.

    """
    new = adapted_model(model.bench, proposed)
    try:
        cfg = tuning(new, values)
    except ValueError as exc:
        raise ValueError(f"the tuning does not fit the new regulator orders "
                         f"{new.bench.regulator_orders}: {exc}") from exc
    changed = changed_lines(current, proposed)
    if not started:
        return Adoption(new, cfg, build_filter(new, cfg, kf.model.dt), tuple(proposed),
                        tuple(changed))
    r_p = values["r_pressure_diag_pa2"]
    x, p = map_estimate(model, new, kf.x, kf.p, cfg.p0, changed, measured_pa, r_p)
    return Adoption(new, cfg, build_filter(new, cfg, kf.model.dt, x0=x, p0=p), tuple(proposed),
                    tuple(changed))


class ModelAdopter:
    """
    Which regulator models the filter uses, and what became of the
    published ones (counts for the diagnostics).

    Attributes
    ----------
    models : tuple of RegulatorModel
        In use (the bench file's at the start).
    adoptions, refusals, unchanged, ignored : int
        Models adopted; refused (bad message or model: the filter keeps its
        own); equal to the ones in use; received while adoption was off.
    last_refusal : str
        Why the last one was refused.
    last_event : str
        What became of the last message, for the log.

    """

    def __init__(self, bench: Bench):
        self.line_names = bench.line_names
        self.models = tuple(bench_regulator_models(bench))
        self.adoptions = self.refusals = self.unchanged = self.ignored = 0
        self.last_refusal = self.last_event = ""
        self._refusals_reported = 0

    def propose(self, kf: KalmanFilter, model: SimplifiedModel, decode, values,
                measured_pa: np.ndarray | None, started: bool) -> Adoption | None:
        """
        Decode a received message (``decode()`` gives the models or raises
        ValueError) and rebuild the filter on them (:func:`rebuild`); None if
        they are the models in use or ``values["adopt_regulator_models"]``
        is false (ignored).

        Raises
        ------
        ValueError
            The message or its models are refused (counted, reason kept).

        """
        if not values["adopt_regulator_models"]:
            self.ignored += 1
            self.last_event = "regulator_model ignored (adopt_regulator_models is false)"
            return None
        try:
            proposed = tuple(decode())
            if proposed == self.models:
                self.unchanged += 1
                self.last_event = "regulator_model: the models in use, nothing to adopt"
                return None
            adoption = rebuild(kf, model, self.models, proposed, values, measured_pa, started)
        except ValueError as exc:
            self.refusals += 1
            self.last_refusal = self.last_event = str(exc)
            raise
        self.adoptions += 1
        self.models = adoption.models
        self.last_event = (f"regulator models adopted ({self.adoptions} so far), lines changed "
                           f"{[n for n, c in zip(self.line_names, adoption.changed) if c]}: "
                           f"{describe(self.line_names, adoption.models)}")
        return adoption

    def health(self) -> tuple[int, str] | None:
        """``(1, message)`` (WARN) if a model was refused since the last call."""
        new, self._refusals_reported = self.refusals - self._refusals_reported, self.refusals
        if new:
            return 1, f"{new} regulator_model messages refused: {self.last_refusal}"
        return None

    def values(self) -> dict:
        return {"regulator_model_adoptions": self.adoptions,
                "regulator_model_refusals": self.refusals,
                "regulator_model_unchanged": self.unchanged,
                "regulator_model_ignored": self.ignored,
                "regulator_model_last_refusal": self.last_refusal,
                "regulator_orders": [m.order for m in self.models],
                "regulator_gains": [m.gain for m in self.models]}
