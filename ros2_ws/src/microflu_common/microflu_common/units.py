"""
Unit conversions, written once.  Messages and cores are SI (m^3/s, Pa, s);
people and parameter names use uL/s (and the Fluigent SDK uL/min).
"""

from __future__ import annotations

#: m^3/s in one uL/s (1 uL = 1e-9 m^3)
M3_S_PER_UL_S = 1.0e-9
#: uL/s in one m^3/s
UL_S_PER_M3_S = 1.0e9
#: m^3/s in one uL/min
M3_S_PER_UL_MIN = M3_S_PER_UL_S / 60.0
#: Pa in one kPa (plots and reports show pressures in kPa)
PA_PER_KPA = 1.0e3
#: nanoseconds in one second (ROS stamps, bag log times)
NS_PER_S = 1_000_000_000


def ul_s_to_m3_s(value):
    """uL/s -> m^3/s (a scalar or a numpy array)."""
    return value * M3_S_PER_UL_S


def m3_s_to_ul_s(value):
    """m^3/s -> uL/s (a scalar or a numpy array)."""
    return value * UL_S_PER_M3_S


def ns_to_s(ns: int) -> float:
    """Integer nanoseconds -> float seconds."""
    return ns * 1e-9


def s_to_ns(seconds: float) -> int:
    """Float seconds -> integer nanoseconds (rounded to the nearest)."""
    return int(round(seconds * NS_PER_S))
