"""
Lumped hydraulic elements from geometry (the paper's eqs. 1-3, 6).

All functions are SI: lengths in m, viscosity in Pa s, density in kg/m^3,
bulk modulus in Pa; resistances in Pa s/m^3, inertances in Pa s^2/m^3,
compressibilities (hydraulic capacitances) in m^3/Pa.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .bench import Bench, Channel

#: sum over odd n of 1/n^5 = (1 - 2^-5) zeta(5)
_ODD_ZETA5 = (31.0 / 32.0) * 1.0369277551433699263
#: tanh(n pi w / 2h) - 1 ~ -2 exp(-n pi w/h) is below 1e-300 long before n = 199
#: for any h <= w, so these terms plus the closed-form sum are exact in double.
RECT_SERIES_TERMS = 100


def rectangular_resistance(viscosity: float, length: float, height: float,
                           width: float) -> float:
    r"""
    Hydraulic resistance of a rectangular channel, ``h <= w``.

    .. math::

        R = \frac{12 \mu l}{h^3 w}\left[1 - \frac{192 h}{\pi^5 w}
            \sum_{j=0}^{\infty} \frac{\tanh((2j+1)\pi w / 2h)}{(2j+1)^5}
            \right]^{-1}

    Tends to the parallel-plate value ``12 mu l / (h^3 w)`` for ``w >> h``.
    """
    if height <= 0 or width <= 0 or length <= 0 or viscosity <= 0:
        raise ValueError("rectangular_resistance needs positive viscosity, length, "
                         f"height and width, got {viscosity}, {length}, {height}, {width}")
    if height > width:
        raise ValueError(f"rectangular_resistance needs height <= width, got "
                         f"h={height} > w={width}")
    # sum tanh(.)/n^5 = sum 1/n^5 + sum (tanh(.) - 1)/n^5; the first is closed
    # form, the second converges exponentially (a plain truncation of the
    # original series would leave an O(1e-9) relative error for a square duct)
    series = _ODD_ZETA5 + sum(
        (math.tanh((2 * j + 1) * math.pi * width / (2 * height)) - 1.0) / (2 * j + 1) ** 5
        for j in range(RECT_SERIES_TERMS))
    factor = 1.0 - 192.0 * height / (math.pi**5 * width) * series
    return 12.0 * viscosity * length / (height**3 * width) / factor


def circular_resistance(viscosity: float, length: float, radius: float) -> float:
    """Hagen-Poiseuille resistance of a circular tube, ``8 mu l / (pi r^4)``."""
    if radius <= 0 or length <= 0 or viscosity <= 0:
        raise ValueError("circular_resistance needs positive viscosity, length and radius")
    return 8.0 * viscosity * length / (math.pi * radius**4)


def inertance(density: float, length: float, area: float) -> float:
    """Fluid inertance ``rho l / A``."""
    if area <= 0 or length <= 0 or density <= 0:
        raise ValueError("inertance needs positive density, length and area")
    return density * length / area


def compressibility(volume: float, bulk_modulus: float) -> float:
    """Hydraulic capacitance of a liquid volume, ``V / E``."""
    if volume < 0 or bulk_modulus <= 0:
        raise ValueError("compressibility needs volume >= 0 and bulk modulus > 0")
    return volume / bulk_modulus


@dataclass(frozen=True)
class LumpedBench:
    """
    Every lumped element of a bench, per line where it applies.

    Attributes
    ----------
    r_chip, l_chip : resistance and inertance of each chip inlet channel.
    r_line, l_line : of each tube including its flow meter.
    c_line : capacitance of each tube + flow meter volume (chip volume
        neglected, as in the paper's eq. 12).
    r_out, l_out : outlet channel.
    c_chip : capacitance of all chip channels together (eq. 8).

    """

    r_chip: tuple[float, ...]
    l_chip: tuple[float, ...]
    r_line: tuple[float, ...]
    l_line: tuple[float, ...]
    c_line: tuple[float, ...]
    r_out: float
    l_out: float
    c_chip: float

    @property
    def r_total(self) -> tuple[float, ...]:
        """Line + channel resistance of the simplified model (eq. 19)."""
        return tuple(a + b for a, b in zip(self.r_chip, self.r_line))

    @property
    def l_total(self) -> tuple[float, ...]:
        """Line + channel inertance of the simplified model (eq. 19)."""
        return tuple(a + b for a, b in zip(self.l_chip, self.l_line))


def _channel_r(bench: Bench, ch: Channel) -> float:
    return rectangular_resistance(bench.fluid.viscosity_pa_s, ch.length_m, ch.height_m,
                                  ch.width_m)


def lumped_elements(bench: Bench) -> LumpedBench:
    """Compute all lumped elements of ``bench``."""
    mu, rho, e = (bench.fluid.viscosity_pa_s, bench.fluid.density_kg_m3,
                  bench.fluid.bulk_modulus_pa)
    r_chip = tuple(_channel_r(bench, ch) for ch in bench.inlets)
    l_chip = tuple(inertance(rho, ch.length_m, ch.area_m2) for ch in bench.inlets)
    r_line = tuple(circular_resistance(mu, ln.length_m, ln.radius_m)
                   + ln.flowmeter_resistance_pa_s_m3 for ln in bench.lines)
    l_line = tuple(inertance(rho, ln.length_m, ln.area_m2) + ln.flowmeter_inertance_pa_s2_m3
                   for ln in bench.lines)
    c_line = tuple(compressibility(ln.volume_m3 + ln.flowmeter_volume_m3, e)
                   for ln in bench.lines)
    chip_volume = sum(ch.volume_m3 for ch in bench.inlets) + bench.outlet.volume_m3
    return LumpedBench(
        r_chip=r_chip, l_chip=l_chip, r_line=r_line, l_line=l_line, c_line=c_line,
        r_out=_channel_r(bench, bench.outlet),
        l_out=inertance(rho, bench.outlet.length_m, bench.outlet.area_m2),
        c_chip=compressibility(chip_volume, e))
