"""
``ControllerNode``: what ``mpc_node`` and ``pi_node`` share at the ROS edge.

A controller node is this base plus a core.  The base translates; the logic is in rclpy-free
modules:

* **parameters**: the node's table (``TABLE`` = :data:`controller_params.SHARED
  <microflu_mpc.controller_params.SHARED>` + its own) declares the descriptors and checks
  each value; the shared rules that tie values together are
  :func:`~microflu_mpc.controller_config.config_from_values`, the controller's own ones its
  ``check_parameters``.  Integers are accepted wherever a number is expected (``ros2 param
  set /mpc pressure_max_pa 9500``: converted, then range-checked).  An invalid request
  through the parameter services returns ``successful = false`` with the reason and nothing
  changes; a valid one takes effect on the next control step.  A setpoint outside the flow
  bounds is accepted but reported (log WARN and diagnostics WARN).
* **timing, staleness, the final safety clamp, counters**:
  :class:`~microflu_mpc.supervisor.Supervisor`, driven by the inputs on ``input_topic`` and
  the node clock. The control step is event-driven: it runs in the input's callback, as soon
  as the input arrives (an input sooner than half a period after the last step waits for the
  next tick). The timer at ``sample_time_s`` (node clock, so it follows ``/clock`` with
  ``use_sim_time``) only watches for stale input (hold, ramp down). In the plant's lockstep
  sim mode (see :mod:`microflu_common.lockstep`) every input is stepped at once, so the
  command for ``t`` is stamped ``t``.
* **publishing** ``pressure_commands`` (JointState ``effort`` = Pa gauge, ``name`` = bench
  lines, stamp = node clock now, COMMAND_QOS) and ``flow_setpoints`` (JointState
  ``velocity`` = m^3/s, same stamp), and ``/diagnostics`` at ~1 Hz (steady wall clock; with
  the rate and stamp checks of both topics).

Subclass contract (see :class:`microflu_mpc.pi_node.PINode` for a small one): a class
attribute ``TABLE`` (shared + own parameters) and the hooks below. ``values`` is the dict of
every parameter of ``TABLE`` (checked, after the proposed change), ``config`` the
:class:`ControllerConfig` built from it, ``changed`` the names that changed (all of them on
the first call, from ``__init__``, before any publisher, timer or subscription exists: build
the core there). ``compute_command`` gets the new input and returns one pressure per line
(Pa); the base clamps and publishes it; a ``ValueError`` it raises is logged, counted and
the last command is held.
"""

from __future__ import annotations

import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_common.params import ParamTable
from microflu_plant.bench import Bench, load_bench

from .controller_config import ControllerConfig, config_from_values
from .controller_params import SHARED
from .supervisor import Supervisor

_SETPOINT_KEYS = {"flow_setpoints_ul_s", "flow_min_ul_s", "flow_max_ul_s"}


class ControllerNode(Node):
    """
    Base of the flow controllers (see the module docstring for the contract).

    Parameters
    ----------
    node_name : str
    input_topic : str
        The controller's input (``state_estimate`` for the MPC, ``flow_rates`` for the PI).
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
    supervisor : Supervisor
        State (``state``), counters (``steps``, ``holds``, ``ramps``, ``rejected_inputs``,
        ``compute_errors``, ``bound_jumps``) and ``last_command``, also on the node.

    """

    TABLE: ParamTable = SHARED

    def __init__(self, node_name: str, *, input_topic: str, input_qos,
                 input_type=JointState, **kwargs):
        super().__init__(node_name, **kwargs)
        self.bench: Bench = load_bench(rc.declare_bench_file(self))
        self.line_names = self.bench.line_names
        self.n_lines = self.bench.n_lines
        self.input_topic = input_topic
        values = rc.declare_table(self, self.TABLE, bench=self.bench)
        config = config_from_values(values, self.n_lines)
        self.check_parameters(config, values)
        self.supervisor = Supervisor(config, input_topic, self.line_names)
        self.apply_parameters(config, values, set(values))
        self._report_setpoints(config)
        self._input: np.ndarray | None = None
        self._pending_config: ControllerConfig | None = None

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self.command_pub = self.create_publisher(JointState, rc.PRESSURE_COMMANDS,
                                                 rc.COMMAND_QOS)
        self.setpoint_pub = self.create_publisher(JointState, rc.FLOW_SETPOINTS,
                                                  rc.COMMAND_QOS)
        self.create_subscription(input_type, input_topic, self._on_input, input_qos)
        self._timer = self.create_timer(config.sample_time_s, self._on_tick)
        hz = 1.0 / config.sample_time_s        # rate and stamp checks of output and input
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "flow controller",
                                          topics={rc.PRESSURE_COMMANDS: hz, input_topic: hz})
        self.create_timer(1.0, self.diagnostics.update,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    # the supervisor's state, on the node (tests, subclasses)
    config = property(lambda self: self.supervisor.config,
                      lambda self, value: setattr(self.supervisor, "config", value))
    last_command = property(lambda self: self.supervisor.last_command)
    state = property(lambda self: self.supervisor.state)
    steps = property(lambda self: self.supervisor.steps)
    holds = property(lambda self: self.supervisor.holds)
    ramps = property(lambda self: self.supervisor.ramps)
    rejected_inputs = property(lambda self: self.supervisor.rejected_inputs)
    compute_errors = property(lambda self: self.supervisor.compute_errors)

    # ================================================================ hooks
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
    def _on_set_parameters(self, params) -> SetParametersResult:
        if not any(p.name in self.TABLE for p in params):
            return SetParametersResult(successful=True)
        try:
            values = rc.table_values(self, self.TABLE, params, self.n_lines)
            config = config_from_values(values, self.n_lines)
            self.check_parameters(config, values)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending_config = config
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params) -> None:
        changed = {p.name for p in params if p.name in self.TABLE}
        if not changed or self._pending_config is None:
            return
        config, self._pending_config = self._pending_config, None
        values = rc.table_values(self, self.TABLE, n_lines=self.n_lines)
        old, self.config = self.config, config
        self.apply_parameters(config, values, changed)
        if config.sample_time_s != old.sample_time_s:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(config.sample_time_s, self._on_tick)
        if changed & _SETPOINT_KEYS:
            self._report_setpoints(config)
        self.get_logger().info(f"parameters changed: {sorted(changed)}")

    def _report_setpoints(self, config: ControllerConfig) -> None:
        for problem in config.setpoint_problems(self.line_names):
            self.get_logger().warning(f"{problem}: the flow is held at the bound")

    # ================================================================ input and timing
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_input(self, msg) -> None:
        try:
            inp = self.parse_input(msg)
        except ValueError as exc:
            if self.supervisor.input_rejected(time.monotonic()):
                self.get_logger().warning(
                    f"dropped {self.input_topic} message ({exc}); "
                    f"{self.supervisor.rejected_inputs} dropped so far")
            return
        self._input = inp
        if self.supervisor.input_arrived(self._now_ns()):
            self._control_step()

    def input_age_s(self) -> float:
        """Node-clock seconds since the last valid input (inf if none yet)."""
        return self.supervisor.input_age_s(self._now_ns())

    def _on_tick(self) -> None:
        action = self.supervisor.tick(self._now_ns())
        if action.kind == "step":
            self._control_step()
            return
        if action.log and action.kind == "hold":
            self.get_logger().warning(action.log)
        elif action.log:
            self.get_logger().error(action.log)
        if action.command is not None:
            self._publish(action.command)

    def _control_step(self) -> None:
        sup = self.supervisor
        if sup.begin_step():
            self.get_logger().info(f"{self.input_topic} back: control resumes")
            self.reset_controller()
        try:
            u = np.asarray(self.compute_command(self._input, self.config,
                                                sup.last_command.copy()), dtype=float)
            if u.shape != (self.n_lines,):
                raise ValueError(f"controller returned shape {u.shape}, expected "
                                 f"({self.n_lines},)")
        except ValueError as exc:
            self.get_logger().error(f"control step failed ({exc}); holding the last command")
            u = sup.compute_failed(str(exc))
        self._publish(sup.step_done(u))

    # ================================================================ output
    def _publish(self, u: np.ndarray) -> None:
        """Publish the (clamped) command and the setpoints in force, one stamp."""
        stamp = self.get_clock().now().to_msg()
        self.command_pub.publish(rc.joint_state(stamp, self.line_names, effort=u))
        self.setpoint_pub.publish(rc.joint_state(stamp, self.line_names,
                                                 velocity=self.config.setpoints_m3_s))

    def _diagnostic_status(self):
        c_level, c_message, c_values = self.controller_diagnostics()
        level, message, values = self.supervisor.status(
            self._now_ns(), (_level(c_level), c_message, c_values))
        return bytes([level]), message, values


def _level(level) -> int:
    return int.from_bytes(level, "little") if isinstance(level, bytes) else int(level)
