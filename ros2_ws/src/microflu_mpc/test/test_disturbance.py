"""Output-disturbance filter: the first-order recursion against its closed form."""

import math

import numpy as np
import pytest

from microflu_mpc.disturbance import OutputDisturbanceFilter


def test_constant_residual_converges_like_the_closed_form():
    f = OutputDisturbanceFilter(2)
    bias = np.array([2e-10, -1e-10])
    dt, tau = 0.1, 0.5
    lam = 1.0 - math.exp(-dt / tau)
    y_model = np.array([1e-9, 3e-9])
    for k in range(1, 40):
        d = f.update(y_model + bias, y_model, dt=dt, tau=tau)
        np.testing.assert_allclose(d, bias * (1 - (1 - lam) ** k), rtol=1e-12, atol=1e-30)
    assert f.gain(dt, tau) == lam


def test_tau_equal_to_the_sample_time_reaches_the_residual():
    """l = 1 - 1/e: after a few steps d is the residual to rounding."""
    f = OutputDisturbanceFilter(1)
    for _ in range(60):
        d = f.update(np.array([5.0]), np.array([2.0]), dt=0.1, tau=0.1)
    assert d[0] == pytest.approx(3.0, rel=1e-12)


def test_no_measurement_or_infinite_tau_holds_d():
    f = OutputDisturbanceFilter(1)
    assert f.update(None, np.zeros(1), dt=0.1, tau=1.0) is None
    assert f.update(np.ones(1), np.zeros(1), dt=0.1, tau=math.inf) is None
    d = f.update(np.ones(1), np.zeros(1), dt=0.1, tau=1.0).copy()
    np.testing.assert_array_equal(f.update(None, np.zeros(1), dt=0.1, tau=1.0), d)
    f.reset()
    assert f.value is None


@pytest.mark.parametrize("y_meas", [np.zeros(3), np.array([np.nan, 0.0])])
def test_bad_measurement_raises(y_meas):
    f = OutputDisturbanceFilter(2)
    with pytest.raises(ValueError, match=r"y_meas must be 2 finite measured flows \(m\^3/s\)"):
        f.update(y_meas, np.zeros(2), dt=0.1, tau=1.0)
    assert f.value is None
