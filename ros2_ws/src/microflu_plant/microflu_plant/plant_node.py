"""``plant_node``: the simulated bench in place of the regulators and flow meters.

Subscribes ``pressure_commands``, integrates the full nonlinear model and
publishes noisy ``flow_rates`` at the sensor rate, plus the true state on
``plant_state``.

Two clock modes (``clock_mode``, read-only):

* ``wall``: a wall timer at the sensor period; stamps are ROS time.
* ``sim``: the plant owns time and publishes ``/clock``; every other node runs
  with ``use_sim_time:=true``.  With ``lockstep`` (default) the plant publishes
  a measurement stamped ``t``, then waits until a command stamped ``>= t``
  arrives (the controller's answer) before integrating to ``t + T``, so an
  experiment runs as fast as the graph can compute and the same seed gives
  the same run.  If no answer comes within ``lockstep_timeout_s`` (wall) the
  plant goes on with the last command and counts it.  ``real_time_factor``
  caps the pace (1 = real time: a deterministic run one can watch live, or
  time at the pace of the real bench); 0, the default, does not wait.
"""

from __future__ import annotations

import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from microflu_common import ros_edge as rc
from .bench import load_bench
from .full_model import FullModel
from .simulator import DEFAULT_MAX_SUBSTEP_S, RealTimePacer, SimulatedBench

CLOCK_MODES = ("wall", "sim")


class PlantNode(Node):
    def __init__(self, **kwargs):
        super().__init__("plant", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names = bench.line_names
        p = self.declare_parameter
        self.sensor_rate_hz = p("sensor_rate_hz", 10.0, rc.describe(
            "Flow-meter sample rate (Hz); also the lockstep period in sim mode",
            read_only=True, float_range=(0.1, 1000.0))).value
        noise = p("noise_std_m3_s", bench.flowmeter_noise_std_m3_s, rc.describe(
            "Standard deviation of the flow-meter noise (m^3/s); bench default",
            float_range=(0.0, 1.0e-6))).value
        seed = p("seed", 0, rc.describe("Seed of the measurement noise", read_only=True,
                                        int_range=(0, 2**31 - 1))).value
        self.clock_mode = p("clock_mode", "wall", rc.describe(
            "'wall': real time; 'sim': publish /clock and run as fast as the graph "
            "allows", read_only=True, additional_constraints="one of: wall, sim")).value
        self.lockstep = p("lockstep", True, rc.describe(
            "sim mode: wait for the command answering each measurement", read_only=True)).value
        self.start_wait_s = p("start_wait_s", 0.5, rc.describe(
            "sim lockstep: wall seconds to wait, once a controller is seen, for "
            "discovery to settle before time starts", read_only=True,
            float_range=(0.0, 60.0))).value
        self.min_listeners = p("min_listeners", 1, rc.describe(
            "sim lockstep: subscribers of flow_rates required before time starts, e.g. "
            "3 for the estimator, the MPC and a recorder", read_only=True,
            int_range=(1, 100))).value
        self.min_state_listeners = p("min_state_listeners", 0, rc.describe(
            "sim lockstep: subscribers of plant_state required before time starts "
            "(1 for a recorder)", read_only=True, int_range=(0, 100))).value
        self.ack_topics = [t for t in (p("lockstep_ack_topics", Parameter.Type.STRING_ARRAY, rc.describe(
            "sim lockstep: topics (std_msgs/Header) on which other nodes confirm they "
            "are done with sample t; the plant also waits for these, e.g. "
            "reference_ack", read_only=True)).value or []) if t]
        self.lockstep_timeout_s = p("lockstep_timeout_s", 2.0, rc.describe(
            "sim mode: wall seconds to wait for a command before going on with the "
            "last one", float_range=(0.001, 60.0))).value
        rtf = p("real_time_factor", 0.0, rc.describe(
            "sim mode: at most this many simulated seconds per wall second (1 = real "
            "time, e.g. to watch a lockstep run live); 0 = as fast as the graph allows",
            float_range=(0.0, 1.0e6))).value
        self.sim_duration_s = p("sim_duration_s", 0.0, rc.describe(
            "sim mode: stop stepping after this simulated time (s); 0 = run forever",
            float_range=(0.0, 1.0e7))).value
        max_substep = p("max_substep_s", DEFAULT_MAX_SUBSTEP_S, rc.describe(
            "Longest integrator sub-step (s)", read_only=True,
            float_range=(1.0e-5, 1.0))).value
        initial = p("initial_command_pa", [0.0] * bench.n_lines, rc.describe(
            "Pressure references (Pa gauge) held until the first command arrives; one "
            "per line")).value
        if self.clock_mode not in CLOCK_MODES:
            raise ValueError(f"parameter 'clock_mode' must be one of {CLOCK_MODES}, "
                             f"got '{self.clock_mode}'")
        self.command = self._check_command(initial)

        self.sim = SimulatedBench(FullModel(bench), noise, seed, max_substep)
        self.period_ns = int(round(1e9 / self.sensor_rate_hz))
        self.pacer = RealTimePacer(rtf, self.period_ns * 1e-9)
        self.sim_time_ns = 0
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.flow_pub = self.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        self.state_pub = self.create_publisher(JointState, rc.PLANT_STATE, rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.PRESSURE_COMMANDS, self._on_command,
                                 rc.COMMAND_QOS)
        self.rejected_commands = 0
        self.lockstep_timeouts = 0
        self.last_command_stamp_ns = -1
        self.ack_stamp_ns = {topic: -1 for topic in self.ack_topics}
        for topic in self.ack_topics:
            self.create_subscription(Header, topic,
                                     lambda msg, topic=topic: self._on_ack(topic, msg),
                                     rc.COMMAND_QOS)
        self._last_reject_log = 0.0
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, "simulated bench")
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self.diagnostics.update, clock=self._wall)

        if self.clock_mode == "wall":
            self.create_timer(1.0 / self.sensor_rate_hz, self._wall_step)
        else:
            self.clock_pub = self.create_publisher(ClockMsg, "/clock", rc.CLOCK_QOS)
            self.clock_pub.publish(ClockMsg(clock=rc.ns_to_stamp(0)))
            self._started = False
            self._graph_seen_at = None
            self._waiting_since = time.monotonic()
            self._pace_timer = None
            # lockstep steps on the answer's arrival; the poll only starts
            # time and notices timeouts.  Free-running steps from the poll.
            self.create_timer(0.01 if self.lockstep else 0.001, self._sim_poll,
                              clock=self._wall)
        self.get_logger().info(
            f"simulated bench: {bench.n_lines} lines {self.line_names}, "
            f"{self.sim.model.n_states} states, {self.sensor_rate_hz:g} Hz, "
            f"clock {self.clock_mode}{' lockstep' if self.lockstep else ''}")

    # ------------------------------------------------------------ parameters
    def _check_command(self, values) -> np.ndarray:
        arr = np.asarray(list(values), dtype=float)
        if arr.shape != (len(self.line_names),) or not np.all(np.isfinite(arr)):
            raise ValueError(f"expected {len(self.line_names)} finite pressures (Pa gauge), "
                             f"one per line {self.line_names}, got {list(values)}")
        return arr

    def _validate_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == "initial_command_pa":
                try:
                    self._check_command(param.value)
                except (ValueError, TypeError) as exc:
                    return SetParametersResult(successful=False,
                                               reason=f"initial_command_pa: {exc}")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        for param in params:
            if param.name == "noise_std_m3_s":
                self.sim.noise_std = float(param.value)
            elif param.name == "lockstep_timeout_s":
                self.lockstep_timeout_s = float(param.value)
            elif param.name == "sim_duration_s":
                self.sim_duration_s = float(param.value)
            elif param.name == "real_time_factor":
                self.pacer.set_factor(float(param.value), self.sim_time_ns * 1e-9,
                                      time.monotonic())

    # ------------------------------------------------------------ commands
    def _on_command(self, msg: JointState) -> None:
        try:
            self.command = rc.joint_state_field(msg, "effort", self.line_names)
        except ValueError as exc:
            self.rejected_commands += 1
            now = time.monotonic()
            if now - self._last_reject_log > 1.0:
                self._last_reject_log = now
                self.get_logger().warning(
                    f"dropped pressure command ({exc}); keeping the last one "
                    f"{self.command.tolist()} ({self.rejected_commands} dropped so far)")
            return
        self.last_command_stamp_ns = rc.stamp_to_ns(msg.header.stamp)
        self._step_if_answered()

    def _on_ack(self, topic: str, msg: Header) -> None:
        self.ack_stamp_ns[topic] = max(self.ack_stamp_ns[topic], rc.stamp_to_ns(msg.stamp))
        self._step_if_answered()

    def _answered(self) -> bool:
        """The command (and every acknowledgement) for the current sample is in."""
        t = self.sim_time_ns
        return self.last_command_stamp_ns >= t and all(
            stamp >= t for stamp in self.ack_stamp_ns.values())

    def _step_if_answered(self) -> None:
        if (self.clock_mode == "sim" and self._started and self.lockstep
                and self._answered()):
            self._step_when_due()

    def _step_when_due(self) -> None:
        """Step now if the next sample's wall time has come
        (``real_time_factor``), else once, at that time, from a one-shot
        timer (a paced plant sleeps between samples, it does not poll)."""
        nxt, now = (self.sim_time_ns + self.period_ns) * 1e-9, time.monotonic()
        if self.pacer.due(nxt, now):
            self._sim_step()
        elif self._pace_timer is None:
            self._pace_timer = self.create_timer(self.pacer.seconds_until(nxt, now),
                                                 self._on_pace_timer, clock=self._wall)

    def _on_pace_timer(self) -> None:
        self.destroy_timer(self._pace_timer)
        self._pace_timer = None
        if not self.lockstep or self._answered():
            self._step_when_due()

    # ------------------------------------------------------------ stepping
    def _publish_sample(self) -> None:
        if self.clock_mode == "sim":
            stamp = rc.ns_to_stamp(self.sim_time_ns)
            self.clock_pub.publish(ClockMsg(clock=stamp))
        else:
            stamp = self.get_clock().now().to_msg()
        q, p_reg = self.sim.measure()
        self.flow_pub.publish(rc.joint_state(stamp, self.line_names, velocity=q,
                                             effort=p_reg))
        self.state_pub.publish(rc.joint_state(stamp, self.sim.model.state_names,
                                              position=self.sim.state))

    def _wall_step(self) -> None:
        self.sim.advance(self.command, 1.0 / self.sensor_rate_hz)
        self._publish_sample()

    def _sim_step(self) -> None:
        if self.sim_duration_s > 0 and self.sim_time_ns >= self.sim_duration_s * 1e9 - 1:
            return
        self.sim.advance(self.command, self.period_ns * 1e-9)
        self.sim_time_ns += self.period_ns
        self._waiting_since = time.monotonic()
        self._publish_sample()

    def _start_when_graph_ready(self) -> None:
        """Publish the first sample (t = 0) once a commander, ``min_listeners``
        flow listeners and ``min_state_listeners`` state listeners exist
        (lockstep) and discovery had ``start_wait_s`` to settle."""
        if self.lockstep:
            if (self.count_publishers(rc.PRESSURE_COMMANDS) == 0
                    or self.count_subscribers(rc.FLOW_RATES) < self.min_listeners
                    or self.count_subscribers(rc.PLANT_STATE) < self.min_state_listeners):
                self._graph_seen_at = None
                return
            now = time.monotonic()
            if self._graph_seen_at is None:
                self._graph_seen_at = now
            if now - self._graph_seen_at < self.start_wait_s:
                return
        self._started = True
        self._waiting_since = time.monotonic()
        self.pacer.start(0.0, self._waiting_since)
        self._publish_sample()

    def _sim_poll(self) -> None:
        if not self._started:
            self._start_when_graph_ready()
            return
        if not self.lockstep:
            self._step_when_due()
            return
        if self._answered():
            self._step_when_due()
        elif time.monotonic() - self._waiting_since > self.lockstep_timeout_s:
            self.lockstep_timeouts += 1
            if self.lockstep_timeouts == 1 or self.lockstep_timeouts % 100 == 0:
                late = [t for t, stamp in self.ack_stamp_ns.items()
                        if stamp < self.sim_time_ns]
                if self.last_command_stamp_ns < self.sim_time_ns:
                    late.insert(0, rc.PRESSURE_COMMANDS)
                self.get_logger().warning(
                    f"no answer on {late} for t={self.sim_time_ns * 1e-9:.3f} s within "
                    f"{self.lockstep_timeout_s} s; going on with the last one "
                    f"({self.lockstep_timeouts} times so far)")
            self._sim_step()

    # ------------------------------------------------------------ diagnostics
    def _diagnostic_status(self):
        level, message = rc.OK, "running"
        if self.rejected_commands:
            level, message = rc.WARN, f"{self.rejected_commands} malformed commands dropped"
        if self.lockstep_timeouts:
            level = rc.WARN
            message += f"; {self.lockstep_timeouts} lockstep timeouts"
        return level, message, {
            "clock_mode": self.clock_mode,
            "sim_time_s": self.sim_time_ns * 1e-9 if self.clock_mode == "sim" else "",
            "command_pa": self.command.tolist(),
            "rejected_commands": self.rejected_commands,
            "lockstep_timeouts": self.lockstep_timeouts,
        }


def main(args=None):
    from microflu_common.ros_edge import run_node
    raise SystemExit(run_node(PlantNode, args))


if __name__ == "__main__":
    main()
