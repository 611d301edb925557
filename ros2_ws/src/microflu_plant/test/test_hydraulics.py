"""Lumped elements against hand-computed values for the reference bench."""

import math
from pathlib import Path

import pytest
from microflu_plant.bench import load_bench
from microflu_plant.hydraulics import (circular_resistance, compressibility, inertance,
                                       lumped_elements, rectangular_resistance)

BENCH_FILE = Path(__file__).resolve().parents[4] / "config" / "bench.yaml"
MU, RHO, E = 2.6e-3, 1066.0, 2.5e9


@pytest.fixture(scope="module")
def lumped():
    return lumped_elements(load_bench(BENCH_FILE))


def _rect_by_hand(length, h, w, terms=20000):
    s = 0.0
    for j in range(terms):
        n = 2 * j + 1
        s += math.tanh(n * math.pi * w / (2 * h)) / n**5
    return 12 * MU * length / (h**3 * w) / (1 - 192 * h / (math.pi**5 * w) * s)


def test_line_elements_match_hand_values(lumped):
    r, length = 2.5e-4, 0.40
    area = math.pi * r**2
    assert lumped.r_line[0] == pytest.approx(8 * MU * length / (math.pi * r**4), rel=1e-9)
    assert lumped.l_line[0] == pytest.approx(RHO * length / area, rel=1e-9)
    assert lumped.c_line[0] == pytest.approx((area * length + 1.0e-9) / E, rel=1e-9)
    # 6.78e11 Pa s/m^3 by hand: 8 * 2.6e-3 * 0.4 / (pi * 3.90625e-15)
    assert lumped.r_line[0] == pytest.approx(6.7797459278e11, rel=1e-9)


@pytest.mark.parametrize("index, h, w", [(0, 1.0e-4, 2.0e-4), (1, 1.0e-4, 1.0e-4),
                                         (2, 1.0e-4, 2.0e-4)])
def test_chip_inlets_match_hand_values(lumped, index, h, w):
    length = 5.0e-3
    assert lumped.r_chip[index] == pytest.approx(_rect_by_hand(length, h, w), rel=1e-9)
    assert lumped.l_chip[index] == pytest.approx(RHO * length / (h * w), rel=1e-9)


def test_outlet_and_chip_compressibility(lumped):
    assert lumped.r_out == pytest.approx(_rect_by_hand(5.0e-3, 1.0e-4, 4.0e-4), rel=1e-9)
    chip_volume = 5.0e-3 * 1.0e-4 * (2.0e-4 + 1.0e-4 + 2.0e-4 + 4.0e-4)
    assert lumped.c_chip == pytest.approx(chip_volume / E, rel=1e-9)


def test_square_channel_known_factor():
    # for a square duct the bracket is 1 - 0.6302..., i.e. R = 28.454 mu l / h^4
    h = 1.0e-4
    assert rectangular_resistance(MU, 1.0, h, h) == pytest.approx(28.4545 * MU / h**4, rel=1e-4)


@pytest.mark.parametrize("aspect", [1e2, 1e3, 1e4])
def test_rectangular_tends_to_parallel_plates(aspect):
    h, length = 1.0e-5, 1.0e-2
    w = aspect * h
    plates = 12 * MU * length / (h**3 * w)
    r = rectangular_resistance(MU, length, h, w)
    # first-order correction is 0.630 h / w
    assert r / plates - 1 == pytest.approx(0.630 / aspect, rel=0.05)
    assert r > plates


def test_formula_inputs_are_checked():
    with pytest.raises(ValueError, match="height <= width"):
        rectangular_resistance(MU, 1.0, 2.0e-4, 1.0e-4)
    with pytest.raises(ValueError, match="positive"):
        circular_resistance(MU, 1.0, 0.0)
    with pytest.raises(ValueError, match="positive"):
        inertance(RHO, -1.0, 1.0)
    with pytest.raises(ValueError, match="bulk modulus"):
        compressibility(1.0, 0.0)
