"""
The lockstep loop in one process: the node graph's cores stepped in the
order the lockstep protocol (:mod:`microflu_common.lockstep`) imposes, with
no DDS in between, written to the same bag layout as the recorder's.

One sample ``t = k T`` is, as in the graph:

1. **plant** (:class:`~microflu_plant.simulator.SimulatedBench` on the
   :class:`~microflu_plant.full_model.FullModel` of the plant bench, seeded):
   ``flow_rates`` stamped ``t`` (one noise draw) and ``plant_state``;
2. **estimator** (MPC loop): the measurement goes through the filter's
   :class:`~microflu_estimator.timeline.FilterTimeline`, which predicts with
   the command stamped ``t - T`` and updates (the first sample: update only);
   ``state_estimate`` and ``flow_estimate`` stamped ``t``;
3. **controller**: the :class:`~microflu_mpc.supervisor.Supervisor` takes the
   fresh input, the core (:class:`~microflu_mpc.mpc.MPCController` with the
   measurement of the same stamp for its offset filter, or
   :class:`~microflu_mpc.pi.PIController`) proposes a command, the
   supervisor's safety clamp makes it final: ``pressure_commands`` and
   ``flow_setpoints`` stamped ``t``; the filter gets the command;
4. **reference** (:class:`~microflu_mpc.reference_player.ReferencePlayer`):
   the setpoints due at the controller's next step ``t + T`` become its
   parameters (as ``set_parameters`` would: checked by the controller's
   table and rules, a change of limits rebuilds the MPC's bounds);
5. the plant integrates to ``t + T`` holding the command.

Every node's parameters come from the same sources as in the graph: its
table's defaults, its params file, the role parameters the runner gives it
(:func:`microflu_experiments.sim_graph.role_parameters`) and ``--set``
overrides, checked by its table.  A seed gives the same flows as the node
graph to the last bit (``tests/test_inprocess_graph.py`` compares them).
Faster than the graph by the three DDS hops per sample: for parameter
sweeps and Monte Carlo studies (``run_experiments --in-process``).  No rclpy.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from microflu_common.checks import read_yaml
from microflu_common.graph import Composition, NodeEntry
from microflu_common.units import M3_S_PER_UL_S, ns_to_s, s_to_ns
from microflu_common.topics import (FLOW_ESTIMATE, FLOW_RATES, FLOW_SETPOINTS, JOINT_TOPICS,
                                    PLANT_STATE, PRESSURE_COMMANDS, STATE_ESTIMATE)
from microflu_estimator import gate as gt
from microflu_estimator.adoption import ModelAdopter
from microflu_estimator import timeline as tl
from microflu_estimator.kalman_params import build_filter, tuning
from microflu_mpc.controller_config import config_from_values
from microflu_mpc.controller_params import FLOW_SETPOINTS_PARAM, PRESSURE_MAX_PARAM
from microflu_mpc.adaptive import AdaptiveMPC
from microflu_mpc.adaptive_params import adaptation_settings, core_options
from microflu_mpc.mpc import MPCController, MPCSettings
from microflu_mpc.mpc_settings import guard_from_values, settings_from_values
from microflu_mpc.pi import PIController
from microflu_mpc.preview import horizon_rows
from microflu_mpc.preview import parse as parse_preview
from microflu_mpc.profiles import load_profile
from microflu_mpc.reference_player import PLAYING, ReferencePlayer
from microflu_mpc.supervisor import Supervisor
from microflu_plant.bench import load_bench
from microflu_plant.envelope import CommandEnvelope
from microflu_plant.full_model import FullModel
from microflu_plant.plant_core import SimSchedule
from microflu_plant.simplified_model import SimplifiedModel
from microflu_plant.simulator import SimulatedBench

from .inprocess_bag import LoopBag
from .sim_graph import SimRun, role_parameters

#: the controllers this loop has cores for (graph name -> input topic)
CONTROLLER_INPUTS = {"mpc": STATE_ESTIMATE, "pi": FLOW_RATES, "adaptive": STATE_ESTIMATE}
#: controller parameters written to /parameter_events: the limits, which the
#: analysis reads from them (the setpoints are on flow_setpoints)
_EVENT_PARAMETERS = ("pressure_min_pa", "pressure_max_pa", "pressure_rate_max_pa_s")


def params_file_values(path: Path | None, node: str) -> dict:
    """
    The ``ros__parameters`` of ``node`` (or of ``/**``) in a ROS params file.

    Raises
    ------
    ValueError
        The file is not a ROS params file (the message names it).

    """
    if path is None:
        return {}
    data = read_yaml(path, "ROS params file") or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a ROS params file (a mapping of node names), "
                         f"got {type(data).__name__}")
    out: dict = {}
    for key in ("/**", node, "/" + node):
        section = data.get(key)
        if section is not None:
            if not isinstance(section, dict) or not isinstance(
                    section.get("ros__parameters", {}), dict):
                raise ValueError(f"{path}: section '{key}' must hold 'ros__parameters:'")
            out.update(section.get("ros__parameters") or {})
    return out


def node_values(entry: NodeEntry, comp: Composition, run: SimRun, params_file: Path | None,
                overrides: dict, bench) -> dict:
    """
    The checked values of ``entry``'s table in ``run``: defaults, params
    file, role parameters, overrides (later wins), as the node would declare them.

    Raises
    ------
    ValueError
        An override names no parameter of the node, or a value its table refuses.

    """
    table = entry.load_table()
    values = table.defaults(bench, bench.n_lines)
    given = {**params_file_values(params_file, entry.name),
             **role_parameters(entry, comp, run)}
    values.update({k: v for k, v in given.items() if k in table})
    own = overrides.get(entry.name, {})
    unknown = sorted(k for k in own if k not in table)
    if unknown:
        raise ValueError(f"--set {entry.name}.{unknown[0]}: {table.unknown_message(unknown[0])}")
    values.update(own)
    return table.check(values, bench.n_lines)


class _Controller:
    """
    Supervisor + core of one controller, with its parameters (what
    :class:`~microflu_mpc.controller_node.ControllerNode` does per step).
    """

    def __init__(self, name: str, values: dict, bench, table):
        self.name, self.values, self.table = name, dict(values), table
        self.preview = None     # (times s, setpoints m^3/s) of the reference's setpoint_preview
        self.n_lines, self.line_names = bench.n_lines, bench.line_names
        self.config = config_from_values(self.values, self.n_lines, bench)
        self.supervisor = Supervisor(self.config, CONTROLLER_INPUTS[name], self.line_names)
        self.bench = bench
        self.build()

    def set_parameters(self, changes: dict) -> None:
        """
        Validate and apply ``changes`` as ``set_parameters`` would.

        Raises
        ------
        ValueError
            Refused (the reason), nothing changed.

        """
        checked = self.table.check(changes, self.n_lines)
        values = {**self.values, **checked}
        if set(checked) == {FLOW_SETPOINTS_PARAM}:
            # a new setpoint is valid on its own (checked above; a setpoint outside the
            # flow bounds is reported, not refused): the config of config_from_values
            # with only the setpoints recomputed, as it computes them
            config = dataclasses.replace(self.config, setpoints_m3_s=np.asarray(
                checked[FLOW_SETPOINTS_PARAM], dtype=float) * M3_S_PER_UL_S)
        else:
            config = config_from_values(values, self.n_lines, self.bench)
            self.check(config, values)
        self.values, self.config = values, config
        self.supervisor.config = config
        self.apply(set(changes))

    def step(self, t_ns: int, inp: np.ndarray, y_meas: np.ndarray) -> np.ndarray:
        """A control step on the fresh input of sample ``t_ns``: the final command."""
        sup = self.supervisor
        self.t_ns = t_ns                # the step's stamp (the MPC's preview look-up)
        sup.input_arrived(t_ns)
        if sup.begin_step():
            self.reset()
        try:
            u = np.asarray(self.compute(inp, y_meas, sup.last_command.copy()), dtype=float)
            if u.shape != (self.n_lines,):
                raise ValueError(f"controller returned shape {u.shape}, expected "
                                 f"({self.n_lines},)")
        except ValueError as exc:
            u = sup.compute_failed(str(exc))
        return sup.step_done(u, t_ns)

    def build(self) -> None: ...

    def check(self, config, values) -> None: ...

    def apply(self, changed: set) -> None: ...

    def reset(self) -> None: ...

    def after_command(self) -> None:
        """Work once the command is out (the nodes' ``after_command`` hook)."""

    def compute(self, inp, y_meas, u_prev) -> np.ndarray:
        raise NotImplementedError


class _MPC(_Controller):
    """``mpc_node``'s core: settings from the values as ``MPCNode._settings``."""

    def settings(self, config, values) -> MPCSettings:
        return settings_from_values(self.core.settings if hasattr(self, "core") else None,
                                    config, values)

    #: node-clock time of the step (s), set by the loop
    t_s: float = 0.0

    def build(self) -> None:
        self.model = SimplifiedModel(self.bench)
        self.core = MPCController(self.model.discretize(self.config.sample_time_s),
                                  self.settings(self.config, self.values))
        self.guard = guard_from_values(self.values, self.config, self.bench)

    def check(self, config, values) -> None:
        self.settings(config, values)
        guard_from_values(values, config, self.bench)

    def guarded(self, u: np.ndarray, inp, y_meas, u_prev) -> np.ndarray:
        """The loop monitor and the fallback on the MPC's proposal ``u``."""
        h = self.core.model.h_ctrl if hasattr(self.core, "model") else \
            self.core.controller.model.h_ctrl
        u, _ = self.guard.step(self.t_s, u, u_prev, y_meas, self.config, h @ inp)
        return u

    def apply(self, changed: set) -> None:
        if changed <= {FLOW_SETPOINTS_PARAM}:
            return          # the settings do not depend on the setpoints: nothing to update
        model = None
        if self.config.sample_time_s != self.core.model.dt:
            model = self.model.discretize(self.config.sample_time_s)
        self.core.update_settings(self.settings(self.config, self.values), model=model)
        guard_from_values(self.values, self.config, self.bench, self.guard)

    def reset(self) -> None:
        self.core.reset()

    def compute(self, inp, y_meas, u_prev) -> np.ndarray:
        y_ref = self.config.setpoints_m3_s
        if self.values["use_preview"] and self.preview is not None:    # as mpc_node
            y_ref = horizon_rows(*self.preview, ns_to_s(self.t_ns), self.config.sample_time_s,
                                 self.core.horizon, y_ref)
        u = self.core.step(inp, y_ref, u_prev, y_meas=y_meas)
        return self.guarded(u, inp, y_meas, u_prev)


class _Adaptive(_MPC):
    """
    ``adaptive_node``'s core: the MPC with online regulator identification on
    the measured pressures of the sample (``pressures``, set by the loop).
    """

    pressures: np.ndarray | None = None

    def build(self) -> None:
        v, c = self.values, self.config
        self.core = AdaptiveMPC(self.bench, c.sample_time_s, self.settings(c, v),
                                adaptation_settings(v), **core_options(v))
        self.guard = guard_from_values(v, c, self.bench)

    def settings(self, config, values) -> MPCSettings:
        return settings_from_values(self.core.controller.settings if hasattr(self, "core")
                                    else None, config, values)

    def check(self, config, values) -> None:
        super().check(config, values)
        adaptation_settings(values)

    def apply(self, changed: set) -> None:
        if changed <= {FLOW_SETPOINTS_PARAM}:
            return
        v, c = self.values, self.config
        self.core.configure(self.settings(c, v), adaptation_settings(v), c.sample_time_s,
                            **core_options(v))
        guard_from_values(v, c, self.bench, self.guard)

    def compute(self, inp, y_meas, u_prev) -> np.ndarray:
        u = self.core.control(inp, self.config.setpoints_m3_s, u_prev, y_meas=y_meas,
                              p_meas=self.pressures)
        return self.guarded(u, inp, y_meas, u_prev)

    def after_command(self) -> None:
        """As ``adaptive_node``: update the estimates, rebuild if due, once the command is out."""
        if self.core.adapt():
            self.guard.switch.allow_return()      # re-identified: the MPC may return


class _PI(_Controller):
    """``pi_node``'s core: the PI tracks the setpoints clipped to the flow bounds."""

    def build(self) -> None:
        c = self.config
        self.core = PIController(self.values["kp_pa_s_m3"], self.values["ki_pa_m3"],
                                 c.sample_time_s, c.pressure_min_pa, c.pressure_max_pa,
                                 c.pressure_rate_max_pa_s)

    def apply(self, changed: set) -> None:
        c = self.config
        self.core.set_gains(self.values["kp_pa_s_m3"], self.values["ki_pa_m3"])
        self.core.set_sample_time(c.sample_time_s)
        self.core.set_limits(c.pressure_min_pa, c.pressure_max_pa, c.pressure_rate_max_pa_s)

    def reset(self) -> None:
        c = self.config
        self.core.reset(np.clip(self.supervisor.last_command, c.pressure_min_pa,
                                c.pressure_max_pa))

    def compute(self, inp, y_meas, u_prev) -> np.ndarray:
        c = self.config
        self.core.last_command = np.asarray(u_prev, dtype=float).copy()
        return self.core.step(inp, np.clip(c.setpoints_m3_s, c.flow_min_m3_s, c.flow_max_m3_s))


class _Estimator:
    """
    ``kalman_node``'s filter, measurement gate and timeline (events
    carried out in order, as the node does).
    """

    def __init__(self, values: dict, bench):
        self.model = m = SimplifiedModel(bench)
        cfg = tuning(m, values)
        period_s = values["sample_time_s"]
        self.kf, self.pressures = build_filter(m, cfg, period_s), cfg.pressures
        self.line_names = bench.line_names
        self.gate = gt.MeasurementGate(cfg.gate)
        self.rejected = False        # the last estimate's measurement was rejected
        self.p0 = cfg.p0
        self.timeline = tl.FilterTimeline(s_to_ns(period_s), cfg.initial_command,
                                          values["command_wait_s"])
        self.flow_idx = m.flow_indices[:bench.n_lines]
        self.reg_idx = m.regulator_pressure_indices
        self.values, self.adopter = values, ModelAdopter(bench)
        self.last_p_reg: np.ndarray | None = None

    def measurement(self, t_ns: int, y: np.ndarray, p_reg: np.ndarray) -> bool:
        """
        Screen and filter the measurement of ``t_ns`` (flows ``y``,
        read-backs ``p_reg``, used as the node does; read at node-clock
        ``t_ns``: lockstep); whether an estimate is out.

        Raises
        ------
        RuntimeError
            The gate is in ERROR (a run of rejected samples): the node would
            publish nothing and the controller hold on its timer, which this
            loop does not reproduce.

        """
        t = self.timeline
        self.last_p_reg = np.asarray(p_reg, float)
        if self.pressures:
            y = np.concatenate((y, gt.read_back(p_reg, (), self.line_names)[0]))
        y, stamp_ns, kind, why = self.gate.screen(y, t_ns, t_ns, t.last_stamp_ns, t.period_ns)
        return self._run(t.measurement(tl.Measurement(stamp_ns, y, why, (kind, why))))

    def command(self, t_ns: int, u: np.ndarray) -> None:
        self._run(self.timeline.command(t_ns, u))

    def adopt(self, models) -> None:
        """
        Adopt the published regulator ``models`` as ``kalman_node`` does
        (:class:`microflu_estimator.adoption.ModelAdopter`: the estimate
        mapped across, ``adopt_regulator_models`` respected).
        """
        measured = (self.last_p_reg if self.pressures and self.last_p_reg is not None
                    else np.full(len(self.line_names), np.nan))      # as the node does
        adoption = self.adopter.propose(self.kf, self.model, lambda: models, self.values,
                                        measured, True)
        if adoption is not None:
            self.kf, self.model = adoption.kf, adoption.model

    def _run(self, events) -> bool:
        out = False
        for ev in events:
            if ev.kind == tl.STEP:
                self.gate.step(self.kf, ev.u, ev.y, self.p0)
            elif ev.kind == tl.PREDICT:
                self.kf.predict(ev.u)
            elif ev.kind == tl.UPDATE:
                self.kf.update(ev.y)
            elif ev.kind == tl.RESET:
                self.kf.reset(p0=self.p0)
                self.gate.forget_time_base()
            elif ev.kind == tl.ESTIMATE:
                self.rejected = bool(self.gate.settle(*ev.tag))
                if self.gate.in_error:
                    raise RuntimeError(f"in-process loop: the filter's gate is in ERROR "
                                       f"({self.gate.last_reason}); the node graph would hold "
                                       "the command on the controller's timer: use it here")
                out = True
            elif ev.kind == tl.WAIT:
                raise RuntimeError("in-process loop: a measurement waits for its command, "
                                   "which cannot happen when the loop runs in order")
        return out


class _Reference:
    """
    ``reference_node`` in lockstep: profile time 0 at node-clock 0 (the
    service is there from the start), then the setpoints of each next step.
    """

    def __init__(self, values: dict, profile, controller: _Controller, on_change):
        self.player = ReferencePlayer(profile, values["ramp_update_period_s"],
                                      values["start_time_s"], values["sample_time_s"])
        self.controller, self.on_change = controller, on_change
        self.preview_steps, self.line_names = values["preview_steps"], controller.line_names
        self.player.start(0.0)
        if profile.pressure_max_pa is not None:
            self._set(0, {PRESSURE_MAX_PARAM: float(profile.pressure_max_pa)})
        self._play(0, 0.0 - self.player.t0_s)

    def controller_stepped(self, t_ns: int) -> None:
        """
        The controller published its step ``t_ns``: prepare its next one
        (the preview first, as reference_node publishes it).
        """
        if self.player.state == PLAYING:
            parts = self.player.preview_due(ns_to_s(t_ns), self.preview_steps, self.line_names)
            if parts is not None:
                self.controller.preview = parse_preview(*parts, self.line_names)
            self._play(t_ns, self.player.step_time_s(t_ns))

    def _play(self, t_ns: int, t: float) -> None:
        update = self.player.due(t)
        if update is not None:
            self._set(t_ns, {FLOW_SETPOINTS_PARAM: update[1]})

    def _set(self, t_ns: int, changes: dict) -> None:
        self.controller.set_parameters(changes)     # ValueError: refused, with the reason
        self.on_change(t_ns, changes)


@dataclass
class LoopRun:
    """
    What :meth:`Loop.execute` did: samples, wall and CPU seconds of the
    loop (bag creation and closing included), simulated seconds, and the
    controller's counters.
    """

    samples: int = 0
    wall_s: float = 0.0
    sim_s: float = 0.0
    cpu_s: float = 0.0
    counters: dict = field(default_factory=dict)


class Loop:
    """
    The cores of ``comp`` (a :meth:`Graph.sim <microflu_common.graph.Graph.sim>`
    composition), parameterised for ``run`` (see the module docstring).

    Parameters
    ----------
    comp : Composition
        Its controller must be one of :data:`CONTROLLER_INPUTS`.
    run : SimRun
    params_file : callable
        Graph entry -> its params file (or None), as for the node graph.
    overrides : dict
        ``{node: {param: value}}`` (``--set``).

    Raises
    ------
    ValueError
        A controller without a core here, or a parameter its table refuses.

    """

    #: what records the run: the bag (default), or e.g.
    #: :class:`~microflu_experiments.inprocess_memory.MemoryBag` (same methods)
    bag_factory = LoopBag

    def __init__(self, comp: Composition, run: SimRun,
                 params_file: Callable[[NodeEntry], Path | None], overrides: dict | None = None):
        if comp.controller not in CONTROLLER_INPUTS:
            raise ValueError(f"--in-process has cores for the controllers "
                             f"{sorted(CONTROLLER_INPUTS)}, not '{comp.controller}'")
        self.comp, self.run = comp, run
        nominal, plant_bench = load_bench(run.nominal_bench), load_bench(run.plant_bench)
        self.line_names = nominal.line_names

        def values(role: str, bench) -> dict:
            (entry,) = comp.role(role)
            return node_values(entry, comp, run, params_file(entry), overrides or {}, bench)

        self.plant_values = values("plant", plant_bench)
        pv = self.plant_values
        # the regulators' range, as plant_node applies it to every command
        self.envelope = CommandEnvelope(plant_bench.limits.pressure_min_pa,
                                        plant_bench.limits.pressure_max_pa)
        self.plant = SimulatedBench(FullModel(plant_bench), pv["noise_std_m3_s"], pv["seed"],
                                    pv["max_substep_s"],
                                    pressure_noise_std_pa=plant_bench.pressure_noise_std_pa)
        (ctrl_entry,) = comp.role("controller")
        cls = {"mpc": _MPC, "adaptive": _Adaptive}.get(comp.controller, _PI)
        self.controller = cls(comp.controller, values("controller", nominal), nominal,
                              ctrl_entry.load_table())
        self.estimator = (_Estimator(values("estimator", nominal), nominal)
                          if comp.role("estimator") else None)
        self.reference_values = rv = values("reference", nominal)
        # read here, not in execute(): the loop's time is the loop's
        self.profile = load_profile(rv["profile_file"], rv["profile_name"],
                                    n_lines=nominal.n_lines)
        self.topics = self._recorded_topics()
        self.bag: LoopBag | None = None

    def _recorded_topics(self) -> list[str]:
        (recorder,) = self.comp.role("recorder")
        published = self.comp.published(("plant", "estimator", "controller", "reference"))
        return ["/" + t for t in JOINT_TOPICS if t in published and t in recorder.subscribes]

    # ------------------------------------------------------------ running
    def execute(self) -> LoopRun:
        """
        Run the whole profile and write the bag at ``run.bag``.

        Raises
        ------
        ValueError
            The reference's setpoints were refused by the controller.
        BagError
            The bag cannot be written.

        """
        t0, cpu0 = time.monotonic(), time.process_time()
        pv = self.plant_values
        schedule = SimSchedule(pv["sensor_rate_hz"], 0.0, pv["sim_duration_s"])
        applied = self.envelope.apply(pv["initial_command_pa"])   # what the regulators hold
        self.bag = self.bag_factory(self.run.bag, self.topics, best_effort=["/" + FLOW_RATES],
                                    custom_data=self.run.metadata or {
                                        "controller": self.comp.controller,
                                        "profile": self.run.profile_name,
                                        "runner": "in_process"})
        try:
            self._declare_parameters()
            reference = _Reference(self.reference_values, self.profile, self.controller,
                                   self._parameters_changed)
            samples = 0
            while True:
                command = self._sample(schedule.t_ns, reference, applied)
                samples += 1
                if schedule.finished():
                    break
                applied = self.envelope.apply(command)
                self.plant.advance(applied, schedule.period_s)
                schedule.advance()
            self.bag.close()
        except BaseException:
            self.bag.abort()
            raise
        sup = self.controller.supervisor
        return LoopRun(samples, time.monotonic() - t0, schedule.t_s, time.process_time() - cpu0,
                       {"steps": sup.steps, "compute_errors": sup.compute_errors,
                        "bound_jumps": sup.bound_jumps})

    def _sample(self, t_ns: int, reference: _Reference, applied: np.ndarray) -> np.ndarray:
        """
        Steps 1-4 of the module docstring for sample ``t_ns`` (``applied``:
        the set points the regulators held until it); the command.
        """
        q, p_reg = self.plant.measure()
        self._write(FLOW_RATES, t_ns, self.line_names, velocity=q, effort=p_reg,
                    position=applied)
        self._write(PLANT_STATE, t_ns, self.plant.model.state_names,
                    position=self.plant.state)
        inp = q
        est = self.estimator
        if est is not None:
            if not est.measurement(t_ns, q, p_reg):
                raise RuntimeError(f"in-process loop: no estimate for t = {t_ns} ns")
            inp = est.kf.x.copy()
            frame = gt.REJECTED_FRAME_ID if est.rejected else ""
            self._write(STATE_ESTIMATE, t_ns, est.model.state_names, position=inp,
                        velocity=est.kf.std(), effort=applied, frame_id=frame)
            self._write(FLOW_ESTIMATE, t_ns, self.line_names, velocity=inp[est.flow_idx],
                        effort=inp[est.reg_idx], frame_id=frame)
        # the MPC's matcher never hands a rejected measurement to the offset filter
        self.controller.pressures, self.controller.t_s = p_reg, t_ns * 1e-9
        u = self.controller.step(t_ns, inp, None if est is not None and est.rejected else q)
        self._write(PRESSURE_COMMANDS, t_ns, self.line_names, effort=u)
        self._write(FLOW_SETPOINTS, t_ns, self.line_names,
                    velocity=self.controller.config.setpoints_m3_s)
        if est is not None:
            est.command(t_ns, u)
        self.controller.after_command()
        published = getattr(self.controller.core, "published", None)
        if published and est is not None:
            est.adopt(published)
        reference.controller_stepped(t_ns)
        return u

    def _write(self, topic: str, t_ns: int, names, **fields) -> None:
        if "/" + topic in self.topics:
            self.bag.joint_state("/" + topic, t_ns, names, **fields)

    def _declare_parameters(self) -> None:
        values = {k: self.controller.values[k] for k in _EVENT_PARAMETERS}
        self.bag.parameters(0, "/" + self.comp.controller, values, new=True)

    def _parameters_changed(self, t_ns: int, changes: dict) -> None:
        limits = {k: v for k, v in changes.items() if k in _EVENT_PARAMETERS}
        if limits:
            self.bag.parameters(t_ns, "/" + self.comp.controller, limits)
