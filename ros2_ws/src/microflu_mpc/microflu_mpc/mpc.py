"""
The paper's model predictive flow controller (section "MPC controller").

Pure numpy/scipy and a QP solver: no ROS here.  :class:`MPCController`
composes

* the prediction ``Y = Psi x(k) + Phi dU`` of the move form of the model
  (:mod:`microflu_mpc.prediction`, on ``model.h_ctrl``, the controlled flows);
* the condensed, scaled QP with hard pressure and rate bounds and soft,
  exactly penalised flow bounds (:mod:`microflu_mpc.mpc_qp`: cost, units and
  constraints);
* a QP back-end set up once per structure and updated per step
  (:mod:`microflu_mpc.qp`; OSQP in :mod:`microflu_mpc.qp_osqp`, DAQP in
  :mod:`microflu_mpc.qp_daqp`), chosen by ``MPCSettings.solver``;
* the output-disturbance filter that makes the loop offset-free
  (:mod:`microflu_mpc.disturbance`);
* active-set diagnostics (:mod:`microflu_mpc.active_set`), computed from the
  last solution only when they are read (``last_status.active``, ...).

The controller keeps the previous estimate, so a call with the estimate
``x_hat(k)`` builds ``x(k) = [x_hat(k) - x_hat(k-1); H_m x_hat(k) + d(k)]``
(the very first call, and the first after :meth:`MPCController.reset`, takes
``x_hat(k-1) = x_hat(k)``: at rest).

Solver
------
The back-end is set up once per structure (``N``, ``alpha``, model, penalty,
solver settings, and for a back-end that drops the slack of infinite flow
bounds, which bounds are finite); each step only fills ``q``, ``l`` and ``u``
(bounds tiled once per change, :meth:`CondensedQP.step_vectors
<microflu_mpc.mpc_qp.CondensedQP.step_vectors>`) and warm-starts from the
previous solution (see :mod:`microflu_mpc.qp_osqp` for OSQP's loose solve,
polish and tight second pass, :mod:`microflu_mpc.qp_daqp` for DAQP's hot
start).  A *solved* status is used;
*solved inaccurate* is used (and counted) if finite; anything else holds the
previous command and counts a fallback.  Whatever the solver returns, the
command passes the final safety clamp
(:func:`microflu_common.clamp.clamp_command`): finite, within the move bound
of ``u(k-1)`` and within ``[u_min, u_max]``.

"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from microflu_common.checks import all_finite, finite_vector
from microflu_common.clamp import clamp_command
from microflu_common.units import UL_S_PER_M3_S
from microflu_plant.simplified_model import DiscreteModel

from .active_set import active_masks, summarize
from .disturbance import OutputDisturbanceFilter
from .mpc_qp import CondensedQP
from .mpc_settings import STRUCTURAL, MPCSettings, MPCStatus, resolve_bounds
from .prediction import Prediction, check_model, same_model
from .qp import QPResult, QPStatus, make_backend

__all__ = ["MPCController", "MPCSettings", "MPCStatus"]


class MPCController:
    """
    Offset-free MPC of the paper on a :class:`DiscreteModel` (see module doc).

    Parameters
    ----------
    model : DiscreteModel
        ``F_m (n, n)``, ``G_m (n, m)``, ``H_m = h_ctrl (p, n)`` at sample time
        ``dt``; inputs are pressure references (Pa), outputs flows (m^3/s).
        As many inputs as outputs (one regulator per line) is not required.
    settings : MPCSettings

    Attributes
    ----------
    last_status : MPCStatus
        What the last :meth:`step` did.
    last_du : (N m,) ndarray or None
        The whole optimal move sequence of the last step (Pa); ``None`` on a
        fallback.
    rebuilds : int
        How many times the matrices and the QP were built.

    Examples
    --------
    >>> ctrl = MPCController(SimplifiedModel(bench).discretize(0.1), MPCSettings())
    >>> u = ctrl.step(x_hat, np.array([1e-9, 2e-9, 3e-9]))        # doctest: +SKIP

    """

    def __init__(self, model: DiscreteModel, settings: MPCSettings | None = None):
        self._model: DiscreteModel | None = None
        self._settings: MPCSettings | None = None
        self.last_status = MPCStatus()
        self._x_prev: np.ndarray | None = None
        self._u_last: np.ndarray | None = None
        self._filter: OutputDisturbanceFilter | None = None
        self.last_du: np.ndarray | None = None
        self.rebuilds = 0
        self._backend = None
        self.update_settings(settings or MPCSettings(), model=model)

    # ------------------------------------------------------------ properties
    @property
    def model(self) -> DiscreteModel:
        return self._model

    @property
    def settings(self) -> MPCSettings:
        return self._settings

    @property
    def n_states(self) -> int:
        return self._model.f.shape[0]

    @property
    def n_inputs(self) -> int:
        return self._model.g.shape[1]

    @property
    def n_outputs(self) -> int:
        return self._model.h_ctrl.shape[0]

    @property
    def horizon(self) -> int:
        return self._settings.horizon

    @property
    def psi(self) -> np.ndarray:
        """``Psi`` (N p, n + p), outputs in uL/s per SI state / per uL/s."""
        return self._pred.psi

    @property
    def phi(self) -> np.ndarray:
        """``Phi`` (N p, N m) in uL/s per Pa."""
        return self._pred.phi

    @property
    def output_disturbance(self) -> np.ndarray | None:
        """
        Output-disturbance estimate ``d(k)`` (m^3/s), ``None`` before the
        first measurement; see ``MPCSettings.offset_filter_time_s``.
        """
        return self._filter.value

    # ------------------------------------------------------------ set-up
    def update_settings(self, settings: MPCSettings | None = None, *,
                        model: DiscreteModel | None = None, **changes) -> bool:
        """
        Apply new settings and/or a new model; validated before anything changes.

        ``changes`` are :class:`MPCSettings` fields applied on top of
        ``settings`` (or the current settings).  The prediction matrices and the
        QP are rebuilt only when ``N``, ``alpha``, the soft penalty, the solver
        or its settings, the sample time or the model change; bounds only
        change the per-step vectors.

        Returns
        -------
        bool
            True if the matrices were rebuilt.

        Raises
        ------
        ValueError
            Invalid settings or model; the controller is left unchanged.

        """
        new = settings if settings is not None else self._settings
        if new is None:
            raise ValueError("no settings given")
        if not isinstance(new, MPCSettings):
            raise ValueError(f"settings must be an MPCSettings, got {type(new).__name__}")
        if changes:
            try:
                new = dataclasses.replace(new, **changes)
            except TypeError as exc:
                raise ValueError(f"unknown MPC setting: {exc}") from None
        new_model = model if model is not None else self._model
        n, m, p = check_model(new_model)
        bounds = resolve_bounds(new, m, p)

        old_s, old_m = self._settings, self._model
        rebuild = (old_s is None or old_m is None or model is not None and (
            model is not old_m and not same_model(model, old_m))
            or any(getattr(new, k) != getattr(old_s, k) for k in STRUCTURAL))
        finite = (np.isfinite(bounds["y_min"]), np.isfinite(bounds["y_max"]))
        rebuild = rebuild or (self._backend is not None
                              and self._backend.drop_infinite_slack and not all(
                                  np.array_equal(a, b) for a, b in zip(finite, self._finite)))
        if rebuild:
            self._build(new_model, new, finite)
            self.rebuilds += 1
            if old_m is not None and (old_m.f.shape != new_model.f.shape
                                      or old_m.g.shape != new_model.g.shape):
                self.reset()
        if self._filter is None or self._filter.n_outputs != p:
            self._filter = OutputDisturbanceFilter(p)
        self._model, self._settings, self._bounds = new_model, new, bounds
        self._qp.set_bounds(bounds, new.soft_penalty)
        return rebuild

    def _build(self, model: DiscreteModel, s: MPCSettings, finite) -> None:
        pred = Prediction.from_model(model, s.horizon)
        backend = make_backend(s.solver)
        qp = CondensedQP(pred, s.alpha, s.soft_penalty_quadratic,
                         finite if backend.drop_infinite_slack else None)
        rows = qp.a_mat.shape[0]
        backend.setup(qp.p_mat, np.zeros(qp.n_variables), qp.a_mat, np.full(rows, -np.inf),
                      np.full(rows, np.inf), s.qp_settings())
        self._pred, self._qp, self._backend, self._finite = pred, qp, backend, finite
        self._n, self._m, self._p = pred.n_states, pred.n_inputs, pred.n_outputs
        self._yd = np.empty((s.horizon, self._p))       # the held reference, uL/s
        self._xa = np.empty(self._n + self._p)          # the augmented state
        self._x_what = f"the simplified-model state {list(model.state_names)}"

    # ------------------------------------------------------------ running
    def reset(self) -> None:
        """
        Forget the previous estimate, command and output disturbance (next
        step starts at rest).
        """
        self._x_prev = None
        self._u_last = None
        if self._filter is not None:
            self._filter.reset()

    def augmented_state(self, x_hat: np.ndarray, x_prev: np.ndarray | None = None,
                        disturbance: np.ndarray | None = None) -> np.ndarray:
        """
        ``x(k) = [x_hat - x_prev; H_m x_hat + d]`` with the output in uL/s
        (``d`` in m^3/s, default 0).
        """
        return self._pred.augmented_state(x_hat, x_prev, disturbance)

    def problem(self, x_hat: np.ndarray, y_ref, u_prev: np.ndarray,
                x_prev: np.ndarray | None = None) -> dict:
        """
        The QP of one step in physical units, for independent checks.

        Minimise ``dU^T H dU / 2 + f^T dU + rho 1^T s + w s^T s`` subject to the
        bounds below, ``dU`` in Pa, ``s`` in uL/s::

            u_lo <= C2 dU <= u_hi          du_lo <= dU <= du_hi
            Phi dU - s <= y_hi             Phi dU + s >= y_lo        s >= 0

        Returns a dict with ``hessian, gradient, c2, u_lo, u_hi, du_lo,
        du_hi, phi, y_lo, y_hi, rho, w, free_response, tracking_error``.
        """
        x_hat, u_prev = self._check_inputs(x_hat, u_prev)
        free = self._pred.free_response(self.augmented_state(x_hat, x_prev))
        prob = self._qp.physical(self._qp.bounds(free, self._pred.reference(y_ref), u_prev,
                                                 self._bounds))
        prob["rho"] = self._settings.soft_penalty
        prob["w"] = self._settings.soft_penalty_quadratic
        return prob

    def _check_inputs(self, x_hat, u_prev) -> tuple[np.ndarray, np.ndarray]:
        x_hat = finite_vector(x_hat, self._n, "x_hat", self._x_what)
        if u_prev is None:
            u_prev = self._u_last if self._u_last is not None else np.clip(
                np.zeros(self._m), self._bounds["u_min"], self._bounds["u_max"])
        return x_hat, finite_vector(u_prev, self._m, "u_prev", "last pressure references, Pa")

    def step(self, x_hat: np.ndarray, y_ref, u_prev: np.ndarray | None = None,
             y_meas: np.ndarray | None = None) -> np.ndarray:
        """
        One control step: estimate in, clamped pressure references out.

        Parameters
        ----------
        x_hat : (n,) ndarray
            State estimate ``x_hat(k)`` (SI, order of ``model.state_names``).
        y_ref : (p,) or (N, p) ndarray
            Flow setpoints (m^3/s): held over the horizon, or one row per
            predicted step ``k+1 .. k+N`` (a preview of a known profile).
        u_prev : (m,) ndarray, optional
            The command actually applied at ``k-1`` (Pa); default: this
            controller's last output (``u_min`` clipped zero before the first).
        y_meas : (p,) ndarray, optional
            The measured flows of the same instant (m^3/s), for the
            offset-free output-disturbance filter
            (``MPCSettings.offset_filter_time_s``); ignored when it is inf.

        Returns
        -------
        (m,) ndarray
            ``u(k) = u(k-1) + du(k)`` (Pa gauge), finite, within the move bound
            and ``[u_min, u_max]``.  On a solver failure: ``u(k-1)`` (clamped).

        """
        x_hat, u_prev = self._check_inputs(x_hat, u_prev)
        yd = self._reference(y_ref)
        d = self._filter.update(y_meas, self._model.h_ctrl @ x_hat, dt=self._model.dt,
                                tau=self._settings.offset_filter_time_s)
        free = self._pred.psi @ self._augmented(x_hat, d)
        self._x_prev = x_hat.copy()
        q, lo, hi = self._qp.step_vectors(free, yd, u_prev)
        st = self.last_status
        st.steps += 1
        t0 = time.perf_counter()
        self._backend.update(q=q, l=lo, u=hi)
        res = self._backend.solve()
        st.solve_time_s = time.perf_counter() - t0
        u = self._apply(res, u_prev, free)
        safe = self.safety_clamp(u, u_prev)
        st.clamp_pair = (u, safe)               # st.clamped is computed when read
        self._u_last = safe.copy()
        return safe

    def _reference(self, y_ref) -> np.ndarray:
        """
        :meth:`Prediction.reference` into a buffer kept between steps for a
        setpoint held over the horizon (the same numbers).
        """
        r = np.asarray(y_ref, dtype=float)
        if r.shape != (self._p,) or not all_finite(r):
            return self._pred.reference(r)          # a preview, or the error
        np.multiply(r, UL_S_PER_M3_S, out=self._yd)  # every row: r in uL/s
        return self._yd.reshape(-1)

    def _augmented(self, x_hat: np.ndarray, d: np.ndarray | None) -> np.ndarray:
        """
        :meth:`augmented_state` against the previous estimate, into a
        buffer kept between steps (the same numbers).
        """
        xa, n = self._xa, self._n
        if self._x_prev is None:
            xa[:n] = 0.0
        else:
            np.subtract(x_hat, self._x_prev, out=xa[:n])
        y = xa[n:]
        np.dot(self._pred.hm, x_hat, out=y)
        if d is not None:
            y += d * UL_S_PER_M3_S
        return xa

    def _apply(self, res: QPResult, u_prev: np.ndarray, free: np.ndarray) -> np.ndarray:
        """The command before the clamp from a solve; fills :attr:`last_status`."""
        st = self.last_status
        st.refined = res.refined
        st.refinements += int(res.refined)
        st.status, st.status_val, st.iterations = res.status.value, res.status_val, \
            res.iterations
        st.polished = res.polished
        ok = res.status.usable
        x = res.x
        if ok and (x is None or x.shape != (self._qp.n_variables,) or not all_finite(x)):
            ok = False
            st.status = f"{st.status} (non-finite solution)"
        st.used = ok
        if not ok:
            self.last_du = None
            st.fallbacks += 1
            st.objective = float("nan")
            st.on_demand(None)
            return u_prev.copy()
        if res.status is QPStatus.SOLVED_INACCURATE:
            st.inaccurate += 1
        du = x[:self._qp.n_moves] * self._qp.u_scale
        st.objective = float(res.objective)
        # active set and slack are for diagnostics: computed when asked for
        st.on_demand(lambda: self._diagnose(x, u_prev, free, self._bounds))
        self.last_du = du
        return u_prev + du[:self._m]

    def safety_clamp(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """
        Finite, within ``du_max`` of ``u_prev``, then within ``[u_min, u_max]``
        (the pressure bounds win if they moved past ``u_prev``); a non-finite
        entry holds ``u_prev`` on that line (:func:`clamp_command`).
        """
        b = self._bounds
        return clamp_command(u, u_prev, u_min_pa=b["u_min"], u_max_pa=b["u_max"],
                             du_max_pa=b["du_max"])

    def _diagnose(self, x: np.ndarray, u_prev: np.ndarray, free: np.ndarray,
                  bounds: dict) -> tuple[dict, tuple, float]:
        """``(active counts, active now, largest slack in uL/s)`` of a solution."""
        m, p, big_n, qp = self._m, self._p, self.horizon, self._qp
        du, slack = qp.split(x)
        u_traj = (np.tile(u_prev, big_n) + qp.c2 @ du).reshape(big_n, m)
        y_pred = (free + qp.pred.phi @ du).reshape(big_n, p)
        counts, now = summarize(active_masks(u_traj, du.reshape(big_n, m), y_pred, bounds))
        return counts, now, float(max(0.0, np.max(slack))) if qp.n_slack else 0.0
