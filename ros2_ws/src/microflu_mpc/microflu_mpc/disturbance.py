r"""
The output-disturbance filter that makes the MPC offset-free.

With the measured flows ``y_meas(k)`` and the model's ``H x_hat(k)``,

.. math::

    d(k) = d(k-1) + l \, (y_{meas}(k) - H \hat x(k) - d(k-1)),
    \qquad l = 1 - e^{-T/\tau}

and the controller predicts from ``y(k) = H x_hat(k) + d(k)`` (``d`` held over
the horizon: an output disturbance).  In steady state ``y(k)`` is the
measurement, so the integral action of the move formulation removes any
offset.  ``tau = inf`` switches the filter off (the paper's ``y(k) = H
x_hat(k)``); ``tau = T`` feeds back the raw measurement (Wang's formulation).
"""

from __future__ import annotations

import math

import numpy as np

from microflu_common.checks import all_finite


class OutputDisturbanceFilter:
    """
    First-order filter of the output residual (module doc).

    Parameters
    ----------
    n_outputs : int
        ``p``, the number of controlled outputs (flows).

    Attributes
    ----------
    value : (p,) ndarray or None
        ``d(k)`` (m^3/s); ``None`` until the first measurement (and after
        :meth:`reset`).

    Examples
    --------
    >>> f = OutputDisturbanceFilter(1)
    >>> f.update(np.array([2.0]), np.array([1.0]), dt=1.0, tau=1.0).round(4).tolist()
    [0.6321]

    """

    def __init__(self, n_outputs: int):
        self.n_outputs = int(n_outputs)
        self.value: np.ndarray | None = None

    def reset(self) -> None:
        """Forget ``d`` (the next measurement starts from 0)."""
        self.value = None

    @staticmethod
    def gain(dt: float, tau: float) -> float:
        """``l = 1 - exp(-dt / tau)``."""
        return 1.0 - math.exp(-dt / tau)

    def update(self, y_meas, y_model: np.ndarray, *, dt: float, tau: float):
        """
        One filter step; returns ``d(k)`` (``None`` if never measured).

        Parameters
        ----------
        y_meas : (p,) array_like or None
            Measured flows (m^3/s); ``None``: no measurement, ``d`` is held.
        y_model : (p,) ndarray
            ``H x_hat(k)`` (m^3/s), the model's flows for the same instant.
        dt : float
            Sample time ``T`` (s).
        tau : float
            Filter time constant (s); ``inf``: off, ``d`` is held.

        Raises
        ------
        ValueError
            ``y_meas`` of the wrong length or not finite.

        """
        if y_meas is None or not math.isfinite(tau):
            return self.value
        y_meas = np.asarray(y_meas, dtype=float)
        if y_meas.shape != (self.n_outputs,) or not all_finite(y_meas):
            raise ValueError(f"y_meas must be {self.n_outputs} finite measured flows (m^3/s), "
                             f"got {y_meas.tolist()}")
        residual = y_meas - y_model
        if self.value is None:
            self.value = np.zeros(self.n_outputs)
        self.value = self.value + self.gain(dt, tau) * (residual - self.value)
        return self.value
