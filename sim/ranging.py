"""Laser and ultrasonic ranging sensors with 4-20 mA outputs, and the EM AE04 that reads them.

The laser (BL-200NMZ, sec. 2.1.1): range 120-280 mm, visible beam 0.5 mm wide, a new measurement
every 4 ms (no averaging), each one on the output 1.5 ms after it was taken (response time) and
held until the next; "out of range" when nothing is in range, which this model puts on the loop
as ``out_of_range_ma`` (21 mA, above the 20 mA of 280 mm, so the PLC reads it beyond d_max).
Its transfer law is chosen so that the paper's calibration, formula (1), is what a fit of its
output recovers.

The ultrasonic sensor (UT 12-370-A-IL4) sees the nearest surface anywhere in a wide cone, so a
stem shows as a long plateau whose length says nothing about its diameter (sec. 3.1,
Figure 16); its law is formula (2).

The EM AE04 (sec. 2.2; analog filter off, 400 Hz) converts every 2.5 ms; the PLC reads the last
conversion. Conversion, quantisation and overflow are ``plc.analog.ma_to_raw``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from plc.analog import ma_to_raw
from sim.plants import Stem

__all__ = ["LaserSpec", "UltrasonicSpec", "RangingSensor", "AnalogChannel", "FAULTS"]

FAULTS = (None, "wire_break", "stuck", "overflow")


@dataclass(frozen=True)
class LaserSpec:
    range_min_mm: float = 120.0
    range_max_mm: float = 280.0
    beam_mm: float = 0.5
    # a stem is measured while any of the beam touches it: over its diameter + beam_mm
    # + 2 x fringe_mm of travel (fringe_mm widens the beam for a receiver that triggers on
    # the spot's tails)
    fringe_mm: float = 0.0
    response_ms: float = 1.5
    sample_ms: float = 4.0
    noise_sd_mm: float = 0.15
    out_of_range_ma: float = 21.0
    # transfer law: raw(0-20 mA range) = (d_cm - intercept) / slope  (formula (1))
    law_slope_cm_per_count: float = 0.0007239
    law_intercept_cm: float = 8.005
    cone_half_angle_deg: float = 0.0   # a beam, not a cone
    outlier_share: float = 0.04        # calibration: readings spoiled by "poor operation"
    outlier_mm: float = 4.0


@dataclass(frozen=True)
class UltrasonicSpec(LaserSpec):
    range_min_mm: float = 30.0
    range_max_mm: float = 400.0
    beam_mm: float = 0.0
    fringe_mm: float = 0.0
    response_ms: float = 25.0
    sample_ms: float = 20.0
    noise_sd_mm: float = 1.2
    out_of_range_ma: float = 21.0
    law_slope_cm_per_count: float = 0.00156   # formula (2)
    law_intercept_cm: float = -3.648
    cone_half_angle_deg: float = 6.0
    outlier_share: float = 0.05
    outlier_mm: float = 12.0


class RangingSensor:
    """One ranging sensor looking across the belt at ``beam_height_mm``.

    ``travel_mm(t_ms)`` gives the belt travel at a time; objects cross the beam when the travel
    equals their position. The noise of measurement j is fixed by the seed and j alone, so any
    pattern of reads sees the same trace.
    """

    def __init__(self, spec: LaserSpec, beam_height_mm: float, objects: Sequence[Stem],
                 travel_mm: Callable[[float], float], rng: np.random.Generator) -> None:
        self.spec = spec
        self.beam_height_mm = beam_height_mm
        self.travel_mm = travel_mm
        self.phase_ms = float(rng.uniform(0.0, spec.sample_ms))
        self._noise_seed = int(rng.integers(0, 2**63 - 1))
        self._chunks: dict[int, np.ndarray] = {}
        self._last_j = None
        self._last_ma = spec.out_of_range_ma
        self.fault: str | None = None
        self._stuck_ma: float | None = None
        self.target_mm: float | None = None   # a flat calibration target across the beam
        self._build(objects)

    # -- geometry -----------------------------------------------------------------------------
    def _build(self, objects: Sequence[Stem]) -> None:
        hb = self.beam_height_mm
        fps = []  # (lo, hi, distance, centre, radius)
        for o in objects:
            if o.height_mm >= hb:
                d = o.diameter_at(hb)
                c = o.centre_at(hb)
                fps.append((c - d / 2, c + d / 2, o.lateral_at(hb), c, d / 2))
            for lf in o.leaves:
                if lf.h_lo_mm <= hb <= lf.h_hi_mm:
                    fps.append((o.x_mm + lf.x_lo_mm, o.x_mm + lf.x_hi_mm,
                                o.lateral_mm + lf.lateral_mm, None, 0.0))
        fps.sort()
        self._fps = fps
        self._los = [f[0] for f in fps]
        self._max_w = max((f[1] - f[0] for f in fps), default=0.0)

    def distance_at_travel(self, x_mm: float) -> float | None:
        """Nearest surface on the beam (or in the cone) at belt travel ``x_mm``, noise-free;
        None when nothing is there."""
        if self.target_mm is not None:
            return self.target_mm
        half = self.spec.beam_mm / 2 + self.spec.fringe_mm
        cone = math.tan(math.radians(self.spec.cone_half_angle_deg))
        reach = half + cone * self.spec.range_max_mm
        i0 = bisect.bisect_left(self._los, x_mm - self._max_w - reach)
        i1 = bisect.bisect_right(self._los, x_mm + reach)
        best = None
        for lo, hi, lat, c, r in self._fps[i0:i1]:
            if c is not None:
                surface = lat - r
                w = half + cone * surface
                y = abs(x_mm - c)
                if y > r + w:
                    continue
                yy = max(0.0, y - w)
                d = lat - math.sqrt(max(r * r - yy * yy, 0.0))
            else:
                w = half + cone * lat
                if x_mm < lo - w or x_mm > hi + w:
                    continue
                d = lat
            if best is None or d < best:
                best = d
        return best

    # -- electrical output ----------------------------------------------------------------------
    def _noise(self, j: int) -> float:
        k, i = divmod(j, 1024)
        chunk = self._chunks.get(k)
        if chunk is None:
            rng = np.random.default_rng([self._noise_seed, k])
            chunk = np.empty((1024, 3))
            chunk[:, 0] = rng.standard_normal(1024)
            chunk[:, 1] = rng.random(1024)
            chunk[:, 2] = rng.standard_normal(1024)
            if len(self._chunks) > 4:
                self._chunks.clear()
            self._chunks[k] = chunk
        return chunk[i]

    def ma_for_distance(self, d_mm: float | None) -> float:
        s = self.spec
        if d_mm is None or not s.range_min_mm <= d_mm <= s.range_max_mm:
            return s.out_of_range_ma
        raw = (d_mm / 10.0 - s.law_intercept_cm) / s.law_slope_cm_per_count
        return raw * 20.0 / 27648.0

    def measure(self, j: int) -> float:
        """Loop current of measurement j, taken at time phase + j * sample_ms."""
        s = self.spec
        t = self.phase_ms + j * s.sample_ms
        d = self.distance_at_travel(self.travel_mm(t))
        if d is not None:
            z = self._noise(j)
            d = d + s.noise_sd_mm * float(z[0])
            if self.target_mm is not None and z[1] < s.outlier_share:
                d += s.outlier_mm * (1.0 if z[2] > 0 else -1.0)
        return self.ma_for_distance(d)

    def output_ma(self, t_ms: float) -> float:
        """The current on the loop at ``t_ms``: the last measurement whose response time has
        passed, held until the next one."""
        if self.fault == "wire_break":
            return 0.0
        if self.fault == "overflow":
            return 24.0
        if self.fault == "stuck":
            if self._stuck_ma is None:
                self._stuck_ma = self._last_ma
            return self._stuck_ma
        self._stuck_ma = None
        s = self.spec
        j = math.floor((t_ms - s.response_ms - self.phase_ms) / s.sample_ms)
        if j < 0:
            self._last_ma = s.out_of_range_ma
        elif j != self._last_j:
            self._last_j = j
            self._last_ma = self.measure(j)
        return self._last_ma


class AnalogChannel:
    """One EM AE04 current channel in the 0-20 mA range: a conversion every ``period_ms``
    (400 Hz, analog filter off), the PLC reading the latest one."""

    def __init__(self, sensor: RangingSensor, rng: np.random.Generator,
                 period_ms: float = 2.5, range_: str = "0-20") -> None:
        self.sensor = sensor
        self.period_ms = period_ms
        self.range_ = range_
        self.phase_ms = float(rng.uniform(0.0, period_ms))
        self._last_k = None
        self._last_raw = 0

    def raw(self, t_ms: float) -> int:
        k = math.floor((t_ms - self.phase_ms) / self.period_ms)
        if k != self._last_k or self.sensor.fault is not None:
            self._last_k = k
            self._last_raw = ma_to_raw(self.sensor.output_ma(self.phase_ms + k * self.period_ms),
                                       self.range_)
        return self._last_raw
