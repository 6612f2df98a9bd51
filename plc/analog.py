"""EM AE04 analog input in current mode, and linear calibrations raw <-> engineering unit.

The S7-200 SMART analog module converts a current to a raw INT:

* range ``"0-20"``: 0 mA -> 0, 20 mA -> 27648;
* range ``"4-20"``: 4 mA -> 0, 20 mA -> 27648; below 4 mA the value goes negative down to the
  undershoot limit -4864 (1.185 mA); a smaller current is a wire break;
* above 20 mA the value overshoots up to 32511; beyond that, and on a wire break, the module
  reports 32767 (overflow / wire break / no valid value).

In current mode the resolution is 11 bits + sign: the converter's steps are 16 counts wide
(32768 / 2048), so raw values are multiples of 16 (truncated toward zero).

The paper's sensors (4-20 mA over 120-280 mm) are read in the 0-20 mA range: raw 5530 is 4 mA
and 27648 is 20 mA, which is what formula (1) ``d_cm = 0.0007239 * raw + 8.005`` fits.
"""

from __future__ import annotations

__all__ = ["RAW_NOMINAL", "RAW_OVERSHOOT", "RAW_UNDERSHOOT", "RAW_OVERFLOW", "RAW_STEP",
           "VALID", "OVERSHOOT", "BELOW_RANGE", "OVERFLOW", "STATUS_NAMES",
           "ma_to_raw", "raw_to_ma", "raw_status", "LinearCalibration", "AnalogRangeError"]

RAW_NOMINAL = 27648      # 20 mA
RAW_OVERSHOOT = 32511    # last valid overshoot value
RAW_UNDERSHOOT = -4864   # last valid undershoot value (4-20 mA range only)
RAW_OVERFLOW = 32767     # overflow / wire break / no valid value
RAW_STEP = 16            # 11 bits + sign in current mode

# status codes (an ST programmer would keep them as INT constants)
VALID = 0         # inside the nominal range
OVERSHOOT = 1     # above 20 mA but still a measured value
BELOW_RANGE = 2   # below the range's start (4-20 mA: below 4 mA; at 0 mA a broken wire)
OVERFLOW = 3      # 32767: overflow, wire break or no value
STATUS_NAMES = {VALID: "valid", OVERSHOOT: "overshoot", BELOW_RANGE: "below range",
                OVERFLOW: "overflow / wire break"}

_RANGES = {"0-20": 0.0, "4-20": 4.0}


class AnalogRangeError(ValueError):
    """An unknown measuring range or a value the module cannot produce."""


def _zero_ma(range_: str) -> float:
    try:
        return _RANGES[range_]
    except KeyError:
        raise AnalogRangeError(f"unknown current range {range_!r}; use '0-20' or '4-20'") from None


def ma_to_raw(ma: float, range_: str = "0-20") -> int:
    """The raw INT the EM AE04 reports for a loop current of ``ma`` milliamperes."""
    zero = _zero_ma(range_)
    if ma != ma:  # NaN: nothing to convert, the module reports no valid value
        return RAW_OVERFLOW
    span = 20.0 - zero
    raw = (ma - zero) / span * RAW_NOMINAL
    if raw > RAW_OVERSHOOT:
        return RAW_OVERFLOW
    if zero > 0.0:
        if raw < RAW_UNDERSHOOT:
            return RAW_OVERFLOW  # wire break in 4-20 mA
    elif raw < 0.0:
        raw = 0.0  # 0-20 mA cannot go below 0 mA
    return int(raw / RAW_STEP) * RAW_STEP


def raw_to_ma(raw: int, range_: str = "0-20") -> float:
    """The loop current of a raw value; raises AnalogRangeError for 32767 (no value)."""
    zero = _zero_ma(range_)
    if raw == RAW_OVERFLOW:
        raise AnalogRangeError("raw 32767: overflow / wire break, there is no current value")
    if not -32768 <= raw <= 32767:
        raise AnalogRangeError(f"raw value {raw} is not an INT")
    return zero + raw / RAW_NOMINAL * (20.0 - zero)


def raw_status(raw: int, range_: str = "0-20") -> int:
    """VALID, OVERSHOOT, BELOW_RANGE or OVERFLOW for a raw value. In the 4-20 mA range a
    current under 4 mA (a failing loop) reads BELOW_RANGE and a broken wire reads OVERFLOW."""
    _zero_ma(range_)
    if raw >= RAW_OVERFLOW:
        return OVERFLOW
    if raw > RAW_NOMINAL:
        return OVERSHOOT
    if raw < 0:
        return BELOW_RANGE
    return VALID


class LinearCalibration:
    """``eng = slope * raw + intercept``, the form of the paper's formulas (1) and (2): a
    host-side calibration (fitting, docs, the simulator); in the programs the two words of the
    parameter block become ``slope`` and ``intercept`` REALs (plc/soybean_program.py)."""

    __slots__ = ("slope", "intercept", "unit")

    def __init__(self, slope: float, intercept: float, unit: str = "cm") -> None:
        if not slope or slope != slope:
            raise AnalogRangeError(f"calibration slope must be a non-zero number, got {slope!r}")
        self.slope = float(slope)
        self.intercept = float(intercept)
        self.unit = unit

    def to_eng(self, raw: int) -> float:
        return self.slope * raw + self.intercept

    def to_raw(self, eng: float) -> float:
        return (eng - self.intercept) / self.slope

    def __repr__(self) -> str:
        return f"LinearCalibration(slope={self.slope!r}, intercept={self.intercept!r}, unit={self.unit!r})"
