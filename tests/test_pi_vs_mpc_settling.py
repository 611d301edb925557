"""Acceptance: the PI baseline on the same steps is at least 3x slower to
settle (2 %, noise-free) than the MPC (the paper reports 3 to 5x).

* core level: both controllers close the loop on the full nonlinear plant
  (``SimulatedBench``), the MPC through the paper's Kalman filter, on the
  paper's two step profiles;
* graph level: the PI through ``pi_node``, with ``reference_node`` playing the
  profile and the plant in lockstep simulated time, against the same MPC.

Settling follows Matlab's ``stepinfo`` (the paper's tool): a line has settled
when its flow stays within 2 % of the step size ``|r_new - r_old|`` of the new
setpoint (for a step from rest, 2 % of the setpoint).  The acceptance compares
the **response time of each step**, the time until every line that stepped has
settled.  Per line the ratio is printed and checked more loosely: on
``different_steps`` at t = 10 s lines 1 and 3 settle only ~2.5x slower with the
PI, because line 2 steps the other way at the same moment and the shared
outlet helps them.  Run with ``-s`` to see every figure.  A PI that has not
settled when the next step comes is counted with the segment's length, a lower
bound of its settling time (so the ratio printed is a lower bound too).
"""

from __future__ import annotations

import numpy as np
import pytest
from microflu_estimator.kalman import (KalmanFilter, paper_measurement_noise,
                                       paper_process_noise)
from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.full_model import FullModel
from microflu_plant.plant_node import PlantNode
from microflu_plant.simplified_model import SimplifiedModel
from microflu_plant.simulator import SimulatedBench
from ros_harness import CONFIG, RosHarness
from sensor_msgs.msg import JointState

from microflu_mpc import mpc_params
from microflu_mpc.mpc import MPCController, MPCSettings
from microflu_mpc.pi import PIController
from microflu_mpc.pi_node import PINode
from microflu_mpc.pi_params import PAPER_GAINS
from microflu_mpc.profiles import load_profile
from microflu_mpc.reference_node import ReferenceNode

BENCH_FILE = CONFIG / "bench.yaml"
PROFILE_FILE = CONFIG / "profiles.yaml"
BENCH = load_bench(BENCH_FILE)
#: the paper's MPC tuning: mpc_node's defaults
MPC_TUNING = mpc_params.TABLE.defaults(BENCH)
T = MPC_TUNING["sample_time_s"]
BAND = 0.02
MIN_RATIO = 3.0
#: per line, every change (see the module doc for the lines that are below 3)
MIN_LINE_RATIO = 2.0


def settling_times(y: np.ndarray, r: np.ndarray, dt: float) -> list[dict]:
    """2 % settling time of every setpoint change of every line.

    ``y`` and ``r`` are ``(K, n)``: the flow measured at sample ``k`` and the
    setpoint in force at ``k`` (before sample 0 the setpoints are 0, so the
    first samples are a step from rest).  For a change of line ``i`` at sample
    ``c`` from ``r_old`` to ``r_new``, the settling time is ``(j + 1 - c) dt``
    with ``j`` the last sample of the segment (until the next change of any
    line) where ``|y - r_new| > 2 % |r_new - r_old|``; if the flow is still
    outside the band at the segment's end, the segment's length is returned
    with ``settled = False``.
    """
    k_total, n = r.shape
    previous = np.vstack([np.zeros((1, n)), r[:-1]])
    changed = previous != r
    starts = np.flatnonzero(changed.any(axis=1))
    out = []
    for s, c in enumerate(starts):
        end = starts[s + 1] if s + 1 < len(starts) else k_total
        for i in np.flatnonzero(changed[c]):
            target, band = r[c, i], BAND * abs(r[c, i] - previous[c, i])
            outside = np.flatnonzero(np.abs(y[c:end, i] - target) > band)
            settled = not (len(outside) and outside[-1] == end - c - 1)
            t_settle = 0.0 if not len(outside) else (outside[-1] + 1) * dt
            out.append({"t": c * dt, "line": int(i), "from": float(previous[c, i]),
                        "to": float(target), "settle_s": t_settle, "settled": settled})
    return out


def step_response_times(entries: list[dict]) -> list[dict]:
    """Per setpoint change: the time until every line that stepped settled."""
    out = {}
    for e in entries:
        step = out.setdefault(e["t"], {"t": e["t"], "settle_s": 0.0, "settled": True})
        step["settle_s"] = max(step["settle_s"], e["settle_s"])
        step["settled"] &= e["settled"]
    return list(out.values())


def _mpc_loop(setpoints_ul_s: np.ndarray) -> np.ndarray:
    """MPC + Kalman filter (the paper's tuning) on the full plant, no noise."""
    sim = SimulatedBench(FullModel(BENCH), 0.0)
    model = SimplifiedModel(BENCH)
    discrete = model.discretize(T)
    # the paper's filter tuning (beta 1e-4, R 1e-20 (m^3/s)^2): the functions' defaults
    kf = KalmanFilter(discrete, paper_process_noise(model), paper_measurement_noise(model))
    lim = BENCH.limits
    mpc = MPCController(discrete, MPCSettings(
        horizon=MPC_TUNING["horizon"], alpha=MPC_TUNING["alpha"],
        u_min=lim.pressure_min_pa, u_max=lim.pressure_max_pa,
        du_max=lim.pressure_rate_max_pa_s * T))
    u = np.full(BENCH.n_lines, lim.pressure_min_pa)
    flows = []
    for r in setpoints_ul_s * rc.M3_S_PER_UL_S:
        y, _ = sim.measure()
        flows.append(y)
        u = mpc.step(kf.step(u, y), r, u)
        sim.advance(u, T)
    return np.array(flows) / rc.M3_S_PER_UL_S


def _pi_loop(setpoints_ul_s: np.ndarray) -> np.ndarray:
    sim = SimulatedBench(FullModel(BENCH), 0.0)
    pi = PIController.from_bench(BENCH, **PAPER_GAINS)
    flows = []
    for r in setpoints_ul_s * rc.M3_S_PER_UL_S:
        y, _ = sim.measure()
        flows.append(y)
        sim.advance(pi.step(y, r), T)
    return np.array(flows) / rc.M3_S_PER_UL_S


def _profile_setpoints(name: str) -> np.ndarray:
    profile = load_profile(PROFILE_FILE, name, BENCH.n_lines)
    k = np.arange(int(round(profile.duration_s / T)))
    return profile.setpoints_ul_s(k * T)


def _ratios(pi: list[dict], mpc: list[dict]) -> list[float]:
    assert [a["t"] for a in pi] == [b["t"] for b in mpc]
    for b in mpc:
        assert b["settled"], f"MPC did not settle before the next step: {b}"
    return [a["settle_s"] / b["settle_s"] for a, b in zip(pi, mpc)]


def _row(what: str, a: dict, b: dict, ratio: float) -> str:
    lower = not a["settled"]
    return (f"  {what}: PI {'>' if lower else ' '}{a['settle_s']:5.1f}  MPC "
            f"{b['settle_s']:4.1f}  ratio {'>=' if lower else '  '}{ratio:5.1f}")


def _compare(y_pi: np.ndarray, y_mpc: np.ndarray, r: np.ndarray, label: str
             ) -> tuple[list[float], list[float]]:
    """Print the table; return (per-step ratios, per-line ratios)."""
    pi, mpc = settling_times(y_pi, r, T), settling_times(y_mpc, r, T)
    assert [(a["t"], a["line"]) for a in pi] == [(b["t"], b["line"]) for b in mpc]
    per_line = _ratios(pi, mpc)
    pi_steps, mpc_steps = step_response_times(pi), step_response_times(mpc)
    per_step = _ratios(pi_steps, mpc_steps)
    print(f"\n{label}: 2 % settling, s ('>' = PI not settled before the next step)")
    for a, b, ratio in zip(pi, mpc, per_line):
        print(_row(f"t={a['t']:5.1f} line {a['line'] + 1} {a['from']:g} -> {a['to']:g} uL/s",
                   a, b, ratio))
    for a, b, ratio in zip(pi_steps, mpc_steps, per_step):
        print(_row(f"t={a['t']:5.1f} step response (all lines)    ", a, b, ratio))
    print(f"  per step: min {min(per_step):.1f}; per line: min {min(per_line):.1f}, "
          f"median {np.median(per_line):.1f}")
    return per_step, per_line


def _check(per_step: list[float], per_line: list[float]) -> None:
    assert min(per_step) >= MIN_RATIO, per_step            # the acceptance line
    assert np.median(per_line) >= MIN_RATIO, per_line
    assert min(per_line) >= MIN_LINE_RATIO, per_line


@pytest.mark.parametrize("profile", ["different_steps", "equal_steps"])
def test_pi_settles_at_least_3x_slower_than_mpc_on_the_profile_steps(profile):
    r = _profile_setpoints(profile)
    y_mpc = _mpc_loop(r)
    _check(*_compare(_pi_loop(r), y_mpc, r, f"core, {profile}"))
    # the MPC itself is as fast as the issue says (about 1 s, within 1.5 s)
    assert max(e["settle_s"] for e in settling_times(y_mpc, r, T)) <= 1.5


def test_settling_times_helper_on_a_known_signal():
    """First-order response y = r (1 - exp(-t/tau)): 2 % after tau ln 50."""
    dt, tau = 0.01, 0.5
    t = np.arange(400) * dt
    y = (1 - np.exp(-t / tau))[:, None] * np.array([2.0])
    r = np.full_like(y, 2.0)
    [entry] = settling_times(y, r, dt)
    assert entry["settled"]
    assert entry["settle_s"] == pytest.approx(tau * np.log(50), abs=dt)
    [short] = settling_times(y[:100], r[:100], dt)       # 1 s < 1.96 s: not settled
    assert not short["settled"] and short["settle_s"] == pytest.approx(1.0)
    # a step between levels: the band is 2 % of the step, not of the value
    y2 = np.concatenate([y, 2.0 + y])                      # 2 -> 4 uL/s at t = 4 s
    r2 = np.concatenate([r, r + 2.0])
    first, second = settling_times(y2, r2, dt)
    assert (first["from"], first["to"], second["from"], second["to"]) == (0.0, 2.0, 2.0, 4.0)
    assert second["t"] == pytest.approx(4.0)
    assert second["settle_s"] == pytest.approx(first["settle_s"])
    [step1, step2] = step_response_times([first, second])
    assert step2["settle_s"] == second["settle_s"] and step1["settled"]


def test_pi_through_the_graph_is_at_least_3x_slower_than_mpc():
    """plant (lockstep sim time) + pi_node + reference_node (lockstep, acked as
    in the runner: an event-driven controller otherwise steps before a
    setpoint request of the same sample is served) playing different_steps; the PI's settling is measured on what the graph
    published: the flows on flow_rates and the setpoints pi_node tracked."""
    profile = load_profile(PROFILE_FILE, "different_steps", BENCH.n_lines)
    steps = int(round(profile.duration_s / T))
    with RosHarness() as h:
        plant = h.add(PlantNode, parameters={
            "bench_file": str(BENCH_FILE), "clock_mode": "sim", "noise_std_m3_s": 0.0,
            "sim_duration_s": profile.duration_s, "start_wait_s": 0.3,
            "lockstep_ack_topics": [rc.REFERENCE_ACK]})
        h.add(PINode, parameters={"bench_file": str(BENCH_FILE), "use_sim_time": True,
                                  **PAPER_GAINS})
        reference = h.add(ReferenceNode, parameters={
            "bench_file": str(BENCH_FILE), "use_sim_time": True,
            "profile_file": str(PROFILE_FILE), "profile_name": "different_steps",
            "controller_node": "/pi", "lockstep": True})
        probe = h.node("probe")
        flows, setpoints = {}, {}
        probe.create_subscription(JointState, rc.FLOW_RATES, lambda m: flows.setdefault(
            rc.stamp_to_ns(m.header.stamp), rc.joint_state_field(m, "velocity",
                                                                 BENCH.line_names)),
            rc.SENSOR_QOS)
        probe.create_subscription(JointState, rc.FLOW_SETPOINTS, lambda m: setpoints.setdefault(
            rc.stamp_to_ns(m.header.stamp), rc.joint_state_field(m, "velocity",
                                                                 BENCH.line_names)),
            rc.COMMAND_QOS)
        h.spin_until(lambda: len(setpoints) >= steps, timeout_s=120,
                     what=f"{steps} lockstep cycles")
        assert reference.failures == 0 and reference.t0_s == 0.0
        assert plant.lockstep_timeouts == 0
    stamps = [k * 100_000_000 for k in range(steps)]
    assert all(s in flows and s in setpoints for s in stamps)
    y = np.array([flows[s] for s in stamps]) / rc.M3_S_PER_UL_S
    r = np.array([setpoints[s] for s in stamps]) / rc.M3_S_PER_UL_S
    # the graph applied each change within one sample of the profile's time
    changes = np.flatnonzero(np.any(np.diff(r, axis=0) != 0, axis=1)) + 1
    np.testing.assert_allclose(changes * T, [10.0, 20.0], atol=T + 1e-9)
    _check(*_compare(y, _mpc_loop(r), r, "graph (pi_node) vs core MPC, different_steps"))
