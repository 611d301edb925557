"""Excitation records: the commands, measured regulator pressures and flows
of one bag on the measurement grid, checked before anything is fitted.

Alignment (see :mod:`microflu_common.lockstep`): sample ``k`` is the
measurement stamped ``t_k``; a command acts from its stamp on until the next
(zero-order hold).  In sim lockstep every command is stamped at a
measurement, so the command in force over ``(t_k, t_{k+1}]`` is the last one
stamped at or before ``t_k``: ``u[k]`` acts on ``p[k + 1]`` and ``q[k + 1]``,
exactly as the plant integrates.  On the rig the excitation's timer and the
driver's are not in phase: a command may start anywhere inside a sample
interval, so the record also holds the commands on a grid ``SUBSTEPS``
times finer (``u_sub``), and the models are simulated on that grid and read
at the measurements: the switch times are then right to a tenth of a sample
instead of a whole one.  (Only the transport delay of the command is not
modelled.)

``plant_state`` (simulation only) is never read here: the fit uses what a
rig would give.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microflu_common.topics import FLOW_RATES, PRESSURE_COMMANDS

#: fewer samples than this (per record) cannot support a fit
MIN_SAMPLES = 200
#: how early (in periods) a stamp may be against the line through its
#: neighbours and still be in its own slot; later than 1 - EARLY_TOL, it is
#: a late sample of the next slot (see :func:`grid_slots`)
EARLY_TOL = 0.25
#: dropped flow_rates messages (best-effort QoS under load) that are bridged:
#: runs of at most MAX_DROPPED_RUN samples, MAX_DROPPED_SHARE of all at most;
#: the models run through them on the commands, the residuals skip them
MAX_DROPPED_RUN = 5
MAX_DROPPED_SHARE = 0.02
#: a command whose standard deviation is below this fraction of the pressure
#: range (limits) does not excite its line
MIN_EXCITATION_FRACTION = 1.0e-3
#: a measured pressure at the top limit (within this fraction of the range)
#: on more than SATURATED_SHARE of the samples is a saturated regulator
SATURATION_TOL_FRACTION = 1.0e-3
SATURATED_SHARE = 0.05
#: a measured pressure within CEILING_TOL_FRACTION of the range of its maximum
#: while the command is above it, on more than CEILING_SHARE of the samples, is
#: a regulator saturating below the limit (its supply)
CEILING_TOL_FRACTION = 0.01
CEILING_SHARE = 0.02
#: stamps within this of a measurement count as at that measurement (s)
STAMP_TOL_S = 1.0e-6
#: sub-intervals per sample of the input grid when commands fall between
#: measurements (wall-clock rigs); 1 when every command is at a measurement
SUBSTEPS = 10


class IdentificationError(ValueError):
    """The data cannot support a fit; the message names what is missing."""


@dataclass
class Record:
    """One excitation record on its measurement grid.

    Attributes
    ----------
    source : str
        Where it came from (bag path).
    names : list of str
        Line names, in the bench's order.
    t : (K,) ndarray
        Measurement times (s).
    u : (K, N) ndarray
        Command in force from ``t[k]`` to ``t[k + 1]`` (Pa gauge).
    p : (K, N) ndarray
        Measured regulator pressures at ``t[k]`` (Pa gauge).
    q : (K, N) ndarray
        Measured line flows at ``t[k]`` (m^3/s).
    u_sub : (K * substeps, N) ndarray, optional
        Command in force over sub-interval ``j`` of sample ``k`` (row
        ``k * substeps + j``); default ``u`` (``substeps`` = 1).
    substeps : int
    present : (K,) bool ndarray, optional
        False where a ``flow_rates`` message was dropped (``p``, ``q`` NaN
        there); default all True.
    """

    source: str
    names: list[str]
    t: np.ndarray
    u: np.ndarray
    p: np.ndarray
    q: np.ndarray
    u_sub: np.ndarray | None = None
    substeps: int = 1
    present: np.ndarray | None = None

    def __post_init__(self):
        if self.u_sub is None:
            self.u_sub, self.substeps = self.u, 1
        if self.present is None:
            self.present = np.ones(len(self.t), bool)

    @property
    def sample_time_s(self) -> float:
        """Median sample interval (s), to the nanosecond of the stamps."""
        return round(float(np.median(np.diff(self.t))), 9)

    def __len__(self) -> int:
        return len(self.t)


def _series(bag, base: str, source: str):
    s = bag.series(base)
    if s is None or len(s) == 0:
        raise IdentificationError(f"{source}: no '{base}' messages in the bag (the fit needs "
                                  f"'{FLOW_RATES}' and '{PRESSURE_COMMANDS}')")
    return s


def _columns(series, field: str, names, source: str) -> np.ndarray:
    try:
        return series.columns(field, names)
    except KeyError as exc:
        raise IdentificationError(f"{source}: {exc.args[0]}") from None


def check_one_command_per_stamp(t_cmd: np.ndarray, u_cmd: np.ndarray, source: str) -> None:
    """Refuse commands that disagree at one stamp: two publishers drove the
    plant (e.g. two graphs on one ROS domain), so its response is not the
    response to these commands.

    Raises
    ------
    IdentificationError
    """
    order = np.lexsort((np.arange(len(t_cmd)), t_cmd))
    t, u = t_cmd[order], u_cmd[order]
    same = np.abs(np.diff(t)) <= STAMP_TOL_S
    differ = same & np.any(np.abs(np.diff(u, axis=0)) > 0.0, axis=1)
    if differ.any():
        k = np.flatnonzero(differ)[0]
        raise IdentificationError(
            f"{source}: pressure_commands has {int(differ.sum())} stamps with different "
            f"commands (first at t = {t[k]:.6g} s: {u[k].tolist()} and {u[k + 1].tolist()} Pa): "
            "two publishers drove the plant (another graph on this ROS domain?)")


def held_commands(t_meas: np.ndarray, t_cmd: np.ndarray, u_cmd: np.ndarray) -> np.ndarray:
    """For each measurement time, the last command stamped at or before it
    (rows of ``u_cmd``; ``t_cmd`` need not be sorted).  NaN before the first."""
    order = np.argsort(t_cmd, kind="stable")
    t_cmd, u_cmd = t_cmd[order], u_cmd[order]
    idx = np.searchsorted(t_cmd, t_meas + STAMP_TOL_S, side="right") - 1
    out = np.full((len(t_meas), u_cmd.shape[1]), np.nan)
    ok = idx >= 0
    out[ok] = u_cmd[idx[ok]]
    return out


def grid_slots(t: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """The sample slot of every stamp: ``(k, period, lateness)``.

    A measurement timer (the driver's on a rig, the plant's) fires on a grid
    ``a + period * k``, and fires late when the machine is busy, never early:
    so a sample belongs to the slot at or before it, if it is at most
    ``EARLY_TOL`` periods early (the line through the stamps sits at their
    mean lateness) and less than ``1 - EARLY_TOL`` late.  ``a`` and
    ``period`` are fitted to the stamps (least squares on the slots, twice),
    which follows a timer whose period differs slightly from the median
    interval.  ``lateness`` is each stamp's offset from its slot, in periods.
    Slots are not checked here: dropped samples skip slots, and a sample too
    far from its slot shares one with a neighbour (see :func:`bridge_dropped`).
    """
    dt = np.diff(t)
    period = float(np.median(dt)) if len(dt) else 0.0
    if len(dt) == 0 or not period > 0:
        return np.zeros(len(t), int), period, np.zeros(len(t))
    k = np.r_[0, np.cumsum(np.maximum(1, np.floor(dt / period + EARLY_TOL)))]
    for _ in range(2):
        period, a = np.polyfit(k, t, 1)
        k = np.floor((t - a) / period + EARLY_TOL)
    return k.astype(int), float(period), (t - a) / period - k


def bridge_dropped(t: np.ndarray, *arrays: np.ndarray):
    """Re-insert dropped samples: where :func:`grid_slots` skips slots (runs
    of up to ``MAX_DROPPED_RUN``, ``MAX_DROPPED_SHARE`` of all at most), add
    the missing samples, NaN in ``arrays``, at the interpolated times.
    Returns ``t``, the arrays and the ``present`` mask; unchanged when
    nothing is to bridge or the stamps do not sit one per slot (the gap
    check then refuses).  Present samples keep their own stamps: the
    commands are looked up at the time the sample was really taken.
    """
    present = np.ones(len(t), bool)
    if len(t) < 2:
        return (t, *arrays, present)
    k, _, _ = grid_slots(t)
    n = np.diff(k)
    if (not np.any(n > 1) or np.any(n < 1) or n.max() - 1 > MAX_DROPPED_RUN
            or (n - 1).sum() > MAX_DROPPED_SHARE * len(t)):
        return (t, *arrays, present)
    idx = k - k[0]
    full_t = np.interp(np.arange(idx[-1] + 1), idx, t)
    out = []
    for a in arrays:
        full = np.full((idx[-1] + 1,) + a.shape[1:], np.nan)
        full[idx] = a
        out.append(full)
    mask = np.zeros(idx[-1] + 1, bool)
    mask[idx] = True
    return (full_t, *out, mask)


def record_from_bagdata(bag, names, source: str) -> Record:
    """Build a :class:`Record` from a decoded bag (:func:`bagdata.load_bag`).

    Raises
    ------
    IdentificationError
        A topic or line is missing, the record has no regulator pressures
        (``flow_rates.effort``), or no command precedes the measurements.
    """
    flows = _series(bag, FLOW_RATES, source)
    cmds = _series(bag, PRESSURE_COMMANDS, source)
    t = np.asarray(flows.t, float)
    order = np.argsort(t, kind="stable")
    t = t[order]
    q = _columns(flows, "velocity", names, source)[order]
    p = _columns(flows, "effort", names, source)[order]
    t, q, p, present = bridge_dropped(t, q, p)
    for i, name in enumerate(names):
        if not np.any(np.isfinite(p[:, i])):
            raise IdentificationError(
                f"{source}: flow_rates carries no regulator pressure (effort) for {name}: "
                "the regulator fit needs the measured pressures")
    u_cmd = _columns(cmds, "effort", names, source)
    check_one_command_per_stamp(np.asarray(cmds.t, float), u_cmd, source)
    u = held_commands(t, np.asarray(cmds.t, float), u_cmd)
    first = np.flatnonzero(np.all(np.isfinite(u), axis=1) & present)
    if len(first) == 0:
        raise IdentificationError(f"{source}: no pressure command is stamped at or before "
                                  "any measurement")
    k0 = first[0]
    t_cmd = np.asarray(cmds.t, float)
    t = t[k0:]
    present = present[k0:]
    if _commands_at_measurements(t, t_cmd):
        return Record(source, list(names), t, u[k0:], p[k0:], q[k0:], present=present)
    u_sub = held_commands(sub_times(t, SUBSTEPS), t_cmd, u_cmd)
    u_sub[np.isnan(u_sub)] = np.take(u[k0], np.nonzero(np.isnan(u_sub))[1])
    return Record(source, list(names), t, u[k0:], p[k0:], q[k0:], u_sub, SUBSTEPS, present)


def _commands_at_measurements(t: np.ndarray, t_cmd: np.ndarray) -> bool:
    t_cmd = t_cmd[(t_cmd >= t[0] - STAMP_TOL_S) & (t_cmd <= t[-1] + STAMP_TOL_S)]
    idx = np.clip(np.searchsorted(t, t_cmd), 1, len(t) - 1)
    near = np.minimum(np.abs(t[idx] - t_cmd), np.abs(t[idx - 1] - t_cmd))
    return bool(np.all(near <= STAMP_TOL_S))


def sub_times(t: np.ndarray, m: int) -> np.ndarray:
    """Start times of ``m`` equal sub-intervals of every sample interval
    (the last sample's interval takes the previous one's length)."""
    dt = np.diff(t)
    dt = np.r_[dt, dt[-1] if len(dt) else 0.0]
    return (t[:, None] + dt[:, None] * (np.arange(m) / m)[None, :]).reshape(-1)


def load_record(path, names) -> Record:
    """Read one bag into a :class:`Record` (see :func:`record_from_bagdata`).

    Raises
    ------
    IdentificationError
        The bag cannot be read or lacks what the fit needs.
    """
    from ..bag import BagError
    from ..bagdata import load_bag
    try:
        bag = load_bag(str(path))
    except (BagError, OSError) as exc:
        raise IdentificationError(f"{path}: cannot read the bag: {exc}") from None
    return record_from_bagdata(bag, names, str(path))


def _check_grid(rec: Record) -> None:
    if len(rec) < MIN_SAMPLES:
        raise IdentificationError(
            f"{rec.source}: too short: {len(rec)} samples after the first command, at least "
            f"{MIN_SAMPLES} are needed")
    dt = np.diff(rec.t)
    if not float(np.median(dt)) > 0:
        raise IdentificationError(f"{rec.source}: measurement stamps do not advance")
    k, period, _ = grid_slots(rec.t)
    gaps = np.flatnonzero(np.diff(k) != 1)
    if len(gaps):
        g = gaps[0]
        what = "gap in flow_rates" if k[g + 1] > k[g] else "two flow_rates samples in one period"
        raise IdentificationError(
            f"{rec.source}: {what}: {dt[g]:.6g} s between t = {rec.t[g]:.6g} s and "
            f"the next sample (sample period {period:.6g} s; samples late by less than "
            f"{1 - EARLY_TOL:g} period, and up to {MAX_DROPPED_RUN} dropped samples in a row "
            f"and {100 * MAX_DROPPED_SHARE:g} % in all are bridged): record without gaps or "
            "split")


def _check_finite(rec: Record) -> None:
    here = rec.present
    for label, arr, t in (("flow_rates.velocity (flow)", rec.q[here], rec.t[here]),
                          ("flow_rates.effort (pressure)", rec.p[here], rec.t[here]),
                          ("pressure_commands.effort", rec.u, rec.t)):
        bad = ~np.isfinite(arr)
        if bad.any():
            k, i = np.argwhere(bad)[0]
            raise IdentificationError(
                f"{rec.source}: NaN gap in {label} of {rec.names[i]} at t = {t[k]:.6g} s "
                f"({int(bad[:, i].sum())} samples): the fit needs every sample")


def _check_excitation(rec: Record, p_min: float, p_max: float,
                      pressure_noise_pa: float) -> None:
    span = p_max - p_min
    for i, name in enumerate(rec.names):
        u, p = rec.u[:, i], rec.p[rec.present, i]
        if np.std(u) < MIN_EXCITATION_FRACTION * span:
            raise IdentificationError(
                f"{rec.source}: no excitation on {name}: its command stays at "
                f"{np.mean(u):.6g} Pa (std {np.std(u):.3g} Pa)")
        if np.std(p) < max(5.0 * pressure_noise_pa, MIN_EXCITATION_FRACTION * span):
            raise IdentificationError(
                f"{rec.source}: constant pressure on {name}: the measured regulator pressure "
                f"stays at {np.mean(p):.6g} Pa (std {np.std(p):.3g} Pa) while the command "
                "varies (regulator not supplied, or saturated)")
        top = np.mean(p >= p_max - SATURATION_TOL_FRACTION * span)
        if top > SATURATED_SHARE:
            raise IdentificationError(
                f"{rec.source}: saturated pressure on {name}: {100 * top:.1f} % of the samples "
                f"at the {p_max:.6g} Pa limit (at most {100 * SATURATED_SHARE:.0f} % allowed): "
                "excite below the limit")


def _check_ceiling(rec: Record, span: float, pressure_noise_pa: float) -> None:
    tol = max(5.0 * pressure_noise_pa, CEILING_TOL_FRACTION * span)
    for i, name in enumerate(rec.names):
        p_next, u = rec.p[1:, i], rec.u[:-1, i]
        top = float(np.nanmax(rec.p[:, i]))
        capped = (p_next >= top - tol) & (u > top + tol)
        if capped.mean() > CEILING_SHARE:
            raise IdentificationError(
                f"{rec.source}: saturated pressure on {name}: it stays at its maximum "
                f"{top:.6g} Pa on {100 * capped.mean():.1f} % of the samples while the command "
                "is higher (regulator supply too low?): excite below it")


def check_record(rec: Record, p_min: float, p_max: float, pressure_noise_pa: float = 0.0
                 ) -> None:
    """Refuse a record that cannot support a fit.

    Parameters
    ----------
    rec : Record
    p_min, p_max : float
        The bench's pressure limits (Pa gauge).
    pressure_noise_pa : float
        The pressure sensor's noise standard deviation (Pa), if known.

    Raises
    ------
    IdentificationError
        Too short, gaps in time, NaN gaps, no excitation on a line, constant
        or saturated measured pressures (at the top limit, or capped below
        the command); one line naming the record and line.
    """
    _check_grid(rec)
    _check_finite(rec)
    _check_excitation(rec, p_min, p_max, pressure_noise_pa)
    _check_ceiling(rec, p_max - p_min, pressure_noise_pa)


def records_from_bags(bags, bench) -> list[Record]:
    """Load and check every bag against ``bench`` (line names, limits).

    Raises
    ------
    IdentificationError
        No bags, or any bag fails :func:`load_record` / :func:`check_record`,
        or the bags disagree on the sample period.
    """
    if not bags:
        raise IdentificationError("no bags given")
    lim = bench.limits
    noise = float(getattr(bench, "pressure_noise_std_pa", 0.0))
    recs = []
    for path in bags:
        rec = load_record(path, bench.line_names)
        check_record(rec, lim.pressure_min_pa, lim.pressure_max_pa, noise)
        recs.append(rec)
    check_same_period(recs)
    return recs


def check_same_period(recs: list[Record], rtol: float = 1e-6) -> float:
    """The common sample period of ``recs`` (s).

    Raises
    ------
    IdentificationError
        The records' periods differ.
    """
    periods = [r.sample_time_s for r in recs]
    if max(periods) - min(periods) > rtol * max(periods):
        raise IdentificationError(
            "the bags have different sample periods "
            f"[{', '.join(f'{p:.6g}' for p in periods)}] s: fit bags of one rate")
    return periods[0]
