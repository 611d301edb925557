"""
The adaptive MPC: the paper's MPC whose regulator models are identified
online (pure, no ROS).

:class:`AdaptiveMPC` composes an :class:`~microflu_mpc.mpc.MPCController` on
the bench's simplified model and a
:class:`~microflu_mpc.adaptation.RegulatorAdaptation`, in two phases per
sample so that only what the command needs is on its path:

1. :meth:`AdaptiveMPC.control`: the measured regulator pressures of the
   instant and the command applied since the last step give each line's
   one-step prediction error (``RegulatorAdaptation.measure``, a few
   microseconds), then the MPC step of the paper's controller runs on the
   model in force, with one precaution: while a line's prediction error over
   the window exceeds ``fit_tolerance_pa`` (the model in use does not
   describe the regulator yet), the MPC's move bound is
   ``cautious_rate_fraction`` of the rate limit, so a badly wrong model
   cannot drive a fast regulator into ringing before it is re-identified (a
   change of bounds only, no rebuild).  The node publishes this command.
2. :meth:`AdaptiveMPC.adapt`: the estimators' update on that sample
   (``RegulatorAdaptation.learn``: RLS, guards, now and then a
   re-linearisation) and, when the estimates moved enough, the rebuild of
   the prediction model from the models in force
   (:func:`~microflu_mpc.adaptation.adapted_model`, exact zero-order hold at
   the controller's period, ``MPCController.update_settings(model=...)``: the
   output-disturbance filter and the previous estimate are kept, so the
   rebuild is bumpless); :attr:`AdaptiveMPC.published` then holds the new
   models for the ``regulator_model`` topic (and the filter).  The next
   command uses them, one period after the data, instead of the 20-40 ms a
   rebuild (a 16-state matrix exponential) added to the command it fell on.

The order of the arithmetic is that of one sample after the other, so the
split changes no estimate; only a rebuild reaches the MPC one sample later.
The caution must stay in phase 1: one sample late, the fast rig's first step
has already rung (0.31 instead of 0.20 uL/s RMSE on ``fast_underdamped`` /
``different_steps`` line 1).  :meth:`AdaptiveMPC.step` is both phases.  With
adaptation off (``enabled = False``) it is the paper's MPC.
"""

from __future__ import annotations

import math

import numpy as np

from microflu_plant.bench import Bench

from .adaptation import AdaptationSettings, RegulatorAdaptation, adapted_model
from .mpc import MPCController, MPCSettings


class AdaptiveMPC:
    """
    MPC + online regulator identification (module doc).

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
                 adaptation: AdaptationSettings | None = None, enabled: bool = True,
                 fit_tolerance_pa: float = math.inf, cautious_rate_fraction: float = 1.0):
        self.bench = bench
        self.enabled = bool(enabled)
        self.fit_tolerance_pa = float(fit_tolerance_pa)
        self.cautious_rate_fraction = float(cautious_rate_fraction)
        self._cautious_lines = np.zeros(bench.n_lines, dtype=bool)
        self.adaptation = RegulatorAdaptation(bench, dt, adaptation)
        self.controller = MPCController(adapted_model(bench, self.adaptation.models)
                                        .discretize(dt), settings)
        self.published = None
        self._measured = False          # control() measured a sample that adapt() owes

    def configure(self, settings: MPCSettings, adaptation: AdaptationSettings,
                  dt: float, enabled: bool = True, fit_tolerance_pa: float = math.inf,
                  cautious_rate_fraction: float = 1.0) -> bool:
        """
        New settings (and period); True if the MPC matrices were rebuilt.
        A new period restarts the estimates (they are per sample).
        """
        self.fit_tolerance_pa = float(fit_tolerance_pa)
        self.cautious_rate_fraction = float(cautious_rate_fraction)
        self._cautious_lines = np.zeros(self.bench.n_lines, dtype=bool)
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

    def control(self, x_hat: np.ndarray, y_ref, u_prev: np.ndarray,
                y_meas: np.ndarray | None = None, p_meas: np.ndarray | None = None
                ) -> np.ndarray:
        """
        Phase 1 (module doc): the prediction errors of ``p_meas`` (Pa, the
        regulator pressures of this instant; ``None``: not known) after
        ``u_prev`` (the command applied since the last step), then one MPC
        step on the model in force, cautious on the lines whose model does
        not fit (see :meth:`MPCController.step`).
        """
        self._measured = self.enabled and p_meas is not None
        if self._measured:
            self.adaptation.measure(p_meas, u_prev)
        self._caution()
        return self.controller.step(x_hat, y_ref, u_prev, y_meas=y_meas)

    def adapt(self) -> list | None:
        """
        Phase 2 (module doc), after the command of :meth:`control` is out:
        update the estimates on its sample, rebuild the prediction model if
        they moved enough.  Returns and keeps in :attr:`published` the
        models committed (``None``: none).
        """
        self.published = None
        if self._measured:
            self._measured = False
            self.adaptation.learn()
            if self.adaptation.rebuild_due():
                self.published = self.rebuild()
        return self.published

    def step(self, x_hat: np.ndarray, y_ref, u_prev: np.ndarray,
             y_meas: np.ndarray | None = None, p_meas: np.ndarray | None = None
             ) -> np.ndarray:
        """:meth:`control`, then :meth:`adapt`; the command."""
        u = self.control(x_hat, y_ref, u_prev, y_meas=y_meas, p_meas=p_meas)
        self.adapt()
        return u

    def _caution(self) -> None:
        """
        Narrow (or restore) the move bound of the lines whose model does not
        fit: bounds only, no rebuild.
        """
        lines = np.array([self.enabled and line.fit_error_pa > self.fit_tolerance_pa
                          for line in self.adaptation.lines])
        if np.array_equal(lines, self._cautious_lines):
            return
        s = self.controller.settings
        base = np.broadcast_to(np.asarray(s.du_max, float) / np.where(
            self._cautious_lines, self.cautious_rate_fraction, 1.0), lines.shape)
        self.controller.update_settings(s.replace(
            du_max=base * np.where(lines, self.cautious_rate_fraction, 1.0)))
        self._cautious_lines = lines

    @property
    def cautious(self) -> bool:
        """Some line moves at the cautious rate."""
        return bool(np.any(self._cautious_lines))

    def reset(self) -> None:
        self.controller.reset()
