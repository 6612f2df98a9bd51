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
conversion (or, with the ``integrating`` model, the module as its manual gives it: a 2.5 ms
integration updated every 0.625 ms; see :class:`AnalogChannel`). Conversion, quantisation and
overflow are ``plc.analog.ma_to_raw``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from plc.analog import ma_to_raw
from sim.plants import Stem

__all__ = ["LaserSpec", "UltrasonicSpec", "RangingSensor", "AnalogChannel", "AI_MODELS",
           "FAULTS"]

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
    # calibration: a repeat spoiled by "poor operation" (the target misplaced)
    outlier_share: float = 0.04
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
        self._blocks: dict[int, list[float]] = {}
        self._last_j = None
        self._last_ma = spec.out_of_range_ma
        self._valid_from = self._valid_to = 0.0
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
        # by place along the row, then distance; a stem before a leaf of the same place (a
        # leaf has no centre: tuples that tie up to it cannot be compared past it)
        fps.sort(key=lambda f: (f[0], f[1], f[2], f[3] is None, f[3] or 0.0, f[4]))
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
    BLOCK = 1024

    def _noise_block(self, k: int) -> np.ndarray:
        """Standard normal noise of measurements k*BLOCK .. (k+1)*BLOCK-1, fixed by the seed
        and k alone."""
        return np.random.default_rng([self._noise_seed, k]).standard_normal(self.BLOCK)

    def ma_for_distance(self, d_mm: float | None) -> float:
        s = self.spec
        if d_mm is None or not s.range_min_mm <= d_mm <= s.range_max_mm:
            return s.out_of_range_ma
        raw = (d_mm / 10.0 - s.law_intercept_cm) / s.law_slope_cm_per_count
        return raw * 20.0 / 27648.0

    def _block(self, k: int) -> np.ndarray:
        """Loop currents of a block of measurements, computed with numpy over the footprints
        the block's travel passes (the same geometry as distance_at_travel)."""
        s = self.spec
        n = self.BLOCK
        j = np.arange(k * n, (k + 1) * n)
        x = np.asarray(self.travel_mm(self.phase_ms + j * s.sample_ms), dtype=float)
        best = np.full(n, np.inf)
        half = s.beam_mm / 2 + s.fringe_mm
        cone = math.tan(math.radians(s.cone_half_angle_deg))
        reach = half + cone * s.range_max_mm
        i0 = bisect.bisect_left(self._los, float(x.min()) - self._max_w - reach)
        i1 = bisect.bisect_right(self._los, float(x.max()) + reach)
        for lo, hi, lat, c, r in self._fps[i0:i1]:
            if c is not None:
                w = half + cone * (lat - r)
                y = np.abs(x - c)
                hit = y <= r + w
                if not hit.any():
                    continue
                yy = np.maximum(0.0, y[hit] - w)
                d = lat - np.sqrt(np.maximum(r * r - yy * yy, 0.0))
            else:
                w = half + cone * lat
                hit = (x >= lo - w) & (x <= hi + w)
                if not hit.any():
                    continue
                d = np.full(int(hit.sum()), lat)
            best[hit] = np.minimum(best[hit], d)
        d = best + s.noise_sd_mm * self._noise_block(k)
        ok = np.isfinite(best) & (d >= s.range_min_mm) & (d <= s.range_max_mm)
        raw = (d / 10.0 - s.law_intercept_cm) / s.law_slope_cm_per_count
        return np.where(ok, raw * 20.0 / 27648.0, s.out_of_range_ma)

    def measure(self, j: int) -> float:
        """Loop current of measurement j, taken at time phase + j * sample_ms."""
        s = self.spec
        if self.target_mm is not None:
            d = self.target_mm + s.noise_sd_mm * float(self._noise_block(j // self.BLOCK)[
                j % self.BLOCK])
            return self.ma_for_distance(d)
        k, i = divmod(j, self.BLOCK)
        block = self._blocks.get(k)
        if block is None:
            if len(self._blocks) > 2:
                self._blocks.clear()
            block = self._blocks[k] = self._block(k).tolist()
        return block[i]

    def output_ma(self, t_ms: float) -> float:
        """The current on the loop at ``t_ms``: the last measurement whose response time has
        passed, held until the next one."""
        if self.fault is not None or self.target_mm is not None:
            self._valid_to = self._valid_from  # no caching across faults and targets
        if self.fault == "wire_break":
            return 0.0
        if self.fault == "overflow":
            return 24.0
        if self.fault == "stuck":
            if self._stuck_ma is None:
                self._stuck_ma = self._last_ma
            return self._stuck_ma
        self._stuck_ma = None
        if self._valid_from <= t_ms < self._valid_to:
            return self._last_ma
        j = self.measurement_at(t_ms)
        if j < 0:
            self._last_ma = self.spec.out_of_range_ma
        elif j != self._last_j:
            self._last_j = j
            self._last_ma = self.measure(j)
        self._valid_from, self._valid_to = self.measurement_span_ms(j)
        return self._last_ma

    def measurement_at(self, t_ms: float) -> int:
        """The index of the measurement on the output at ``t_ms`` (negative before the
        first)."""
        s = self.spec
        return math.floor((t_ms - s.response_ms - self.phase_ms) / s.sample_ms)

    def measurement_span_ms(self, j: int) -> tuple[float, float]:
        """When measurement j is on the output: from its time + response until the next
        one's."""
        s = self.spec
        start = self.phase_ms + j * s.sample_ms + s.response_ms
        return start, start + s.sample_ms


AI_MODELS = ("instant", "integrating")


class AnalogChannel:
    """One EM AE04 current channel in the 0-20 mA range; the PLC reads the latest update.

    Two models of the conversion:

    * ``instant`` (the default, what the experiments are calibrated with): a conversion every
      ``period_ms`` (2.5 ms, the 400 Hz acquisition of sec. 2.2) samples the loop current at one
      instant;
    * ``integrating``: the module as the S7-200 SMART system manual specifies it (table "Sample
      time and update times for the analog inputs"): the rejection frequency sets an integration
      time (400 Hz: 2.5 ms; 50 Hz: 20 ms) and a 4-channel module updates each channel every
      0.625 ms at 400 Hz; each update is the mean loop current over the integration time
      before it. A conversion that straddles the edge of a stem then mixes the stem's current
      with the out-of-range current and reads a distance between the two (which formula (3)'s
      n-test rejects), and a 20 ms window (50 Hz, the paper's first setting, sec. 3.1) smears a
      stem into its surroundings. ``fieldplc experiment soybean-* --ai integrating`` runs the
      experiments with it (docs/results.md gives what it changes).
    """

    def __init__(self, sensor: RangingSensor, rng: np.random.Generator,
                 period_ms: float = 2.5, range_: str = "0-20",
                 integration_ms: float = 0.0) -> None:
        if not period_ms > 0.0 or integration_ms < 0.0:
            raise ValueError(f"AnalogChannel: period_ms {period_ms} must be > 0 and "
                             f"integration_ms {integration_ms} >= 0")
        self.sensor = sensor
        self.period_ms = period_ms
        self.integration_ms = integration_ms
        self.range_ = range_
        self.phase_ms = float(rng.uniform(0.0, period_ms))
        self._last_k = None
        self._last_ma = None
        self._last_raw = 0

    @classmethod
    def for_model(cls, model: str, sensor: RangingSensor, rng: np.random.Generator,
                  range_: str = "0-20") -> "AnalogChannel":
        """The channel of one of :data:`AI_MODELS` at the 400 Hz setting."""
        if model == "instant":
            return cls(sensor, rng, period_ms=2.5, range_=range_)
        if model == "integrating":
            return cls(sensor, rng, period_ms=0.625, range_=range_, integration_ms=2.5)
        raise ValueError(f"analog input model {model!r}: expected one of {', '.join(AI_MODELS)}")

    def mean_ma(self, t_end_ms: float) -> float:
        """The loop current a conversion ending at ``t_end_ms`` reports: the instant value, or
        the mean over the integration window. The sensor's output is constant between its
        updates (measurement + response, held one sample period), so the mean is exact: a sum
        over the pieces the window covers."""
        sensor = self.sensor
        if self.integration_ms <= 0.0 or sensor.fault is not None:
            return sensor.output_ma(t_end_ms)
        total = 0.0
        t = t_end_ms - self.integration_ms
        while t < t_end_ms:
            nxt = min(sensor.measurement_span_ms(sensor.measurement_at(t))[1], t_end_ms)
            if nxt <= t:            # rounding at a piece boundary
                nxt = min(t + 1e-9, t_end_ms)
            # the piece's value, taken inside it (at a boundary rounding could pick its
            # neighbour)
            total += sensor.output_ma(0.5 * (t + nxt)) * (nxt - t)
            t = nxt
        return total / self.integration_ms

    def raw(self, t_ms: float) -> int:
        k = math.floor((t_ms - self.phase_ms) / self.period_ms)
        if k != self._last_k or self.sensor.fault is not None:
            self._last_k = k
            ma = self.mean_ma(self.phase_ms + k * self.period_ms)
            if ma != self._last_ma:
                self._last_ma = ma
                self._last_raw = ma_to_raw(ma, self.range_)
        return self._last_raw
