"""
Identification excitation: the open-loop pressure schedule that drives
``pressure_commands`` so that a recorded bag can be fitted (issue 12, part 1).

The schedule is sampled at ``sample_time_s`` (the flow-meter period) and has
three phases, in this order:

1. **steps**: multi-level steps over ``step_levels_pa`` (default 0 to
   140 kPa: the paper's 0-150 kPa range, the top level kept below the
   limit, where a regulator is saturated).  Each line visits
   every level ``step_cycles`` times in a seeded random order of its own, and
   each level is held for the ramp at the rate limit plus ``hold_s``, so the
   flows settle (steady pressure -> flow map of the coupled lines).  With
   ``mode = "together"`` the lines step at the same instants to independent
   levels; with ``"one_at_a_time"`` one line steps while the others hold
   ``pressure_min_pa``.
2. **prbs**: around each of ``operating_points_pa``, every line switches
   between ``op - prbs_amplitude_pa`` and ``op + prbs_amplitude_pa`` as a
   random binary sequence with switching interval ``prbs_switch_s`` (a coin
   toss per interval, seeded, independent per line, so the lines are
   uncorrelated); power up to about ``1 / (2 prbs_switch_s)`` Hz excites the
   regulator and line dynamics.  ``"one_at_a_time"`` plays it line by line.
3. **end**: a ramp to ``safe_pressure_pa`` at the rate limit and a hold of
   ``hold_s`` there.

The targets are shaped last by :func:`microflu_common.clamp.clamp_command`
(the one command clamp) with the rate limit times the sample time and the
pressure bounds, so every sample respects both; the last sample is the safe
pressure.  Pure numpy, no rclpy: ``excitation_node`` plays a
:class:`Schedule`.

Examples
--------
>>> d = ExcitationDesign(n_lines=2, pressure_max_pa=20e3, step_levels_pa=(0.0, 10e3, 20e3),
...                      step_cycles=1, operating_points_pa=(10e3,), prbs_amplitude_pa=2e3,
...                      prbs_duration_s=2.0, hold_s=1.0)
>>> s = design_schedule(d)
>>> s.commands_pa.shape[1], float(s.commands_pa[-1].max()), [p.name for p in s.phases]
(2, 0.0, ['steps', 'prbs', 'end'])

"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from microflu_common.clamp import clamp_command

MODES = ("together", "one_at_a_time")
#: step levels over the paper's identification range 0-150 kPa (Pa gauge), the top one
#: 10 kPa below the limit: a regulator held at its limit is saturated, not excited
PAPER_LEVELS_PA = (0.0, 28.0e3, 56.0e3, 84.0e3, 112.0e3, 140.0e3)


@dataclass(frozen=True)
class ExcitationDesign:
    """
    What the schedule is made of (see the module docstring).

    Parameters
    ----------
    n_lines : int
        Number of bench lines, >= 1.
    sample_time_s : float
        Command period (s), the flow-meter period; > 0.
    pressure_min_pa, pressure_max_pa : float
        Pressure bounds (Pa gauge), min < max.
    pressure_rate_max_pa_s : float
        Largest slope of the commands (Pa/s), > 0.
    step_levels_pa : tuple of float
        At least two distinct step levels (Pa gauge) within the bounds.
    hold_s : float
        Hold after a step's ramp (s), >= one sample.
    step_cycles : int
        How many times each line visits every level, >= 1.
    operating_points_pa : tuple of float
        Centres of the PRBS segments (Pa gauge); may be empty (no PRBS).
    prbs_amplitude_pa : float
        Half the PRBS swing (Pa), > 0; ``op +- amplitude`` within the bounds.
    prbs_switch_s : float
        Switching interval of the PRBS (s), a whole number of samples.
    prbs_duration_s : float
        Length of one PRBS segment (s, per operating point and, one at a
        time, per line), > 0.
    mode : str
        ``"together"`` or ``"one_at_a_time"``.
    safe_pressure_pa : float
        Pressure (Pa gauge) at the end, within the bounds.
    seed : int
        Seed of the level orders and the PRBS, >= 0.

    """

    n_lines: int
    sample_time_s: float = 0.1
    pressure_min_pa: float = 0.0
    pressure_max_pa: float = 150.0e3
    pressure_rate_max_pa_s: float = 100.0e3
    step_levels_pa: tuple = PAPER_LEVELS_PA
    hold_s: float = 3.0
    step_cycles: int = 2
    operating_points_pa: tuple = (40.0e3, 100.0e3)
    prbs_amplitude_pa: float = 10.0e3
    prbs_switch_s: float = 0.1
    prbs_duration_s: float = 20.0
    mode: str = "together"
    safe_pressure_pa: float = 0.0
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "step_levels_pa", tuple(float(v) for v in self.step_levels_pa))
        object.__setattr__(self, "operating_points_pa",
                           tuple(float(v) for v in self.operating_points_pa))
        check_design(self)

    @property
    def switch_samples(self) -> int:
        return int(round(self.prbs_switch_s / self.sample_time_s))

    def samples(self, seconds: float) -> int:
        """Whole samples covering ``seconds`` (at least one)."""
        return max(1, int(math.ceil(seconds / self.sample_time_s - 1e-9)))


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def check_design(d: ExcitationDesign) -> None:
    """Raise ValueError naming the first parameter that is wrong and what is expected."""
    _require(isinstance(d.n_lines, int) and d.n_lines >= 1,
             f"n_lines must be an integer >= 1, got {d.n_lines!r}")
    for name in ("sample_time_s", "pressure_rate_max_pa_s", "prbs_amplitude_pa",
                 "prbs_duration_s", "prbs_switch_s"):
        value = getattr(d, name)
        _require(math.isfinite(value) and value > 0, f"{name} must be a finite number > 0, "
                 f"got {value!r}")
    lo, hi = d.pressure_min_pa, d.pressure_max_pa
    _require(math.isfinite(lo) and math.isfinite(hi) and lo < hi,
             f"pressure_min_pa ({lo!r}) must be below pressure_max_pa ({hi!r}), both finite")
    _require(d.mode in MODES, f"mode must be one of {MODES}, got {d.mode!r}")
    _require(len(set(d.step_levels_pa)) >= 2, "step_levels_pa needs at least two distinct "
             f"levels (Pa), got {list(d.step_levels_pa)}")
    outside = [v for v in d.step_levels_pa if not lo <= v <= hi]
    _require(not outside, f"step_levels_pa {outside} lie outside the pressure bounds "
             f"[{lo:g}, {hi:g}] Pa")
    wide = [v for v in d.operating_points_pa
            if not lo <= v - d.prbs_amplitude_pa <= v + d.prbs_amplitude_pa <= hi]
    _require(not wide, f"operating_points_pa {wide} +- prbs_amplitude_pa "
             f"{d.prbs_amplitude_pa:g} leave the pressure bounds [{lo:g}, {hi:g}] Pa")
    _require(d.hold_s >= d.sample_time_s and math.isfinite(d.hold_s),
             f"hold_s must be at least one sample ({d.sample_time_s:g} s), got {d.hold_s!r}")
    _require(isinstance(d.step_cycles, int) and d.step_cycles >= 1,
             f"step_cycles must be an integer >= 1, got {d.step_cycles!r}")
    ratio = d.prbs_switch_s / d.sample_time_s
    _require(abs(ratio - round(ratio)) < 1e-6,
             f"prbs_switch_s ({d.prbs_switch_s:g} s) must be a whole number of samples "
             f"({d.sample_time_s:g} s)")
    _require(lo <= d.safe_pressure_pa <= hi, f"safe_pressure_pa ({d.safe_pressure_pa:g}) "
             f"must lie within the pressure bounds [{lo:g}, {hi:g}] Pa")
    _require(isinstance(d.seed, int) and d.seed >= 0,
             f"seed must be an integer >= 0, got {d.seed!r}")


@dataclass(frozen=True)
class Phase:
    """A phase of the schedule: samples ``[start, stop)``."""

    name: str
    start: int
    stop: int


@dataclass(frozen=True)
class Schedule:
    """
    The designed commands: row ``k`` is the command for ``t = k T``.

    Attributes
    ----------
    sample_time_s : float
    commands_pa : (K, n) ndarray
        Pressure commands (Pa gauge), bounded and rate limited; the last row
        is the safe pressure.
    targets_pa : (K, n) ndarray
        The piecewise-constant targets before the rate limit.
    phases : tuple of Phase

    """

    sample_time_s: float
    commands_pa: np.ndarray
    targets_pa: np.ndarray
    phases: tuple

    @property
    def n_samples(self) -> int:
        return self.commands_pa.shape[0]

    @property
    def duration_s(self) -> float:
        """Time of the last command (s): the schedule is done once it is sent."""
        return (self.n_samples - 1) * self.sample_time_s

    def index(self, t_s: float) -> int:
        """Row answering time ``t_s`` (nearest sample; past the end: the last)."""
        k = int(round(t_s / self.sample_time_s))
        return min(max(k, 0), self.n_samples - 1)

    def command_at(self, t_s: float) -> np.ndarray:
        return self.commands_pa[self.index(t_s)].copy()

    def phase_at(self, t_s: float) -> str:
        k = self.index(t_s)
        return next((p.name for p in self.phases if p.start <= k < p.stop), self.phases[-1].name)


def _step_targets(d: ExcitationDesign, rng: np.random.Generator) -> np.ndarray:
    """Targets of the steps phase: one row per step, one column per line."""
    levels = np.array(sorted(set(d.step_levels_pa)))
    orders = np.column_stack([
        np.concatenate([rng.permutation(levels) for _ in range(d.step_cycles)])
        for _ in range(d.n_lines)])
    if d.mode == "together":
        return orders
    rows = []
    for line in range(d.n_lines):
        block = np.full_like(orders, d.pressure_min_pa)
        block[:, line] = orders[:, line]
        rows.append(block)
    return np.vstack(rows)


def _prbs(d: ExcitationDesign, rng: np.random.Generator, n_samples: int) -> np.ndarray:
    """A random binary sequence in {-1, +1}, one switch decision per interval."""
    n_switch = -(-n_samples // d.switch_samples)
    bits = np.cumsum(rng.integers(0, 2, n_switch)) % 2 * 2 - 1
    return np.repeat(bits, d.switch_samples)[:n_samples].astype(float)


def _prbs_targets(d: ExcitationDesign, rng: np.random.Generator) -> np.ndarray:
    """Targets of the PRBS phase, sample by sample."""
    n = d.samples(d.prbs_duration_s)
    blocks = []
    for op in d.operating_points_pa:
        if d.mode == "together":
            seq = np.column_stack([_prbs(d, rng, n) for _ in range(d.n_lines)])
            blocks.append(op + d.prbs_amplitude_pa * seq)
            continue
        for line in range(d.n_lines):
            block = np.full((n, d.n_lines), op)
            block[:, line] += d.prbs_amplitude_pa * _prbs(d, rng, n)
            blocks.append(block)
    return np.vstack(blocks) if blocks else np.zeros((0, d.n_lines))


def design_schedule(d: ExcitationDesign) -> Schedule:
    """The schedule of ``d`` (see the module docstring); deterministic per seed."""
    rng = np.random.default_rng(d.seed)
    span = max(d.step_levels_pa) - min(d.step_levels_pa)
    step_len = d.samples(span / d.pressure_rate_max_pa_s + d.hold_s)
    steps = np.repeat(_step_targets(d, rng), step_len, axis=0)
    prbs = _prbs_targets(d, rng)
    start_gap = abs(max(d.step_levels_pa + d.operating_points_pa) - d.safe_pressure_pa)
    end_len = d.samples(max(span, start_gap) / d.pressure_rate_max_pa_s + d.hold_s)
    end = np.full((end_len, d.n_lines), d.safe_pressure_pa)
    targets = np.vstack([steps, prbs, end])
    lengths = np.cumsum([0, len(steps), len(prbs), len(end)])
    phases = tuple(Phase(name, int(a), int(b)) for name, a, b
                   in zip(("steps", "prbs", "end"), lengths[:-1], lengths[1:]) if b > a)
    commands = shape_commands(targets, d)
    return Schedule(d.sample_time_s, commands, targets, phases)


def shape_commands(targets: np.ndarray, d: ExcitationDesign) -> np.ndarray:
    """
    Rate-limit and bound ``targets`` sample by sample with the one command
    clamp, starting from the safe pressure (what the source holds before).
    """
    du = d.pressure_rate_max_pa_s * d.sample_time_s
    last = np.full(d.n_lines, d.safe_pressure_pa)
    out = np.empty_like(targets, dtype=float)
    for k, target in enumerate(targets):
        last = clamp_command(target, last, u_min_pa=d.pressure_min_pa,
                             u_max_pa=d.pressure_max_pa, du_max_pa=du)
        out[k] = last
    return out
