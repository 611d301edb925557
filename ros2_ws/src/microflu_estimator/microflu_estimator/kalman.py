r"""
The paper's discrete Kalman filter on the simplified model (section
"State observer"), as a pure-numpy core (no rclpy).

Model (``microflu_plant.simplified_model``, zero-order hold at ``T``):

.. math::

    x_m(k+1) = F_m x_m(k) + G_m u(k) + w(k), \qquad
    y(k) = H_m x_m(k) + v(k), \qquad
    w \sim N(0, Q_{KF}),\; v \sim N(0, R_{KF})

One step (the paper's eqs., predict with ``u(k-1)``, update with ``y(k)``):

.. math::

    x'(k) &= F_m \hat x(k-1) + G_m u(k-1), \qquad
    P'(k) = F_m \hat P(k-1) F_m^T + Q_{KF}, \\
    S(k) &= H_m P'(k) H_m^T + R_{KF}, \qquad
    K(k) = P'(k) H_m^T S(k)^{-1}, \\
    \hat x(k) &= x'(k) + K(k) \nu(k), \qquad \nu(k) = y(k) - H_m x'(k), \\
    \hat P(k) &= (I - K H_m) P'(k) (I - K H_m)^T + K R_{KF} K^T .

The covariance update is written in Joseph form (algebraically equal to the
paper's ``P' - K H P'`` but symmetric and positive semi-definite by
construction, whatever the rounding of ``K``), and ``P`` is re-symmetrised
after every step, so it stays symmetric positive definite over arbitrarily
long runs (``tests`` iterate 24 h at 10 Hz).  The states span ~30 orders of
magnitude (flows ~1e-9 m^3/s, pressures ~1e4 Pa); every operation above is a
sum of dimensionally consistent terms, so floating point handles the scales
without an explicit state scaling, and the checks here
(:func:`is_symmetric_positive_definite`) work on the correlation matrix
``D^-1/2 P D^-1/2`` rather than on ``P`` itself.

The normalised innovation squared ``NIS = nu^T S^-1 nu`` is chi-square with
``p`` (number of measurements used) degrees of freedom when the model is right.

Measured regulator pressures.  The measured output ``H_m`` may carry more rows
than the controlled flows (``DiscreteModel.h_meas`` vs ``h_ctrl``):
:func:`measured_model` appends one row per line selecting ``P_i^reg`` (the
regulators' pressure read-back, ``flow_rates.effort``), with its own noise
(:func:`measurement_noise`).  Those rows are *optional outputs*: a ``NaN`` in
them means "not measured this sample" and the update uses the other rows only
(the same arithmetic, to the last bit, as a filter without those rows).  The
controlled output ``h_ctrl`` is never changed.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from microflu_common.checks import finite_vector
from microflu_plant.simplified_model import DiscreteModel, SimplifiedModel, check_discrete_model

#: the paper's scales: Q_Q = beta * diag(1, .., 1, N^2) * 1e-18, Q_P = beta * I * 1e8
PAPER_FLOW_SCALE_M6_S2 = 1.0e-18
PAPER_PRESSURE_SCALE = 1.0e8
#: the paper's beta and R_KF entry, (m^3/s)^2
PAPER_BETA = 1.0e-4
PAPER_R_M6_S2 = 1.0e-20
#: default initial covariance entries: the paper's characteristic scales
DEFAULT_INITIAL_FLOW_VARIANCE_M6_S2 = 1.0e-18     # (1 uL/s)^2
DEFAULT_INITIAL_PRESSURE_VARIANCE = 1.0e8         # (10 kPa)^2, (10 kPa/s)^2, ...


# ----------------------------------------------------------------- helpers
def _diagonal(values: Sequence[float] | np.ndarray, size: int, name: str,
              *, positive: bool) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.size != size:
        raise ValueError(f"{name} must be {size} numbers, got shape {arr.shape} "
                         f"({np.ravel(arr).tolist()})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if positive and not np.all(arr > 0):
        raise ValueError(f"{name} must be > 0 (variances), got {arr.tolist()}")
    if not positive and not np.all(arr >= 0):
        raise ValueError(f"{name} must be >= 0 (variances), got {arr.tolist()}")
    return arr


def _scaled(m: np.ndarray) -> np.ndarray:
    """``D^-1/2 M D^-1/2`` with ``D = diag(M)`` (zero diagonal entries kept)."""
    d = np.sqrt(np.abs(np.diag(m)))
    d = np.where(d > 0, d, 1.0)
    return m / np.outer(d, d)


def is_symmetric_positive_definite(p: np.ndarray, rtol: float = 1.0e-9) -> bool:
    """
    Whether ``p`` is symmetric (to ``rtol`` of ``sqrt(p_ii p_jj)``) with a
    positive diagonal and a Cholesky-factorisable correlation matrix.

    Scale-free: works for covariances whose entries span many decades, where
    ``eigvalsh(p)`` would lose the small eigenvalues to rounding.
    """
    p = np.asarray(p, dtype=float)
    if p.ndim != 2 or p.shape[0] != p.shape[1] or not np.all(np.isfinite(p)):
        return False
    diag = np.diag(p)
    if not np.all(diag > 0):
        return False
    c = _scaled(p)
    if np.max(np.abs(c - c.T)) > rtol:
        return False
    try:
        np.linalg.cholesky(0.5 * (c + c.T))
    except np.linalg.LinAlgError:
        return False
    return True


def _covariance(m: np.ndarray | Sequence[float], n: int, name: str, *,
                definite: bool) -> np.ndarray:
    """
    Validate a covariance: a 1-D array is its diagonal, else an ``(n, n)``
    symmetric positive (semi-)definite matrix.
    """
    arr = np.asarray(m, dtype=float)
    if arr.ndim == 1:
        return np.diag(_diagonal(arr, n, f"{name} diagonal", positive=definite))
    if arr.shape != (n, n):
        raise ValueError(f"{name} must be ({n}, {n}) or its {n} diagonal entries, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    diag = np.diag(arr)
    if np.any(diag < 0) or (definite and np.any(diag <= 0)):
        raise ValueError(f"{name} must have {'positive' if definite else 'non-negative'} "
                         f"diagonal entries (variances), got {diag.tolist()}")
    zero = diag == 0
    if np.any(arr[zero, :] != 0) or np.any(arr[:, zero] != 0):
        raise ValueError(f"{name}: a state with zero variance cannot be correlated")
    c = _scaled(arr)
    if np.max(np.abs(c - c.T)) > 1.0e-9:
        raise ValueError(f"{name} must be symmetric")
    arr = 0.5 * (arr + arr.T)
    eig = np.linalg.eigvalsh(_scaled(arr))
    if definite and not np.min(eig) > 1.0e-12:
        raise ValueError(f"{name} must be positive definite (smallest eigenvalue of its "
                         f"correlation matrix {np.min(eig):.3g})")
    if not definite and np.min(eig) < -1.0e-9:
        raise ValueError(f"{name} must be positive semi-definite (smallest eigenvalue of "
                         f"its correlation matrix {np.min(eig):.3g})")
    return arr


# ----------------------------------------------------------------- tuning
def paper_process_noise(model: SimplifiedModel, beta: float = PAPER_BETA,
                        q_flow_diag: Sequence[float] | np.ndarray | None = None,
                        q_pressure_diag: Sequence[float] | np.ndarray | None = None
                        ) -> np.ndarray:
    r"""
    The paper's block-diagonal process noise ``Q_KF``.

    .. math::

        Q_{KF} = \mathrm{blkdiag}(Q_Q, Q_P), \quad
        Q_Q = \beta\,\mathrm{diag}(1, \dots, 1, N^2)\,10^{-18}, \quad
        Q_P = \beta\,I\,10^{8}

    with ``Q_Q`` on the flows ``Q_1..Q_N, Q_out`` (``model.flow_indices``)
    and ``Q_P`` on ``P_M`` and the regulator states
    (``model.pressure_indices``).  The outlet entry is ``N^2`` (9 for the
    paper's three lines) because the outlet carries the sum of the ``N`` inlet
    flows, so its characteristic value (hence noise std) is ``N`` times larger.

    Parameters
    ----------
    model : SimplifiedModel
        Gives the block sizes (line count, regulator orders).
    beta : float
        Dimensionless trade-off factor (> 0); the paper uses 1e-4.  Not applied
        to a block given explicitly.
    q_flow_diag : sequence of float, optional
        Explicit variances ((m^3/s)^2) of the ``N + 1`` flow states, e.g. the
        paper's real-rig ``[50, 1, 10, 100] * 1e-20``.
    q_pressure_diag : sequence of float, optional
        Explicit variances of the pressure states in ``model.state_names``
        order (Pa^2 for pressures, (Pa/s^k)^2 for their k-th derivatives), e.g.
        the paper's real-rig ``[10, 10, 10, 10, 1, 1, 1, 1, 1] * 1e5``.

    Returns
    -------
    (n, n) ndarray

    Raises
    ------
    ValueError
        ``beta`` not finite and > 0, or a diagonal of the wrong length or with a
        negative or non-finite entry.

    """
    n_lines = len(model.flow_indices) - 1
    beta = float(beta)
    if not (np.isfinite(beta) and beta > 0):
        raise ValueError(f"beta must be finite and > 0, got {beta}")
    qq = _block(q_flow_diag, lambda: beta * PAPER_FLOW_SCALE_M6_S2 * np.concatenate(
        (np.ones(n_lines), [float(n_lines ** 2)])), len(model.flow_indices),
        f"q_flow_diag (variances of {n_lines} line flows + outlet, (m^3/s)^2)")
    qp = _block(q_pressure_diag,
                lambda: beta * PAPER_PRESSURE_SCALE * np.ones(len(model.pressure_indices)),
                len(model.pressure_indices), "q_pressure_diag (variances of P_M and the "
                f"regulator states {[model.state_names[i] for i in model.pressure_indices[1:]]})")
    q = np.zeros((model.n_states, model.n_states))
    q[model.flow_indices, model.flow_indices] = qq
    q[model.pressure_indices, model.pressure_indices] = qp
    return q


def _block(explicit, beta_form, size: int, name: str) -> np.ndarray:
    """
    An explicit diagonal block (checked), or the paper's ``beta_form()``
    when none (None or empty) is given.
    """
    if explicit is None or len(explicit) == 0:
        return beta_form()
    return _diagonal(explicit, size, name, positive=False)


def paper_measurement_noise(model: SimplifiedModel,
                            r_diag: float | Sequence[float] = PAPER_R_M6_S2) -> np.ndarray:
    """``R_KF = diag(r)`` ((m^3/s)^2); a scalar gives the paper's ``I_p * r``."""
    p = model.n_outputs
    r = np.full(p, float(r_diag)) if np.ndim(r_diag) == 0 else r_diag
    return np.diag(_diagonal(r, p, "r_diag (flow-meter noise variances, (m^3/s)^2)",
                             positive=True))


def initial_covariance(model: SimplifiedModel,
                       flow_variance: float = DEFAULT_INITIAL_FLOW_VARIANCE_M6_S2,
                       pressure_variance: float = DEFAULT_INITIAL_PRESSURE_VARIANCE
                       ) -> np.ndarray:
    """
    Diagonal ``P_0``: ``flow_variance`` ((m^3/s)^2) on the flow block and
    ``pressure_variance`` (Pa^2, (Pa/s^k)^2) on the pressure block.
    """
    for name, v in (("flow_variance", flow_variance), ("pressure_variance", pressure_variance)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"initial {name} must be finite and > 0, got {v}")
    d = np.empty(model.n_states)
    d[model.flow_indices] = flow_variance
    d[model.pressure_indices] = pressure_variance
    return np.diag(d)


def measured_model(model: SimplifiedModel, dt: float, pressures: bool) -> DiscreteModel:
    """
    The ZOH model at ``dt`` whose measured output is the flow meters and,
    if ``pressures``, the regulator pressures ``P_i^reg`` (one row per line,
    after the flows); ``h_ctrl`` stays the line flows.
    """
    d = model.discretize(dt)
    if not pressures:
        return d
    e = np.zeros((model.n_inputs, model.n_states))
    e[np.arange(model.n_inputs), model.regulator_pressure_indices] = 1.0
    return DiscreteModel(f=d.f, g=d.g, h_ctrl=d.h_ctrl, dt=d.dt, state_names=d.state_names,
                         h_meas=np.vstack((d.h_meas, e)))


def measurement_noise(model: SimplifiedModel, r_flow: np.ndarray,
                      r_pressure_pa2: Sequence[float] | None) -> np.ndarray:
    """
    ``blkdiag(R_flow, diag(r_pressure_pa2))``: the flow meters' noise
    ((m^3/s)^2) and, unless None, the pressure read-backs' (Pa^2, > 0, one per
    line), in the row order of :func:`measured_model`.
    """
    if r_pressure_pa2 is None:
        return r_flow
    rp = _diagonal(r_pressure_pa2, model.n_inputs,
                   "r_pressure_diag_pa2 (pressure read-back noise variances, Pa^2)", positive=True)
    p = r_flow.shape[0]
    r = np.zeros((p + rp.size, p + rp.size))
    r[:p, :p] = r_flow
    r[p:, p:] = np.diag(rp)
    return r


# ----------------------------------------------------------------- filter
class KalmanFilter:
    """
    Discrete Kalman filter ``x(k+1) = F x + G u + w``, ``y = H x + v``
    (see the module doc for the equations).

    Parameters
    ----------
    model : DiscreteModel
        ``F (n, n)``, ``G (n, m)``, ``H (p, n)``.
    q : ndarray
        Process noise ``(n, n)`` (symmetric PSD) or its ``n`` diagonal entries.
    r : ndarray
        Measurement noise ``(p, p)`` (symmetric PD) or its ``p`` diagonal entries.
    x0 : ndarray, optional
        Prior state at the first measurement (default zeros: at rest, zero gauge
        pressure).
    p0 : ndarray, optional
        Prior covariance ``(n, n)`` or diagonal (default ``q``).
    optional_outputs : sequence of int, optional
        Rows of ``y`` that may be ``NaN`` (not measured this sample: the
        update uses the other rows); every other row must be finite.

    Attributes
    ----------
    x : (n,) ndarray
        Current estimate (a posteriori after :meth:`step`/:meth:`update`, a
        priori after :meth:`predict`).
    p : (n, n) ndarray
        Its covariance.
    gain : (n, p) ndarray or None
        Kalman gain of the last update.
    last_innovation : (p,) ndarray or None
        ``y - H x'`` of the last update (NaN in the rows not measured); None
        after a predict-only step.
    last_nis : float
        ``nu^T S^-1 nu`` of the last update (over the rows used); NaN after a
        predict-only step.
    last_rows : (k,) ndarray of int
        The output rows the last update used (empty after a predict-only step).
    steps : int
        Predictions made since the last reset.

    """

    def __init__(self, model: DiscreteModel, q: np.ndarray, r: np.ndarray,
                 x0: np.ndarray | None = None, p0: np.ndarray | None = None,
                 optional_outputs: Sequence[int] = ()):
        f, g, h = check_discrete_model(model, "h_meas")   # the measured output
        n = f.shape[0]
        self.model = model
        self.n_states, self.n_inputs, self.n_outputs = n, g.shape[1], h.shape[0]
        self._f, self._g, self._h = f, g, h
        self._ft, self._ht = f.T.copy(), h.T.copy()
        self._eye = np.eye(n)
        opt = np.zeros(h.shape[0], dtype=bool)
        opt[np.asarray(optional_outputs, dtype=int)] = True
        self._optional = opt
        self._all_rows = np.arange(h.shape[0])
        self.set_noise(q, r)
        self.reset(x0, p0)

    # ------------------------------------------------------------ set-up
    @property
    def q(self) -> np.ndarray:
        return self._q.copy()

    @property
    def r(self) -> np.ndarray:
        return self._r.copy()

    def set_noise(self, q: np.ndarray, r: np.ndarray) -> None:
        """
        Replace ``Q_KF`` and ``R_KF`` (live retuning): used from the next step
        on; the estimate and its covariance are kept.  Both are validated
        before either is changed.
        """
        q = _covariance(q, self.n_states, "Q (process noise)", definite=False)
        r = _covariance(r, self.n_outputs, "R (measurement noise)", definite=True)
        self._q, self._r = q, r

    def reset(self, x0: np.ndarray | None = None, p0: np.ndarray | None = None) -> None:
        """Restart from the prior ``x0``, ``p0`` (defaults as in the constructor)."""
        n = self.n_states
        if x0 is None:
            x = np.zeros(n)
        else:
            x = np.asarray(x0, dtype=float)
            if x.shape != (n,) or not np.all(np.isfinite(x)):
                raise ValueError(f"x0 must be {n} finite values, got shape {x.shape}")
            x = x.copy()
        p = self._q.copy() if p0 is None else _covariance(p0, n, "P0 (initial covariance)",
                                                          definite=True)
        if p0 is None and not is_symmetric_positive_definite(p):
            raise ValueError("p0 defaults to Q, which is singular here: pass p0 explicitly")
        self.x, self.p = x, p
        self.gain: np.ndarray | None = None
        self.last_innovation: np.ndarray | None = None
        self.last_nis = float("nan")
        self.last_rows = self._all_rows[:0]
        self._last_s: np.ndarray | None = None
        self.steps = 0

    def _check_u(self, u: np.ndarray) -> np.ndarray:
        return finite_vector(u, self.n_inputs, "u", "pressure references, Pa")

    def _check_y(self, y: np.ndarray) -> np.ndarray:
        """``y`` as an array; NaN allowed in the optional rows only."""
        y = np.asarray(y, dtype=float)
        if not self._optional.any():
            return finite_vector(y, self.n_outputs, "y", "measured output, m^3/s")
        missing = np.isnan(y) if y.shape == (self.n_outputs,) else None
        if missing is None or np.any(missing & ~self._optional) or \
                not np.all(np.isfinite(y[~missing])):
            return finite_vector(y, self.n_outputs, "y", "measured output, m^3/s; NaN only "
                                 f"in the optional rows {self._all_rows[self._optional].tolist()}")
        return y

    def _rows(self, y: np.ndarray) -> np.ndarray | None:
        """The measured rows of a checked ``y`` (None: all of them)."""
        if not self._optional.any():
            return None
        rows = self._all_rows[~np.isnan(y)]
        return None if rows.size == self.n_outputs else rows

    def _measurement(self, rows: np.ndarray | None):
        """``H``, ``H^T`` (contiguous, as the full-row case) and ``R`` of ``rows``."""
        if rows is None:
            return self._h, self._ht, self._r
        h = self._h[rows]
        return h, np.ascontiguousarray(h.T), self._r[np.ix_(rows, rows)]

    # ------------------------------------------------------------ the filter
    def predict(self, u_prev: np.ndarray) -> np.ndarray:
        """Time update with the input held over the last interval; returns ``x'``."""
        u = self._check_u(u_prev)
        f = self._f
        self.x = f @ self.x + self._g @ u
        p = f @ self.p @ self._ft + self._q
        self.p = 0.5 * (p + p.T)
        self.last_innovation = None
        self.last_nis = float("nan")
        self.last_rows = self._all_rows[:0]
        self._last_s = None
        self.steps += 1
        return self.x.copy()

    def update(self, y: np.ndarray) -> np.ndarray:
        """
        Update the estimate (Joseph form) with ``y`` (NaN in an optional row:
        that row is not used); returns ``x_hat``.
        """
        y = self._check_y(y)
        rows = self._rows(y)
        h, ht, r = self._measurement(rows)
        p = self.p
        pht = p @ ht
        s = h @ pht + r
        s = 0.5 * (s + s.T)
        nu = (y if rows is None else y[rows]) - h @ self.x
        # one solve gives S^-1 H P' (-> K^T) and S^-1 nu (-> NIS)
        sol = np.linalg.solve(s, np.column_stack((pht.T, nu)))
        k = sol[:, :-1].T
        a = self._eye - k @ h
        p = a @ p @ a.T + k @ r @ k.T
        self.p = 0.5 * (p + p.T)
        self.x = self.x + k @ nu
        self.gain = k
        self.last_rows = self._all_rows if rows is None else rows
        self.last_innovation = nu if rows is None else np.full(self.n_outputs, np.nan)
        if rows is not None:
            self.last_innovation[rows] = nu
        self._last_s = s
        self.last_nis = float(nu @ sol[:, -1])
        return self.x.copy()

    def nis_of(self, rows: Sequence[int]) -> tuple[float, int]:
        """
        ``(NIS, dimension)`` of the last update's innovation restricted to
        the output ``rows`` it used (``nu_r^T S_rr^-1 nu_r``, chi-square with
        that dimension for a consistent filter); ``(NaN, 0)`` if it used none
        of them (or after a predict-only step).
        """
        if self._last_s is None or self.last_innovation is None:
            return float("nan"), 0
        pos = np.flatnonzero(np.isin(self.last_rows, np.asarray(rows, dtype=int)))
        if pos.size == 0:
            return float("nan"), 0
        nu = self.last_innovation[self.last_rows[pos]]
        s = self._last_s[np.ix_(pos, pos)]
        return float(nu @ np.linalg.solve(s, nu)), int(pos.size)

    def step(self, u_prev: np.ndarray, y: np.ndarray | None) -> np.ndarray:
        """
        One sample: predict with ``u(k-1)``, then update with ``y(k)``.

        ``y=None`` (a missing or invalid measurement) predicts only.
        Returns the new estimate.
        """
        if y is not None:
            y = self._check_y(y)   # checked before anything changes
        self.predict(u_prev)
        if y is None:
            return self.x.copy()
        return self.update(y)

    def innovation_nis(self, y: np.ndarray, rows: Sequence[int] | None = None) -> float:
        """
        The NIS ``nu^T S^-1 nu`` that :meth:`update` with ``y`` would give
        (``nu = y - H x``, ``S = H P H^T + R`` of the current, predicted
        state), without changing anything.  ``rows``: only those output rows
        (the measured ones among them); NaN if none of them is measured.
        """
        y = self._check_y(y)
        measured = ~np.isnan(y)
        if rows is not None:
            keep = np.zeros(self.n_outputs, dtype=bool)
            keep[np.asarray(rows, dtype=int)] = True
            measured &= keep
        if not measured.any():
            return float("nan")
        sel = None if measured.all() else self._all_rows[measured]
        h, ht, r = self._measurement(sel)
        s = h @ self.p @ ht + r
        nu = (y if sel is None else y[sel]) - h @ self.x
        return float(nu @ np.linalg.solve(0.5 * (s + s.T), nu))

    def widen(self, p_add: np.ndarray) -> None:
        """
        Add ``p_add`` (n, n, symmetric >= 0) to the covariance: the state
        is kept, its uncertainty grows (re-acquisition after a long
        prediction).
        """
        p_add = np.asarray(p_add, dtype=float)
        if p_add.shape != self.p.shape:
            raise ValueError(f"p_add must be {self.p.shape}, got {p_add.shape}")
        self.p = self.p + 0.5 * (p_add + p_add.T)

    # ------------------------------------------------------------ read-outs
    def std(self) -> np.ndarray:
        """Standard deviation of each state estimate, ``sqrt(diag P)``."""
        # np.clip(d, 0.0, None) is np.maximum(d, 0.0), without its wrapper (every step)
        return np.sqrt(np.maximum(self.p.diagonal(), 0.0))

    def output(self) -> np.ndarray:
        """Estimated measured outputs ``H x``."""
        return self._h @ self.x
