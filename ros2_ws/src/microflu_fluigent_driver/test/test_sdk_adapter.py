"""
The SDK adapter against the fake SDK: the unit edge both ways, error codes
returned (not raised), NaN, the hardware counter, install help; and the fake
itself against the real wrapper's signatures (fgt-SDK 23.0.0).
"""

import inspect
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from fluigent_testing import fake_sdk, rig  # the fake, first on sys.path (conftest.py)
from microflu_fluigent_driver import sdk_adapter as sa

BENCH_FILE = Path(__file__).resolve().parents[4] / "config" / "bench.yaml"


class Clock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


@pytest.fixture
def clock():
    c = Clock()
    rig.clock = c
    rig.reset()
    rig.refresh_s = 0.0
    yield c
    rig.clock = __import__("time").monotonic
    rig.reset()


@pytest.fixture
def adapter(clock):
    rig.add_instrument("LineUP", 1001, pressure_channels=3, sensor_channels=3,
                       pressure_max_mbar=2000.0)
    a = sa.FluigentAdapter(fake_sdk)
    assert a.init(None) == sa.OK
    assert a.use_edge_units([0, 1, 2], [0, 1, 2]) == []
    return a


# the real wrapper's public signatures (Python/Fluigent/SDK/__init__.py, 23.0.0)
REAL_SIGNATURES = {
    "fgt_init": ["instruments"],
    "fgt_close": [],
    "fgt_detect": [],
    "fgt_create_simulated_instr": ["instr_type", "serial", "version", "config"],
    "fgt_remove_simulated_instr": ["instr_type", "serial"],
    "fgt_get_pressureChannelsInfo": ["get_error"],
    "fgt_get_sensorChannelsInfo": ["get_error"],
    "fgt_get_pressureChannelCount": ["get_error"],
    "fgt_get_sensorChannelCount": ["get_error"],
    "fgt_set_sessionPressureUnit": ["unit"],
    "fgt_get_pressureUnit": ["pressure_index", "get_error"],
    "fgt_set_sensorUnit": ["sensor_index", "unit"],
    "fgt_get_sensorUnit": ["sensor_index", "get_error"],
    "fgt_set_pressure": ["pressure_index", "pressure"],
    "fgt_get_pressure": ["pressure_index", "include_timestamp", "get_error"],
    "fgt_get_sensorValue": ["sensor_index", "include_timestamp", "get_error"],
    "fgt_get_pressureRange": ["pressure_index", "get_error"],
    "fgt_set_pressureLimit": ["pressure_index", "p_lim_min", "p_lim_max"],
}


@pytest.mark.parametrize("name, params", sorted(REAL_SIGNATURES.items()))
def test_fake_has_the_real_signatures(name, params):
    sig = inspect.signature(getattr(fake_sdk, name))
    assert list(sig.parameters) == params
    for p in ("include_timestamp", "get_error"):
        if p in sig.parameters:
            assert sig.parameters[p].default is False


def test_fake_enums_behave_like_the_real_ones():
    assert str(fake_sdk.fgt_ERROR(9)) == "Overpressure"
    assert fake_sdk.fgt_ERROR.USB_error == 1 and int(fake_sdk.fgt_ERROR.No_instr_found) == 11
    assert str(fake_sdk.fgt_INSTRUMENT_TYPE.LineUP) == "LineUP"
    with pytest.raises(ValueError, match="Invalid enum value"):
        fake_sdk.fgt_ERROR(99)


def test_missing_sdk_gives_install_instructions():
    with pytest.raises(sa.SdkNotInstalled) as info:
        sa.load_sdk("Fluigent_not_installed_here.SDK")
    msg = str(info.value)
    for needle in ("github.com/Fluigent/fgt-SDK/releases", "pip install",
                   "fluigent_sdk-<version>.zip", "setuptools<81", "not on PyPI", "udev"):
        assert needle in msg
    assert isinstance(info.value, ValueError)  # run_node prints it and exits 2


@pytest.mark.parametrize("p_pa", [0.0, 12345.6, 99999.0, 150000.0])
def test_pressure_set_in_pa_reaches_the_sdk_in_mbar_and_reads_back(adapter, p_pa):
    assert adapter.set_pressure_pa(1, p_pa) == sa.OK
    ch = rig.pressure_channels[1]
    assert ch.set_mbar == pytest.approx(p_pa / 100.0, rel=1e-6)  # float32 on the wire
    r = adapter.read_pressure_pa(1)
    assert r.code == sa.OK
    assert r.value == pytest.approx(p_pa, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("ul_min", [0.0, 60.0, 180.0, -12.5])
def test_flow_in_ul_min_reads_as_m3_s(adapter, ul_min):
    rig.set_sensor_value(2, ul_min)
    r = adapter.read_flow_m3_s(2)
    assert r.code == sa.OK
    assert r.value == pytest.approx(ul_min * 1e-9 / 60.0, rel=1e-6, abs=1e-30)


def test_edge_units_are_forced_back_to_mbar_and_ul_min(clock):
    rig.add_instrument("MFCS_EZ", 77, pressure_channels=2, sensor_channels=1)
    fake_sdk.fgt_init()
    fake_sdk.fgt_set_sessionPressureUnit("psi")
    fake_sdk.fgt_set_sensorUnit(0, "ul/h")
    a = sa.FluigentAdapter(fake_sdk)
    assert a.use_edge_units([0, 1], [0]) == []
    assert fake_sdk.fgt_get_pressureUnit(0) == "mbar"
    a.set_pressure_pa(0, 5000.0)
    assert rig.pressure_channels[0].set_mbar == pytest.approx(50.0)


def test_limits_and_range_in_pa(adapter):
    assert adapter.set_pressure_limit_pa(0, 0.0, 150e3) == sa.OK
    assert rig.pressure_channels[0].limit_hi_mbar == pytest.approx(1500.0)
    code, lo, hi = adapter.pressure_range_pa(0)
    assert (code, lo, hi) == (sa.OK, 0.0, pytest.approx(200e3))


def test_usb_loss_comes_back_as_codes_and_nan_never_raised(adapter, caplog):
    rig.unplug()
    with caplog.at_level(logging.WARNING):
        assert adapter.set_pressure_pa(0, 1000.0) == sa.USB_ERROR
        r = adapter.read_flow_m3_s(0)
    assert r.code == sa.USB_ERROR and math.isnan(r.value)
    assert adapter.error_name(r.code) == "USB_error"
    assert "USB error" in caplog.text  # the SDK logs, it does not raise
    assert adapter.detect() == []


def test_reads_without_an_instrument_are_nan(clock):
    a = sa.FluigentAdapter(fake_sdk)
    assert a.init(None) == 11  # No_instr_found
    assert a.error_name(11) == "No_instr_found"
    r = a.read_pressure_pa(0)
    assert r.code == 3 and math.isnan(r.value)  # No_module_at_index
    assert a.error_name(3) == "No_module_at_index"


def test_injected_nan_with_code_ok_is_still_nan(adapter):
    rig.inject_nan("fgt_get_sensorValue", channel=0, count=1)
    r = adapter.read_flow_m3_s(0)
    assert r.code == sa.OK and math.isnan(r.value)
    assert math.isfinite(adapter.read_flow_m3_s(0).value)  # count exhausted


@pytest.mark.parametrize("code, name", [(9, "Overpressure"), (10, "Underpressure"),
                                        (14, "Calibrating"), (6, "Master_error")])
def test_error_codes_are_named(adapter, code, name):
    rig.inject("fgt_get_pressure", code, channel=2)
    r = adapter.read_pressure_pa(2)
    assert r.code == code and math.isnan(r.value)
    assert adapter.error_name(code) == name


def test_hardware_counter_is_16_bit_ms_and_wraps(adapter, clock):
    rig.counter_start_ms = 65530
    stamps = []
    for _ in range(5):
        stamps.append(adapter.read_flow_m3_s(0).counter_ms)
        clock.t += 0.004
    assert stamps == [(65530 + 4 * k) % 65536 for k in range(5)]
    assert stamps[2] < stamps[1]  # wrapped


def test_simulated_instruments_by_type_name(clock):
    a = sa.FluigentAdapter(fake_sdk)
    assert a.create_simulated("MFCS_EZ", 4321, 0, [4, 0]) == sa.OK
    assert a.detect() == [(4321, "MFCS_EZ")]
    with pytest.raises(ValueError, match="unknown Fluigent instrument type 'Nope'"):
        a.create_simulated("Nope", 1, 0, [])
    a.init(None)
    code, chans = a.pressure_channels()
    assert code == sa.OK and [c.index for c in chans] == [0, 1, 2, 3]
    assert "MFCS_EZ SN 4321" in chans[0].describe()


def test_plant_backed_fake_returns_the_model_flows(clock):
    from microflu_plant.bench import load_bench
    from microflu_plant.simplified_model import SimplifiedModel
    bench = load_bench(BENCH_FILE)
    rig.add_instrument("LineUP", 1001)
    rig.attach_plant(bench, noise_std_m3_s=0.0)
    a = sa.FluigentAdapter(fake_sdk)
    a.init(None)
    a.use_edge_units([0, 1, 2], [0, 1, 2])
    u = np.array([10e3, 8e3, 6e3])
    for k in range(3):
        a.set_pressure_pa(k, u[k])
    clock.t += 10.0
    q = np.array([a.read_flow_m3_s(k).value for k in range(3)])
    p = np.array([a.read_pressure_pa(k).value for k in range(3)])
    np.testing.assert_allclose(q, SimplifiedModel(bench).dc_gain() @ u, rtol=0.01)
    np.testing.assert_allclose(p, u, rtol=1e-4)


# ----------------------------------------------------------------- units
@pytest.mark.parametrize("pa, mbar", [(0.0, 0.0), (100.0, 1.0), (150e3, 1500.0),
                                      (-2.5e3, -25.0)])
def test_pressure_units_both_ways(pa, mbar):
    assert sa.pa_to_mbar(pa) == pytest.approx(mbar, rel=1e-15)
    assert sa.mbar_to_pa(mbar) == pytest.approx(pa, rel=1e-15)


@pytest.mark.parametrize("m3_s, ul_min", [(1e-9, 60.0), (3e-9, 180.0), (0.0, 0.0),
                                          (-1.0 / 6e10, -1.0)])
def test_flow_units_both_ways(m3_s, ul_min):
    # 1 uL/s = 1e-9 m^3/s = 60 uL/min
    assert sa.m3_s_to_ul_min(m3_s) == pytest.approx(ul_min, rel=1e-12)
    assert sa.ul_min_to_m3_s(ul_min) == pytest.approx(m3_s, rel=1e-12)
