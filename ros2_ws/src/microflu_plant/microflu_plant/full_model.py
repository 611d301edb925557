r"""
The full nonlinear model of the bench (the paper's Table 1, eqs. 7-18).

With ``N`` lines and regulator orders ``n_i`` the state is

``x = [Qc_1..Qc_N, Q_out, P_M, Ql_1..Ql_N, Pc_1..Pc_N, Pres_1..Pres_N, z_1..z_N]``

(``4 N + 2 + sum n_i``; 22 for the paper's rig), gauge pressures, SI units:

.. math::

    I^{chip}_i \dot Q^{chip}_i &= P^{chip}_i - P_M - R^{chip}_i Q^{chip}_i \\
    I_{out} \dot Q_{out} &= P_M - R_{out} Q_{out} \\
    C^{chip} \dot P_M &= \textstyle\sum_i Q^{chip}_i - Q_{out} \\
    I^{line}_i \dot Q^{line}_i &= P^{res}_i - P^{chip}_i - R^{line}_i Q^{line}_i \\
    C^{line}_i \dot P^{chip}_i &= Q^{line}_i - Q^{chip}_i \\
    V^{res}_i \dot P^{res}_i &= R T \, \dot m_i(P^{reg}_i, P^{res}_i)

and the regulator blocks ``u_i = P^{reg}_i + c_1 \dot P^{reg}_i + ...``.

The air mass flow (eq. 15) is the isentropic nozzle law on *absolute*
pressures, written for any adiabatic index ``gamma`` (``2 gamma/(gamma-1) = 7``
for air gives the paper's form):

.. math::

    \dot m = \frac{A^{duct} p_{up}}{\sqrt{R T}} \psi(\varepsilon), \quad
    \psi = \sqrt{\tfrac{2\gamma}{\gamma-1}\left(r^{2/\gamma}
            - r^{(\gamma+1)/\gamma}\right)}, \quad
    r = 1 - \varepsilon = p_{down} / p_{up}.

Three things make it integrable:

* **direction**: the upstream side is whichever of regulator and reservoir is
  higher, and the flow changes sign with the difference;
* **choking**: below the critical ratio ``(2/(gamma+1))^(gamma/(gamma-1))``
  (0.528 for air) ``psi`` stays at its critical value;
* **regularisation**: ``psi ~ sqrt(2 eps)`` has infinite slope at zero
  difference, which stalls implicit integrators.  For ``eps < eps0``
  (``AIR_REGULARISATION_RATIO``, default 1e-4, i.e. about 10 Pa at 1 bar
  absolute) ``psi`` is replaced by the odd cubic ``a eps + b eps^3`` that
  matches ``psi`` and ``psi'`` at ``eps0``.  The flow is still zero exactly
  and only at zero difference, so **the steady state is unchanged**
  (``P_res = P_reg``); the reservoir lags the regulator by a few pascal while
  the pressure ramps (tested).
"""

from __future__ import annotations

import math

import numpy as np

from .bench import Bench
from .hydraulics import LumpedBench, lumped_elements
from .linear import regulator_block, regulator_state_names

AIR_REGULARISATION_RATIO = 1.0e-4
#: absolute pressures are floored here (Pa) so a wild regulator state never
#: makes the nozzle law divide by zero.
MIN_ABSOLUTE_PRESSURE_PA = 1.0


class AirFlowLaw:
    """
    Isentropic duct flow between a regulator and a reservoir (module doc).

    Parameters
    ----------
    gamma, gas_constant, temperature, duct_area, p_atm :
        Air properties (SI; ``p_atm`` absolute).
    regularisation_ratio : float
        ``eps0`` below which ``psi`` is the matching odd cubic.

    """

    def __init__(self, gamma: float, gas_constant: float, temperature: float,
                 duct_area: float, p_atm: float,
                 regularisation_ratio: float = AIR_REGULARISATION_RATIO):
        if not 0 < regularisation_ratio < 0.1:
            raise ValueError("regularisation_ratio must be in (0, 0.1), got "
                             f"{regularisation_ratio}")
        self.gamma = gamma
        self.p_atm = p_atm
        self.k = duct_area / math.sqrt(gas_constant * temperature)
        self.coef = 2.0 * gamma / (gamma - 1.0)
        self.eps_crit = 1.0 - (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
        self.eps0 = regularisation_ratio
        psi0, dpsi0 = self._exact(self.eps0)
        self.cubic_b = (dpsi0 * self.eps0 - psi0) / (2.0 * self.eps0**3)
        self.cubic_a = (3.0 * psi0 - dpsi0 * self.eps0) / (2.0 * self.eps0)
        self.psi_crit = self._exact(self.eps_crit)[0]

    def _exact(self, eps: float) -> tuple[float, float]:
        g = self.gamma
        r = 1.0 - eps
        inner = max(r ** (2.0 / g) - r ** ((g + 1.0) / g), 0.0)
        psi = math.sqrt(self.coef * inner)
        if psi == 0.0:
            return 0.0, 0.0
        dinner_dr = (2.0 / g) * r ** (2.0 / g - 1.0) - ((g + 1.0) / g) * r ** (1.0 / g)
        return psi, -self.coef * dinner_dr / (2.0 * psi)

    def psi(self, eps: float) -> tuple[float, float]:
        """Regularised, choked flow function and its derivative ``dpsi/deps``, ``eps >= 0``."""
        if eps < self.eps0:
            return (eps * (self.cubic_a + self.cubic_b * eps * eps),
                    self.cubic_a + 3.0 * self.cubic_b * eps * eps)
        if eps >= self.eps_crit:
            return self.psi_crit, 0.0
        return self._exact(eps)

    def line_mass_flow(self, p_reg: float, p_res: float) -> tuple[float, float, float]:
        """
        Mass flow into one reservoir (kg/s) and its partial derivatives
        with respect to the regulator and reservoir gauge pressures (Pa).
        """
        pa = max(p_reg + self.p_atm, MIN_ABSOLUTE_PRESSURE_PA)
        pb = max(p_res + self.p_atm, MIN_ABSOLUTE_PRESSURE_PA)
        if pa >= pb:
            eps = 1.0 - pb / pa
            psi, dpsi = self.psi(eps)
            return (self.k * pa * psi, self.k * (psi + dpsi * (1.0 - eps)), -self.k * dpsi)
        eps = 1.0 - pa / pb
        psi, dpsi = self.psi(eps)
        return (-self.k * pb * psi, self.k * dpsi, -self.k * (psi + dpsi * (1.0 - eps)))

    def mass_flow(self, p_reg: np.ndarray, p_res: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        :meth:`line_mass_flow` for every line.

        Parameters
        ----------
        p_reg, p_res : ndarray
            Gauge pressures (Pa) at the regulators and in the reservoirs.

        Returns
        -------
        mdot, dmdot_dpreg, dmdot_dpres : ndarray

        """
        out = np.array([self.line_mass_flow(float(a), float(b))
                        for a, b in zip(np.atleast_1d(p_reg), np.atleast_1d(p_res))])
        return out[:, 0], out[:, 1], out[:, 2]


class FullModel:
    """
    ODE right-hand side and analytic Jacobian of the full model.

    Parameters
    ----------
    bench : Bench
    air_regularisation_ratio : float
        See :class:`AirFlowLaw`.

    Attributes
    ----------
    state_names : tuple of str
    n_states, n_inputs : int
    idx_q_chip, idx_q_line, idx_p_chip, idx_p_res, idx_p_reg : ndarray of int
        Per-line index arrays; ``idx_q_out`` and ``idx_p_junction`` are ints.
    a_linear : ndarray
        Jacobian of every linear equation (the ``P_res`` rows are zero: their
        dynamics are the nonlinear air law).
    b : ndarray
        Input matrix (regulator references enter the regulator blocks only).

    """

    def __init__(self, bench: Bench, air_regularisation_ratio: float = AIR_REGULARISATION_RATIO):
        self.bench = bench
        self.lumped: LumpedBench = lumped_elements(bench)
        lb = self.lumped
        nl = bench.n_lines
        orders = bench.regulator_orders
        names = bench.line_names
        self.idx_q_chip = np.arange(nl)
        self.idx_q_out = nl
        self.idx_p_junction = nl + 1
        self.idx_q_line = np.arange(nl + 2, 2 * nl + 2)
        self.idx_p_chip = np.arange(2 * nl + 2, 3 * nl + 2)
        self.idx_p_res = np.arange(3 * nl + 2, 4 * nl + 2)
        n = 4 * nl + 2 + sum(orders)
        self.n_states, self.n_inputs = n, nl
        state_names = ([f"{s}.q_chip" for s in names] + ["q_out", "p_junction"]
                       + [f"{s}.q_line" for s in names] + [f"{s}.p_chip" for s in names]
                       + [f"{s}.p_res" for s in names])

        a = np.zeros((n, n))
        b = np.zeros((n, nl))
        pm, qo = self.idx_p_junction, self.idx_q_out
        offset = 4 * nl + 2
        p_reg = []
        for i in range(nl):
            qc, ql = self.idx_q_chip[i], self.idx_q_line[i]
            pc, pr = self.idx_p_chip[i], self.idx_p_res[i]
            a[qc, pc] = 1.0 / lb.l_chip[i]
            a[qc, pm] = -1.0 / lb.l_chip[i]
            a[qc, qc] = -lb.r_chip[i] / lb.l_chip[i]
            a[pm, qc] = 1.0 / lb.c_chip
            a[ql, pr] = 1.0 / lb.l_line[i]
            a[ql, pc] = -1.0 / lb.l_line[i]
            a[ql, ql] = -lb.r_line[i] / lb.l_line[i]
            a[pc, ql] = 1.0 / lb.c_line[i]
            a[pc, qc] = -1.0 / lb.c_line[i]
            ar, br = regulator_block(bench.regulators[i])
            k = orders[i]
            a[offset:offset + k, offset:offset + k] = ar
            b[offset:offset + k, i] = br[:, 0]
            state_names += regulator_state_names(names[i], k)
            p_reg.append(offset)
            offset += k
        a[qo, pm] = 1.0 / lb.l_out
        a[qo, qo] = -lb.r_out / lb.l_out
        a[pm, qo] = -1.0 / lb.c_chip
        self.a_linear, self.b = a, b
        self.idx_p_reg = np.asarray(p_reg)
        self.state_names: tuple[str, ...] = tuple(state_names)

        air = bench.air
        self.air = AirFlowLaw(air.gamma, air.gas_constant_j_kg_k, air.temperature_k,
                              air.duct_area_m2, air.p_atm_pa_abs, air_regularisation_ratio)
        self.air_gain = np.array([air.gas_constant_j_kg_k * air.temperature_k
                                  / ln.reservoir_air_volume_m3 for ln in bench.lines])

    def _check(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        if x.shape != (self.n_states,):
            raise ValueError(f"x must have shape ({self.n_states},), got {x.shape}")
        if u.shape != (self.n_inputs,):
            raise ValueError(f"u must have shape ({self.n_inputs},), got {u.shape}")
        return x, u

    def rhs(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``dx/dt`` at state ``x`` under references ``u`` (Pa gauge)."""
        x, u = self._check(x, u)
        dx = self.a_linear @ x + self.b @ u
        mdot, _, _ = self.air.mass_flow(x[self.idx_p_reg], x[self.idx_p_res])
        dx[self.idx_p_res] = self.air_gain * mdot
        return dx

    def jacobian(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Analytic ``d(rhs)/dx``."""
        x, u = self._check(x, u)
        jac = self.a_linear.copy()
        _, dreg, dres = self.air.mass_flow(x[self.idx_p_reg], x[self.idx_p_res])
        jac[self.idx_p_res, self.idx_p_reg] = self.air_gain * dreg
        jac[self.idx_p_res, self.idx_p_res] = self.air_gain * dres
        return jac

    def steady_state(self, u: np.ndarray) -> np.ndarray:
        """
        State at rest under constant references ``u``: ``P_res = P_reg = u``
        and the linear network solved with the reservoirs as sources.
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n_inputs,):
            raise ValueError(f"u must have shape ({self.n_inputs},), got {u.shape}")
        a = self.a_linear.copy()
        rhs = -(self.b @ u)
        # replace the nonlinear rows by the equilibrium condition P_res = P_reg
        for pr, preg in zip(self.idx_p_res, self.idx_p_reg):
            a[pr, :] = 0.0
            a[pr, pr] = 1.0
            a[pr, preg] = -1.0
            rhs[pr] = 0.0
        return np.linalg.solve(a, rhs)

    def measured_flows(self, x: np.ndarray) -> np.ndarray:
        """What the flow meters see: the line flows ``Q^line`` (m^3/s)."""
        return np.asarray(x)[self.idx_q_line]

    def regulator_pressures(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x)[self.idx_p_reg]
