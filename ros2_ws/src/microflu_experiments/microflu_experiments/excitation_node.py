"""
``excitation_node`` (node name ``excitation``): plays the identification
schedule (:mod:`microflu_experiments.excitation`) on ``pressure_commands``
in place of a controller, open loop.

* Simulation, ``lockstep:=true`` (plant ``clock_mode:=sim``, see
  :mod:`microflu_common.lockstep`): each ``flow_rates`` sample stamped ``t``
  is answered with the command for ``t``, stamped ``t`` -- what a controller
  does -- so the run is deterministic per seed.
* Rig, ``lockstep:=false``: a timer at ``sample_time_s`` on the node clock
  publishes the command for the time since the first tick.

Every command passes the one command clamp (bounds and rate limit, from the
last command sent; the schedule already respects both).  Once the last
command (the safe pressure) is out, ``/diagnostics`` says ``done`` and, with
``exit_when_done``, the node shuts down with status 0 a second later (wall),
so the recorder gets the last messages.  Stopped early: if its context is
still up (destroyed from Python) it sends the safe pressure; after Ctrl-C the
context is down and the source takes over (``fluigent_node``'s watchdog ramps
to its safe pressure after ``watchdog_timeout_s``; the plant holds the last
command).  ``pressure_commands``: JointState ``effort`` = Pa gauge, ``name`` =
bench lines, COMMAND_QOS.
"""

from __future__ import annotations

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_common.clamp import clamp_command
from microflu_plant.bench import load_bench

from .excitation import design_schedule
from .excitation_params import TABLE, design_from_values

#: wall seconds between "done" and the shutdown (the last messages reach the recorder)
EXIT_GRACE_S = 1.0


class ExcitationNode(Node):
    def __init__(self, **kwargs):
        super().__init__("excitation", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names = bench.line_names
        v = rc.declare_table(self, TABLE, bench=bench)
        self.design = design_from_values(v, bench.n_lines)
        self.schedule = design_schedule(self.design)
        self.lockstep, self.exit_when_done = v["lockstep"], v["exit_when_done"]
        self.add_on_set_parameters_callback(
            rc.parameter_validator(self, TABLE, bench.n_lines))
        self.last_command = np.full(bench.n_lines, self.design.safe_pressure_pa)
        self.last_stamp_ns: int | None = None
        self.t0_ns: int | None = None
        self.sent = 0
        self.clamped = 0
        self.done = False
        self.command_pub = self.create_publisher(JointState, rc.PRESSURE_COMMANDS,
                                                 rc.COMMAND_QOS)
        if self.lockstep:
            self.create_subscription(JointState, rc.FLOW_RATES, self._on_sample, rc.SENSOR_QOS)
        else:
            self.create_timer(self.design.sample_time_s, self._on_tick)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.diagnostics = rc.Diagnostics(self, self._status, "identification excitation")
        self.create_timer(1.0, self.diagnostics.update, clock=self._wall)
        self.get_logger().info(
            f"excitation ready: {self.schedule.n_samples} commands over "
            f"{self.schedule.duration_s:.6f} s on {self.line_names} ({self.design.mode}; phases "
            f"{[(p.name, p.start * self.design.sample_time_s) for p in self.schedule.phases]}),"
            f" {'lockstep' if self.lockstep else 'timer'}")

    # ------------------------------------------------------------ timing
    def _on_sample(self, msg: JointState) -> None:
        """Lockstep: the command for the sample's time, stamped like it."""
        t_ns = rc.stamp_to_ns(msg.header.stamp)
        if self.done or (self.last_stamp_ns is not None and t_ns <= self.last_stamp_ns):
            return      # a duplicate or an old sample: answered already
        self._send(t_ns, t_ns * 1e-9)

    def _on_tick(self) -> None:
        """Rig: the command for the time since the first tick."""
        if self.done:
            return
        now_ns = self.get_clock().now().nanoseconds
        if self.t0_ns is None:
            self.t0_ns = now_ns
        self._send(now_ns, (now_ns - self.t0_ns) * 1e-9)

    def _send(self, stamp_ns: int, t_s: float) -> None:
        k = self.schedule.index(t_s)
        dt = self.design.sample_time_s if self.last_stamp_ns is None else \
            max((stamp_ns - self.last_stamp_ns) * 1e-9, 0.0)
        self._publish(self.schedule.commands_pa[k], stamp_ns, dt)
        if k == self.schedule.n_samples - 1:
            self._finish()

    def _publish(self, target: np.ndarray, stamp_ns: int, dt_s: float) -> None:
        d = self.design
        u = clamp_command(target, self.last_command, u_min_pa=d.pressure_min_pa,
                          u_max_pa=d.pressure_max_pa,
                          du_max_pa=d.pressure_rate_max_pa_s * dt_s)
        if not np.array_equal(u, target):
            self.clamped += 1
        self.command_pub.publish(rc.joint_state(rc.ns_to_stamp(stamp_ns), self.line_names,
                                                effort=u))
        self.last_command, self.last_stamp_ns = u, stamp_ns
        self.sent += 1

    # ------------------------------------------------------------ the end
    def _finish(self) -> None:
        self.done = True
        self.get_logger().info(
            f"excitation done: {self.sent} commands, safe pressure "
            f"{self.design.safe_pressure_pa:g} Pa commanded ({self.clamped} clamped)")
        self.diagnostics.update()
        if self.exit_when_done:
            self._exit_timer = self.create_timer(EXIT_GRACE_S, self._exit, clock=self._wall)

    def _exit(self) -> None:
        self._exit_timer.cancel()
        self.context.try_shutdown()

    def on_shutdown(self) -> None:
        """Stopped before the end with the context up: command the safe pressure."""
        if self.done or not self.context.ok():
            return
        safe = np.full(len(self.line_names), self.design.safe_pressure_pa)
        self.command_pub.publish(rc.joint_state(self.get_clock().now().to_msg(),
                                                self.line_names, effort=safe))

    def _status(self):
        t = 0.0 if self.last_stamp_ns is None else (
            self.last_stamp_ns - (self.t0_ns or 0)) * 1e-9
        values = {"commands_sent": self.sent, "commands_planned": self.schedule.n_samples,
                  "clamped": self.clamped, "t_s": t, "duration_s": self.schedule.duration_s,
                  "phase": self.schedule.phase_at(t), "done": self.done}
        if self.done:
            return rc.OK, "done: schedule played, safe pressure commanded", values
        return rc.OK, f"running: {values['phase']} ({self.sent}/{self.schedule.n_samples})", \
            values


def main(args=None):
    raise SystemExit(rc.run_node(ExcitationNode, args))


if __name__ == "__main__":
    main()
