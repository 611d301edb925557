r"""
Recursive least squares with exponential forgetting (pure numpy, no ROS).

For the regression ``y(k) = phi(k)^T theta + e(k)``, one update is

.. math::

    K &= \frac{P \varphi}{\lambda + \varphi^T P \varphi}, \qquad
    \theta \leftarrow \theta + K (y - \varphi^T \theta), \qquad
    P \leftarrow (P - K \varphi^T P) / \lambda

with the forgetting factor ``0 < lambda <= 1`` (a memory of about
``1 / (1 - lambda)`` updates).  With ``lambda < 1`` the covariance grows in
directions the data do not excite ("wind-up"), so after each update the
eigenvalues of ``P`` are capped at the prior's ``p0``: a direction the data
never see stays as uncertain as the prior, no more.  The caller decides
whether a sample excites at all (:mod:`microflu_mpc.adaptation`) and skips the
update otherwise.  Used on a linearised model (recursive prediction error:
``phi`` the gradient of the prediction, ``y = error + phi^T theta``) it is a
Gauss-Newton step per sample.
"""

from __future__ import annotations

import numpy as np

from microflu_common.checks import finite_vector


class RecursiveLeastSquares:
    """
    RLS estimate of ``theta`` (see the module doc).

    Parameters
    ----------
    theta0 : (n,) array_like
        Prior estimate.
    p0 : float
        Prior covariance ``p0 I`` (in the units of ``theta`` squared), > 0; also
        the cap on the eigenvalues of ``P``.
    forgetting : float
        ``lambda`` in (0, 1].

    Attributes
    ----------
    theta : (n,) ndarray
    p : (n, n) ndarray
    updates : int
        Updates since the last reset.

    """

    def __init__(self, theta0, p0: float = 1.0, forgetting: float = 0.99):
        theta0 = np.asarray(theta0, dtype=float)
        if theta0.ndim != 1 or theta0.size == 0 or not np.isfinite(theta0).all():
            raise ValueError(f"theta0 must be a finite 1-D array, got {theta0!r}")
        if not (np.isfinite(p0) and p0 > 0):
            raise ValueError(f"p0 (prior covariance) must be finite and > 0, got {p0!r}")
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting factor must be in (0, 1], got {forgetting!r}")
        self.n = theta0.size
        self.forgetting = float(forgetting)
        self.p0 = float(p0)
        self._theta0 = theta0.copy()
        self.reset()

    def reset(self, theta0=None) -> None:
        """Back to the prior (or to ``theta0``), covariance ``p0 I``."""
        self.theta = (self._theta0 if theta0 is None else np.asarray(theta0, float)).copy()
        self.p = self.p0 * np.eye(self.n)
        self.updates = 0

    def residual(self, phi, y: float) -> float:
        """``y - phi^T theta``: the a-priori error."""
        return float(y - np.asarray(phi, float) @ self.theta)

    def update(self, phi, y: float) -> float:
        """
        One update with regressor ``phi`` and target ``y``; the a-priori error.

        Raises
        ------
        ValueError
            ``phi`` of the wrong size or non-finite, or ``y`` non-finite.

        """
        phi = finite_vector(phi, self.n, "phi", "the regressor vector")
        if not np.isfinite(y):
            raise ValueError(f"y must be finite, got {y!r}")
        p_phi = self.p @ phi
        gain = p_phi / (self.forgetting + float(phi @ p_phi))
        err = float(y - phi @ self.theta)
        self.theta = self.theta + gain * err
        p = (self.p - np.outer(gain, p_phi)) / self.forgetting
        p = 0.5 * (p + p.T)
        if np.trace(p) > self.p0:             # some eigenvalue may exceed the cap
            w, v = np.linalg.eigh(p)
            p = (v * np.clip(w, 0.0, self.p0)) @ v.T
        self.p = p
        self.updates += 1
        return err
