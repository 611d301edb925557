"""``kalman_node``'s diagnostic level and message (a pure core, no rclpy).

Levels are 0 = OK, 1 = WARN, 2 = ERROR (``diagnostic_msgs`` order).  Before
the first measurement the node is starting up, not failing: OK "waiting for
first measurement" until ``measurement_timeout_warn_s``, WARN until
``startup_grace_s``, then ERROR (a graph whose flow meters never start).
Afterwards a gap in the measurements is WARN after
``measurement_timeout_warn_s`` and ERROR after ``measurement_timeout_error_s``.
"""

from __future__ import annotations

from typing import Iterable

OK, WARN, ERROR = 0, 1, 2


def startup_health(since_start_s: float, warn_s: float, grace_s: float) -> tuple[int, str]:
    """Level and message before any measurement, ``since_start_s`` after the start."""
    if since_start_s <= warn_s:
        return OK, "waiting for first measurement"
    if since_start_s <= grace_s:
        return WARN, f"waiting for first measurement ({since_start_s:.1f} s since start)"
    return ERROR, (f"no measurement since start ({since_start_s:.1f} s, start-up grace "
                   f"{grace_s:g} s)")


def health(gap_s: float, received: bool, new_skips: int, skip_reason: str,
           findings: Iterable[tuple[int, str] | None], warn_s: float, error_s: float,
           grace_s: float) -> tuple[int, str]:
    """The node's level and message.

    Parameters
    ----------
    gap_s : float
        Wall seconds since the last measurement (since the start if none).
    received : bool
        A measurement has been received since the start.
    new_skips : int
        Measurements skipped (predict only) since the last report, and why.
    findings : iterable
        ``(level, message)`` or None from the gate and the model adopter, in
        order: an ERROR always wins, a WARN only over OK (skips say why).
    warn_s, error_s, grace_s : float
        ``measurement_timeout_warn_s``, ``..._error_s``, ``startup_grace_s``.
    """
    if not received:
        return startup_health(gap_s, warn_s, grace_s)
    level, message = OK, "estimating"
    if new_skips:
        level, message = WARN, f"{new_skips} measurements skipped (predict only): {skip_reason}"
    for found in findings:
        if found is not None and (found[0] == ERROR or level == OK):
            level, message = found
    if gap_s > error_s:
        return ERROR, f"no measurement for {gap_s:.1f} s"
    if gap_s > warn_s:
        return WARN, f"no measurement for {gap_s:.1f} s"
    return level, message
