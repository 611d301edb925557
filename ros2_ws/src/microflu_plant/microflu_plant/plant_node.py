"""
``plant_node``: the simulated bench in place of the regulators and flow meters.

Subscribes ``pressure_commands``, integrates the full nonlinear model and publishes noisy
``flow_rates`` (``position``: the command it held) at the sensor rate, plus the true state
on ``plant_state``.  Parameters: :data:`microflu_plant.plant_params.TABLE`.

Two clock modes (``clock_mode``, read-only):

* ``wall``: samples at the sensor period on absolute deadlines of the monotonic clock, from
  a thread of their own (:class:`~microflu_plant.plant_core.DeadlineLoop`: no drift, and a
  busy executor cannot delay a sample); stamps are ROS time.
* ``sim``: the plant owns time and publishes ``/clock``; every other node runs with
  ``use_sim_time:=true``.  With ``lockstep`` (default) the plant steps only when the loop
  has answered each sample, as the protocol in :mod:`microflu_common.lockstep` describes
  (answers, timeouts, pacing by ``real_time_factor``, start-up); without it, it runs free at
  most at ``real_time_factor``.

The node translates; the cores decide: :class:`~microflu_common.lockstep.PlantLockstep`,
:class:`~microflu_common.lockstep.StartGate`, :class:`~microflu_plant.plant_core.SimSchedule`,
:class:`~microflu_plant.plant_core.LoopWatch` (commands stopping, listeners leaving: WARN).
"""

from __future__ import annotations

import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from microflu_common import ros_edge as rc
from microflu_common.lockstep import PlantLockstep, StartGate
from .bench import load_bench
from .envelope import CommandEnvelope
from .full_model import FullModel
from .plant_core import (DeadlineLoop, LoopWatch, SimSchedule, plant_status,
                         timeout_message, timeout_to_log)
from .plant_params import TABLE
from .simulator import SimulatedBench

#: parameters applied live (the others are read-only)
_LIVE = ("noise_std_m3_s", "lockstep_timeout_s", "sim_duration_s", "real_time_factor")


class PlantNode(Node):
    def __init__(self, **kwargs):
        super().__init__("plant", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names = bench.line_names
        v = rc.declare_table(self, TABLE, bench=bench)
        self.clock_mode, self.lockstep = v["clock_mode"], v["lockstep"]
        self.sensor_rate_hz = v["sensor_rate_hz"]
        self.envelope = CommandEnvelope(bench.limits.pressure_min_pa, bench.limits.pressure_max_pa)
        self.command = self.envelope.apply(v["initial_command_pa"])
        self.sim = SimulatedBench(FullModel(bench), v["noise_std_m3_s"], v["seed"],
                                  v["max_substep_s"],
                                  pressure_noise_std_pa=bench.pressure_noise_std_pa)
        self.schedule = SimSchedule(self.sensor_rate_hz, v["real_time_factor"],
                                    v["sim_duration_s"])
        self.answers = PlantLockstep(v["lockstep_ack_topics"], v["lockstep_timeout_s"])
        self.gate = StartGate(v["min_listeners"], v["min_state_listeners"], v["start_wait_s"])
        self.rejected_commands = 0
        self.watch = LoopWatch(v["command_timeout_s"])
        self.add_on_set_parameters_callback(
            rc.parameter_validator(self, TABLE, len(self.line_names)))
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._create_io(Path(bench.source).name)
        self.get_logger().info(
            f"simulated bench: {bench.n_lines} lines {self.line_names}, "
            f"{self.sim.model.n_states} states, {self.sensor_rate_hz:g} Hz, "
            f"clock {self.clock_mode}{' lockstep' if self.lockstep else ''}")

    def _create_io(self, bench_id: str) -> None:
        self.flow_pub = self.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        self.state_pub = self.create_publisher(JointState, rc.PLANT_STATE, rc.COMMAND_QOS)
        self.create_subscription(JointState, rc.PRESSURE_COMMANDS, self._on_command,
                                 rc.COMMAND_QOS)
        for topic in self.answers.ack_topics:
            self.create_subscription(Header, topic,
                                     lambda msg, topic=topic: self._on_ack(topic, msg),
                                     rc.COMMAND_QOS)
        self.diagnostics = rc.Diagnostics(   # hardware id: the bench file; sim time in sim
            self, self._diagnostic_status, "simulated bench", bench_id,
            now_ns=(lambda: self.schedule.t_ns) if self.clock_mode == "sim" else None,
            topics={rc.FLOW_RATES: self.sensor_rate_hz, rc.PRESSURE_COMMANDS: (1.0, None)},
            peers=True)                  # the other nodes' liveliness: a killed one WARNs
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self.diagnostics.update, clock=self._wall)
        self.create_timer(0.1, self._watch_loop, clock=self._wall)
        if self.clock_mode == "wall":
            self._wall_loop = DeadlineLoop(1.0 / self.sensor_rate_hz, self._wall_step,
                                           "plant-sampling", on_error=self._wall_failed)
            self._wall_loop.start()
            return
        self.clock_pub = self.create_publisher(ClockMsg, rc.CLOCK, rc.CLOCK_QOS)
        self.clock_pub.publish(ClockMsg(clock=rc.ns_to_stamp(0)))
        self._started = False
        self._pace_timer = None
        # lockstep steps on the answer's arrival; the poll only starts time
        # and notices timeouts.  Free-running steps from the poll.
        self.create_timer(0.01 if self.lockstep else 0.001, self._sim_poll, clock=self._wall)

    # ------------------------------------------------------------ parameters
    def _apply_parameters(self, params) -> None:
        for param in params:
            if param.name not in _LIVE:
                continue
            value = float(param.value)
            if param.name == "noise_std_m3_s":
                self.sim.noise_std = value
            elif param.name == "lockstep_timeout_s":
                self.answers.set_timeout(value)
            elif param.name == "sim_duration_s":
                self.schedule.duration_s = value
            else:
                self.schedule.set_factor(value, time.monotonic())

    # ------------------------------------------------------------ answers
    def _on_command(self, msg: JointState) -> None:
        try:
            u = rc.joint_state_field(msg, "effort", self.line_names)
        except ValueError as exc:
            self.rejected_commands += 1
            self.get_logger().warning(
                f"dropped pressure command ({exc}); keeping the last one "
                f"{self.command.tolist()} ({self.rejected_commands} so far)",
                throttle_duration_sec=1.0)
            return
        self.watch.command(time.monotonic())
        self.command = (env := self.envelope).apply(u)   # the regulators' range, as on the bench
        if env.clamped:
            self.get_logger().warning(f"{env.last_clamp} ({env.clamped_commands} so far)",
                                      throttle_duration_sec=1.0)
        if self.answers.command(rc.stamp_to_ns(msg.header.stamp)):
            self._step_if_answered()

    def _on_ack(self, topic: str, msg: Header) -> None:
        if self.answers.ack(topic, rc.stamp_to_ns(msg.stamp)):
            self._step_if_answered()

    def _step_if_answered(self) -> None:
        if self.clock_mode == "sim" and self._started and self.lockstep:
            self._step_when_due()

    def _step_when_due(self) -> None:
        """Step now if the sample's wall time has come, else from a one-shot timer then."""
        wait_s = self.schedule.wait_s(time.monotonic())
        if wait_s == 0.0:
            self._sim_step()
        elif self._pace_timer is None:
            self._pace_timer = self.create_timer(wait_s, self._on_pace_timer, clock=self._wall)

    def _on_pace_timer(self) -> None:
        self.destroy_timer(self._pace_timer)
        self._pace_timer = None
        if not self.lockstep or self.answers.answered():
            self._step_when_due()

    # ------------------------------------------------------------ stepping
    def _publish_sample(self, applied) -> None:   # applied: the command of the interval
        if self.clock_mode == "sim":
            stamp = rc.ns_to_stamp(self.schedule.t_ns)
            self.clock_pub.publish(ClockMsg(clock=stamp))
        else:
            stamp = self.get_clock().now().to_msg()
        q, p_reg = self.sim.measure()
        self.flow_pub.publish(rc.joint_state(stamp, self.line_names, velocity=q,
                                             effort=p_reg, position=applied))
        self.state_pub.publish(rc.joint_state(stamp, self.sim.model.state_names,
                                              position=self.sim.state))

    def _wall_step(self) -> None:
        self.sim.advance(u := self.command, 1.0 / self.sensor_rate_hz)
        self._publish_sample(u)

    def _wall_failed(self, exc: BaseException) -> None:
        self.context.ok() and self.get_logger().error(f"wall-clock sampling stopped: {exc!r}")

    def destroy_node(self):
        loop = getattr(self, "_wall_loop", None)
        if loop is not None:
            loop.stop()
        return super().destroy_node()

    def _sim_step(self) -> None:
        if self.schedule.finished():
            return
        self.sim.advance(u := self.command, self.schedule.period_s)
        self.answers.published(self.schedule.advance(), time.monotonic())
        self._publish_sample(u)

    def _sim_poll(self) -> None:
        now = time.monotonic()
        if not self._started:
            if not self.lockstep or self.gate.ready(self._graph_counts(), now):
                self._start(now)
        elif not self.lockstep or self.answers.answered():
            self._step_when_due()
        elif self.answers.timed_out(now):
            count = self.answers.counters.timeouts
            if timeout_to_log(count):
                self.get_logger().warning(timeout_message(
                    self.answers.missing(), self.schedule.t_ns, self.answers.timeout_s, count))
            self._sim_step()

    def _graph_counts(self) -> dict:
        return {rc.PRESSURE_COMMANDS: self.count_publishers(rc.PRESSURE_COMMANDS),
                rc.FLOW_RATES: self.count_subscribers(rc.FLOW_RATES),
                rc.PLANT_STATE: self.count_subscribers(rc.PLANT_STATE)}

    def _watch_loop(self) -> None:  # WARN at once: the commands stop, a listener leaves
        if self.clock_mode == "wall" or not self.schedule.finished():
            now = time.monotonic()       # the graph (listeners) once a second: it costs
            counts = {t: self.count_subscribers(t) for t in (rc.FLOW_RATES, rc.PLANT_STATE)
                      } if self.watch.graph_due(now) else {}
            if self.watch.check(now, counts):
                self.diagnostics.update()

    def _start(self, now: float) -> None:
        """Time starts: publish sample 0 (t = 0)."""
        self._started = True
        self.schedule.start(now)
        self.answers.published(0, now)
        self._publish_sample(self.command)

    # ------------------------------------------------------------ state
    sim_time_ns = property(lambda self: self.schedule.t_ns)
    pacer = property(lambda self: self.schedule.pacer)
    lockstep_timeouts = property(lambda self: self.answers.counters.timeouts)

    def _diagnostic_status(self):
        level, message, values = plant_status(
            self.clock_mode, self.schedule.t_s if self.clock_mode == "sim" else None,
            self.command.tolist(), self.rejected_commands, self.lockstep_timeouts,
            self.envelope.clamped_commands, self.envelope.last_clamp,
            (self.watch.problems(time.monotonic()), self.watch.values()))
        return getattr(rc, level), message, values


def main(args=None):
    raise SystemExit(rc.run_node(PlantNode, args))


if __name__ == "__main__":
    main()
