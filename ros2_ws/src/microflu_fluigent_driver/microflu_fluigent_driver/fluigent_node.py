"""
``fluigent_node``: the Fluigent pressure controllers and flow units in place
of ``plant_node``, behind a safety envelope.

Same topic contract as the simulated bench (see ``microflu_common.topics``):

* publishes ``flow_rates`` (sensor-data QoS) at ``sensor_rate_hz``, polled
  on absolute deadlines of the monotonic clock from a thread of its own
  (:class:`microflu_plant.plant_core.DeadlineLoop`: no drift, and a busy
  executor cannot delay a poll; the driver core is guarded by one lock):
  ``velocity`` = flow of each bench line (m^3/s) from its flow unit,
  ``effort`` = measured regulator pressure (Pa gauge; left empty when a
  pressure reading is missing), host time stamps (the node clock at the read);
* subscribes ``pressure_commands`` (reliable): ``effort`` = pressure
  references (Pa gauge) per line, validated with ``joint_state_field``; with
  ``regulation:=vendor_flow`` (rig only) ``flow_setpoints`` instead
  (``velocity`` = m^3/s per line), followed by the instruments' own flow loop
  (:mod:`.vendor`: the vendor baseline);
* ``/diagnostics`` at 1 Hz: envelope counters, SDK error codes by name,
  connection state, hardware counters (:mod:`.status`).

Line ``k`` of the bench file is driven by SDK pressure channel
``pressure_channels[k]`` and measured by SDK sensor channel
``sensor_channels[k]`` (indices as listed by ``fgt_get_pressureChannelsInfo`` /
``fgt_get_sensorChannelsInfo``).  Parameters: :mod:`.fluigent_params`.

Safety, independent of any controller (:mod:`.safety`): every set point is
clamped to ``[pressure_min_pa, pressure_max_pa]`` (read-only; the maximum is
also programmed into the instruments with ``fgt_set_pressureLimit``), slews at
most ``pressure_rate_max_pa_s``, and ramps to ``safe_pressure_pa`` when no
valid command came for ``watchdog_timeout_s``.  A USB loss holds the safe
state and reconnects with exponential back-off.  On shutdown (SIGINT,
SIGTERM, an exception) every channel is set to the safe pressure and
``fgt_close`` is called; this needs no ROS (it runs after rclpy shut down).
The logic is in :class:`.driver.FluigentDriver`; this module translates.
"""

from __future__ import annotations

import signal
import threading
import weakref

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from microflu_common import ros_edge as rc
from microflu_plant.bench import load_bench
from microflu_plant.plant_core import DeadlineLoop

from .config import DriverConfig
from .driver import FluigentDriver
from .fluigent_params import TABLE
from .sdk_adapter import FluigentAdapter
from .vendor import VendorDriver

#: nodes holding an SDK session, closed by main() whatever happens
_LIVE: "weakref.WeakSet[FluigentNode]" = weakref.WeakSet()
#: diagnostics levels of :mod:`.status` (0, 1, 2) as DiagnosticStatus levels
_LEVELS = (rc.OK, rc.WARN, rc.ERROR)


class FluigentNode(Node):
    """
    The hardware bench (see the module docstring).

    Parameters
    ----------
    sdk : module, optional
        A ``Fluigent.SDK``-like module; default: import the vendor's.

    """

    def __init__(self, *, sdk=None, **kwargs):
        super().__init__("fluigent", **kwargs)
        self.driver: FluigentDriver | None = None  # nothing to close until it exists
        self._poll: DeadlineLoop | None = None
        self._lock = threading.RLock()               # the driver core, one caller at a time
        bench = load_bench(rc.declare_bench_file(self))
        self.line_names = bench.line_names
        values = rc.declare_table(self, TABLE, bench=bench)
        self.config = DriverConfig.from_values(values, self.line_names)
        self.vendor = values["regulation"] == "vendor_flow"
        adapter = FluigentAdapter(sdk)
        self.driver = (VendorDriver if self.vendor else FluigentDriver)(
            adapter, self.config, log=self._log)
        _LIVE.add(self)
        try:
            self._start_ros()
        except BaseException:
            self._shutdown_hardware("start-up failed")
            raise

    def _start_ros(self) -> None:
        self.add_on_set_parameters_callback(rc.parameter_validator(
            self, TABLE, len(self.line_names),
            lambda values, changes: self.driver.check_tuning({p.name: p.value for p in changes})))
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.flow_pub = self.create_publisher(JointState, rc.FLOW_RATES, rc.SENSOR_QOS)
        if self.vendor:       # the instruments' flow loop follows the setpoints
            self.create_subscription(JointState, rc.FLOW_SETPOINTS, self._on_setpoint,
                                     rc.COMMAND_QOS)
        else:
            self.create_subscription(JointState, rc.PRESSURE_COMMANDS, self._on_command,
                                     rc.COMMAND_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.diagnostics = rc.Diagnostics(   # hardware id: the instruments' serial numbers
            self, self._diagnostic_status, "Fluigent instruments", self.driver.session.hardware_id,
            topics={rc.FLOW_RATES: self.config.sensor_rate_hz,
                    rc.FLOW_SETPOINTS if self.vendor else rc.PRESSURE_COMMANDS: (1.0, None)},
            peers=True)                  # the other nodes' liveliness: a killed one WARNs
        self.create_timer(1.0, self.diagnostics.update, clock=steady)
        self._poll = DeadlineLoop(1.0 / self.config.sensor_rate_hz, self._tick, "fluigent-poll",
                                  on_error=self._poll_failed)
        self._poll.start()
        lim = self.driver.envelope.limits
        self.get_logger().info(
            f"Fluigent bench: {len(self.line_names)} lines {self.line_names}; "
            f"{self.driver.session.channel_text}; envelope "
            f"{lim.pressure_min_pa.tolist()}..{lim.pressure_max_pa.tolist()} Pa, "
            f"{lim.rate_max_pa_s:g} Pa/s, watchdog {lim.watchdog_timeout_s:g} s, safe "
            f"{lim.safe_pressure_pa:g} Pa; {self.config.sensor_rate_hz:g} Hz")

    def _log(self, level: str, text: str) -> None:
        """
        The driver core's log lines (it throttles them itself).  One call
        per severity: rclpy ties a severity to the line that logs.
        """
        if level == "error":
            self.get_logger().error(text)
        elif level == "warning":
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    # ------------------------------------------------------------ parameters
    def _apply_parameters(self, params) -> None:
        with self._lock:
            self.driver.apply_tuning({p.name: p.value for p in params})

    # ------------------------------------------------------------ messages
    def _on_command(self, msg: JointState) -> None:
        try:
            values = rc.joint_state_field(msg, "effort", self.line_names)
        except ValueError as exc:
            with self._lock:
                self.driver.reject(str(exc))
            return
        with self._lock:
            self.driver.command(values)

    def _on_setpoint(self, msg: JointState) -> None:
        try:
            values = rc.joint_state_field(msg, "velocity", self.line_names)
            with self._lock:
                self.driver.setpoint(values)
        except ValueError as exc:
            with self._lock:
                self.driver.reject(str(exc))

    def _tick(self) -> None:
        with self._lock:
            if self.driver.closed:
                return
            sample = self.driver.tick(lambda: self.get_clock().now().to_msg())
        if sample is not None:
            self.flow_pub.publish(rc.joint_state(sample.stamp, self.line_names,
                                                 velocity=sample.flows_m3_s,
                                                 effort=sample.pressures_pa,
                                                 position=sample.applied_pa))

    def _poll_failed(self, exc: BaseException) -> None:
        """
        The polling thread died: re-raise its exception on the executor, so
        the node stops as it would on a callback's (``run_node``: safe
        pressure, close, the traceback, a non-zero exit).
        """
        self._poll_error = exc
        self.create_timer(0.0, self._raise_poll_error)

    def _raise_poll_error(self) -> None:
        raise self._poll_error

    def _diagnostic_status(self):
        with self._lock:
            level, message, values = self.driver.status()
            self.diagnostics.hardware_id = self.driver.session.hardware_id   # after a reconnect
        return _LEVELS[level], message, values

    # ------------------------------------------------------------ shutdown
    def _shutdown_hardware(self, reason: str) -> None:
        """
        Stop polling, safe pressure on every channel, then fgt_close.
        Idempotent; needs no ROS.
        """
        if self._poll is not None:
            self._poll.stop()
        if self.driver is not None:
            with self._lock:
                self.driver.shutdown(reason)

    def on_shutdown(self) -> None:
        """Called by ``ros_edge.run_node`` on SIGINT, SIGTERM or an exception."""
        self._shutdown_hardware("shutdown")

    def destroy_node(self):
        self._shutdown_hardware("node destroyed")
        return super().destroy_node()


def _on_signal(signum, frame) -> None:
    """
    SIGINT/SIGTERM: stop spinning, never interrupt the safe-state code.

    rclpy's own handler (installed by ``rclpy.init`` on top of this one) shuts
    the context down, so ``spin`` returns and ``run_node`` calls
    ``on_shutdown``; it then chains to this handler, which must not raise
    KeyboardInterrupt into the middle of that clean-up.  Shutting down here
    too covers a process where rclpy's handler is not installed; it races
    with rclpy's own shutdown, whose "already shut down" error is ignored.
    """
    try:
        rclpy.try_shutdown()
    except Exception:  # noqa: BLE001 - rclpy's handler shut the context down first
        pass


def main(args=None):
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    code = 1
    try:
        code = rc.run_node(FluigentNode, args)
    finally:
        for node in list(_LIVE):  # whatever happened, leave the hardware safe
            node._shutdown_hardware("exit")
    raise SystemExit(code)


if __name__ == "__main__":
    main()
