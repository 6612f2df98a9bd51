"""The simulated soybean test bench as one I/O driver.

Conveyor + tacho encoder -> HC0 and I0.0/I0.1; two laser sensors at 70 and 170 mm through the
EM AE04 -> AIW16 / AIW18; Q0.0 -> servo and comb. It implements the runtime's driver interface
(``open``, ``read_inputs``, ``read_interrupt_inputs``, ``write_outputs``,
``write_interrupt_outputs``, ``close``) without
importing the host, and judges afterwards what happened to every plant and weed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sim.comb import CombSpec, ServoComb
from sim.conveyor import Conveyor, TachoEncoder
from sim.plants import LOWER_BEAM_MM, UPPER_BEAM_MM, Stem
from sim.ranging import AnalogChannel, LaserSpec, RangingSensor

__all__ = ["SoybeanBench", "Outcome"]


@dataclass(frozen=True)
class Outcome:
    ident: int
    kind: str
    x_mm: float
    recognised: bool      # a plant decision of the PLC fell on this object
    safe: bool            # plant: the comb was fully open while its stem was in the comb zone
    weeded: bool          # weed: the comb was at most half open when it reached the comb line
    min_opening: float


class SoybeanBench:
    name = "soybean-bench"

    def __init__(self, objects: Sequence[Stem], speed_m_s: float, rng: np.random.Generator,
                 laser: LaserSpec = LaserSpec(), comb: CombSpec = CombSpec(),
                 encoder: TachoEncoder | None = None, start_mm: float = 0.0,
                 lower_beam_mm: float = LOWER_BEAM_MM,
                 upper_beam_mm: float = UPPER_BEAM_MM, ai_model: str = "instant") -> None:
        self.objects = sorted(objects, key=lambda o: o.x_mm)
        self.conveyor = Conveyor(speed_m_s, start_mm=start_mm)
        self.encoder = encoder if encoder is not None else TachoEncoder()
        travel = self.conveyor.travel_mm
        self.lower = RangingSensor(laser, lower_beam_mm, self.objects, travel, rng)
        self.upper = RangingSensor(laser, upper_beam_mm, self.objects, travel, rng)
        self.ch0 = AnalogChannel.for_model(ai_model, self.lower, rng)
        self.ch1 = AnalogChannel.for_model(ai_model, self.upper, rng)
        self.comb = ServoComb(comb)
        self.detections_mm: list[float] = []
        # plants the PLC withdrew after their comb window had opened (the window ran: the comb
        # opened for them all the same, see outcomes)
        self.late_mm: list[float] = []

    # -- driver interface -----------------------------------------------------------------------
    def open(self, image) -> None:
        pass

    def read_interrupt_inputs(self, image, t_ms: int) -> None:
        image.HC[0] = self.encoder.count(self.conveyor.travel_mm(t_ms))
        aiw = image.AIW
        aiw[8] = self.ch0.raw(t_ms)
        aiw[9] = self.ch1.raw(t_ms)

    def read_inputs(self, image, now_ms: int) -> None:
        self.read_interrupt_inputs(image, now_ms)
        a, b = TachoEncoder.phases(image.HC[0])
        i0 = image.I[0] & 0xFC
        image.I[0] = i0 | (1 if a else 0) | (2 if b else 0)

    def write_outputs(self, image, now_ms: int) -> None:
        self.comb.set_command(bool(image.Q[0] & 0x01), now_ms)

    def write_interrupt_outputs(self, image, t_ms: int) -> None:
        """Q0.0 as a timed interrupt wrote it (an immediate output) reaches the servo at once."""
        self.write_outputs(image, t_ms)

    def close(self) -> None:
        pass

    # -- bookkeeping ----------------------------------------------------------------------------
    def belt_mm_of_count(self, count: int, now_count: int, now_ms: float) -> float:
        """Belt travel at which the encoder showed ``count``, by the wrapped difference to the
        count at ``now_ms`` (the encoder origin does not matter)."""
        d = ((now_count - count + 0x80000000) & 0xFFFFFFFF) - 0x80000000
        return self.conveyor.travel_mm(now_ms) - d / self.encoder.counts_per_mm

    def record_detection(self, count: int, now_count: int, now_ms: float) -> None:
        self.detections_mm.append(self.belt_mm_of_count(count, now_count, now_ms))

    def withdraw_detection(self, count: int, now_count: int, now_ms: float,
                           late: bool = False) -> None:
        """The PLC withdrew the plant it recognised at ``count``: forget that detection, or with
        ``late`` (its comb window had opened, so the comb opened for it) keep it among the
        withdrawn-late ones (``late_mm``), which outcomes() matches with the standing ones."""
        x = self.belt_mm_of_count(count, now_count, now_ms)
        if self.detections_mm:
            i = min(range(len(self.detections_mm)), key=lambda k: abs(self.detections_mm[k] - x))
            if abs(self.detections_mm[i] - x) < 1.0:
                d = self.detections_mm.pop(i)
                if late:
                    self.late_mm.append(d)

    @staticmethod
    def _body_gap(o: Stem, x: float) -> float:
        """How far belt position ``x`` lies from what ``o`` shows the lower beam: its stem
        there, or a leaf crossing the beam (0 on it)."""
        c = o.centre_at(LOWER_BEAM_MM)
        gap = max(0.0, abs(x - c) - o.diameter_at(LOWER_BEAM_MM) / 2)
        for lf in o.leaves:
            if lf.h_lo_mm <= LOWER_BEAM_MM <= lf.h_hi_mm:
                lo, hi = o.x_mm + lf.x_lo_mm, o.x_mm + lf.x_hi_mm
                gap = min(gap, max(0.0, lo - x, x - hi))
        return gap

    def end_ms(self, tail_mm: float = 150.0) -> int:
        last = self.objects[-1].x_mm if self.objects else 0.0
        spec = self.comb.spec
        x_end = last + spec.sensor_to_comb_mm + spec.zone_half_mm + tail_mm
        return int(self.conveyor.time_at_travel(x_end)) + 10

    def outcomes(self, match_mm: float = 15.0) -> list[Outcome]:
        spec = self.comb.spec
        conv = self.conveyor
        # Each plant takes the nearest detection within match_mm of it (nearest pairs first:
        # the one that opened the comb for it). A detection left over is the nearest weed's
        # within match_mm (it opened the comb for nothing), unless it lies nearer to a plant's
        # own stem or leaf in the lower beam than to that weed's stalk: a second decision on a
        # plant (its leaf, say) is not a weed taken for a plant (``duplicates``). The rest are
        # counted as spurious. The detections are the PLC's standing decisions and those it
        # withdrew too late to cancel their windows (``late_mm``): at speed a plant's leaf may
        # be decided first and withdrawn by its stem's decision, and the leaf's decision must
        # not take the plant's place and push the stem's onto a weed beside it (seed 21).
        centres = [o.centre_at(LOWER_BEAM_MM) for o in self.objects]
        hit = [False] * len(self.objects)
        dets = self.detections_mm + self.late_mm
        used = [False] * len(dets)
        pairs = sorted((abs(c - d), j, i) for j, d in enumerate(dets)
                       for i, c in enumerate(centres)
                       if self.objects[i].kind != "weed" and abs(c - d) <= match_mm)
        for _, j, i in pairs:
            if not used[j] and not hit[i]:
                used[j] = hit[i] = True
        self.spurious = 0
        self.duplicates = 0
        for j, d in enumerate(dets):
            if used[j]:
                continue
            chosen, best = -1, match_mm
            for i, c in enumerate(centres):
                if self.objects[i].kind == "weed" and abs(c - d) <= best:
                    best, chosen = abs(c - d), i
            if chosen < 0:
                self.spurious += 1
                continue
            gap = self._body_gap(self.objects[chosen], d)
            if any(o.kind != "weed" and self._body_gap(o, d) < gap for o in self.objects):
                self.duplicates += 1
            else:
                hit[chosen] = True
        out = []
        for i, o in enumerate(self.objects):
            x_comb = o.x_mm + spec.sensor_to_comb_mm
            r = o.d_lower_mm / 2
            t0 = conv.time_at_travel(x_comb - spec.zone_half_mm - r)
            t1 = conv.time_at_travel(x_comb + spec.zone_half_mm + r)
            m = self.comb.min_opening_during(t0, t1)
            at_line = self.comb.position(conv.time_at_travel(x_comb))
            out.append(Outcome(o.ident, o.kind, o.x_mm, hit[i], m >= 1.0, at_line <= 0.5, m))
        return out
