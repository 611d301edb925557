"""
``ControllerNode``: what ``mpc_node`` and ``pi_node`` share at the ROS edge.

A controller node is this base plus a core.  The base translates; the logic
is in rclpy-free modules:

* **parameters**: the node's table (``TABLE`` = :data:`controller_params.SHARED
  <microflu_mpc.controller_params.SHARED>` + its own) declares and checks each
  value; :func:`~microflu_mpc.controller_config.config_from_values` the rules
  that tie them (pressure bounds inside the bench's hard limits among them),
  the controller's ``check_parameters`` its own.  Integers are accepted for
  numbers.  An invalid request is refused with the reason and nothing
  changes; a valid one takes effect on the next control step.  A setpoint
  outside the flow bounds is accepted but reported (log and diagnostics WARN).
* **timing, staleness, the final clamp, counters**:
  :class:`~microflu_mpc.supervisor.Supervisor`, on the node clock (``/clock``
  with ``use_sim_time``).  A step runs in the input's callback as soon as it
  arrives (an early one waits for the tick or is skipped); the timer at ``sample_time_s``
  watches for stale input (hold, ramp down).  The rate limit holds in time on
  the published stamps, commands never burst, and until its first command
  the node listens to ``flow_rates`` (read-back ``effort``) and
  ``pressure_commands`` (another controller's) to start from the applied
  pressures.  In lockstep the command for ``t`` is stamped ``t``.
* **publishing** ``pressure_commands`` (JointState ``effort`` = Pa gauge,
  ``name`` = bench lines, COMMAND_QOS) and ``flow_setpoints`` (``velocity`` =
  m^3/s, same stamp), ``/diagnostics`` at ~1 Hz and at once on a hold or ramp.

Subclass contract (a ``TABLE``, hooks): :class:`~microflu_mpc.controller_hooks.ControllerHooks`.
"""

from __future__ import annotations

import functools
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_common.params import ParamTable
from microflu_plant.bench import Bench, load_bench

from .controller_config import ControllerConfig, config_from_values
from .controller_hooks import ControllerHooks
from .controller_params import SHARED
from .controller_state import ControllerState, state_path
from .supervisor import COMMAND, EFFORT, Supervisor

_SETPOINT_KEYS = {"flow_setpoints_ul_s", "flow_min_ul_s", "flow_max_ul_s"}


class ControllerNode(ControllerHooks, Node):
    """
    Base of the flow controllers (see the module docstring for the contract).

    ``input_topic`` / ``input_qos`` / ``input_type``: the controller's input
    (``state_estimate`` for the MPC, ``flow_rates`` for the PI); ``**kwargs``
    go to ``rclpy.node.Node``.  Attributes: ``bench``, ``line_names``,
    ``config`` (the shared parameters in force) and ``supervisor`` (state,
    counters and ``last_command``, the main ones also readable on the node).
    """

    TABLE: ParamTable = SHARED

    def __init__(self, node_name: str, *, input_topic: str, input_qos,
                 input_type=JointState, **kwargs):
        super().__init__(node_name, **kwargs)
        self.bench: Bench = load_bench(rc.declare_bench_file(self))
        self.line_names = self.bench.line_names
        self.n_lines = self.bench.n_lines
        self.input_topic = input_topic
        values = self._resume(rc.declare_table(self, self.TABLE, bench=self.bench))
        config = config_from_values(values, self.n_lines, self.bench)
        self.check_parameters(config, values)
        self.supervisor = Supervisor(config, input_topic, self.line_names)
        self.apply_parameters(config, values, set(values))
        self._report_setpoints(config)
        self._input: np.ndarray | None = None
        self._input_stamp_ns = 0
        self._pending_config: ControllerConfig | None = None

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self.command_pub = self.create_publisher(JointState, rc.PRESSURE_COMMANDS,
                                                 rc.COMMAND_QOS)
        self.setpoint_pub = self.create_publisher(JointState, rc.FLOW_SETPOINTS,
                                                  rc.COMMAND_QOS)
        self._applied_subs = [self.create_subscription(    # before the input: read first
            JointState, topic, functools.partial(self._on_applied, source=source), qos)
            for topic, source, qos in ((rc.FLOW_RATES, EFFORT, rc.SENSOR_QOS),
                                       (rc.PRESSURE_COMMANDS, COMMAND, rc.COMMAND_QOS))]
        self.create_subscription(input_type, input_topic, self._on_input, input_qos)
        self._timer = self.create_timer(config.sample_time_s, self._on_tick)
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "flow controller")
        self.create_timer(1.0, self._housekeeping, clock=Clock(clock_type=ClockType.STEADY_TIME))

    # the supervisor's state, on the node (tests, subclasses)
    config = property(lambda self: self.supervisor.config,
                      lambda self, value: setattr(self.supervisor, "config", value))
    _SUPERVISED = frozenset({"last_command", "state", "steps", "holds", "ramps",
                             "rejected_inputs", "compute_errors"})

    def __getattr__(self, name):
        if name in ControllerNode._SUPERVISED:
            return getattr(self.supervisor, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # ================================================================ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        if not any(p.name in self.TABLE for p in params):
            return SetParametersResult(successful=True)
        try:
            values = rc.table_values(self, self.TABLE, params, self.n_lines)
            config = config_from_values(values, self.n_lines, self.bench)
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
        self.state_file.save({n: values[n] for n in changed})
        if changed & _SETPOINT_KEYS:
            self._report_setpoints(config)
        self.get_logger().info(f"parameters changed: {sorted(changed)}")

    def _report_setpoints(self, config: ControllerConfig) -> None:
        for problem in config.setpoint_problems(self.line_names):
            self.get_logger().warning(f"{problem}: the flow is held at the bound")

    def _resume(self, values: dict) -> dict:
        """The predecessor's live settings over ``values`` if it died recently."""
        sim = self.get_parameter("use_sim_time").value          # no state in simulations
        self.state_file = ControllerState(None if sim else state_path(
            self.get_fully_qualified_name(), self.context.get_domain_id()),
            values["resume_window_s"])
        kept, note = self.state_file.load(self.TABLE.names)
        if note:
            self.get_logger().warning(note)
        if not kept:
            return values
        self.set_parameters([Parameter(k, value=v) for k, v in kept.items()])
        return rc.table_values(self, self.TABLE, n_lines=self.n_lines)

    def _housekeeping(self) -> None:
        self.state_file.touch()
        self.diagnostics.update()

    def destroy_node(self):
        self.state_file.remove()            # a clean stop: nothing to resume
        return super().destroy_node()

    # ================================================================ input and timing
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_input(self, msg) -> None:
        try:
            inp = self.parse_input(msg)
        except ValueError as exc:
            if self.supervisor.input_rejected(time.monotonic(), str(exc)):
                self.get_logger().warning(
                    f"dropped {self.input_topic} message ({exc}); "
                    f"{self.supervisor.rejected_inputs} dropped so far")
            return
        self._input = inp
        self._input_stamp_ns = rc.stamp_to_ns(msg.header.stamp)
        if self._applied_subs and len(getattr(msg, "effort", ())) == self.n_lines:
            # flow_rates' read-back (PI) or the set points held, from the filter (MPC)
            self.supervisor.note_applied(self._input_stamp_ns, msg.effort, EFFORT)
        if self.supervisor.input_arrived(self._now_ns(), self._input_stamp_ns):
            self._control_step()

    def _on_tick(self) -> None:
        now_ns = self._now_ns()
        action = self.supervisor.tick(now_ns)
        if action.kind == "step":
            self._control_step()
            return
        if action.log and action.kind == "hold":
            self.get_logger().warning(action.log)
        elif action.log:
            self.get_logger().error(action.log)
        if action.log:                      # a hold or a ramp-down begins: report it now
            self.diagnostics.update()
        if action.command is not None:
            self._publish(action.command, now_ns)

    def _on_applied(self, msg: JointState, source: str) -> None:
        if msg.effort and list(msg.name) == list(self.line_names):
            self.supervisor.note_applied(rc.stamp_to_ns(msg.header.stamp), msg.effort, source)

    def _control_step(self) -> None:
        sup = self.supervisor
        adopted = sup.adopt_applied(self._input_stamp_ns)
        resumed = sup.begin_step()
        if adopted or resumed:
            self.get_logger().info(
                f"starting from the applied pressures ({sup.seed_source}) "
                f"{sup.last_command.tolist()} Pa" if adopted else
                f"{self.input_topic} back: control resumes")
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
        now_ns = self._now_ns()
        self._publish(sup.step_done(u, now_ns), now_ns)
        self.after_command()

    # ================================================================ output
    def _publish(self, u: np.ndarray, now_ns: int) -> None:
        """The clamped command and the setpoints, stamped the clamp's ``now_ns``."""
        for sub in self._applied_subs:          # the first command: no more seeding
            self.destroy_subscription(sub)
        self._applied_subs = []
        stamp = rc.ns_to_stamp(now_ns)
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
