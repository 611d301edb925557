"""``reference_node``: plays a setpoint profile into a controller.

It sets the controller's ``flow_setpoints_ul_s`` through the controller's
standard parameter service ``<controller_node>/set_parameters`` -- exactly
what ``ros2 param set /mpc flow_setpoints_ul_s "[1.0, 2.0, 3.0]"`` calls -- so
a profile and a person at the keyboard take the same path, and swapping the
MPC for the PI baseline is ``-p controller_node:=/pi``.

* ``steps`` profiles: one request at each change time;
* ``ramp`` profiles: one request every ``ramp_update_period_s`` (and at each
  breakpoint);
* a profile with ``pressure_max`` first sets the controller's
  ``pressure_max_pa`` (before profile time 0).

Time is the node clock, so ``use_sim_time:=true`` plays the profile in the
plant's simulated time.  Profile time 0 is ``start_time_s`` on that clock, or
the moment the controller's parameter service is found if that is later: the
node always waits for the service before it starts.  Values are evaluated at
the scheduled profile times (not at the instant a callback happens to run), so
a run is reproducible; if several updates fell due at once, only the latest is
sent.

A refused request (``successful = false``), a missing service or no answer
within ``response_timeout_s`` is logged with the reason and counted on
``/diagnostics``.

With ``lockstep:=true`` (simulated experiments) the node plays in step with
the control loop instead of on a timer: when the controller reports on
``flow_setpoints`` that it has done its step for time *t*, the node sets the
setpoints due at the controller's next step *t + sample_time_s*, and once the
controller has answered it publishes ``reference_ack`` (std_msgs/Header
stamped *t*).  The plant, given ``lockstep_ack_topics:=[reference_ack]``,
waits for that acknowledgement before it integrates past *t*, so every change
lands exactly on its sample however loaded the machine is, and a seed always
gives the same run.
"""

from __future__ import annotations

import os
import time

import numpy as np
from rcl_interfaces.srv import SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench

from .profiles import load_profile

SETPOINT_PARAMETER = "flow_setpoints_ul_s"
PRESSURE_MAX_PARAMETER = "pressure_max_pa"
_WAIT_POLL_S = 0.05
_MAX_PLAY_POLL_S = 0.02


class ReferenceNode(Node):
    def __init__(self, **kwargs):
        super().__init__("reference", **kwargs)
        bench = load_bench(rc.declare_bench_file(self))
        p = self.declare_parameter
        profile_file = p("profile_file", rc.default_config_file("microflu_mpc", "profiles.yaml"),
                         rc.describe("Path of the setpoint profile YAML (times in s, flows "
                                     "in uL/s)", read_only=True)).value
        self.profile_name = p("profile_name", "different_steps", rc.describe(
            "Name of the profile to play (a key of profile_file)", read_only=True)).value
        self.controller = p("controller_node", "/mpc", rc.describe(
            "Controller whose flow_setpoints_ul_s is set (its <name>/set_parameters "
            "service), e.g. /mpc or /pi", read_only=True)).value
        self.ramp_period_s = p("ramp_update_period_s", 0.1, rc.describe(
            "ramp profiles: time between two setpoint updates (s, node clock)",
            read_only=True, float_range=(0.001, 60.0))).value
        self.start_time_s = p("start_time_s", 0.0, rc.describe(
            "Node-clock time (s) of profile time 0; if the controller's parameter "
            "service appears later, the profile starts when it does (with "
            "use_sim_time, 0.0 = the simulation start)", read_only=True,
            float_range=(0.0, 1.0e10))).value
        self.response_timeout_s = p("response_timeout_s", 5.0, rc.describe(
            "Wall seconds to wait for the controller's answer before counting a "
            "request as failed", float_range=(0.01, 600.0))).value
        self.lockstep = p("lockstep", False, rc.describe(
            "Play in step with the controller (sim experiments): on its flow_setpoints "
            "for time t, set those due at t + sample_time_s and acknowledge on "
            "reference_ack", read_only=True)).value
        default_t = bench.controller.sample_time_s if bench.controller else 0.1
        self.sample_time_s = p("sample_time_s", default_t, rc.describe(
            "lockstep: the controller's sample time (s), the preview of one step",
            read_only=True, float_range=(1.0e-4, 60.0))).value
        if not profile_file:
            raise ValueError("parameter 'profile_file' is empty and microflu_mpc's "
                             "share/config/profiles.yaml is not installed: pass "
                             "-p profile_file:=/path/to/profiles.yaml")
        if not self.controller.strip("/"):
            raise ValueError("parameter 'controller_node' is empty: give the controller's "
                             "node name, e.g. /mpc or /pi")
        self.profile = load_profile(os.path.expanduser(profile_file), self.profile_name,
                                    n_lines=bench.n_lines)
        self.schedule = self.profile.update_times(self.ramp_period_s)
        self.add_post_set_parameters_callback(self._apply_parameters)

        service = self.controller.rstrip("/") + "/set_parameters"
        self.client = self.create_client(SetParameters, service)
        self.service_name = self.client.service_name
        self.state = "waiting"
        self.t0_s: float | None = None
        self.next_index = 0
        self.requests_sent = 0
        self.failures = 0
        self.last_failure = ""
        self.last_setpoints_ul_s: list[float] = []
        self.last_play_time_s: float | None = None     # node clock of the last check
        self._pending: dict[int, tuple[object, float, str]] = {}
        self._request_id = 0
        self._wait_started = time.monotonic()
        self._last_wait_log = 0.0

        if self.lockstep:
            self.ack_pub = self.create_publisher(Header, rc.REFERENCE_ACK, rc.COMMAND_QOS)
            self.create_subscription(JointState, rc.FLOW_SETPOINTS, self._on_controller_step,
                                     rc.COMMAND_QOS)
        self._ack_waiting: dict[int, object] = {}   # request id -> stamp to acknowledge
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait_timer = self.create_timer(_WAIT_POLL_S, self._wait_for_service, clock=wall)
        self._play_timer = None
        self.diagnostics = rc.Diagnostics(self, self._diagnostic_status, self.service_name)
        self.create_timer(1.0, self._housekeeping, clock=wall)
        pmax = ("" if self.profile.pressure_max_pa is None
                else f", pressure cap {self.profile.pressure_max_pa:g} Pa")
        self.get_logger().info(
            f"profile '{self.profile_name}' ({self.profile.kind}, "
            f"{self.profile.duration_s:g} s, {len(self.schedule)} updates{pmax}) for "
            f"{self.service_name}; waiting for the service")

    # ------------------------------------------------------------ parameters
    def _apply_parameters(self, params) -> None:
        for param in params:
            if param.name == "response_timeout_s":
                self.response_timeout_s = float(param.value)

    # ------------------------------------------------------------ time
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    @property
    def profile_time_s(self) -> float | None:
        return None if self.t0_s is None else self._now_s() - self.t0_s

    # ------------------------------------------------------------ start
    def _wait_for_service(self) -> None:
        if not self.client.service_is_ready():
            now = time.monotonic()
            if now - self._last_wait_log > 10.0:
                if self._last_wait_log:
                    self.get_logger().warning(
                        f"still waiting for {self.service_name} "
                        f"({now - self._wait_started:.0f} s)")
                self._last_wait_log = now
            return
        self._wait_timer.cancel()
        found = self._now_s()
        self.t0_s = max(self.start_time_s, found)
        if self.start_time_s > 0 and found > self.start_time_s + 1e-9:
            self.get_logger().warning(
                f"{self.service_name} appeared at {found:.3f} s, after start_time_s = "
                f"{self.start_time_s:.3f} s: the profile starts {found - self.start_time_s:.3f}"
                " s late")
        self.state = "playing"
        self.get_logger().info(f"{self.service_name} found; profile time 0 = node-clock "
                               f"{self.t0_s:.3f} s")
        if self.profile.pressure_max_pa is not None:
            self._send(Parameter(PRESSURE_MAX_PARAMETER, Parameter.Type.DOUBLE,
                                 float(self.profile.pressure_max_pa)),
                       f"{PRESSURE_MAX_PARAMETER}={self.profile.pressure_max_pa:g}")
        if self.lockstep:
            self._play_timer = None
            self._play_at(self._now_s() - self.t0_s)
            return
        period = min(self.ramp_period_s, _MAX_PLAY_POLL_S)
        self._play_timer = self.create_timer(period, self._play)
        self._play()

    # ------------------------------------------------------------ play
    def _on_controller_step(self, msg: JointState) -> None:
        """lockstep: the controller stepped at ``stamp``; prepare its next step."""
        if self.state == "waiting":
            return
        stamp = msg.header.stamp
        t_next = rc.stamp_to_ns(stamp) * 1e-9 + self.sample_time_s - self.t0_s
        rid = self._play_at(t_next) if self.state == "playing" else None
        if rid is None:
            self.ack_pub.publish(Header(stamp=stamp))
        else:
            self._ack_waiting[rid] = stamp

    def _play(self) -> None:
        if self.state != "playing":
            return
        self._play_at(self._now_s() - self.t0_s)

    def _play_at(self, t: float) -> int | None:
        """Send the setpoints due at profile time ``t`` if they are new;
        return the request id, or None if nothing was sent."""
        self.last_play_time_s = self._now_s()
        rid = None
        due = int(np.searchsorted(self.schedule, t + 1e-9, side="right"))
        if due > self.next_index:
            t_update = float(self.schedule[due - 1])
            values = [float(v) for v in self.profile.setpoints_ul_s(t_update)]
            self.last_setpoints_ul_s = values
            rid = self._send(Parameter(SETPOINT_PARAMETER, Parameter.Type.DOUBLE_ARRAY, values),
                             f"{SETPOINT_PARAMETER}={values} (profile t={t_update:g} s)")
            self.next_index = due
        if self.next_index >= len(self.schedule) and t >= self.profile.duration_s - 1e-9:
            self.state = "finished"
            if self._play_timer is not None:
                self._play_timer.cancel()
            self.get_logger().info(f"profile '{self.profile_name}' finished at profile "
                                   f"t={t:.3f} s ({self.requests_sent} requests, "
                                   f"{self.failures} failed)")
        return rid

    def _send(self, parameter: Parameter, what: str) -> int | None:
        """Call the controller's set_parameters; the request id, or None if
        the service is gone (counted as a failure)."""
        self.requests_sent += 1
        if not self.client.service_is_ready():
            self._fail(what, f"{self.service_name} is not available")
            return None
        request = SetParameters.Request(parameters=[parameter.to_parameter_msg()])
        future = self.client.call_async(request)
        self._request_id += 1
        rid = self._request_id
        self._pending[rid] = (future, time.monotonic(), what)
        future.add_done_callback(lambda f, rid=rid: self._on_response(rid, f))
        return rid

    def _on_response(self, rid: int, future) -> None:
        self._acknowledge(rid)
        entry = self._pending.pop(rid, None)
        if entry is None:        # already counted as timed out
            return
        what = entry[2]
        if future.cancelled():
            return
        exc = future.exception()
        if exc is not None:
            self._fail(what, f"the call raised {exc!r}")
            return
        reasons = [r.reason or "no reason given" for r in future.result().results
                   if not r.successful]
        if reasons:
            self._fail(what, "; ".join(reasons))

    def _acknowledge(self, rid: int) -> None:
        stamp = self._ack_waiting.pop(rid, None)
        if stamp is not None:
            self.ack_pub.publish(Header(stamp=stamp))

    def _fail(self, what: str, reason: str) -> None:
        self.failures += 1
        self.last_failure = f"{what}: {reason}"
        self.get_logger().error(f"{self.service_name} refused {what}: {reason} "
                                f"({self.failures} failures so far)")

    # ------------------------------------------------------------ health
    def _housekeeping(self) -> None:
        now = time.monotonic()
        for rid, (future, sent, what) in list(self._pending.items()):
            if now - sent > self.response_timeout_s:
                del self._pending[rid]
                self._acknowledge(rid)       # a lost answer must not stall the plant
                self.client.remove_pending_request(future)
                future.cancel()
                self._fail(what, f"no answer within {self.response_timeout_s:g} s")
        self.diagnostics.update()

    def _diagnostic_status(self):
        if self.failures:
            level, message = rc.ERROR, f"{self.failures} requests failed; last: {self.last_failure}"
        elif self.state == "waiting":
            level, message = rc.WARN, f"waiting for {self.service_name}"
        else:
            level, message = rc.OK, self.state
        t = self.profile_time_s
        return level, message, {
            "state": self.state,
            "profile": self.profile_name,
            "kind": self.profile.kind,
            "controller_service": self.service_name,
            "profile_time_s": "" if t is None else float(t),
            "duration_s": float(self.profile.duration_s),
            "requests_sent": self.requests_sent,
            "requests_pending": len(self._pending),
            "failures": self.failures,
            "last_failure": self.last_failure,
            "last_setpoints_ul_s": self.last_setpoints_ul_s,
        }

    @property
    def pending(self) -> int:
        return len(self._pending)


def main(args=None):
    raise SystemExit(rc.run_node(ReferenceNode, args))


if __name__ == "__main__":
    main()
