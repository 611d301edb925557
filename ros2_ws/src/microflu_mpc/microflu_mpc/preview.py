"""
Setpoint preview: the coming profile, from the reference to the MPC.

A profile is known in advance; the MPC's cost already takes one setpoint row
per predicted step (``y_d(k+1) .. y_d(k+N)``).  ``reference_node`` (parameter
``preview_steps`` > 0) publishes the setpoints it will set at the coming
controller steps on ``setpoint_preview``; ``mpc_node`` (``use_preview:=true``)
tracks them instead of holding the current setpoint over its horizon, so it
starts moving before a step and follows a ramp without lag.

Message: ``std_msgs/Float64MultiArray``, one per controller step (lockstep)
or ramp update (timer), a row per coming step::

    layout.dim[0] = {label: "step", size: P, stride: P (n + 1)}
    layout.dim[1] = {label: "time_s,<line_1>,...,<line_n>", size: n + 1, stride: n + 1}
    data          = row-major [t (node-clock s), q_1 .. q_n (m^3/s)] per row

The first column says when each row is due, so the MPC looks rows up by its
own step times (:func:`horizon_rows`): a late or early message, or a preview
that ends before the horizon, costs nothing but the preview itself (the last
row holds; before the first row the current setpoint holds).  No rclpy.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

STEP_LABEL = "step"
TIME_LABEL = "time_s"
#: a row due within this of a step time is that step's (s)
TIME_EPS_S = 1e-6


def layout(times_s: Sequence[float], setpoints_m3_s: np.ndarray,
           line_names: Sequence[str]) -> tuple[list[tuple[str, int, int]], list[float]]:
    """
    ``(dims, data)`` of the preview message: dims as (label, size, stride).

    Raises
    ------
    ValueError
        The setpoints are not one row of ``len(line_names)`` finite values per time.

    """
    t = np.asarray(times_s, dtype=float).reshape(-1)
    q = np.asarray(setpoints_m3_s, dtype=float)
    n = len(line_names)
    if q.shape != (len(t), n) or not np.all(np.isfinite(q)) or not np.all(np.isfinite(t)):
        raise ValueError(f"preview: expected ({len(t)}, {n}) finite setpoints (m^3/s) for "
                         f"{len(t)} finite times, got shape {q.shape}")
    rows = np.column_stack([t, q])
    dims = [(STEP_LABEL, len(t), rows.size),
            (",".join([TIME_LABEL, *line_names]), n + 1, n + 1)]
    return dims, rows.reshape(-1).tolist()


def parse(dims: Sequence[tuple[str, int, int]], data: Sequence[float],
          line_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """
    ``(times (P,), setpoints (P, n) m^3/s)`` of a preview message, columns in
    ``line_names`` order.

    Raises
    ------
    ValueError
        Not a preview layout, lines missing, or non-finite / non-increasing
        times; the message says what was expected.

    """
    if len(dims) != 2 or dims[0][0] != STEP_LABEL:
        raise ValueError(f"preview: expected dims ['{STEP_LABEL}', '{TIME_LABEL},<lines>'], "
                         f"got {[d[0] for d in dims]}")
    columns = dims[1][0].split(",")
    rows, width = int(dims[0][1]), int(dims[1][1])
    if columns[0] != TIME_LABEL or width != len(columns) or len(data) != rows * width:
        raise ValueError(f"preview: columns '{dims[1][0]}' of width {width} and {len(data)} "
                         f"values do not make {rows} rows of '{TIME_LABEL},<lines>'")
    missing = [n for n in line_names if n not in columns[1:]]
    if missing:
        raise ValueError(f"preview: no column for lines {missing} (it has {columns[1:]})")
    table = np.asarray(data, dtype=float).reshape(rows, width)
    t = table[:, 0]
    if not np.all(np.isfinite(table)) or np.any(np.diff(t) <= 0):
        raise ValueError("preview: times must be finite and increasing, values finite")
    return t, table[:, [columns.index(n) for n in line_names]]


def horizon_rows(times_s: np.ndarray, setpoints_m3_s: np.ndarray, step_s: float,
                 sample_time_s: float, horizon: int, current_m3_s: np.ndarray) -> np.ndarray:
    """
    The ``(horizon, n)`` reference of the step at ``step_s``: row ``j`` is
    the preview's setpoint due at ``step_s + (j + 1) T`` -- the last row due
    by then, ``current_m3_s`` before the preview's first row.
    """
    want = step_s + sample_time_s * np.arange(1, horizon + 1)
    idx = np.searchsorted(np.asarray(times_s, dtype=float), want + TIME_EPS_S, side="right") - 1
    current = np.asarray(current_m3_s, dtype=float)
    out = np.tile(current, (horizon, 1))
    have = idx >= 0
    out[have] = np.asarray(setpoints_m3_s, dtype=float)[idx[have]]
    return out
