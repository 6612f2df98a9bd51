"""Hypothesis strategies for property-testing scan logic on the soybean bench and the boom.

Public, so that users can property-test their own variants of the scan logic:

* :func:`speeds` - belt speeds the conveyor can run (0.1-2 m/s in 0.05 m/s steps);
* :func:`encoder_origins` - HSC0 start values anywhere in the DINT range, and as often just
  below the wrap (and just above -2**31), so that a run's travel crosses it;
* :func:`stems` / :func:`rows` - plants and weeds with physically sensible geometry, laid out
  along the belt (seeded by hypothesis, so failures shrink to small rows);
* :func:`conveyor_scenarios` - a row, a speed, an encoder origin and a seed for the sensors;
* :func:`raw_traces` - AIW sequences of in-range runs, out-of-range gaps and faults (32767,
  wire break), in EM AE04 counts;
* :func:`guidance_streams` - what the boom program finds in VW1200... scan by scan: no frame,
  valid and invalid frames, headings and offsets inside and far outside the +-5 deg / +-20 cm
  filter, frame counters that step, repeat, skip and wrap; :func:`write_guidance` puts one into
  a process image as the CAN receiver does.
"""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import strategies as st

from plc.analog import RAW_OVERFLOW
from plc.boom_program import GUIDANCE_BASE, put_guidance
from sim.plants import LOWER_BEAM_MM, Leaf, Stem

__all__ = ["speeds", "encoder_origins", "stems", "rows", "ConveyorScenario",
           "conveyor_scenarios", "raw_traces", "RAW_OUT_OF_RANGE", "GuidanceFrame",
           "guidance_streams", "write_guidance"]

#: raw of the laser's out-of-range output (21 mA in the 0-20 mA range)
RAW_OUT_OF_RANGE = 29024


def speeds(lo: float = 0.1, hi: float = 2.0) -> st.SearchStrategy[float]:
    return st.integers(round(lo / 0.05), round(hi / 0.05)).map(lambda k: round(k * 0.05, 2))


def encoder_origins(travel_counts: int = 5_000) -> st.SearchStrategy[int]:
    """HSC0 start values: anywhere in the DINT range, and as often within ``travel_counts`` of
    either end of it, so that a run of at least that much travel up (or down) crosses the
    wrap from 2**31 - 1 to -2**31 (or back). Give the least travel of the runs the property
    drives: an origin that never meets the wrap proves nothing about it."""
    if travel_counts < 1:
        raise ValueError(f"travel_counts must be at least 1, got {travel_counts}")
    near_top = st.integers(2**31 - travel_counts, 2**31 - 1)
    near_bottom = st.integers(-2**31, -2**31 + travel_counts - 1)
    return st.one_of(near_top, st.integers(-2**31, 2**31 - 1), near_top, near_bottom,
                     st.just(0))


@st.composite
def stems(draw, kind: str | None = None) -> Stem:
    kind = kind or draw(st.sampled_from(["plant", "weed"]))
    if kind == "plant":
        d_lo = draw(st.floats(3.5, 5.5))
        d_up = d_lo * draw(st.floats(0.65, 0.85))
        height = draw(st.floats(190.0, 320.0))
    else:
        d_lo = draw(st.floats(1.0, 2.95))
        d_up = d_lo * draw(st.floats(0.5, 0.8))
        height = draw(st.one_of(st.floats(LOWER_BEAM_MM, 100.0), st.floats(150.0, 230.0)))
    leaves = ()
    if draw(st.booleans()) and draw(st.booleans()):
        w = draw(st.floats(4.0, 35.0))
        off = draw(st.floats(-0.5, 0.5)) * w
        leaves = (Leaf(off - w / 2, off + w / 2, LOWER_BEAM_MM - 10.0, LOWER_BEAM_MM + 10.0,
                       draw(st.floats(-40.0, 40.0))),)
    lean = draw(st.floats(-0.05, 0.05))
    return Stem(kind, 0.0, 0.0, height, d_lo, max(d_up, 0.3), lean, leaves, 0,
                draw(st.floats(-0.05, 0.05)))


@st.composite
def rows(draw, min_plants: int = 1, max_plants: int = 6, weeds: bool = True) -> list[Stem]:
    """Plants roughly every 100 mm (planting error up to 20 mm), weeds in between."""
    n = draw(st.integers(min_plants, max_plants))
    out = []
    x = 150.0
    ident = 0
    for _ in range(n):
        s = draw(stems("plant"))
        px = x + draw(st.floats(-20.0, 20.0))
        lat = draw(st.floats(185.0, 215.0))
        out.append(_at(s, px, lat, ident))
        ident += 1
        if weeds:
            for _ in range(draw(st.integers(0, 2))):
                w = draw(stems("weed"))
                wx = px + draw(st.floats(15.0, 85.0))
                out.append(_at(w, wx, draw(st.floats(170.0, 240.0)), 1000 + ident))
                ident += 1
        x += 100.0
    out.sort(key=lambda o: o.x_mm)
    return out


def _at(s: Stem, x: float, lateral: float, ident: int) -> Stem:
    return Stem(s.kind, x, lateral, s.height_mm, s.d_lower_mm, s.d_upper_mm, s.lean, s.leaves,
                ident, s.lean_lateral)


@dataclass(frozen=True)
class ConveyorScenario:
    objects: list[Stem]
    speed_m_s: float
    origin: int
    seed: int


@st.composite
def conveyor_scenarios(draw, lo: float = 0.1, hi: float = 0.8, weeds: bool = True,
                       max_plants: int = 5) -> ConveyorScenario:
    return ConveyorScenario(draw(rows(max_plants=max_plants, weeds=weeds)), draw(speeds(lo, hi)),
                            draw(encoder_origins()), draw(st.integers(0, 2**32 - 1)))


@st.composite
def raw_traces(draw, min_size: int = 1, max_size: int = 300, faults: bool = True
               ) -> list[int]:
    """A sensor's AIW values over consecutive records: gaps out of range, runs on objects at a
    steady distance with small noise and occasional jumps, and (optionally) fault values."""
    out: list[int] = []
    n = draw(st.integers(min_size, max_size))
    while len(out) < n:
        kind = draw(st.sampled_from(["gap", "run", "run", "fault"] if faults else
                                    ["gap", "run"]))
        k = draw(st.integers(1, 12))
        if kind == "gap":
            out += [RAW_OUT_OF_RANGE] * k
        elif kind == "run":
            base = draw(st.integers(5600, 27000))
            out += [max(0, min(27648, base + draw(st.integers(-400, 400)))) for _ in range(k)]
        else:
            out += [draw(st.sampled_from([RAW_OVERFLOW, 0, 1000]))] * k
    return out[:n]


# -- the boom ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GuidanceFrame:
    """One decoded GUIDANCE message as the receiver leaves it in V memory."""

    heading_deg: float
    offset_cm: float
    counter: int
    valid: bool = True


@st.composite
def guidance_streams(draw, min_size: int = 1, max_size: int = 400
                     ) -> list[GuidanceFrame | None]:
    """Scan-by-scan guidance: None where no frame arrived before the scan. Counters mostly step
    by one (wrapping at 256), sometimes repeat or skip; values mostly near a slowly drifting row,
    sometimes anywhere in the DBC's range (distorted frames)."""
    n = draw(st.integers(min_size, max_size))
    counter = draw(st.integers(0, 255))
    offset = draw(st.floats(-18.0, 18.0))
    out: list[GuidanceFrame | None] = []
    for _ in range(n):
        if draw(st.integers(0, 2)) > 0:          # about one scan in three has a frame
            out.append(None)
            continue
        counter = (counter + draw(st.sampled_from((1, 1, 1, 1, 0, 2, 7)))) & 0xFF
        if draw(st.integers(0, 9)) == 0:
            h = draw(st.floats(-90.0, 90.0))
            o = draw(st.floats(-100.0, 100.0))
        else:
            offset = max(-20.0, min(20.0, offset + draw(st.floats(-0.5, 0.5))))
            h = draw(st.floats(-4.0, 4.0))
            o = offset
        out.append(GuidanceFrame(round(h, 2), round(o, 2), counter,
                                 draw(st.integers(0, 19)) > 0))
    return out


def write_guidance(image, frame: GuidanceFrame | None) -> None:
    """Leave ``frame`` in the image the way host.can_link.GuidanceReceiver does
    (plc.boom_program.put_guidance); None: no new frame before this scan."""
    if frame is None:
        image.V[GUIDANCE_BASE + 7] &= 0xFD
        return
    put_guidance(image, frame.heading_deg, frame.offset_cm, frame.counter, frame.valid)

