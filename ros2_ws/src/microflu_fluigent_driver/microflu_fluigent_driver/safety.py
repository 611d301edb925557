r"""
The driver's safety envelope, hardware-counter unwrapping and reconnect
back-off: pure Python (numpy only, no rclpy, no SDK), SI units, explicit time.

The envelope sits between whatever arrives on ``pressure_commands`` and the
pressure regulators.  Per channel ``i`` and step ``k`` at time ``t_k``:

.. math::

    r_i(k) = \begin{cases}
        \mathrm{clip}(c_i, p^{min}_i, p^{max}_i) & t_k - t_c \le T_{wd}
            \text{ (valid command } c \text{ received at } t_c) \\
        p^{safe} & \text{otherwise (watchdog, or no command yet)}
    \end{cases}

    u_i(k) = \mathrm{clip}\big(\mathrm{clip}(r_i(k), u_i(k-1) - \dot p^{max} \Delta t_k,
             u_i(k-1) + \dot p^{max} \Delta t_k), p^{min}_i, p^{max}_i\big),
    \qquad \Delta t_k = \min(t_k - t_{k-1}, \Delta t^{max})

so the regulator set point ``u`` never leaves ``[p_min, p_max]`` (the hard
maximum, default 150 kPa for the glass reservoirs), never moves faster than
``rate_max`` (including the watchdog ramp down to the safe pressure), and
falls back to ``p_safe`` (default 0 Pa gauge) when the commander goes quiet.
Commands outside the bounds are clamped and counted, never passed through.

The step is :func:`microflu_common.clamp.clamp_command` (rate limit, then the
bounds win), with the same precedence as the controllers' final clamp.  What
differs is *when* a value is refused: the controllers' clamp holds the last
command on a non-finite entry; the envelope never lets one in
(:meth:`SafetyEnvelope.command` raises, the last valid command stays and the
watchdog keeps running), and it clamps a command to the bounds on receipt
already, so that the clamp is counted once per command rather than per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from microflu_common.checks import finite_vector
from microflu_common.clamp import clamp_command


@dataclass(frozen=True)
class EnvelopeLimits:
    """
    Bounds of the envelope (SI).

    Attributes
    ----------
    pressure_min_pa, pressure_max_pa : array_like, shape (n,) or scalar
        Hard bounds of the set point, Pa gauge.
    rate_max_pa_s : float
        Largest set-point slope, Pa/s (> 0).
    safe_pressure_pa : float
        Where the watchdog, a lost connection and shutdown leave the
        regulators, Pa gauge; must lie inside every channel's bounds.
    watchdog_timeout_s : float
        A command older than this (s, > 0) no longer counts.
    max_step_s : float
        Longest interval one step may use for the rate limit (s, > 0), so a
        stalled caller cannot earn a large jump.

    """

    pressure_min_pa: np.ndarray | float
    pressure_max_pa: np.ndarray | float
    rate_max_pa_s: float
    safe_pressure_pa: float = 0.0
    watchdog_timeout_s: float = 0.5
    max_step_s: float = 0.25

    def check(self, n: int) -> "EnvelopeLimits":
        """
        Validate for ``n`` channels; return a copy with (n,) bound arrays.

        Raises
        ------
        ValueError
            Naming the bound that is wrong and what is expected.

        """
        lo = np.array(self.pressure_min_pa, dtype=float)
        hi = np.array(self.pressure_max_pa, dtype=float)
        lo = np.full(n, float(lo)) if lo.ndim == 0 else lo
        hi = np.full(n, float(hi)) if hi.ndim == 0 else hi
        for name, arr in (("pressure_min_pa", lo), ("pressure_max_pa", hi)):
            if arr.shape != (n,):
                raise ValueError(f"{name} must be a scalar or have {n} values (one per "
                                 f"channel), got shape {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite, got {arr.tolist()}")
        if not np.all(lo < hi):
            raise ValueError(f"pressure_min_pa {lo.tolist()} must be below pressure_max_pa "
                             f"{hi.tolist()} on every channel")
        for name in ("rate_max_pa_s", "watchdog_timeout_s", "max_step_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        s = self.safe_pressure_pa
        if not (math.isfinite(s) and np.all(lo <= s) and np.all(s <= hi)):
            raise ValueError(f"safe_pressure_pa {s!r} must lie inside every channel's bounds "
                             f"[{lo.tolist()}, {hi.tolist()}] Pa")
        return replace(self, pressure_min_pa=lo, pressure_max_pa=hi,
                       rate_max_pa_s=float(self.rate_max_pa_s),
                       safe_pressure_pa=float(s),
                       watchdog_timeout_s=float(self.watchdog_timeout_s),
                       max_step_s=float(self.max_step_s))


@dataclass
class EnvelopeCounters:
    """What the envelope did, for diagnostics (monotonic counts)."""

    commands: int = 0            #: valid commands accepted
    clamped_commands: int = 0    #: commands with at least one value outside the bounds
    clamped_values: int = 0      #: single values clamped
    rate_limited_steps: int = 0  #: steps where the slope limit held a channel back
    watchdog_trips: int = 0      #: times the watchdog took over
    safe_holds: int = 0          #: forced safe states (lost connection, shutdown)


class SafetyEnvelope:
    """
    Clamp, rate limit and watchdog for ``n`` pressure channels.

    Parameters
    ----------
    n_channels : int
    limits : EnvelopeLimits
    now_s : float
        Current time (any monotonic clock, s).  The set point starts at the
        safe pressure and stays there until the first valid command.

    Examples
    --------
    >>> env = SafetyEnvelope(1, EnvelopeLimits(0.0, 150e3, 100e3), now_s=0.0)
    >>> env.command([200e3], now_s=0.0).tolist()     # clamped to the hard max
    [150000.0]
    >>> env.step(0.1).tolist()                        # rate limited: 100 kPa/s
    [10000.0]

    """

    def __init__(self, n_channels: int, limits: EnvelopeLimits, now_s: float):
        if not (isinstance(n_channels, (int, np.integer)) and n_channels > 0):
            raise ValueError(f"n_channels must be a positive int, got {n_channels!r}")
        self.n = int(n_channels)
        self._limits = limits.check(self.n)
        self.counters = EnvelopeCounters()
        self._output = np.full(self.n, self._limits.safe_pressure_pa)
        self._command = np.full(self.n, self._limits.safe_pressure_pa)
        self._command_time: float | None = None
        self._last_step = float(now_s)
        self._tripped = False

    # ------------------------------------------------------------ limits
    @property
    def limits(self) -> EnvelopeLimits:
        return self._limits

    def set_limits(self, limits: EnvelopeLimits) -> None:
        """
        Replace the limits (validated first; nothing changes on error).
        The held command is re-clamped to the new bounds.
        """
        checked = limits.check(self.n)
        self._limits = checked
        self._command = np.clip(self._command, checked.pressure_min_pa, checked.pressure_max_pa)

    # ------------------------------------------------------------ inputs
    def command(self, values, now_s: float) -> np.ndarray:
        """
        Accept a command, in Pa gauge, one per channel; return it clamped.

        Raises
        ------
        ValueError
            Wrong length or a non-finite value; the envelope is unchanged.

        """
        c = finite_vector(values, self.n, "command", "one pressure per channel, Pa gauge")
        lim = self._limits
        clamped = np.clip(c, lim.pressure_min_pa, lim.pressure_max_pa)
        n_out = int(np.count_nonzero(clamped != c))
        self.counters.commands += 1
        if n_out:
            self.counters.clamped_commands += 1
            self.counters.clamped_values += n_out
        self._command = clamped
        self._command_time = float(now_s)
        self._tripped = False
        return clamped.copy()

    def hold_safe(self, now_s: float) -> np.ndarray:
        """
        Jump to the safe pressure and forget the command (lost connection,
        shutdown).  A new command is needed to leave the safe state.
        """
        self.counters.safe_holds += 1
        self._output = np.full(self.n, self._limits.safe_pressure_pa)
        self._command = self._output.copy()
        self._command_time = None
        self._tripped = False
        self._last_step = float(now_s)
        return self._output.copy()

    # ------------------------------------------------------------ step
    def step(self, now_s: float) -> np.ndarray:
        """Advance to ``now_s`` and return the set points to write (Pa gauge)."""
        lim = self._limits
        dt = min(max(float(now_s) - self._last_step, 0.0), lim.max_step_s)
        self._last_step = float(now_s)
        if self._command_time is not None and now_s - self._command_time > lim.watchdog_timeout_s:
            if not self._tripped:
                self._tripped = True
                self.counters.watchdog_trips += 1
        if self._command_time is None or self._tripped:
            target = np.full(self.n, lim.safe_pressure_pa)
        else:
            target = self._command
        max_move = lim.rate_max_pa_s * dt
        if np.any(np.abs(target - self._output) > max_move):
            self.counters.rate_limited_steps += 1
        # rate limit, then the bounds win (they hold even if they were narrowed
        # while the output was outside): the one command clamp
        self._output = clamp_command(target, self._output, u_min_pa=lim.pressure_min_pa,
                                     u_max_pa=lim.pressure_max_pa, du_max_pa=max_move)
        return self._output.copy()

    # ------------------------------------------------------------ state
    @property
    def output(self) -> np.ndarray:
        """The set points of the last step (Pa gauge)."""
        return self._output.copy()

    @property
    def target(self) -> np.ndarray:
        """Where the set points are heading (clamped command, or safe)."""
        if self._command_time is None or self._tripped:
            return np.full(self.n, self._limits.safe_pressure_pa)
        return self._command.copy()

    @property
    def tripped(self) -> bool:
        """True while the watchdog holds the safe pressure."""
        return self._tripped

    @property
    def has_command(self) -> bool:
        """True once a valid command arrived (since start or the last safe hold)."""
        return self._command_time is not None

    def command_age_s(self, now_s: float) -> float:
        """Seconds since the last valid command (inf if none)."""
        return math.inf if self._command_time is None else float(now_s) - self._command_time


class CounterUnwrapper:
    """
    Unwrap a free-running ``bits``-bit hardware counter into a growing count.

    The Fluigent time stamp is a 16-bit millisecond counter: it wraps every
    65.536 s.  Reading it at least once per half period makes the unwrapped
    value unambiguous: each read advances it by ``(raw - last) mod 2**bits``.
    A delta of zero means the instrument has not refreshed its data since the
    previous read (counted in ``repeats``).

    >>> u = CounterUnwrapper()
    >>> [u.update(r) for r in (65530, 65535, 4, 4)]
    [65530, 65535, 65540, 65540]
    """

    def __init__(self, bits: int = 16):
        if not (isinstance(bits, int) and 1 <= bits <= 63):
            raise ValueError(f"bits must be an int in [1, 63], got {bits!r}")
        self.modulus = 1 << bits
        self.reset()

    def reset(self) -> None:
        """Forget the history (after a reconnect: the counter may have restarted)."""
        self.value: int | None = None
        self._last_raw: int | None = None
        self.wraps = 0
        self.repeats = 0

    def update(self, raw: int) -> int:
        """Feed one raw counter reading; return the unwrapped count."""
        raw = int(raw)
        if not 0 <= raw < self.modulus:
            raise ValueError(f"counter value {raw} outside [0, {self.modulus})")
        if self._last_raw is None:
            self.value = raw
        else:
            delta = (raw - self._last_raw) % self.modulus
            if delta == 0:
                self.repeats += 1
            if raw < self._last_raw:
                self.wraps += 1
            self.value += delta
        self._last_raw = raw
        return self.value


@dataclass
class Backoff:
    """
    Exponential back-off between reconnect attempts.

    Delays: ``initial_s, factor*initial_s, ...`` capped at ``max_s``;
    :meth:`reset` after a success.
    """

    initial_s: float = 0.5
    max_s: float = 10.0
    factor: float = 2.0
    attempts: int = field(default=0, init=False)

    def __post_init__(self):
        if not (self.initial_s > 0 and self.max_s >= self.initial_s and self.factor >= 1):
            raise ValueError(f"back-off needs 0 < initial_s <= max_s and factor >= 1, got "
                             f"initial_s={self.initial_s}, max_s={self.max_s}, "
                             f"factor={self.factor}")

    def next_delay(self) -> float:
        """The wait before the next attempt (and count the attempt)."""
        delay = min(self.initial_s * self.factor ** self.attempts, self.max_s)
        self.attempts += 1
        return delay

    def reset(self) -> None:
        self.attempts = 0
