"""The adaptive MPC: the paper's MPC whose regulator models are identified
online (pure, no ROS).

:class:`AdaptiveMPC` composes an :class:`~microflu_mpc.mpc.MPCController` on
the bench's simplified model and a
:class:`~microflu_mpc.adaptation.RegulatorAdaptation`.  Each step first feeds
the measured regulator pressures of the instant and the command applied since
the last step to the estimator; when it says a rebuild is due, the prediction
model is rebuilt from the models in force
(:func:`~microflu_mpc.adaptation.adapted_model`, exact zero-order hold at the
controller's period, ``MPCController.update_settings(model=...)``: the
output-disturbance filter and the previous estimate are kept, so the rebuild
is bumpless) and :attr:`AdaptiveMPC.published` holds the new models for the
``regulator_model`` topic (and the filter).  Then the MPC step runs as in
the paper's controller.  With adaptation off (``enabled = False``) it is the
paper's MPC.
"""

from __future__ import annotations

import numpy as np

from microflu_plant.bench import Bench

from .adaptation import AdaptationSettings, RegulatorAdaptation, adapted_model
from .mpc import MPCController, MPCSettings


class AdaptiveMPC:
    """MPC + online regulator identification (module doc).

    Parameters
    ----------
    bench : Bench
        The nominal bench (the prior of the estimates, and the hydraulics).
    dt : float
        Control period (s).
    settings : MPCSettings
    adaptation : AdaptationSettings
    enabled : bool
        Whether the estimates are updated and the model rebuilt.

    Attributes
    ----------
    controller : MPCController
    adaptation : RegulatorAdaptation
    published : list of RegulatorModel or None
        Models committed by the last step (``None`` if none): publish them.
    """

    def __init__(self, bench: Bench, dt: float, settings: MPCSettings,
                 adaptation: AdaptationSettings | None = None, enabled: bool = True):
        self.bench = bench
        self.enabled = bool(enabled)
        self.adaptation = RegulatorAdaptation(bench, dt, adaptation)
        self.controller = MPCController(adapted_model(bench, self.adaptation.models)
                                        .discretize(dt), settings)
        self.published = None

    def configure(self, settings: MPCSettings, adaptation: AdaptationSettings,
                  enabled: bool, dt: float) -> bool:
        """New settings (and period); True if the MPC matrices were rebuilt.
        A new period restarts the estimates (they are per sample)."""
        model = None
        if dt != self.controller.model.dt:
            self.adaptation = RegulatorAdaptation(self.bench, dt, adaptation)
            model = adapted_model(self.bench, self.adaptation.models).discretize(dt)
        else:
            self.adaptation.configure(adaptation)
        self.enabled = bool(enabled)
        return self.controller.update_settings(settings, model=model)

    def rebuild(self) -> list:
        """Rebuild the prediction model from the models in force; returns them."""
        models = self.adaptation.commit()
        dt = self.controller.model.dt
        self.controller.update_settings(model=adapted_model(self.bench, models).discretize(dt))
        return models

    def step(self, x_hat: np.ndarray, y_ref, u_prev: np.ndarray,
             y_meas: np.ndarray | None = None, p_meas: np.ndarray | None = None
             ) -> np.ndarray:
        """Adapt on ``p_meas`` (Pa, the regulator pressures of this instant;
        ``None``: not known) and ``u_prev`` (the command applied since the last
        step), rebuild if due, then one MPC step (see
        :meth:`MPCController.step`)."""
        self.published = None
        if self.enabled and p_meas is not None:
            self.adaptation.observe(p_meas, u_prev)
            if self.adaptation.rebuild_due():
                self.published = self.rebuild()
        return self.controller.step(x_hat, y_ref, u_prev, y_meas=y_meas)

    def reset(self) -> None:
        self.controller.reset()
