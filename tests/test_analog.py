"""EM AE04 current input and linear calibrations."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from plc.analog import (BELOW_RANGE, OVERFLOW, OVERSHOOT, RAW_NOMINAL, RAW_OVERFLOW,
                        RAW_OVERSHOOT, RAW_STEP, VALID, AnalogRangeError, LinearCalibration,
                        ma_to_raw, raw_status, raw_to_ma)


def test_nominal_points():
    assert ma_to_raw(0.0, "0-20") == 0
    assert ma_to_raw(20.0, "0-20") == RAW_NOMINAL
    assert ma_to_raw(4.0, "4-20") == 0
    assert ma_to_raw(20.0, "4-20") == RAW_NOMINAL
    # the paper's reading: 4 mA in the 0-20 mA range is raw 5530 (to the 16-count step)
    assert abs(ma_to_raw(4.0, "0-20") - 5530) < RAW_STEP


def test_overshoot_then_overflow():
    assert raw_status(ma_to_raw(23.0, "0-20")) == OVERSHOOT
    assert ma_to_raw(23.6, "0-20") == RAW_OVERFLOW
    assert raw_status(RAW_OVERFLOW) == OVERFLOW
    assert ma_to_raw(22.9, "4-20") == RAW_OVERFLOW


def test_4_20_below_range_and_wire_break():
    raw = ma_to_raw(3.0, "4-20")
    assert raw < 0 and raw_status(raw, "4-20") == BELOW_RANGE
    assert ma_to_raw(0.0, "4-20") == RAW_OVERFLOW  # broken wire: no valid value
    assert ma_to_raw(float("nan")) == RAW_OVERFLOW


def test_0_20_clamps_at_zero():
    assert ma_to_raw(-1.0, "0-20") == 0


@given(st.sampled_from(["0-20", "4-20"]), st.floats(0.0, 23.4))
def test_raw_is_quantised_to_11_bits(range_, ma):
    raw = ma_to_raw(ma, range_)
    if raw != RAW_OVERFLOW:
        assert raw % RAW_STEP == 0
        assert raw <= RAW_OVERSHOOT


@given(st.sampled_from(["0-20", "4-20"]), st.floats(4.0, 22.5))
def test_round_trip_within_one_step(range_, ma):
    raw = ma_to_raw(ma, range_)
    assert raw_status(raw, range_) in (VALID, OVERSHOOT)
    span = 20.0 - (0.0 if range_ == "0-20" else 4.0)
    step_ma = RAW_STEP / RAW_NOMINAL * span
    assert -1e-9 <= ma - raw_to_ma(raw, range_) < step_ma + 1e-9


def test_raw_to_ma_refuses_overflow_and_non_int():
    with pytest.raises(AnalogRangeError, match="wire break"):
        raw_to_ma(RAW_OVERFLOW)
    with pytest.raises(AnalogRangeError, match="not an INT"):
        raw_to_ma(40000)


@pytest.mark.parametrize("fn", [lambda: ma_to_raw(4.0, "2-10"), lambda: raw_to_ma(0, "0-10V"),
                                lambda: raw_status(0, "1-5")])
def test_unknown_range_is_named(fn):
    with pytest.raises(AnalogRangeError, match="unknown current range"):
        fn()


def test_paper_calibration_formula_1():
    laser = LinearCalibration(0.0007239, 8.005)
    assert laser.to_eng(5530) == pytest.approx(12.0, abs=0.01)
    assert laser.to_eng(27648) == pytest.approx(28.0, abs=0.02)


@given(st.floats(-1.0, 1.0).filter(lambda s: abs(s) > 1e-9), st.floats(-100, 100),
       st.integers(-32768, 32767))
def test_calibration_round_trip(slope, intercept, raw):
    cal = LinearCalibration(slope, intercept)
    assert math.isclose(cal.to_raw(cal.to_eng(raw)), raw, rel_tol=1e-6, abs_tol=1e-3)


@pytest.mark.parametrize("bad", [0.0, float("nan")])
def test_calibration_refuses_zero_slope(bad):
    with pytest.raises(AnalogRangeError, match="slope"):
        LinearCalibration(bad, 1.0)


def test_raw_to_ma_takes_every_int_and_refuses_the_rest():
    assert raw_to_ma(-32768, "4-20") == pytest.approx(4.0 - 32768 / RAW_NOMINAL * 16.0)
    assert raw_to_ma(32766) == pytest.approx(32766 / RAW_NOMINAL * 20.0)
    for bad in (-32769, 32768, 40000):
        with pytest.raises(AnalogRangeError, match=f"raw value {bad} is not an INT"):
            raw_to_ma(bad)
    with pytest.raises(AnalogRangeError, match="raw 32767: overflow / wire break"):
        raw_to_ma(RAW_OVERFLOW)


def test_20_ma_is_still_valid_and_one_count_more_overshoots():
    assert raw_status(RAW_NOMINAL) == VALID and raw_status(0) == VALID
    assert raw_status(RAW_NOMINAL + 1) == OVERSHOOT and raw_status(-1) == BELOW_RANGE
    assert raw_status(RAW_OVERSHOOT) == OVERSHOOT and raw_status(RAW_OVERFLOW - 1) == OVERSHOOT


def test_calibration_keeps_its_unit():
    cal = LinearCalibration(0.0007239, 8.005)
    assert cal.unit == "cm"
    assert repr(cal) == "LinearCalibration(slope=0.0007239, intercept=8.005, unit='cm')"
    assert LinearCalibration(1.0, 0.0, unit="mm").unit == "mm"
