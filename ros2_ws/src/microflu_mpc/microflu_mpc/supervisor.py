"""
The flow controllers' supervisor: when to step, hold or ramp down, and the
final safety clamp of every command.

A controller node (:mod:`microflu_mpc.controller_node`) feeds a
:class:`Supervisor` the events it sees -- a valid input arrived, an input was
rejected, the control timer ticked -- with the node-clock time in integer
nanoseconds, and publishes what it is told to:

* **event-driven step**: each valid input is stepped on as soon as it arrives
  (:meth:`Supervisor.input_arrived` returns True), whatever the phase of the
  control timer, so a command never waits for a tick.  The exceptions keep
  the controller near its sample rate and its commands apart (counted,
  ``early_inputs``): an input that arrives less than half a period
  (:data:`MIN_STEP_SPACING`) after the input of the last step (node clock) is
  kept and stepped at the next tick, unless a newer input replaces it first
  (a skipped cycle) -- the second and later inputs of a burst after a stall,
  or a lockstep sample whose ``/clock`` has not been read yet; an input that
  arrives in time but less than half a period after the last published
  command (a hold, or a tick's step) is skipped, the next input steps.
  Spacing is measured from input arrivals and commands, never from the
  tick's phase, so the loop cannot lock onto the timer.  In the plant's
  lockstep sim mode every input is a new sample a period after the last, so
  the loop stays deterministic.
* **stale input**: the timer only watches the input's age.  At a tick, an
  input older than ``stale_periods_warn``
  periods holds and re-publishes the last command (WARN); older than
  ``stale_periods_error`` periods the command ramps down to
  ``pressure_min_pa`` at the rate limit (ERROR).  Ages are compared in integer
  nanoseconds, so an input exactly k periods old is not "older than k".
* **resume**: the first step after a stale period tells the node to reset
  its controller (:meth:`Supervisor.begin_step` returns True); control
  resumes from the last published command.
* **final safety clamp** of every published command:
  :func:`microflu_common.clamp.clamp_command` (non-finite entries hold the
  last command, the bounds win); a command that jumped onto bounds moved
  past it is counted (``bound_jumps``).
* **rate limit in time**: the move from the last published command is at
  most ``pressure_rate_max_pa_s x (t - t_last_published)`` on the node clock
  (wall or simulated), the interval capped at ``stale_periods_warn`` periods
  (longer silences earn no larger jump; the first command, and one after the
  clock jumped back, count one period).  In lockstep every interval is one
  period, so this is the per-step limit ``du_max_pa``.
* **no bursts**: no two commands are published closer than
  :data:`MIN_STEP_SPACING` periods: an input early on the last command is
  skipped (above), and a tick that comes too soon after a command (timer
  callbacks delivered late, in a bunch, after an overrun) publishes nothing:
  a waiting input stays for a later tick, a hold or ramp is skipped (counted,
  ``skipped_cycles``, as are waiting inputs replaced unstepped).
* **regulators not holding the commands** (:meth:`Supervisor.note_held`,
  :class:`microflu_mpc.actuator.HeldCheck`): when the plant or driver reports
  (``flow_rates.position``, passed on by the filter in
  ``state_estimate.effort``) that the regulators hold neither of the last two
  commands -- a restarted plant or driver at 0 Pa whose
  subscription to the commands is not matched yet -- the controller does not
  step (its integral action would wind up against an actuator that does not
  move): it holds its last command (WARN) until the regulators hold it, then
  resumes with a controller reset, as after a stale input.
* **bumpless start** (:meth:`Supervisor.note_applied`,
  :meth:`Supervisor.adopt_applied`): before its first command a controller
  started into a running graph takes the pressures applied to the bench (the
  plant's or driver's read-back ``flow_rates.effort``, else the last
  ``pressure_commands`` of another controller) as ``u(k-1)``, so its first
  command moves at most one rate-limit step from them; the first step waits
  up to ``stale_periods_error`` periods for such a reading (after a restart
  the plant's or driver's topic may be matched well after the filter's).  Nothing is taken
  (and nothing waited for) if the first input is stamped 0 (a simulated run
  starting: nothing was applied before it), so a fresh lockstep run starts
  from ``pressure_min_pa``, as the in-process loop does.

Counters and the state make the node's diagnostics (:meth:`Supervisor.status`).
Diagnostic levels are the integers of ``diagnostic_msgs/DiagnosticStatus``
(:data:`OK`, :data:`WARN`, :data:`ERROR`).  This module is rclpy-free.

Examples
--------
>>> import numpy as np
>>> from microflu_mpc.controller_config import config_from_values
>>> from microflu_mpc.controller_params import SHARED
>>> v = SHARED.defaults(n_lines=1)
>>> v.update(pressure_min_pa=0.0, pressure_max_pa=1.0e5, pressure_rate_max_pa_s=1.0e4)
>>> sup = Supervisor(config_from_values(v, 1), "flow_rates", ["line_1"])
>>> sup.input_arrived(0)              # the first input: step at once
True
>>> sup.begin_step()                  # not a resume
False
>>> sup.step_done(np.array([5000.0]), 0).tolist()   # rate limit: 1e4 Pa/s x 0.1 s
[1000.0]
>>> sup.input_arrived(30_000_000)     # 0.3 periods later: early, the tick steps it
False
>>> sup.tick(100_000_000).kind
'step'
>>> sup.begin_step(), sup.step_done(np.array([5000.0]), 100_000_000).tolist()
(False, [2000.0])
>>> sup.input_arrived(130_000_000)    # in time, but 0.3 periods after that command: skipped
False
>>> sup.input_arrived(230_000_000)    # the next: at once, before the tick at 0.3 s
True

"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from microflu_common.clamp import clamp_command, jumped_bounds
from microflu_common.units import M3_S_PER_UL_S, ns_to_s, s_to_ns

from .actuator import HeldCheck
from .controller_config import ControllerConfig

#: node states, as reported in diagnostics
RUNNING, WAITING, HOLDING, RAMPING = "running", "waiting for input", "holding", "ramping down"
#: diagnostic levels (diagnostic_msgs/DiagnosticStatus)
OK, WARN, ERROR = 0, 1, 2
#: wall seconds between two log lines about rejected inputs
REJECT_LOG_PERIOD_S = 1.0
#: an input sooner than this fraction of a period after the last step is early,
#: and no two commands are published closer than it
MIN_STEP_SPACING = 0.5
#: sources of the applied pressures (:meth:`Supervisor.note_applied`), best first
EFFORT, COMMAND = "flow_rates effort", "pressure_commands"


@dataclass(frozen=True)
class Action:
    """
    What a tick asks of the node.

    Attributes
    ----------
    kind : str
        ``"hold"``, ``"ramp"`` (publish ``command``) or ``"wait"`` (nothing).
    command : (n,) ndarray or None
        The clamped command to publish (``hold`` and ``ramp``; None if the
        cycle is skipped: too soon after the last command).
    log : str
        A line to log when the state was just entered ('' otherwise): a
        warning for ``hold``, an error for ``ramp``.

    """

    kind: str
    command: np.ndarray | None = None
    log: str = ""


class Supervisor:
    """
    Stale-input handling, safety clamp and counters of one controller.

    Parameters
    ----------
    config : ControllerConfig
        The shared parameters in force (replace :attr:`config` on a change).
    input_topic : str
        The controller's input, for messages.
    line_names : sequence of str
        Bench lines, for messages.

    Attributes
    ----------
    last_command : (n,) ndarray
        Last command handed out (Pa); ``pressure_min_pa`` before the first.
    state : str
        :data:`RUNNING`, :data:`WAITING`, :data:`HOLDING` or :data:`RAMPING`.
    steps, holds, ramps, rejected_inputs, compute_errors, bound_jumps : int
    early_inputs : int
        Inputs that came sooner than :data:`MIN_STEP_SPACING` periods after
        the last step (stepped at the next tick) or the last command (skipped).
    skipped_cycles : int
        Hold / ramp ticks that came too soon after the last command (nothing
        published: no burst), and waiting inputs replaced before a tick
        stepped them.
    last_publish_ns : int or None
        Node-clock time of the last command handed out.
    seed_source : str
        Where ``u(k-1)`` of the first step came from ('' = ``pressure_min_pa``).
    last_compute_error : str
    input_time_ns : int or None
        Node-clock time of the last valid input.

    """

    def __init__(self, config: ControllerConfig, input_topic: str, line_names: Sequence[str]):
        self.config = config
        self.input_topic = input_topic
        self.line_names = list(line_names)
        self.last_command = np.full(len(self.line_names), config.pressure_min_pa)
        self.state = WAITING
        self.steps = self.holds = self.ramps = 0
        self.rejected_inputs = self.compute_errors = self.bound_jumps = 0
        self.early_inputs = self.skipped_cycles = 0
        self.last_publish_ns: int | None = None
        self.seed_source = ""
        self._applied: dict[str, tuple[int, np.ndarray]] = {}
        self.held_check = HeldCheck()
        self._recent: list[np.ndarray] = []      # the last two commands published
        self.last_compute_error = ""
        self.input_time_ns: int | None = None
        self._fresh = False                      # an input early on arrival waits
        self._first_input: tuple[int, int] | None = None   # (arrival, stamp)
        self._last_step_ns: int | None = None    # arrival of the last stepped input
        self._stale = False
        self._last_reject_log_s = 0.0
        self.last_reject_reason = ""
        self._rejected_reported = 0

    # ------------------------------------------------------------ events
    def input_arrived(self, now_ns: int, stamp_ns: int = 0) -> bool:
        """
        A valid input arrived at ``now_ns``; True if the step is due now:
        always, unless the input is early (sooner than :data:`MIN_STEP_SPACING`
        periods after the arrival of the last stepped input or after the last
        command; a clock that jumped back is not early).  An input early on
        arrival is kept for the next tick (unless a newer one replaces it);
        one early only on the last command is skipped (the next input steps),
        so the loop cannot lock onto the timer's phase.  The first input
        (``stamp_ns`` not 0) also waits while no applied pressure has been
        read yet, up to ``stale_periods_error`` periods (:meth:`awaiting_applied`).
        """
        if self._first_input is None:
            self._first_input = (now_ns, stamp_ns)
        if self.awaiting_applied(now_ns):
            self.input_time_ns, self._fresh = now_ns, True
            return False
        if not self.held_check.following:     # fresh, but no step: the tick holds
            self.input_time_ns, self._fresh = now_ns, False
            return False
        if self._fresh:
            self.skipped_cycles += 1          # the waiting input is replaced unstepped
        self.input_time_ns = now_ns
        self._fresh = False
        if self._too_soon(self._last_step_ns, now_ns):
            self.early_inputs += 1
            self._fresh = True
            return False
        if not self.may_publish(now_ns):
            self.early_inputs += 1
            return False
        self._last_step_ns = now_ns
        return True

    def _too_soon(self, last_ns: int | None, now_ns: int) -> bool:
        spacing_ns = round(MIN_STEP_SPACING * s_to_ns(self.config.sample_time_s))
        return last_ns is not None and 0 <= now_ns - last_ns < spacing_ns

    def awaiting_applied(self, now_ns: int) -> bool:
        """
        True while the first step waits for a reading of the applied
        pressures: before the first command, none read yet, the first input
        not stamped 0 and less than ``stale_periods_error`` periods ago.
        """
        first = self._first_input
        if self.last_publish_ns is not None or self._applied or first is None or not first[1]:
            return False
        wait_ns = round(self.config.stale_periods_error * s_to_ns(self.config.sample_time_s))
        return 0 <= now_ns - first[0] < wait_ns

    def may_publish(self, now_ns: int) -> bool:
        """
        False if a command at ``now_ns`` would come sooner than
        :data:`MIN_STEP_SPACING` periods after the last one (a burst).
        """
        return not self._too_soon(self.last_publish_ns, now_ns)

    def input_rejected(self, wall_s: float, reason: str = "") -> bool:
        """
        Count a rejected input (malformed or implausible: treated as
        missing, so staleness holds and ramps down if they go on); True if it
        should be logged (at most once per :data:`REJECT_LOG_PERIOD_S` of wall
        time ``wall_s``).  The next :meth:`status` is WARN with ``reason``.
        """
        self.rejected_inputs += 1
        self.last_reject_reason = reason
        if wall_s - self._last_reject_log_s > REJECT_LOG_PERIOD_S:
            self._last_reject_log_s = wall_s
            return True
        return False

    def tick(self, now_ns: int) -> Action:
        """
        The control timer fired at ``now_ns``: step (an input early on
        arrival is waiting, and the last command is at least
        :data:`MIN_STEP_SPACING` periods old), hold, ramp or wait.
        """
        if not self.held_check.following and self.last_publish_ns is not None:
            log = self._enter_stale(HOLDING, now_ns, self.held_check.describe())
            if not self.may_publish(now_ns):
                return self._skip("hold", log)
            self.holds += 1
            return Action("hold", self.output(self.last_command, now_ns), log)
        if self._fresh:
            if not self.may_publish(now_ns) or self.awaiting_applied(now_ns):
                return Action("wait")         # a later tick steps it
            self._fresh = False
            self._last_step_ns = self.input_time_ns
            return Action("step")
        cfg = self.config
        period_ns = s_to_ns(cfg.sample_time_s)
        age_ns = now_ns - self.input_time_ns if self.input_time_ns is not None else 0
        if self.input_time_ns is not None and age_ns > round(cfg.stale_periods_error
                                                             * period_ns):
            log = self._enter_stale(RAMPING, now_ns)
            if not self.may_publish(now_ns):
                return self._skip("ramp", log)
            self.ramps += 1
            target = np.minimum(np.full(len(self.last_command), cfg.pressure_min_pa),
                                self.last_command)
            return Action("ramp", self.output(target, now_ns), log)
        if self.input_time_ns is not None and age_ns > round(cfg.stale_periods_warn
                                                             * period_ns):
            log = self._enter_stale(HOLDING, now_ns)
            if not self.may_publish(now_ns):
                return self._skip("hold", log)
            self.holds += 1
            return Action("hold", self.output(self.last_command, now_ns), log)
        if self.state == RUNNING:
            self.state = WAITING
        return Action("wait")

    def _skip(self, kind: str, log: str) -> Action:
        """A hold / ramp too soon after the last command: nothing to publish."""
        self.skipped_cycles += 1
        return Action(kind, None, log)

    def _enter_stale(self, state: str, now_ns: int, why: str = "") -> str:
        log = ""
        if self.state != state:
            why = why or f"no {self.input_topic} for {self.input_age_s(now_ns):.2f} s"
            log = (f"{why}: " + ("holding the last command" if state == HOLDING else
                                 f"ramping down to {self.config.pressure_min_pa:g} Pa"))
        self.state = state
        self._stale = True
        return log

    # ------------------------------------------------------------ control step
    def begin_step(self) -> bool:
        """
        A control step on the fresh input starts; True if it resumes after
        a stale period (the node resets its controller first).
        """
        resumed, self._stale = self._stale, False
        self.state = RUNNING
        return resumed

    def compute_failed(self, reason: str) -> np.ndarray:
        """
        The controller could not compute a command: count it; the last
        command is held (returned).
        """
        self.compute_errors += 1
        self.last_compute_error = reason
        return self.last_command

    def step_done(self, u, now_ns: int) -> np.ndarray:
        """
        The step's proposed command ``u`` (Pa), published at ``now_ns``:
        counted, clamped, returned.
        """
        self.steps += 1
        return self.output(u, now_ns)

    def rate_window_s(self, now_ns: int) -> float:
        """
        The interval the rate limit allows a command at ``now_ns``: the
        time since the last command (s), capped at ``stale_periods_warn``
        periods; one period for the first and after the clock went back.
        """
        cfg, last = self.config, self.last_publish_ns
        if last is None or now_ns < last:
            return cfg.sample_time_s
        return min((now_ns - last) / 1e9, cfg.stale_periods_warn * cfg.sample_time_s)

    def output(self, u, now_ns: int) -> np.ndarray:
        """
        The final safety clamp of ``u`` at ``now_ns`` (rate limit in time,
        then the bounds); the result becomes :attr:`last_command`.
        """
        cfg, last = self.config, self.last_command
        du = cfg.pressure_rate_max_pa_s * self.rate_window_s(now_ns)
        out = clamp_command(np.asarray(u, dtype=float), last, u_min_pa=cfg.pressure_min_pa,
                            u_max_pa=cfg.pressure_max_pa, du_max_pa=du)
        if jumped_bounds(out, last, du):
            self.bound_jumps += 1   # the bounds were moved past the last command
        self.last_command = out
        self.last_publish_ns = now_ns
        self._recent = self._recent[-1:] + [out]
        return out

    def note_held(self, held) -> bool:
        """
        A ``flow_rates`` sample says the regulators held ``held`` (Pa; None:
        not reported); True when they stopped or started holding the
        commands (:class:`~microflu_mpc.actuator.HeldCheck`).
        """
        return self.held_check.observe(held, self._recent)

    # ------------------------------------------------------------ bumpless start
    def note_applied(self, stamp_ns: int, u, source: str) -> None:
        """
        Pressures applied to the bench (Pa), stamped ``stamp_ns``, from
        ``source`` (:data:`EFFORT` or :data:`COMMAND`); kept (the latest per
        source) until the first command, ignored after it or if unusable.
        """
        if self.last_publish_ns is not None:
            return
        u = np.asarray(u, dtype=float)
        if u.shape == self.last_command.shape and np.all(np.isfinite(u)):
            self._applied[source] = (int(stamp_ns), u.copy())

    def adopt_applied(self, input_stamp_ns: int) -> bool:
        """
        Before the first command: take the latest applied pressures read
        (the read-back if there is one, else the other controller's last
        command; nothing for an input stamped ``input_stamp_ns`` 0) as
        :attr:`last_command`; True if taken (the node then resets its
        controller from them).
        """
        if self.last_publish_ns is not None or self.seed_source or input_stamp_ns == 0:
            return False
        for source in (EFFORT, COMMAND):
            stamp, u = self._applied.get(source, (None, None))
            if stamp is not None:
                self.last_command, self.seed_source = u, source
                self._applied.clear()
                return True
        return False

    # ------------------------------------------------------------ diagnostics
    def input_age_s(self, now_ns: int) -> float:
        """Seconds since the last valid input at ``now_ns`` (inf if none yet)."""
        if self.input_time_ns is None:
            return math.inf
        return ns_to_s(now_ns - self.input_time_ns)

    def status(self, now_ns: int, controller: tuple[int, str, dict] = (OK, "", {})
               ) -> tuple[int, str, dict]:
        """
        (level, message, key-values) for diagnostics (WARN at least if
        inputs were rejected since the last call), merged with the
        controller's own ``(level, message, values)``: the worse level wins,
        the messages are joined with '; ', the controller's values come last.
        """
        cfg = self.config
        level, message = OK, self.state
        if self.state == HOLDING:
            level = WARN
        elif self.state == RAMPING:
            level = ERROR
        elif self.state == WAITING and self.input_time_ns is None:
            message = f"waiting for the first {self.input_topic}"
        problems = cfg.setpoint_problems(self.line_names)
        if not self.held_check.following:
            problems = [self.held_check.describe() + " (a restarted plant or driver not "
                        "receiving them yet?)"] + problems
        new_rejects = self.rejected_inputs - self._rejected_reported
        self._rejected_reported = self.rejected_inputs
        if new_rejects:
            problems = [f"{new_rejects} {self.input_topic} dropped since the last report "
                        f"({self.last_reject_reason})"] + problems
        if problems and level == OK:
            level = WARN
        if problems:
            message += "; " + "; ".join(problems)
        c_level, c_message, c_values = controller
        level = max(level, c_level)
        if c_message:
            message += "; " + c_message
        values = {
            "state": self.state,
            "input_age_s": self.input_age_s(now_ns),
            "steps": self.steps,
            "holds": self.holds,
            "commands_not_held": self.held_check.episodes,
            "ramp_downs": self.ramps,
            "rejected_inputs": self.rejected_inputs,
            "compute_errors": self.compute_errors,
            "bound_jumps": self.bound_jumps,
            "early_inputs": self.early_inputs,
            "skipped_cycles": self.skipped_cycles,
            "command_pa": self.last_command.tolist(),
            "setpoints_ul_s": (cfg.setpoints_m3_s / M3_S_PER_UL_S).tolist(),
        }
        values.update(c_values)
        return level, message, values
