"""Soybean plants, weeds and test rods on the conveyor, drawn from the paper's statistics.

Geometry: an object stands on the belt at belt coordinate ``x_mm`` (it crosses the sensor line
when the belt travel equals ``x_mm``), ``lateral_mm`` from the sensors' faces. Its stem is a
(possibly leaning, tapering) cylinder; leaves are boxes along the row at a height band.

Statistics (Ye et al. 2023, sec. 2.3 and 3.2; DESIGN.md section 4): three-leaf-stage soybean, stem
4-5 mm (some about 3 mm), height about 250 mm, lowest leaves about 90 mm, planted every 100 mm;
weeds: stalk below 3 mm, 70-100 mm tall, some above 150 mm. The stem thins with height, so the
upper beam (170 mm) sees a thinner stem than the lower one (70 mm). Every number lives in the
dataclasses below, the one place for them; nothing depends on the belt speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Leaf", "Stem", "PlantStats", "WeedStats", "draw_plant_population", "draw_plants",
           "draw_weeds", "rod", "lay_out_row", "LOWER_BEAM_MM", "UPPER_BEAM_MM"]

LOWER_BEAM_MM = 70.0   # lower beam above the soil (sec. 2.1.1)
UPPER_BEAM_MM = 170.0  # 100 mm above the lower beam


@dataclass(frozen=True, slots=True)
class Leaf:
    """A leaf (or cotyledon) crossing a beam height: a box along the row."""
    x_lo_mm: float      # relative to the stem base position
    x_hi_mm: float
    h_lo_mm: float
    h_hi_mm: float
    lateral_mm: float   # offset from the stem's distance (negative: nearer the sensor)


@dataclass(frozen=True, slots=True)
class Stem:
    kind: str               # "plant", "weed" or "rod"
    x_mm: float             # belt coordinate of the stem base
    lateral_mm: float       # sensor face to stem axis
    height_mm: float
    d_lower_mm: float       # stem diameter at the lower beam height
    d_upper_mm: float       # stem diameter at the upper beam height
    lean: float = 0.0       # travel offset per mm of height (tan of the lean angle)
    leaves: tuple[Leaf, ...] = ()
    ident: int = 0
    lean_lateral: float = 0.0  # lateral offset per mm of height (toward the sensor < 0)

    def lateral_at(self, h_mm: float) -> float:
        return self.lateral_mm + self.lean_lateral * h_mm

    def diameter_at(self, h_mm: float) -> float:
        """Linear taper through the two beam heights, never below 0.3 mm."""
        if h_mm > self.height_mm:
            return 0.0
        f = (h_mm - LOWER_BEAM_MM) / (UPPER_BEAM_MM - LOWER_BEAM_MM)
        return max(0.3, self.d_lower_mm + f * (self.d_upper_mm - self.d_lower_mm))

    def centre_at(self, h_mm: float) -> float:
        return self.x_mm + self.lean * h_mm


@dataclass(frozen=True)
class PlantStats:
    # The stem is measured at the lower beam (70 mm); with the taper below it is about 4.4 mm at
    # mid-stem, the paper's "average diameter of about 4 mm" (sec. 3.2).
    # "4-5 mm" (sec. 2.3), placed so that the diameter condition's expected 0.3 m/s rate sits
    # in the middle of the window its Table 4/5 bars leave for all three models that use it
    # (host.experiments.seeds.diameter_window): P(c >= 2) = w / 3 mm - 1 with w = d + the
    # 0.5 mm beam; the window's middle 76.0 % needs E[w] = 5.28 mm, i.e. with the 2 % thin
    # stems (about 4.0 mm) a normal stem of 4.80 mm at the lower beam
    d_lower_mean_mm: float = 4.80
    d_lower_sd_mm: float = 0.08
    d_lower_min_mm: float = 4.5
    d_lower_max_mm: float = 5.1
    thin_share: float = 0.02        # "some about 3 mm" (at mid-stem)
    thin_mean_mm: float = 4.0
    thin_sd_mm: float = 0.15
    taper_lo: float = 0.80          # d_upper / d_lower: the stem thins with height
    taper_hi: float = 0.90
    height_mean_mm: float = 250.0   # "height average of about 250 mm"
    height_sd_mm: float = 18.0
    lean_sd_deg: float = 1.5
    lateral_mm: float = 200.0       # sensors "about 200 mm" beside the row
    lateral_sd_mm: float = 6.0
    lowest_leaf_mean_mm: float = 95.0  # "the lowest height of the leaves ... is 90 mm"
    lowest_leaf_sd_mm: float = 7.0
    leaf_hang_lo_mm: float = 5.0    # how far a blade hangs below its node
    leaf_hang_hi_mm: float = 12.0
    leaf_width_lo_mm: float = 18.0
    leaf_width_hi_mm: float = 35.0
    spacing_mm: float = 100.0       # agronomic plant spacing
    spacing_sd_mm: float = 6.0      # planting error
    spacing_err_max_mm: float = 20.0


@dataclass(frozen=True)
class WeedStats:
    d_lo_mm: float = 1.2            # "stalk's diameter is below 3 mm"
    d_hi_mm: float = 2.9
    height_lo_mm: float = 70.0      # "70-100 mm"
    height_hi_mm: float = 100.0
    tall_share: float = 0.2         # "some may exceed 150 mm"
    tall_lo_mm: float = 150.0
    tall_hi_mm: float = 230.0
    taper_lo: float = 0.5
    taper_hi: float = 0.8
    leafy_share: float = 0.3        # a leaf cluster in the lower beam
    leaf_lo_mm: float = 4.0
    leaf_hi_mm: float = 14.0
    lateral_sd_mm: float = 15.0
    per_gap: float = 1.0            # mean weeds between two plants (Poisson)
    clearance_mm: float = 12.0      # weeds keep this far from a plant stem


def _plant(rng: np.random.Generator, s: PlantStats, ident: int) -> Stem:
    if rng.random() < s.thin_share:
        d_lo = float(np.clip(rng.normal(s.thin_mean_mm, s.thin_sd_mm), 3.5, 4.4))
    else:
        d_lo = float(np.clip(rng.normal(s.d_lower_mean_mm, s.d_lower_sd_mm),
                             s.d_lower_min_mm, s.d_lower_max_mm))
    d_up = d_lo * float(rng.uniform(s.taper_lo, s.taper_hi))
    height = float(np.clip(rng.normal(s.height_mean_mm, s.height_sd_mm), 190.0, 320.0))
    lean = float(np.tan(np.radians(rng.normal(0.0, s.lean_sd_deg))))
    lean_lat = float(np.tan(np.radians(rng.normal(0.0, s.lean_sd_deg))))
    leaves: tuple[Leaf, ...] = ()
    node = float(rng.normal(s.lowest_leaf_mean_mm, s.lowest_leaf_sd_mm))
    bottom = node - float(rng.uniform(s.leaf_hang_lo_mm, s.leaf_hang_hi_mm))
    w = float(rng.uniform(s.leaf_width_lo_mm, s.leaf_width_hi_mm))
    off = float(rng.uniform(-0.5, 0.5)) * w
    side = -1.0 if rng.random() < 0.5 else 1.0   # toward the sensor (hides the stem) or away
    depth = side * float(rng.uniform(10.0, 40.0))
    if bottom <= LOWER_BEAM_MM:
        # a low cotyledon or leaf that reaches down into the lower beam (Figure 15)
        leaves = (Leaf(off - w / 2, off + w / 2, bottom, node, depth),)
    return Stem("plant", 0.0, 0.0, height, d_lo, d_up, lean, leaves, ident, lean_lat)


def draw_plant_population(rng: np.random.Generator, n: int = 30,
                          stats: PlantStats = PlantStats()) -> list[Stem]:
    """The paper's 30 three-leaf-stage plants (Figure 20a), positions not yet laid out."""
    return [_plant(rng, stats, i) for i in range(n)]


def draw_plants(rng: np.random.Generator, population: list[Stem], k: int = 8) -> list[Stem]:
    """k plants chosen at random from the population (Figure 20b: eight of thirty)."""
    idx = rng.choice(len(population), size=k, replace=False)
    return [population[int(i)] for i in sorted(idx)]


def _weed(rng: np.random.Generator, s: WeedStats, ident: int) -> Stem:
    d_lo = float(rng.uniform(s.d_lo_mm, s.d_hi_mm))
    if rng.random() < s.tall_share:
        height = float(rng.uniform(s.tall_lo_mm, s.tall_hi_mm))
    else:
        height = float(rng.uniform(s.height_lo_mm, s.height_hi_mm))
    d_up = d_lo * float(rng.uniform(s.taper_lo, s.taper_hi))
    lean = float(np.tan(np.radians(rng.normal(0.0, 4.0))))
    lean_lat = float(np.tan(np.radians(rng.normal(0.0, 4.0))))
    leaves: tuple[Leaf, ...] = ()
    if rng.random() < s.leafy_share:
        w = float(rng.uniform(s.leaf_lo_mm, s.leaf_hi_mm))
        off = float(rng.uniform(-0.5, 0.5)) * w
        leaves = (Leaf(off - w / 2, off + w / 2, LOWER_BEAM_MM - 10.0,
                       min(height, LOWER_BEAM_MM + 10.0), -float(rng.uniform(2.0, 8.0))),)
    return Stem("weed", 0.0, float(rng.normal(0.0, s.lateral_sd_mm)), height, d_lo, d_up, lean,
                leaves, ident, lean_lat)


def draw_weeds(rng: np.random.Generator, n: int, stats: WeedStats = WeedStats(),
               first_ident: int = 1000) -> list[Stem]:
    return [_weed(rng, stats, first_ident + i) for i in range(n)]


def rod(diameter_mm: float, x_mm: float, lateral_mm: float = 200.0, ident: int = 0) -> Stem:
    """A straight test rod (Table 3: objects of 3, 5, 8 and 10 mm)."""
    return Stem("rod", x_mm, lateral_mm, 400.0, diameter_mm, diameter_mm, 0.0, (), ident)


def _place(stem: Stem, x_mm: float, lateral_mm: float) -> Stem:
    return Stem(stem.kind, x_mm, lateral_mm, stem.height_mm, stem.d_lower_mm, stem.d_upper_mm,
                stem.lean, stem.leaves, stem.ident, stem.lean_lateral)


def lay_out_row(rng: np.random.Generator, plants: list[Stem], start_mm: float = 150.0,
                plant_stats: PlantStats = PlantStats(), weed_stats: WeedStats | None = None,
                weed_pool: list[Stem] | None = None) -> list[Stem]:
    """Put the plants on the belt every ``spacing_mm`` (with planting error) and, if weed stats
    are given, weeds in the gaps between them. Returns all objects sorted by position."""
    s = plant_stats
    out: list[Stem] = []
    x = start_mm
    xs = []
    for i, p in enumerate(plants):
        err = float(np.clip(rng.normal(0.0, s.spacing_sd_mm), -s.spacing_err_max_mm,
                            s.spacing_err_max_mm))
        px = x + err
        xs.append(px)
        lat = float(rng.normal(s.lateral_mm, s.lateral_sd_mm))
        out.append(_place(p, px, lat))
        x += s.spacing_mm
    if weed_stats is not None:
        pool = list(weed_pool) if weed_pool is not None else []
        wid = 1000
        gaps = list(zip(xs, xs[1:])) + [(xs[-1], xs[-1] + s.spacing_mm)]
        for a, b in gaps:
            for _ in range(int(rng.poisson(weed_stats.per_gap))):
                lo, hi = a + weed_stats.clearance_mm, b - weed_stats.clearance_mm
                if hi <= lo:
                    continue
                w = pool.pop(0) if pool else _weed(rng, weed_stats, wid)
                wid += 1
                lat = s.lateral_mm + w.lateral_mm
                out.append(_place(w, float(rng.uniform(lo, hi)), lat))
    out.sort(key=lambda o: o.x_mm)
    return out
