"""
Whether the regulators hold the controller's commands: the anti-windup of a
restarted plant or driver.

The plant and the driver report, with every ``flow_rates`` sample, the set
points the regulators held over the interval that ends at it
(``flow_rates.position``, :func:`microflu_common.topics.applied_setpoints`).
Normally that is the controller's last command (or the one before, when a
command reached the actuator after its sample).  A plant or driver restarted
(kill -9, a crash, a power-cycled regulator) holds 0 Pa until its
subscription to ``pressure_commands`` is matched, which with Fast DDS's
default discovery took 1.5 s after its samples reached the filter and the
controller (measured: 5 of 10 plant kills).  A controller that steps meanwhile
sees its commands do nothing and winds up (the MPC's move form integrates the
error: 23-25 kPa commands against 4.6-11.6 kPa before, and the actuator gets
them the moment it matches: 5 uL/s of overshoot, not back within 5 s).

:class:`HeldCheck` says when the actuator holds neither of the last two
commands, by more than :data:`TOLERANCE_PA` on some line (:data:`SAMPLES`
sample): the supervisor then holds its last command (no step, no
integration; WARN) until the actuator reports it holds it, and resumes with a
controller reset, as after a stale input.  A sample without the report
(an older bag, a driver that does not know its set points) changes nothing.
This module is rclpy-free.

Examples
--------
>>> import numpy as np
>>> h = HeldCheck()
>>> cmds = [np.array([4000.0, 9000.0]), np.array([4200.0, 9100.0])]
>>> h.observe(np.array([4000.0, 9000.0]), cmds)          # the one before: following
False
>>> h.observe(np.zeros(2), cmds)                         # restarted: holds neither
True
>>> h.following, h.describe()
(False, 'the regulators hold [0.0, 0.0] Pa, not the commands [4200.0, 9100.0] Pa')
>>> h.observe(np.array([4200.0, 9100.0]), cmds), h.following    # matched again
(True, True)

"""

from __future__ import annotations

from typing import Sequence

import numpy as np

#: a held set point within this of a command (every line) is that command:
#: well above float32 on the wire and a driver's own rate-limit rounding,
#: well below the 4-12 kPa a restarted actuator is off by
TOLERANCE_PA = 1000.0
#: misses in a row before the actuator counts as not following: one (a command
#: that crossed a sample on its way is no miss, it is the one before; with 2 the
#: MPC took one more step against a restarted plant: 11-21 kPa held, not 8-14)
SAMPLES = 1


class HeldCheck:
    """
    The actuator's held set points against the controller's recent commands.

    Attributes
    ----------
    following : bool
        False from :data:`SAMPLES` misses in a row until a sample holds one
        of the commands again.
    episodes : int
        Times the actuator stopped following.
    held, commanded : ndarray or None
        The last sample's held set points and the last command (for the text).

    """

    def __init__(self, tolerance_pa: float = TOLERANCE_PA, samples: int = SAMPLES):
        self.tolerance_pa, self.samples = float(tolerance_pa), int(samples)
        self.following = True
        self.misses = self.episodes = 0
        self.held = self.commanded = None

    def observe(self, held, commands: Sequence[np.ndarray]) -> bool:
        """
        A sample says the regulators held ``held`` (None: not reported);
        ``commands``: the controller's last commands, oldest first (empty
        before its first).  True when :attr:`following` changed.
        """
        if held is None or not len(commands):
            return False
        held = np.asarray(held, dtype=float)
        if held.shape != np.shape(commands[-1]):
            return False
        ok = any(np.max(np.abs(held - c)) <= self.tolerance_pa for c in commands[-2:])
        self.misses = 0 if ok else self.misses + 1
        before, self.following = self.following, self.misses < self.samples
        self.held, self.commanded = held, np.asarray(commands[-1], dtype=float)
        if before and not self.following:
            self.episodes += 1
        return before != self.following

    def describe(self) -> str:
        """What the last sample showed, for the log and diagnostics."""
        if self.held is None:
            return ""
        return (f"the regulators hold {np.round(self.held, 1).tolist()} Pa, not the commands "
                f"{np.round(self.commanded, 1).tolist()} Pa")
