"""
Setpoint profiles: the flow references of an experiment, as a function of time.

A profile file (``config/profiles.yaml``) is a YAML mapping from profile names
to profiles::

    different_steps:
      kind: steps          # steps | ramp
      duration: 30.0       # s, how long the experiment lasts
      pressure_max: 9.5e+3 # optional, Pa gauge: the pressure cap of this experiment
      lines:               # one list of [time (s), flow (uL/s)] breakpoints per line
        - [[0.0, 1.0], [10.0, 3.0], [20.0, 2.0]]
        - ...

For line ``i`` with breakpoints ``(t_0 = 0, v_0), (t_1, v_1), ...``:

* ``steps``: ``r_i(t) = v_j`` for ``t_j <= t < t_{j+1}`` (each value holds from
  its time on; the last one until the end);
* ``ramp``: ``r_i(t) = v_j + (v_{j+1} - v_j) (t - t_j) / (t_{j+1} - t_j)`` on
  ``[t_j, t_{j+1}]``, the last value after the last breakpoint.

Setpoints are in uL/s (the unit of the controllers' ``flow_setpoints_ul_s``
parameter) and must be finite and >= 0; times are in s, start at 0, increase
strictly and end no later than ``duration``.  Every error names the key
(``triangle.lines[1][2]``) and says what is expected, and nothing is returned
from a file with any error in it.

This is a core module: no rclpy.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from microflu_common.checks import read_yaml, yaml_number

KINDS = ("steps", "ramp")
_KEYS = ("kind", "duration", "lines", "pressure_max")


class ProfileError(ValueError):
    """A profile that cannot be played; the message names the key."""


@dataclass(frozen=True)
class Profile:
    """
    A validated setpoint profile.

    Attributes
    ----------
    name : str
    kind : str
        ``"steps"`` or ``"ramp"``.
    duration_s : float
    breakpoints : tuple of (k_i, 2) arrays
        Per line, rows ``[time (s), flow (uL/s)]`` with times strictly increasing
        from 0.
    pressure_max_pa : float or None
        The experiment's pressure cap (Pa gauge), if it has one.

    """

    name: str
    kind: str
    duration_s: float
    breakpoints: tuple[np.ndarray, ...]
    pressure_max_pa: float | None = None

    @property
    def n_lines(self) -> int:
        return len(self.breakpoints)

    def setpoints_ul_s(self, t: float | np.ndarray) -> np.ndarray:
        """
        Setpoints at time(s) ``t`` (s, profile time).

        Parameters
        ----------
        t : float or array of shape (m,)
            Profile time, s.

        Returns
        -------
        ndarray
            Shape ``(n_lines,)`` for a scalar ``t``, ``(m, n_lines)`` for an array;
            uL/s.  Before 0 the first values hold, after the last breakpoint the
            last ones.

        """
        if type(t) is float and math.isfinite(t):     # the reference player's every step
            return self._at(t)
        ts = np.asarray(t, dtype=float)
        if ts.ndim > 1:
            raise ValueError(f"t must be a scalar or a 1-D array of times, got shape {ts.shape}")
        if not np.all(np.isfinite(ts)):
            raise ValueError(f"t must be finite, got {t}")
        flat = np.atleast_1d(ts)
        out = np.empty((flat.size, self.n_lines))
        for i, bp in enumerate(self.breakpoints):
            if self.kind == "ramp":
                out[:, i] = np.interp(flat, bp[:, 0], bp[:, 1])
            else:
                j = np.searchsorted(bp[:, 0], flat, side="right") - 1
                out[:, i] = bp[np.clip(j, 0, None), 1]
        return out[0] if ts.ndim == 0 else out

    @functools.cached_property
    def _columns(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Per line, the contiguous (times, flows) of its breakpoints."""
        return tuple((np.ascontiguousarray(bp[:, 0]), np.ascontiguousarray(bp[:, 1]))
                     for bp in self.breakpoints)

    def _at(self, t: float) -> np.ndarray:
        """:meth:`setpoints_ul_s` at one finite time (the same numbers)."""
        out = np.empty(self.n_lines)
        for i, (times, flows) in enumerate(self._columns):
            if self.kind == "ramp":
                out[i] = np.interp(t, times, flows)
            else:
                out[i] = flows[max(int(np.searchsorted(times, t, side="right")) - 1, 0)]
        return out

    def change_times(self) -> np.ndarray:
        """
        Sorted times (s) where some line's setpoint changes value (steps) or
        slope (ramp), within ``[0, duration]``; always includes 0.
        """
        times = {0.0}
        for bp in self.breakpoints:
            if self.kind == "steps":
                changed = np.flatnonzero(np.diff(bp[:, 1]) != 0) + 1
                times.update(bp[changed, 0].tolist())
            else:
                times.update(bp[:, 0].tolist())
        return np.array(sorted(t for t in times if t <= self.duration_s))

    def update_times(self, period_s: float) -> np.ndarray:
        """
        Times (s) at which a player sends setpoints.

        ``steps``: the change times.  ``ramp``: every ``period_s`` from 0 to
        ``duration`` (``k * period_s``, so no drift), plus the breakpoints so a
        corner of the ramp is never cut.
        """
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s)
                and period_s > 0):
            raise ValueError(f"period_s must be a finite number > 0, got {period_s!r}")
        changes = self.change_times()
        if self.kind == "steps":
            return changes
        k = np.arange(int(math.floor(self.duration_s / period_s + 1e-9)) + 1)
        grid = k * float(period_s)
        both = np.concatenate([grid, changes])
        both.sort()
        keep = np.concatenate([[True], np.diff(both) > 1e-9])
        return both[keep]


# ----------------------------------------------------------------- loading
def _finite(value: Any, path: str, what: str) -> float:
    return yaml_number(value, path, what, error=ProfileError)


def _line(node: Any, path: str, duration: float) -> np.ndarray:
    if not isinstance(node, list) or not node:
        raise ProfileError(f"'{path}' must be a non-empty list of [time (s), flow (uL/s)] "
                           f"breakpoints, got {node!r}")
    rows = []
    for j, point in enumerate(node):
        where = f"{path}[{j}]"
        if not isinstance(point, list) or len(point) != 2:
            raise ProfileError(f"'{where}' must be a pair [time (s), flow (uL/s)], "
                               f"got {point!r}")
        t = _finite(point[0], f"{where}[0]", "time in s")
        v = _finite(point[1], f"{where}[1]", "flow setpoint in uL/s")
        if v < 0:
            raise ProfileError(f"'{where}[1]' is a flow setpoint and must be >= 0 uL/s, "
                               f"got {v}")
        if j == 0 and t != 0.0:
            raise ProfileError(f"'{where}[0]': the first breakpoint must be at time 0.0 s "
                               f"(the setpoint before it would be undefined), got {t}")
        if j > 0 and t <= rows[-1][0]:
            raise ProfileError(f"'{where}[0]': breakpoint times must increase strictly, "
                               f"got {t} after {rows[-1][0]}")
        if t > duration:
            raise ProfileError(f"'{where}[0]': time {t} s is after the profile's "
                               f"duration {duration} s")
        rows.append((t, v))
    return np.array(rows, dtype=float)


def profile_from_dict(name: str, data: Any, n_lines: int | None = None) -> Profile:
    """
    Validate one parsed profile and build a :class:`Profile`.

    Parameters
    ----------
    name : str
        The profile's key in the file (used in error messages).
    data : mapping
        ``kind``, ``duration``, ``lines`` and optionally ``pressure_max``.
    n_lines : int, optional
        If given, the number of lines the profile must have (the bench's).

    Raises
    ------
    ProfileError
        Naming the offending key and what is expected.

    """
    if not isinstance(data, Mapping):
        raise ProfileError(f"'{name}' must be a mapping with keys kind, duration, lines "
                           f"(and optionally pressure_max), got {type(data).__name__}")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise ProfileError(f"'{name}' has unknown key(s) {unknown}: expected only {list(_KEYS)}")
    for key in ("kind", "duration", "lines"):
        if key not in data:
            raise ProfileError(f"missing key '{name}.{key}'")
    kind = data["kind"]
    if kind not in KINDS:
        raise ProfileError(f"'{name}.kind' must be one of {list(KINDS)}, got {kind!r}")
    duration = _finite(data["duration"], f"{name}.duration", "seconds")
    if duration <= 0:
        raise ProfileError(f"'{name}.duration' must be > 0 s, got {duration}")
    pressure_max = None
    if data.get("pressure_max") is not None:
        pressure_max = _finite(data["pressure_max"], f"{name}.pressure_max", "Pa gauge")
        if pressure_max <= 0:
            raise ProfileError(f"'{name}.pressure_max' must be > 0 Pa (gauge), "
                               f"got {pressure_max}")
    lines = data["lines"]
    if not isinstance(lines, list) or not lines:
        raise ProfileError(f"'{name}.lines' must be a non-empty list with one breakpoint "
                           f"list per line, got {lines!r}")
    if n_lines is not None and len(lines) != n_lines:
        raise ProfileError(f"'{name}.lines' has {len(lines)} entries but the bench has "
                           f"{n_lines} lines: one breakpoint list per line is expected")
    breakpoints = tuple(_line(node, f"{name}.lines[{i}]", duration)
                        for i, node in enumerate(lines))
    return Profile(name=name, kind=kind, duration_s=duration, breakpoints=breakpoints,
                   pressure_max_pa=pressure_max)


def load_profiles(path: str | Path, n_lines: int | None = None) -> dict[str, Profile]:
    """
    Read and validate every profile of a profile file.

    Raises
    ------
    ProfileError
        If the file is missing, is not YAML, or any profile fails validation;
        the message starts with the file's path.

    """
    path = Path(path)
    data = read_yaml(path, "profile", ProfileError)
    if not isinstance(data, Mapping) or not data:
        raise ProfileError(f"profile file '{path}' must be a non-empty mapping from profile "
                           "names to profiles")
    try:
        return {str(name): profile_from_dict(str(name), node, n_lines)
                for name, node in data.items()}
    except ProfileError as exc:
        raise ProfileError(f"{path}: {exc}") from None


def load_profile(path: str | Path, name: str, n_lines: int | None = None) -> Profile:
    """
    Read one profile by name (the whole file is validated).

    Raises
    ------
    ProfileError
        As :func:`load_profiles`, or if ``name`` is not in the file (the
        message lists the names that are).

    """
    profiles = load_profiles(path, n_lines)
    if name not in profiles:
        raise ProfileError(f"{path}: no profile named '{name}'; the file has "
                           f"{sorted(profiles)}")
    return profiles[name]
