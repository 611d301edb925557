"""
The MPC gives today's commands: a closed-loop trace recorded with the code
before the QP rework (``scripts/record_mpc_trace.py``, OSQP, N = 10, 20, 50,
the different_steps profile with noise, offset filter on) is replayed into a
fresh controller; every command agrees to 1e-6 Pa, with each QP back-end.
"""

from pathlib import Path

import numpy as np
import pytest

from microflu_mpc.mpc import MPCController, MPCSettings
from microflu_mpc.qp import BACKENDS
from microflu_plant.bench import load_bench
from microflu_plant.simplified_model import SimplifiedModel

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parents[3] / "config"
TRACE = np.load(HERE / "data" / "mpc_trace_osqp.npz")


@pytest.mark.parametrize("solver", sorted(BACKENDS))
@pytest.mark.parametrize("horizon", [10, 20, 50])
def test_replayed_trace_gives_the_stored_commands(solver, horizon):
    t = {k.split("_", 1)[1]: TRACE[k] for k in TRACE.files if k.startswith(f"n{horizon}_")}
    n, alpha, u_min, u_max, du_max, rho, tau, dt = t["settings"]
    assert int(n) == horizon
    model = SimplifiedModel(load_bench(CONFIG / "bench.yaml")).discretize(float(dt))
    mpc = MPCController(model, MPCSettings(
        horizon=horizon, alpha=alpha, u_min=u_min, u_max=u_max, du_max=du_max,
        soft_penalty=rho, offset_filter_time_s=tau, solver=solver))
    u = np.array([mpc.step(x, r, up, y_meas=y) for x, r, up, y in
                  zip(t["x_hat"], t["setpoints"], t["u_prev"], t["y_meas"])])
    moved = np.abs(np.diff(t["u"], axis=0))
    assert moved.max() > 1000.0                      # the setpoint steps are in it
    assert mpc.last_status.fallbacks == 0
    np.testing.assert_allclose(u, t["u"], rtol=0, atol=1e-6)
