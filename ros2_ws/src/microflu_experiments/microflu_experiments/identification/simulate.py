"""
Excitation experiments on the simulated bench without ROS, for the tests
and benchmarks of the fit: the full plant (``microflu_plant.simulator``)
driven by a command sequence in the lockstep order of
:mod:`microflu_common.lockstep` (sample ``t_k`` measured and published, the
command stamped ``t_k`` held over ``(t_k, t_k+1]``) and written to a bag of
the recorder's layout (:class:`microflu_experiments.inprocess_bag.LoopBag`).
The graph's own experiment is the excitation node's; this is the same data
path in one process.
"""

from __future__ import annotations

import numpy as np

from microflu_common.clamp import clamp_command
from microflu_common.topics import FLOW_RATES, PLANT_STATE, PRESSURE_COMMANDS
from microflu_common.units import s_to_ns
from microflu_plant.full_model import FullModel
from microflu_plant.simulator import SimulatedBench


def random_step_commands(bench, n_samples: int, dt: float, seed: int, *,
                         hold_s=(0.2, 6.0), level_pa=(0.0, 0.6e5)) -> np.ndarray:
    """
    Uncorrelated random multi-level steps on every line, ``(K, N)`` Pa:
    levels uniform in ``level_pa``, holds log-uniform in ``hold_s``, rate
    limited by the bench (``clamp_command``).
    """
    rng = np.random.default_rng(seed)
    n = bench.n_lines
    raw = np.empty((n_samples, n))
    for i in range(n):
        k = 0
        while k < n_samples:
            hold = max(1, int(round(np.exp(rng.uniform(*np.log(hold_s))) / dt)))
            raw[k:k + hold, i] = rng.uniform(*level_pa)
            k += hold
    lim = bench.limits
    out = np.empty_like(raw)
    last = np.zeros(n)
    for k in range(n_samples):
        last = out[k] = clamp_command(raw[k], last, u_min_pa=lim.pressure_min_pa,
                                      u_max_pa=lim.pressure_max_pa,
                                      du_max_pa=lim.pressure_rate_max_pa_s * dt)
    return out


def simulate_excitation(bench, commands: np.ndarray, dt: float, seed: int, path=None, *,
                        pressure_noise_pa: float | None = None, command_phase_s: float = 0.0):
    """
    Run ``commands`` ``(K, N)`` on the full plant of ``bench``.

    Parameters
    ----------
    bench : Bench
        The "rig" (the plant's bench).
    commands : ndarray
        Command stamped at sample ``k``, held to sample ``k + 1`` (Pa).
    dt : float
        Sample period (s).
    seed : int
        Noise seed.
    path : path-like, optional
        Write a bag there (``/flow_rates``, ``/pressure_commands``,
        ``/plant_state``).
    pressure_noise_pa : float, optional
        Pressure sensor noise (Pa); default the bench's.
    command_phase_s : float
        0 (lockstep) or, as on a rig whose excitation timer is not in phase
        with the driver's, the delay in ``[0, dt)`` after each measurement at
        which command ``k`` is stamped and takes over.

    Returns
    -------
    t, q, p, x : ndarray
        Sample times (s), measured flows, measured pressures, true states.

    """
    noise_p = getattr(bench, "pressure_noise_std_pa", 0.0) if pressure_noise_pa is None \
        else pressure_noise_pa
    sim = SimulatedBench(FullModel(bench), bench.flowmeter_noise_std_m3_s, seed,
                         pressure_noise_std_pa=noise_p)
    k_n = len(commands)
    t = np.arange(k_n) * dt
    q, p = np.empty((k_n, bench.n_lines)), np.empty((k_n, bench.n_lines))
    x = np.empty((k_n, sim.model.n_states))
    if not 0.0 <= command_phase_s < dt:
        raise ValueError(f"command_phase_s must be in [0, dt), got {command_phase_s}")
    held = np.zeros(bench.n_lines)
    for k in range(k_n):
        q[k], p[k] = sim.measure()
        x[k] = sim.state
        if command_phase_s > 0:
            sim.advance(held, command_phase_s)
        sim.advance(commands[k], dt - command_phase_s)
        held = commands[k]
    if path is not None:
        write_bag(path, bench, t, commands, q, p, x, sim.model.state_names,
                  command_phase_s)
    return t, q, p, x


def write_bag(path, bench, t, commands, q, p, x, state_names, command_phase_s=0.0) -> None:
    """
    The bag of :func:`simulate_excitation` (stamps = log times = ``t``,
    commands ``t + command_phase_s``).
    """
    from ..inprocess_bag import LoopBag
    topics = ["/" + FLOW_RATES, "/" + PRESSURE_COMMANDS, "/" + PLANT_STATE]
    bag = LoopBag(path, topics, best_effort=["/" + FLOW_RATES])
    names = bench.line_names
    for k, tk in enumerate(t):
        t_ns = s_to_ns(float(tk))
        bag.joint_state(topics[0], t_ns, names, velocity=q[k], effort=p[k])
        bag.joint_state(topics[2], t_ns, state_names, position=x[k])
        bag.joint_state(topics[1], s_to_ns(float(tk) + command_phase_s), names,
                        effort=commands[k])
    bag.close()
