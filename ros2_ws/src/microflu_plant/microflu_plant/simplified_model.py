r"""
The simplified linear model used by the observer and the controller
(the paper's Table 2 and eqs. 19-23).

Each line + chip inlet is one element (``R_i = R_i^chip + R_i^line``,
``I_i = I_i^chip + I_i^line``), the reservoir pressure equals the regulator
pressure and all pressures are gauge.  With ``N`` lines and regulator orders
``n_i`` the state is

``x_m = [Q_1 .. Q_N, Q_out, P_M, z_1, .., z_N]``,  ``z_i = [P_i^reg, P_i^reg', ...]``

(``n = N + 2 + sum n_i``; 13 for the paper's rig), the input is the vector of
regulator references ``u`` (Pa) and the output the line flows ``y = Q`` (m^3/s):

.. math::

    I_i \dot Q_i = P_i^{reg} - P_M - R_i Q_i, \qquad
    I_{out} \dot Q_{out} = P_M - R_{out} Q_{out}, \qquad
    C^{chip} \dot P_M = \textstyle\sum_i Q_i - Q_{out},

plus the regulator blocks ``u_i = P + c_1 P' + ... + c_n P^{(n)}``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from microflu_common.regulator_model import RegulatorModel, check_model

from .bench import Bench
from .hydraulics import LumpedBench, lumped_elements
from .linear import regulator_block, regulator_state_names, zoh_discretize


@dataclass(frozen=True)
class DiscreteModel:
    """
    ``x(k+1) = F x(k) + G u(k)`` at sample time ``dt`` with two outputs:

    * the **controlled** output ``y(k) = H_ctrl x(k)``, what the controller
      tracks (the line flows, m^3/s);
    * the **measured** output ``z(k) = H_meas x(k)``, what the sensors give
      the estimator (the flow meters, and the regulators' pressures where a
      model adds them).

    ``h_meas`` defaults to ``h_ctrl`` (flow meters only).
    """

    f: np.ndarray
    g: np.ndarray
    h_ctrl: np.ndarray
    dt: float
    state_names: tuple[str, ...]
    h_meas: np.ndarray | None = None

    def __post_init__(self):
        if self.h_meas is None:
            object.__setattr__(self, "h_meas", self.h_ctrl)


def check_discrete_model(model: DiscreteModel, output: str = "h_ctrl"
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    ``F``, ``G`` and the chosen output matrix of ``model`` as float arrays,
    checked once for every user (the filter takes ``h_meas``, the MPC
    ``h_ctrl``).

    Raises
    ------
    ValueError
        Mismatched shapes, non-finite entries or ``dt`` not > 0; the message
        names the matrix and the expected shape.

    """
    f, g, h = (np.asarray(model.f, float), np.asarray(model.g, float),
               np.asarray(getattr(model, output), float))
    if f.ndim != 2 or f.shape[0] != f.shape[1]:
        raise ValueError(f"model F must be square (n, n), got shape {f.shape}")
    n = f.shape[0]
    if g.ndim != 2 or g.shape[0] != n:
        raise ValueError(f"model G must have shape ({n}, m) to match F, got {g.shape}")
    if h.ndim != 2 or h.shape[1] != n:
        raise ValueError(f"model {output} must have shape (p, {n}) to match F, got {h.shape}")
    for name, a in (("F", f), ("G", g), (output, h)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"model {name} has non-finite entries")
    dt = model.dt
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
        raise ValueError(f"model dt must be > 0 (s), got {dt!r}")
    return f, g, h


class SimplifiedModel:
    """
    Continuous ``x' = A x + B u``, ``y = H_ctrl x`` of a bench (see module doc).

    Parameters
    ----------
    bench : Bench
        The validated bench description.

    Attributes
    ----------
    a, b : ndarray
        ``(n, n)`` and ``(n, N)`` matrices.
    h_ctrl, h_meas : ndarray
        ``(N, n)``: controlled output (line flows) and measured output (the
        flow meters: the same flows).
    state_names : tuple of str
    flow_indices : ndarray of int
        Indices of ``Q_1..Q_N, Q_out`` (the Kalman filter's flow block).
    pressure_indices : ndarray of int
        Indices of ``P_M`` and all regulator states (its pressure block).
    regulator_pressure_indices : ndarray of int
        Index of ``P_i^reg`` for each line.

    """

    def __init__(self, bench: Bench):
        self.bench = bench
        self.lumped: LumpedBench = lumped_elements(bench)
        lb = self.lumped
        n_lines = bench.n_lines
        orders = bench.regulator_orders
        n = n_lines + 2 + sum(orders)
        i_out, i_pm = n_lines, n_lines + 1
        a = np.zeros((n, n))
        b = np.zeros((n, n_lines))
        names = [f"{name}.q" for name in bench.line_names] + ["q_out", "p_junction"]
        reg_p = []
        offset = n_lines + 2
        for i, (r, ind) in enumerate(zip(lb.r_total, lb.l_total)):
            a[i, i] = -r / ind
            a[i, i_pm] = -1.0 / ind
            a[i, offset] = 1.0 / ind
            a[i_pm, i] = 1.0 / lb.c_chip
            ar, br = regulator_block(bench.regulators[i])
            k = orders[i]
            a[offset:offset + k, offset:offset + k] = ar
            b[offset:offset + k, i] = br[:, 0]
            names += regulator_state_names(bench.line_names[i], k)
            reg_p.append(offset)
            offset += k
        a[i_out, i_out] = -lb.r_out / lb.l_out
        a[i_out, i_pm] = 1.0 / lb.l_out
        a[i_pm, i_out] = -1.0 / lb.c_chip
        h = np.zeros((n_lines, n))
        h[:, :n_lines] = np.eye(n_lines)

        self.a, self.b = a, b
        self.h_ctrl, self.h_meas = h, h.copy()
        self.state_names: tuple[str, ...] = tuple(names)
        self.n_states, self.n_inputs, self.n_outputs = n, n_lines, n_lines
        self.flow_indices = np.arange(n_lines + 1)
        self.pressure_indices = np.arange(n_lines + 1, n)
        self.regulator_pressure_indices = np.asarray(reg_p)

    def dc_gain(self) -> np.ndarray:
        """Steady-state flows per unit reference, ``-H_ctrl A^{-1} B`` (m^3/s/Pa)."""
        return -self.h_ctrl @ np.linalg.solve(self.a, self.b)

    def steady_state(self, u: np.ndarray) -> np.ndarray:
        """State at rest under constant references ``u`` (Pa gauge)."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n_inputs,):
            raise ValueError(f"u must have shape ({self.n_inputs},), got {u.shape}")
        return -np.linalg.solve(self.a, self.b @ u)

    def discretize(self, dt: float) -> DiscreteModel:
        """Exact zero-order-hold model at sample time ``dt`` (s)."""
        f, g = zoh_discretize(self.a, self.b, dt)
        return DiscreteModel(f=f, g=g, h_ctrl=self.h_ctrl.copy(), dt=float(dt),
                             state_names=self.state_names, h_meas=self.h_meas.copy())


def adapted_model(bench: Bench, models: Sequence[RegulatorModel]) -> SimplifiedModel:
    """
    The simplified model of ``bench`` with ``models`` as its regulators.

    Each line's regulator becomes ``models[i]`` (order and coefficients);
    its gain scales the reference where it enters the regulator block.  Used
    by the filter adopting published models and by the adaptive MPC.

    Raises
    ------
    ValueError
        Not one model per line, or a model that is not finite, positive-gain
        and stable (:func:`~microflu_common.regulator_model.check_model`).

    """
    if len(models) != bench.n_lines:
        raise ValueError(f"{len(models)} regulator models for the {bench.n_lines} lines "
                         f"{bench.line_names}; one per line is expected")
    for name, m in zip(bench.line_names, models):
        check_model(m, f"regulator model of '{name}'")
    adapted = dataclasses.replace(bench, regulators=tuple(tuple(m.coefficients) for m in models))
    model = SimplifiedModel(adapted)
    b = model.b.copy()
    for i, (start, m) in enumerate(zip(model.regulator_pressure_indices, models)):
        b[start + m.order - 1, i] *= m.gain
    model.b = b
    return model
