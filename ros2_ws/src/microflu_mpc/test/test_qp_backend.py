"""
The QP seam: a second back-end is one class and one BACKENDS entry.

* A Clarabel (interior-point) back-end written here against the interface
  drives the same MPC to the same commands as OSQP.
* A scripted back-end shows how the controller reads the one status
  vocabulary: usable, inaccurate, failed, non-finite.
"""

from pathlib import Path

import clarabel
import numpy as np
import pytest
from scipy import sparse

from microflu_mpc import qp as qp_mod
from microflu_mpc.mpc import MPCController, MPCSettings
from microflu_mpc.qp import QPBackend, QPResult, QPStatus
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

CONFIG = Path(__file__).resolve().parents[4] / "config"
SM = SimplifiedModel(load_bench(CONFIG / "bench.yaml"))
DM = SM.discretize(0.1)
REF = np.array([1.0, 2.0, 3.0]) * 1e-9


class ClarabelBackend(QPBackend):
    """l <= A z <= u as A z + s = u, -A z + s = -l, s >= 0 (finite rows only)."""

    def setup(self, p, q, a, l, u, settings):  # noqa: E741 (OSQP's l)
        self.p, self.a = sparse.triu(p, format="csc"), sparse.csr_matrix(a)
        self.q, self.l, self.u = q, l, u

    def update(self, *, q=None, l=None, u=None):  # noqa: E741 (OSQP's l)
        self.q = self.q if q is None else q
        self.l = self.l if l is None else l  # noqa: E741 (OSQP's l)
        self.u = self.u if u is None else u

    def update_matrices(self, *, p=None, a=None):
        self.p = self.p if p is None else sparse.triu(p, format="csc")
        self.a = self.a if a is None else sparse.csr_matrix(a)

    def warm_start(self, x):
        pass                                    # an interior-point method starts afresh

    def solve(self):
        hi, lo = np.isfinite(self.u), np.isfinite(self.l)
        a = sparse.vstack([self.a[hi], -self.a[lo]], format="csc")
        b = np.concatenate([self.u[hi], -self.l[lo]])
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-10
        sol = clarabel.DefaultSolver(self.p, self.q, a, b, [clarabel.NonnegativeConeT(len(b))],
                                     s).solve()
        ok = sol.status == clarabel.SolverStatus.Solved
        return QPResult(x=np.array(sol.x), status=QPStatus.SOLVED if ok else QPStatus.UNSOLVED,
                        iterations=int(sol.iterations), objective=float(sol.obj_val),
                        polished=True)


class ScriptedBackend(QPBackend):
    """Returns the QPResults queued in ``SCRIPT`` (x = zeros of the right size)."""

    SCRIPT: list = []

    def setup(self, p, q, a, l, u, settings):  # noqa: E741 (OSQP's l)
        self.n = p.shape[0]

    def update(self, *, q=None, l=None, u=None):  # noqa: E741 (OSQP's l)
        pass

    def update_matrices(self, *, p=None, a=None):
        pass

    def warm_start(self, x):
        pass

    def solve(self):
        status, fill = self.SCRIPT.pop(0)
        return QPResult(x=np.full(self.n, fill), status=status, status_val=99, iterations=3,
                        objective=1.5, polished=True)


@pytest.fixture
def backends(monkeypatch):
    monkeypatch.setitem(qp_mod.BACKENDS, "clarabel", ClarabelBackend)
    monkeypatch.setitem(qp_mod.BACKENDS, "scripted", ScriptedBackend)


def test_a_second_backend_gives_the_same_commands(backends):
    s = dict(u_max=9500.0, du_max=1500.0, y_max=np.array([0.9, 1.8, 2.7]) * 1e-9)
    ref_ctrl = MPCController(DM, MPCSettings(**s))
    ctrl = MPCController(DM, MPCSettings(**s, solver="clarabel"))
    x, u_prev = np.zeros(SM.n_states), np.zeros(3)
    for _ in range(15):                           # both on OSQP's closed loop
        u_ref = ref_ctrl.step(x, REF, u_prev)
        u = ctrl.step(x, REF, u_prev)
        # exact where OSQP's polish confirmed the active set, else to its tolerance
        rtol = 1e-6 if ref_ctrl.last_status.polished else 1e-3
        np.testing.assert_allclose(u, u_ref, rtol=rtol, atol=1e-3)
        x, u_prev = DM.f @ x + DM.g @ u_ref, u_ref
    assert ctrl.last_status.status == "solved" and ctrl.last_status.fallbacks == 0
    assert {k for k, v in ctrl.last_status.active.items() if v} \
        == {k for k, v in ref_ctrl.last_status.active.items() if v}


def test_switching_the_solver_rebuilds(backends):
    ctrl = MPCController(DM, MPCSettings())
    assert ctrl.update_settings(solver="clarabel") and ctrl.rebuilds == 2
    assert isinstance(ctrl._backend, ClarabelBackend)
    with pytest.raises(ValueError, match=r"solver must be one of \[.*'osqp'.*\], got 'nope'"):
        ctrl.update_settings(solver="nope")
    assert ctrl.settings.solver == "clarabel"


def test_controller_reads_the_status_words(backends):
    ScriptedBackend.SCRIPT[:] = [(QPStatus.SOLVED, 0.0), (QPStatus.SOLVED_INACCURATE, 0.0),
                                 (QPStatus.PRIMAL_INFEASIBLE, 0.0), (QPStatus.SOLVED, np.nan)]
    ctrl = MPCController(DM, MPCSettings(solver="scripted"))
    u_prev = np.array([1000.0, 2000.0, 3000.0])
    x = SM.steady_state(u_prev)
    seen = []
    for _ in range(4):
        u = ctrl.step(x, REF, u_prev)
        st = ctrl.last_status
        seen.append((st.status, st.used, st.fallbacks, st.inaccurate))
        np.testing.assert_array_equal(u, u_prev)          # a zero move, or held
    assert seen == [("solved", True, 0, 0), ("solved inaccurate", True, 0, 1),
                    ("primal infeasible", False, 1, 1),
                    ("solved (non-finite solution)", False, 2, 1)]
    assert st.status_val == 99 and ctrl.last_du is None and st.active == {}
