r"""
Prediction matrices of the MPC (Wang 2009), from a :class:`DiscreteModel`.

Pure numpy: no solver and no ROS here.

Model
-----
The discrete simplified model ``x_m(k+1) = F_m x_m(k) + G_m u(k)``,
``y(k) = H_m x_m(k)`` (``H_m`` = ``model.h_ctrl``, the *controlled* output: the
flows the MPC tracks; ``model.h_meas`` is the filter's) is augmented with the
output so that the input is the move ``du(k) = u(k) - u(k-1)``:

.. math::

    x(k) = \begin{bmatrix} x_m(k) - x_m(k-1) \\ y(k) \end{bmatrix},\quad
    F = \begin{bmatrix} F_m & 0 \\ H_m F_m & I_p \end{bmatrix},\quad
    G = \begin{bmatrix} G_m \\ H_m G_m \end{bmatrix},\quad
    H = [0 \;\; I_p]

With prediction = control horizon ``N``:
``Y = Psi x(k) + Phi dU``, ``Psi = [HF; HF^2; ...; HF^N]``,
``Phi[i, j] = H F^(i-j) G`` (``i >= j``, block lower triangular).

Outputs are in **uL/s** (``H_m`` is scaled by ``UL_S_PER_M3_S``), states SI,
moves in Pa: the units of the cost, see :mod:`microflu_mpc.mpc_qp`.

"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microflu_common.units import UL_S_PER_M3_S
from microflu_plant.simplified_model import DiscreteModel, check_discrete_model


def is_number(v) -> bool:
    """True for a real number (int, float or numpy scalar), not a bool."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def check_model(model: DiscreteModel) -> tuple[int, int, int]:
    """
    Shapes ``(n, m, p)`` of ``model`` (states, inputs, controlled outputs).

    Raises
    ------
    ValueError
        ``F``, ``G``, ``H`` (= ``h_ctrl``) of mismatched shapes or with
        non-finite entries, or ``dt`` not > 0.

    """
    f, g, h = check_discrete_model(model, "h_ctrl")
    n = f.shape[0]
    return n, g.shape[1], h.shape[0]


def same_model(a: DiscreteModel, b: DiscreteModel) -> bool:
    """True if ``a`` and ``b`` have the same sample time and matrices, exactly."""
    return (a.dt == b.dt and np.shape(a.f) == np.shape(b.f) and np.shape(a.g) == np.shape(b.g)
            and np.shape(a.h_ctrl) == np.shape(b.h_ctrl) and np.array_equal(a.f, b.f)
            and np.array_equal(a.g, b.g) and np.array_equal(a.h_ctrl, b.h_ctrl)
            and np.array_equal(a.h_meas, b.h_meas))


def augmented_model(fm: np.ndarray, gm: np.ndarray, hm: np.ndarray):
    """``(F, G, H)`` of the move form (module doc) from ``F_m, G_m, H_m``."""
    n, p = fm.shape[0], hm.shape[0]
    na = n + p
    fa = np.zeros((na, na))
    fa[:n, :n] = fm
    fa[n:, :n] = hm @ fm
    fa[n:, n:] = np.eye(p)
    ga = np.vstack([gm, hm @ gm])
    ha = np.hstack([np.zeros((p, n)), np.eye(p)])
    return fa, ga, ha


@dataclass(frozen=True)
class Prediction:
    """
    ``Y = Psi x(k) + Phi dU`` over ``horizon`` steps (module doc).

    Attributes
    ----------
    psi : (N p, n + p) ndarray
        Free response, uL/s per SI state (first ``n`` columns) / per uL/s.
    phi : (N p, N m) ndarray
        Forced response, uL/s per Pa of move.
    markov : tuple of (p, m) ndarray
        Impulse-response blocks ``H F^k G``, ``k = 0 .. N-1`` (uL/s per Pa).
    fm, gm : ndarray
        The model's ``F_m`` (n, n) and ``G_m`` (n, m), as float arrays.
    hm : (p, n) ndarray
        ``H_m`` (``model.h_ctrl``) in uL/s per SI state.
    horizon : int
        ``N`` (steps).

    """

    psi: np.ndarray
    phi: np.ndarray
    markov: tuple
    fm: np.ndarray
    gm: np.ndarray
    hm: np.ndarray
    horizon: int

    @classmethod
    def from_model(cls, model: DiscreteModel, horizon: int) -> "Prediction":
        """Build ``Psi`` and ``Phi`` of ``model`` (its ``h_ctrl``) for ``N = horizon``."""
        fm, gm = np.asarray(model.f, float), np.asarray(model.g, float)
        hm = np.asarray(model.h_ctrl, float) * UL_S_PER_M3_S      # outputs in uL/s
        fa, ga, ha = augmented_model(fm, gm, hm)
        p, m = hm.shape[0], gm.shape[1]
        psi = np.zeros((horizon * p, fa.shape[0]))
        markov = []
        fk = np.eye(fa.shape[0])
        for k in range(horizon):
            markov.append(ha @ fk @ ga)                      # H F^k G
            fk = fk @ fa
            psi[k * p:(k + 1) * p] = ha @ fk                 # H F^(k+1)
        phi = np.zeros((horizon * p, horizon * m))
        for i in range(horizon):
            for j in range(i + 1):
                phi[i * p:(i + 1) * p, j * m:(j + 1) * m] = markov[i - j]
        return cls(psi=psi, phi=phi, markov=tuple(markov), fm=fm, gm=gm, hm=hm,
                   horizon=int(horizon))

    @property
    def n_states(self) -> int:
        """``n``, states of the (unaugmented) model."""
        return self.fm.shape[0]

    @property
    def n_inputs(self) -> int:
        """``m``, inputs (pressure references)."""
        return self.gm.shape[1]

    @property
    def n_outputs(self) -> int:
        """``p``, controlled outputs (flows)."""
        return self.hm.shape[0]

    def augmented_state(self, x_hat: np.ndarray, x_prev: np.ndarray | None = None,
                        disturbance: np.ndarray | None = None) -> np.ndarray:
        """
        ``x(k) = [x_hat - x_prev; H_m x_hat + d]``, the output in uL/s.

        Parameters
        ----------
        x_hat, x_prev : (n,) ndarray
            Estimates at ``k`` and ``k-1`` (SI); ``x_prev=None``: at rest
            (``dx = 0``).
        disturbance : (p,) ndarray, optional
            Output disturbance ``d`` (m^3/s), default 0.

        """
        dx = np.zeros(self.n_states) if x_prev is None else x_hat - x_prev
        y = self.hm @ x_hat
        if disturbance is not None:
            y = y + disturbance * UL_S_PER_M3_S
        return np.concatenate([dx, y])

    def reference(self, y_ref) -> np.ndarray:
        """
        The setpoints over the horizon as one (N p,) vector in uL/s.

        Parameters
        ----------
        y_ref : (p,) or (N, p) array_like
            Flow setpoints (m^3/s): held over the horizon, or one row per
            predicted step ``k+1 .. k+N``.

        Raises
        ------
        ValueError
            Another shape, or a non-finite entry.

        """
        r = np.asarray(y_ref, dtype=float)
        big_n, p = self.horizon, self.n_outputs
        if r.shape == (p,):
            r = np.tile(r, (big_n, 1))
        elif r.shape != (big_n, p):
            raise ValueError(f"y_ref must have shape ({p},) (setpoint held over the horizon) "
                             f"or ({big_n}, {p}) (one row per step k+1..k+N), m^3/s; got "
                             f"{r.shape}")
        if not np.all(np.isfinite(r)):
            raise ValueError(f"y_ref must be finite (m^3/s), got {r.tolist()}")
        return r.reshape(-1) * UL_S_PER_M3_S

    def free_response(self, xa: np.ndarray) -> np.ndarray:
        """``Psi x(k)`` (N p,), uL/s: the predicted outputs with ``dU = 0``."""
        return self.psi @ xa
