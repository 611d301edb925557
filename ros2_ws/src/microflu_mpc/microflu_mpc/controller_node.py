"""``ControllerNode``: what ``mpc_node`` and ``pi_node`` share at the ROS edge.

A controller node is this base plus a core.  The base owns:

* **Shared parameters**, declared and validated identically for every
  controller (so an experiment swaps controllers without other changes):

  =========================  ==========================================  ===========
  parameter                  meaning                                     default
  =========================  ==========================================  ===========
  ``bench_file``             bench YAML (read-only, structural)          installed
  ``flow_setpoints_ul_s``    setpoint per line (uL/s)                    0 each
  ``pressure_min_pa``        lowest pressure reference (Pa gauge)        bench limits
  ``pressure_max_pa``        highest pressure reference (Pa gauge)       bench limits
  ``pressure_rate_max_pa_s`` largest reference slope (Pa/s)              bench limits
  ``flow_min_ul_s``          lowest flow per line (uL/s)                 0 each
  ``flow_max_ul_s``          highest flow per line (uL/s), ``.inf`` ok   inf each
  ``sample_time_s``          control period (s)                          bench tuning
  ``stale_periods_warn``     input older than this many periods: hold    3
  ``stale_periods_error``    input older than this: ramp down, ERROR     10
  =========================  ==========================================  ===========

  Integers are accepted wherever a number is expected (``ros2 param set
  /mpc pressure_max_pa 9500``, ``"[1, 2, 3]"``): the parameters are
  dynamically typed and checked here, so a string, a bool or an empty value
  is refused with a reason.  Rules checked together on every change (and at
  start): lengths equal the line count, finite values, ``pressure_min <
  pressure_max``, ``flow_min < flow_max`` per line, ``1 <= warn < error``.  A setpoint outside the flow
  bounds is accepted but reported (log WARN and diagnostics WARN): the MPC
  then holds the flow at the bound.  An invalid request through the parameter
  services returns ``successful = false`` with the reason and nothing
  changes; a valid one takes effect on the next control step.

* **Timing**: a timer at ``sample_time_s`` on the node clock (so it follows
  ``/clock`` with ``use_sim_time``).  Each control step consumes a *new*
  input (the message on ``input_topic``); if none arrived since the last step
  the node waits and steps as soon as one arrives.  In the plant's lockstep
  sim mode this makes the loop deterministic.

* **Staleness**: at a tick, if the last input is older than
  ``stale_periods_warn`` periods the last command is held and re-published
  (diagnostics WARN); older than ``stale_periods_error`` periods the command
  ramps down to ``pressure_min_pa`` at the rate limit (ERROR).  When inputs
  come back, ``reset_controller()`` is called and control resumes from the
  last published command.

* **Final safety clamp** of every published command: non-finite entries hold
  the last command, then the move is limited to ``pressure_rate_max_pa_s *
  sample_time_s`` and the value to ``[pressure_min_pa, pressure_max_pa]`` (the
  bounds win if they were just moved past the last command).

* **Publishing** ``pressure_commands`` (JointState ``effort`` = Pa gauge,
  ``name`` = bench lines, stamp = node clock now, COMMAND_QOS) and
  ``flow_setpoints`` (JointState ``velocity`` = m^3/s, same stamp), and
  ``/diagnostics`` at ~1 Hz (steady wall clock).

Subclass contract (all hooks are methods of the subclass)::

    class PINode(ControllerNode):
        def __init__(self, **kwargs):
            super().__init__("pi", input_topic=rc.FLOW_RATES,
                             input_qos=rc.SENSOR_QOS, **kwargs)

        def declare_controller_parameters(self) -> None   # declare own params
        def check_parameters(self, config, values) -> None  # raise ValueError(reason)
        def apply_parameters(self, config, values, changed) -> None
        def parse_input(self, msg) -> np.ndarray           # raise ValueError(reason)
        def compute_command(self, inp, config, u_prev) -> np.ndarray
        def reset_controller(self) -> None                 # optional
        def controller_diagnostics(self) -> tuple[int, str, dict]  # optional

``values`` is a dict of *every* declared parameter's value after the proposed
change (names -> Python values); ``config`` the validated
:class:`ControllerConfig` built from it; ``changed`` the set of names that
changed (all names on the first call, from ``__init__``).  The base calls
``declare_controller_parameters`` then ``check_parameters`` and
``apply_parameters`` from its own ``__init__``, before any publisher, timer or
subscription exists, so the subclass builds its core in ``apply_parameters``.
``compute_command`` gets the new input and must return one pressure per line
(Pa); the base clamps and publishes it.  A ``ValueError`` raised by
``compute_command`` is logged, counted and the last command is held.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.bench import Bench, load_bench

#: parameters owned by the base (subclasses must not redeclare them)
SHARED_PARAMETERS = ("flow_setpoints_ul_s", "pressure_min_pa", "pressure_max_pa",
                     "pressure_rate_max_pa_s", "flow_min_ul_s", "flow_max_ul_s",
                     "sample_time_s", "stale_periods_warn", "stale_periods_error")

_ROS_OWN = frozenset({"use_sim_time", "start_type_description_service"})

#: node states, as reported in diagnostics
RUNNING, WAITING, HOLDING, RAMPING = "running", "waiting for input", "holding", "ramping down"


@dataclass(frozen=True)
class ControllerConfig:
    """The shared parameters, validated, in SI (flows m^3/s, pressures Pa)."""

    setpoints_m3_s: np.ndarray
    pressure_min_pa: float
    pressure_max_pa: float
    pressure_rate_max_pa_s: float
    flow_min_m3_s: np.ndarray
    flow_max_m3_s: np.ndarray
    sample_time_s: float
    stale_periods_warn: float
    stale_periods_error: float

    @property
    def du_max_pa(self) -> float:
        """Largest move per control step (Pa): rate limit x sample time."""
        return self.pressure_rate_max_pa_s * self.sample_time_s

    def setpoint_problems(self, line_names) -> list[str]:
        """Setpoints outside the flow bounds, as readable sentences (may be empty)."""
        out = []
        for name, sp, lo, hi in zip(line_names, self.setpoints_m3_s, self.flow_min_m3_s,
                                    self.flow_max_m3_s):
            if sp < lo:
                out.append(f"{name}: setpoint {sp * 1e9:g} uL/s below flow_min "
                           f"{lo * 1e9:g} uL/s")
            elif sp > hi:
                out.append(f"{name}: setpoint {sp * 1e9:g} uL/s above flow_max "
                           f"{hi * 1e9:g} uL/s")
        return out


def _per_line(name: str, value: Any, n: int, *, allow_inf: bool = False) -> np.ndarray:
    try:
        if isinstance(value, (str, bytes)) or any(isinstance(v, (bool, str, bytes))
                                                  for v in value):
            raise TypeError
        arr = np.asarray(list(value), dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a list of {n} numbers (one per line, uL/s), "
                         f"got {value!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{name} has {arr.size} values, expected {n} (one per line)")
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise ValueError(f"{name} must be {'numbers (inf allowed)' if allow_inf else 'finite'}"
                         f", got {arr.tolist()}")
    return arr


def config_from_values(values: dict, n_lines: int) -> ControllerConfig:
    """Validate the shared parameters together.

    Raises
    ------
    ValueError
        With a reason naming the parameter(s) and what is expected.
    """
    sp = _per_line("flow_setpoints_ul_s", values["flow_setpoints_ul_s"], n_lines)
    fmin = _per_line("flow_min_ul_s", values["flow_min_ul_s"], n_lines, allow_inf=True)
    fmax = _per_line("flow_max_ul_s", values["flow_max_ul_s"], n_lines, allow_inf=True)
    if np.any(fmin == math.inf) or np.any(fmax == -math.inf) or np.any(fmin >= fmax):
        raise ValueError(f"flow_min_ul_s {fmin.tolist()} must be below flow_max_ul_s "
                         f"{fmax.tolist()} on every line")
    scalars = {}
    for key in ("pressure_min_pa", "pressure_max_pa", "pressure_rate_max_pa_s",
                "sample_time_s", "stale_periods_warn", "stale_periods_error"):
        v = values[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{key} must be a finite number, got {v!r}")
        scalars[key] = float(v)
    if scalars["pressure_min_pa"] >= scalars["pressure_max_pa"]:
        raise ValueError(f"pressure_min_pa ({scalars['pressure_min_pa']:g}) must be below "
                         f"pressure_max_pa ({scalars['pressure_max_pa']:g})")
    if scalars["pressure_rate_max_pa_s"] <= 0:
        raise ValueError(f"pressure_rate_max_pa_s must be > 0, got "
                         f"{scalars['pressure_rate_max_pa_s']:g}")
    if scalars["sample_time_s"] <= 0:
        raise ValueError(f"sample_time_s must be > 0, got {scalars['sample_time_s']:g}")
    if not 1.0 <= scalars["stale_periods_warn"] < scalars["stale_periods_error"]:
        raise ValueError(f"need 1 <= stale_periods_warn ({scalars['stale_periods_warn']:g})"
                         f" < stale_periods_error ({scalars['stale_periods_error']:g})")
    m3 = rc.M3_S_PER_UL_S
    return ControllerConfig(setpoints_m3_s=sp * m3, flow_min_m3_s=fmin * m3,
                            flow_max_m3_s=fmax * m3, **scalars)


class ControllerNode(Node):
    """Base of the flow controllers (see the module docstring for the contract).

    Parameters
    ----------
    node_name : str
    input_topic : str
        Topic of the controller's input (``state_estimate`` for the MPC,
        ``flow_rates`` for the PI).
    input_qos : QoSProfile
    input_type : message class, default JointState
    **kwargs
        Passed to ``rclpy.node.Node`` (context, parameter_overrides, ...).

    Attributes
    ----------
    bench : Bench
    line_names : list of str
    config : ControllerConfig
        The shared parameters in force.
    last_command : (n_lines,) ndarray
        Last published command (Pa); ``pressure_min_pa`` before the first.
    state : str
        ``running``, ``waiting for input``, ``holding`` or ``ramping down``.
    steps, holds, ramps, rejected_inputs, compute_errors : int
        Counters (also in diagnostics).
    """

    def __init__(self, node_name: str, *, input_topic: str, input_qos,
                 input_type=JointState, **kwargs):
        super().__init__(node_name, **kwargs)
        self.bench: Bench = load_bench(rc.declare_bench_file(self))
        self.line_names = self.bench.line_names
        self.n_lines = self.bench.n_lines
        try:
            self._declare_shared_parameters()
            self.declare_controller_parameters()
        except ParameterException as exc:      # e.g. out of a descriptor's range
            raise ValueError(str(exc)) from None
        values = self._parameter_values()
        self.config = config_from_values(values, self.n_lines)
        self.check_parameters(self.config, values)
        self.apply_parameters(self.config, values, set(values))
        self._report_setpoints(self.config)

        self.last_command = np.full(self.n_lines, self.config.pressure_min_pa)
        self.state = WAITING
        self.steps = self.holds = self.ramps = 0
        self.rejected_inputs = self.compute_errors = self.bound_jumps = 0
        self.last_compute_error = ""
        self._input: np.ndarray | None = None
        self._input_time_ns: int | None = None
        self._fresh = False
        self._waiting = True        # the first input is used as soon as it arrives
        self._stale = False
        self._last_reject_log = 0.0
        self._pending_config: ControllerConfig | None = None

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self.command_pub = self.create_publisher(JointState, rc.PRESSURE_COMMANDS,
                                                 rc.COMMAND_QOS)
        self.setpoint_pub = self.create_publisher(JointState, rc.FLOW_SETPOINTS,
                                                  rc.COMMAND_QOS)
        self.create_subscription(input_type, input_topic, self._on_input, input_qos)
        self.input_topic = input_topic
        self._timer = self.create_timer(self.config.sample_time_s, self._on_tick)
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "flow controller")
        self.create_timer(1.0, self.diagnostics.update,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ================================================================ hooks
    def declare_controller_parameters(self) -> None:
        """Declare the controller's own parameters (with descriptors)."""

    def check_parameters(self, config: ControllerConfig, values: dict) -> None:
        """Raise ValueError(reason) if the proposed parameter set is invalid."""

    def apply_parameters(self, config: ControllerConfig, values: dict, changed: set) -> None:
        """Make the (validated) parameters effective; build the core on the first call."""

    def parse_input(self, msg) -> np.ndarray:
        """Convert an input message to the array ``compute_command`` expects."""
        raise NotImplementedError

    def compute_command(self, inp: np.ndarray, config: ControllerConfig,
                        u_prev: np.ndarray) -> np.ndarray:
        """One control step: new input -> pressure references (Pa, one per line)."""
        raise NotImplementedError

    def reset_controller(self) -> None:
        """Called when inputs resume after a stale period."""

    def controller_diagnostics(self) -> tuple[int, str, dict]:
        """(level, message, key-values) added to the node's diagnostics."""
        return rc.OK, "", {}

    # ================================================================ parameters
    def _declare_shared_parameters(self) -> None:
        n, lim, tune = self.n_lines, self.bench.limits, self.bench.controller

        def p(name, default, descriptor):
            # integers are accepted too ('ros2 param set /mpc pressure_max_pa 9500');
            # the type and value checks are config_from_values'
            descriptor.dynamic_typing = True
            return self.declare_parameter(name, default, descriptor)
        d = rc.describe
        p("flow_setpoints_ul_s", [0.0] * n, d(
            f"Flow setpoint per line (uL/s), {n} values in the order {self.line_names}"))
        p("pressure_min_pa", lim.pressure_min_pa, d(
            "Lowest pressure reference (Pa gauge); below pressure_max_pa",
            float_range=(-1.0e5, 1.0e7)))
        p("pressure_max_pa", lim.pressure_max_pa, d(
            "Highest pressure reference (Pa gauge); above pressure_min_pa",
            float_range=(-1.0e5, 1.0e7)))
        p("pressure_rate_max_pa_s", lim.pressure_rate_max_pa_s, d(
            "Largest slope of the pressure references (Pa/s); the move per step is "
            "this times sample_time_s", float_range=(1.0e-3, 1.0e8)))
        p("flow_min_ul_s", [0.0] * n, d(
            f"Lowest flow per line (uL/s), {n} values; -.inf for none"))
        p("flow_max_ul_s", [math.inf] * n, d(
            f"Highest flow per line (uL/s), {n} values; .inf for none"))
        p("sample_time_s", tune.sample_time_s if tune else 0.1, d(
            "Control period (s) on the node clock", float_range=(1.0e-3, 10.0)))
        p("stale_periods_warn", 3.0, d(
            "Input older than this many periods: hold the last command (WARN)",
            float_range=(1.0, 1.0e6)))
        p("stale_periods_error", 10.0, d(
            "Input older than this many periods: ramp down to pressure_min_pa at the "
            "rate limit (ERROR); above stale_periods_warn", float_range=(1.0, 1.0e6)))

    def _parameter_values(self, overrides=()) -> dict:
        """Every declared parameter's value (except ROS's own), with ``overrides``."""
        names = [n for n in self.list_parameters([], 0).names if n not in _ROS_OWN]
        values = {name: self.get_parameter(name).value for name in names}
        for param in overrides:
            values[param.name] = param.value
        return values

    def _on_set_parameters(self, params) -> SetParametersResult:
        names = {p.name for p in params}
        if names <= _ROS_OWN:
            return SetParametersResult(successful=True)
        try:
            values = self._parameter_values(params)
            config = config_from_values(values, self.n_lines)
            self.check_parameters(config, values)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending_config = config
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params) -> None:
        changed = {p.name for p in params} - _ROS_OWN
        if not changed or self._pending_config is None:
            return
        config, self._pending_config = self._pending_config, None
        values = self._parameter_values()
        old = self.config
        self.config = config
        self.apply_parameters(config, values, changed)
        if config.sample_time_s != old.sample_time_s:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(config.sample_time_s, self._on_tick)
        if changed & {"flow_setpoints_ul_s", "flow_min_ul_s", "flow_max_ul_s"}:
            self._report_setpoints(config)
        self.get_logger().info(f"parameters changed: {sorted(changed)}")

    def _report_setpoints(self, config: ControllerConfig) -> None:
        for problem in config.setpoint_problems(self.line_names):
            self.get_logger().warning(f"{problem}: the flow is held at the bound")

    # ================================================================ input
    def _on_input(self, msg) -> None:
        try:
            inp = self.parse_input(msg)
        except ValueError as exc:
            self.rejected_inputs += 1
            now = time.monotonic()
            if now - self._last_reject_log > 1.0:
                self._last_reject_log = now
                self.get_logger().warning(
                    f"dropped {self.input_topic} message ({exc}); "
                    f"{self.rejected_inputs} dropped so far")
            return
        self._input = inp
        self._input_time_ns = self.get_clock().now().nanoseconds
        self._fresh = True
        if self._waiting:
            self._control_step()

    def input_age_s(self) -> float:
        """Node-clock seconds since the last valid input (inf if none yet)."""
        if self._input_time_ns is None:
            return math.inf
        return (self.get_clock().now().nanoseconds - self._input_time_ns) * 1e-9

    # ================================================================ timing
    def _on_tick(self) -> None:
        if self._fresh:
            self._control_step()
            return
        cfg = self.config
        # integer nanoseconds: an input exactly k periods old is not "older than k"
        period_ns = int(round(cfg.sample_time_s * 1e9))
        age_ns = (self.get_clock().now().nanoseconds - self._input_time_ns
                  if self._input_time_ns is not None else 0)
        if self._input_time_ns is not None and age_ns > round(cfg.stale_periods_error
                                                              * period_ns):
            self._set_stale_state(RAMPING)
            self.ramps += 1
            target = np.maximum(self.last_command - cfg.du_max_pa, cfg.pressure_min_pa)
            self._publish(np.minimum(target, self.last_command))
        elif self._input_time_ns is not None and age_ns > round(cfg.stale_periods_warn
                                                                * period_ns):
            self._set_stale_state(HOLDING)
            self.holds += 1
            self._publish(self.last_command)
        else:
            self._waiting = True
            if self.state == RUNNING:
                self.state = WAITING

    def _set_stale_state(self, state: str) -> None:
        if self.state != state:
            age = self.input_age_s()
            msg = (f"no {self.input_topic} for {age:.2f} s: "
                   + ("holding the last command" if state == HOLDING else
                      f"ramping down to {self.config.pressure_min_pa:g} Pa"))
            if state == HOLDING:
                self.get_logger().warning(msg)
            else:
                self.get_logger().error(msg)
        self.state = state
        self._stale = True
        self._waiting = True

    def _control_step(self) -> None:
        self._fresh = False
        self._waiting = False
        if self._stale:
            self._stale = False
            self.get_logger().info(f"{self.input_topic} back: control resumes")
            self.reset_controller()
        self.state = RUNNING
        cfg = self.config
        try:
            u = np.asarray(self.compute_command(self._input, cfg, self.last_command.copy()),
                           dtype=float)
            if u.shape != (self.n_lines,):
                raise ValueError(f"controller returned shape {u.shape}, expected "
                                 f"({self.n_lines},)")
        except ValueError as exc:
            self.compute_errors += 1
            self.last_compute_error = str(exc)
            self.get_logger().error(f"control step failed ({exc}); holding the last command")
            u = self.last_command
        self.steps += 1
        self._publish(u)

    # ================================================================ output
    def safety_clamp(self, u: np.ndarray) -> np.ndarray:
        """Finite, within the rate limit of the last command, within the bounds."""
        cfg, last = self.config, self.last_command
        u = np.where(np.isfinite(u), u, last)
        u = np.clip(u, last - cfg.du_max_pa, last + cfg.du_max_pa)
        out = np.clip(u, cfg.pressure_min_pa, cfg.pressure_max_pa)
        if np.any(np.abs(out - last) > cfg.du_max_pa * (1 + 1e-9)):
            self.bound_jumps += 1   # the bounds were moved past the last command
        return out

    def _publish(self, u: np.ndarray) -> None:
        u = self.safety_clamp(np.asarray(u, dtype=float))
        stamp = self.get_clock().now().to_msg()
        self.command_pub.publish(rc.joint_state(stamp, self.line_names, effort=u))
        self.setpoint_pub.publish(rc.joint_state(stamp, self.line_names,
                                                 velocity=self.config.setpoints_m3_s))
        self.last_command = u

    # ================================================================ diagnostics
    def _diagnostic_status(self):
        cfg = self.config
        level, message = rc.OK, self.state
        if self.state == HOLDING:
            level = rc.WARN
        elif self.state == RAMPING:
            level = rc.ERROR
        elif self.state == WAITING and self._input_time_ns is None:
            message = f"waiting for the first {self.input_topic}"
        problems = cfg.setpoint_problems(self.line_names)
        if problems and level == rc.OK:
            level = rc.WARN
        if problems:
            message += "; " + "; ".join(problems)
        c_level, c_message, c_values = self.controller_diagnostics()
        if c_level != rc.OK and _level(c_level) > _level(level):
            level = c_level
        if c_message:
            message += "; " + c_message
        values = {
            "state": self.state,
            "input_age_s": self.input_age_s(),
            "steps": self.steps,
            "holds": self.holds,
            "ramp_downs": self.ramps,
            "rejected_inputs": self.rejected_inputs,
            "compute_errors": self.compute_errors,
            "bound_jumps": self.bound_jumps,
            "command_pa": self.last_command.tolist(),
            "setpoints_ul_s": (cfg.setpoints_m3_s / rc.M3_S_PER_UL_S).tolist(),
        }
        values.update(c_values)
        return level, message, values


def _level(level) -> int:
    return int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
