"""The regulator_model wire contract: encode/decode round trip and refusals."""

import math

import pytest

from microflu_common.regulator_model import (COEFFICIENT_LABEL, RegulatorModel, decode,
                                             encode, is_stable)

NAMES = ["line_1", "line_2", "line_3"]
MODELS = [RegulatorModel(1.0, (0.35, 0.035, 0.001)), RegulatorModel(0.98, (0.25, 0.015)),
          RegulatorModel(1.02, (0.3,))]


def test_round_trip_keeps_orders_and_values():
    dims, data = encode(NAMES, MODELS)
    assert dims == [("line_1,line_2,line_3", 3, 12), (COEFFICIENT_LABEL, 4, 4)]
    assert math.isnan(data[7]) and math.isnan(data[10]) and math.isnan(data[11])
    assert decode(dims, data, NAMES) == MODELS


def test_routh_hurwitz_oracle():
    # 1 + c1 s + c2 s^2 + c3 s^3 with roots -1, -2, -3: (s+1)(s+2)(s+3)/6
    assert is_stable([11 / 6, 6 / 6, 1 / 6])
    # c1 c2 = c3 is the stability boundary (a pair of imaginary roots)
    assert not is_stable([1.0, 1.0, 1.0])
    assert not is_stable([0.3, -0.01])


@pytest.mark.parametrize("mutate, match", [
    (lambda d, x: (d, x[:-1]), "11 values for 3 lines"),
    (lambda d, x: ([("a,b,c", 3, 12), d[1]], x), "for lines 'a,b,c'"),
    (lambda d, x: ([d[0], ("gain,c1", 4, 4)], x), "columns 'gain,c1'"),
    (lambda d, x: (d[:1], x), "1 dimensions"),
    (lambda d, x: (d, [math.inf] + x[1:]), "finite positive DC gain"),
    (lambda d, x: (d, x[:1] + [math.nan, 0.035, 0.001] + x[4:]), "have a gap"),
    (lambda d, x: (d, x[:1] + [0.1, 0.001, 1.0] + x[4:]), "not a stable regulator"),
])
def test_decode_refuses_bad_messages(mutate, match):
    dims, data = encode(NAMES, MODELS)
    dims, data = mutate(dims, data)
    with pytest.raises(ValueError, match=match):
        decode(dims, data, NAMES)


def test_encode_refuses_wrong_count_and_unstable_models():
    with pytest.raises(ValueError, match="2 regulator models for 3 lines"):
        encode(NAMES, MODELS[:2])
    with pytest.raises(ValueError, match="regulator model of 'line_2'.*not a stable"):
        encode(NAMES, [MODELS[0], RegulatorModel(1.0, (0.1, 0.001, 1.0)), MODELS[2]])
