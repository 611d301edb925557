"""
Is a flow-meter sample plausible?  The one rule, shared by the Kalman
filter's measurement gate (:mod:`microflu_estimator.gate`) and every node that
reads ``flow_rates`` directly (the PI baseline), so that no node consumes a
reading the gate would reject.  Pure functions, SI units, no rclpy.

* **bounds**: a line reading above the meter's range (``|q| > flow_range``,
  either sign: absurd but finite values) or below ``-flow_tolerance`` (the
  bench's flows go forward; transient backflow and a few noise sigmas are
  tolerated);
* **stamp**: a stamp further than ``tolerance`` from the expected time (the
  node's clock, or the gate's stream time) is implausible; ``behind_ok``
  accepts any stamp behind it (a replayed stream going back resets the
  filter instead).

Each function returns '' for a plausible sample, else the reason in words.

Examples
--------
>>> flow_problem([1e-9, -5e-9], flow_range_m3_s=2e-8, flow_tolerance_m3_s=1e-9)
'line 2 reads -5 uL/s, below -1 uL/s (flows only go forward)'
>>> flow_problem([1e3, 0.0], flow_range_m3_s=2e-8, flow_tolerance_m3_s=1e-9)
"line 1 reads 1e+12 uL/s, outside the meter's range +-20 uL/s"
>>> stamp_problem(10**15, 10**9, 10**9)
'stamp 1000000.000 s is 1e+06 s ahead of the clock (1.000 s; tolerance 1 s)'

"""

from __future__ import annotations

import numpy as np

from .units import UL_S_PER_M3_S, ns_to_s

#: default meter range (uL/s): Fluigent Flow Unit L, +-1000 uL/min
FLOW_RANGE_UL_S = 16.7
#: default most negative plausible reading is minus this (uL/s): transient
#: backflow of -1.3 uL/s after random 0-12 kPa steps on the reference bench,
#: +20 sigma of meter noise
FLOW_TOLERANCE_UL_S = 2.0
#: default largest plausible |stamp - clock| (s)
STAMP_TOLERANCE_S = 1.0


def flow_problem(y, *, flow_range_m3_s: float, flow_tolerance_m3_s: float) -> str:
    """
    '' if every flow of ``y`` (m^3/s, one per line) lies within the
    meter's range and above ``-flow_tolerance_m3_s``, else the reason naming
    the first line that does not (non-finite values are outside the range).
    """
    for i, q in enumerate(np.asarray(y, dtype=float)):
        if not -flow_range_m3_s <= q <= flow_range_m3_s:
            return (f"line {i + 1} reads {q * UL_S_PER_M3_S:.4g} uL/s, outside the "
                    f"meter's range +-{flow_range_m3_s * UL_S_PER_M3_S:g} uL/s")
        if q < -flow_tolerance_m3_s:
            return (f"line {i + 1} reads {q * UL_S_PER_M3_S:.4g} uL/s, below "
                    f"{-flow_tolerance_m3_s * UL_S_PER_M3_S:g} uL/s (flows only go forward)")
    return ""


def stamp_problem(stamp_ns: int, expected_ns: int, tolerance_ns: int, *,
                  what: str = "the clock", behind_ok: bool = False) -> str:
    """
    '' if ``stamp_ns`` lies within ``tolerance_ns`` of ``expected_ns``
    (any amount behind it with ``behind_ok``), else the reason; ``what``
    names the expected time in the reason.
    """
    off = stamp_ns - expected_ns
    if off <= tolerance_ns and (behind_ok or off >= -tolerance_ns):
        return ""
    side = "ahead of" if off > 0 else "behind"
    return (f"stamp {ns_to_s(stamp_ns):.3f} s is {abs(ns_to_s(off)):.3g} s {side} {what} "
            f"({ns_to_s(expected_ns):.3f} s; tolerance {ns_to_s(tolerance_ns):g} s)")


def sample_problem(y, stamp_ns: int, now_ns: int, *, flow_range_m3_s: float,
                   flow_tolerance_m3_s: float, stamp_tolerance_ns: int) -> str:
    """
    Bounds, then the stamp against the node's clock ``now_ns`` (not
    checked while the clock reads 0: simulated time not started); '' if
    plausible, else ``'implausible: <reason>'``.

    >>> sample_problem([1e-9], 5 * 10**9, 10**9, flow_range_m3_s=2e-8,
    ...                flow_tolerance_m3_s=1e-9, stamp_tolerance_ns=10**9)
    'implausible: stamp 5.000 s is 4 s ahead of the clock (1.000 s; tolerance 1 s)'
    """
    reason = flow_problem(y, flow_range_m3_s=flow_range_m3_s,
                          flow_tolerance_m3_s=flow_tolerance_m3_s)
    if not reason and now_ns != 0:
        reason = stamp_problem(stamp_ns, now_ns, stamp_tolerance_ns)
    return "implausible: " + reason if reason else ""


def plausibility_params(prefix: str, rejected: str) -> dict:
    """
    The rule's three parameters (``flow_range_ul_s``, ``flow_tolerance_ul_s``,
    ``stamp_tolerance_s``) for a node's table, by name: the same names,
    defaults and ranges wherever the rule runs.  ``prefix`` starts each
    description, ``rejected`` (in the first) says what happens to a rejected
    sample there.
    """
    from .params import Param
    return {p.name: p for p in (
        Param("flow_range_ul_s", "float", FLOW_RANGE_UL_S, "uL/s",
              f"{prefix}the flow meter's range; a line reading more than it (either sign) is "
              f"{rejected}. Default: Fluigent Flow Unit L, +-1000 uL/min",
              range=(1.0e-3, 1.0e6), yaml_comment="uL/s, meter range (Flow Unit L: 1 mL/min)"),
        Param("flow_tolerance_ul_s", "float", FLOW_TOLERANCE_UL_S, "uL/s",
              f"{prefix}a line reading below -flow_tolerance_ul_s is rejected (the "
              "bench's flows go forward but for transient backflow: -1.3 uL/s after random "
              "0-12 kPa steps on the reference bench; +20 sigma of meter noise)",
              range=(0.0, 1.0e6), yaml_comment="uL/s, most negative plausible reading"),
        Param("stamp_tolerance_s", "float", STAMP_TOLERANCE_S, "s",
              f"{prefix}a sample stamped further than this in the future or the past "
              "of the node's clock is rejected (not checked while the clock reads 0)",
              range=(1.0e-3, 1.0e6), yaml_comment="s, |stamp - clock| accepted"),
    )}
