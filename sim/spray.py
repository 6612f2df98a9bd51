"""Spray deposition on the ground from flat-fan nozzles on a boom (Zheng et al. 2023, sec. 2.4.6
and 3.6, Table 4, Figure 20): full-coverage spraying with 110 deg fans on a fixed boom against
row-oriented spraying with 40 deg fans on the sliding boom, at 0.27 MPa and 0.5 m/s.

The model, from the nozzle to the ground:

1. **Flow**: a nozzle's rated flow at its rated pressure, scaled by the square-root pressure law
   (orifice flow, Bernoulli): ``q = q_rated * sqrt(p / p_rated)``.
2. **Droplets**: a volume-weighted log-normal spectrum of ``n_classes`` classes from the
   nozzle's volume median diameter (VMD) and relative span (D90 - D10) / D50; the VMD scales
   as ``p ** (-1/3)`` with pressure (the usual empirical law for hydraulic flat fans).
3. **The fan**: droplets leave the break-up point ``breakup_m`` below the orifice at
   ``velocity_coeff * sqrt(2 p / rho)`` (Bernoulli, with a velocity coefficient) in directions
   across the fan angle; a tapered fan (the standard flat fan, built to be overlapped) puts its
   volume across the angle as ``cos(pi/2 * phi / half_angle)``.
4. **Flight**: each droplet class on each direction is flown in the vertical plane across the
   travel with Schiller-Naumann drag (``Cd = 24/Re (1 + 0.15 Re^0.687)``) through the air: the
   crosswind plus the air the fan sheet entrains, which moves along the sheet at the droplets'
   initial speed at break-up and slows as ``breakup / r`` (a radial sheet whose momentum spreads
   over a growing width). The nozzle's own sideways speed (a sliding boom on the move) is added
   to every droplet's initial velocity: the extra spread of a moving boom. Droplets still
   aloft after ``max_flight_s`` or carried beyond ``half_width_m`` are airborne drift: they
   leave the ground strip.
5. **Deposit**: the landing positions of each class make a lateral pattern (volume per metre,
   exact by interpolating each class's cumulative volume over its landing positions); a boom's
   pattern is its nozzles' patterns side by side; moving along the travel at speed ``v`` a
   boom lays ``q / v * pattern`` litres per square metre.

What is the paper's and what is ours: the fan angles (110 and 40 deg), the pressure
(0.27 MPa), the speed (0.5 m/s), the boom (12.2 m with 22 spraying locations, at most 1.4 m
high; chassis 1.2 m high) are the paper's (sec. 2.1, 2.4.6). The paper names no nozzle model,
size, height or droplet size; ours (``NOZZLE_110``, ``NOZZLE_40``, ``SprayConditions``) are
stated beside each value. Physical constants are for water and air at 20 deg C.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from statistics import NormalDist

import numpy as np

__all__ = ["Nozzle", "NOZZLE_110", "NOZZLE_40", "SprayConditions", "Boom", "full_boom",
           "row_boom", "lateral_pattern", "Pattern", "StripDeposit", "deposit_strip",
           "ROW_SPACING_M", "PAPER_BOOM_WIDTH_M", "PAPER_BOOM_LOCATIONS"]

RHO_WATER = 998.2        # kg/m^3, water at 20 deg C
RHO_AIR = 1.204          # kg/m^3, air at 20 deg C, 101.3 kPa
MU_AIR = 1.813e-5        # Pa s, air at 20 deg C
G = 9.81                 # m/s^2

PAPER_BOOM_WIDTH_M = 12.2      # sec. 2.1: the sliding boom is 12.2 m wide ...
PAPER_BOOM_LOCATIONS = 22      # ... with 22 spraying locations
# The rows: the sampling layout (sec. 2.4.6, Figure 14) has 30 cm squares side by side in five
# columns with B and D on the two rows and A, C, E between rows: the rows are 60 cm apart.
ROW_SPACING_M = 0.60


@dataclass(frozen=True)
class Nozzle:
    """A hydraulic flat-fan nozzle: fan angle, rated flow at rated pressure (ISO 10625 sizes are
    rated at 0.3 MPa), droplet VMD at the rated pressure and the spectrum's relative span, and
    the pressures it is made for."""

    name: str
    fan_deg: float
    rated_flow_l_min: float
    rated_pressure_mpa: float = 0.3
    vmd_um: float = 250.0
    span: float = 1.1
    min_pressure_mpa: float = 0.1
    max_pressure_mpa: float = 0.6

    def __post_init__(self) -> None:
        if not 0.0 < self.fan_deg < 170.0:
            raise ValueError(f"nozzle {self.name!r}: fan angle {self.fan_deg} deg is not in "
                             f"(0, 170)")
        if not 0.0 < self.rated_flow_l_min <= 20.0:
            raise ValueError(f"nozzle {self.name!r}: rated flow {self.rated_flow_l_min} L/min "
                             f"is not in (0, 20]")
        if not 0.0 < self.rated_pressure_mpa <= 2.0:
            raise ValueError(f"nozzle {self.name!r}: rated pressure {self.rated_pressure_mpa} "
                             f"MPa is not in (0, 2]")
        if not 10.0 <= self.vmd_um <= 2000.0:
            raise ValueError(f"nozzle {self.name!r}: VMD {self.vmd_um} um is not in 10..2000")
        if not 0.0 < self.span <= 4.0:
            raise ValueError(f"nozzle {self.name!r}: relative span {self.span} is not in (0, 4]")

    def check_pressure(self, pressure_mpa: float) -> None:
        if not self.min_pressure_mpa <= pressure_mpa <= self.max_pressure_mpa:
            raise ValueError(f"pressure {pressure_mpa} MPa is outside nozzle {self.name!r}'s "
                             f"range {self.min_pressure_mpa}..{self.max_pressure_mpa} MPa")

    def flow_l_min(self, pressure_mpa: float) -> float:
        """Flow at ``pressure_mpa`` by the square-root law."""
        self.check_pressure(pressure_mpa)
        return self.rated_flow_l_min * math.sqrt(pressure_mpa / self.rated_pressure_mpa)

    def vmd_um_at(self, pressure_mpa: float) -> float:
        self.check_pressure(pressure_mpa)
        return self.vmd_um * (self.rated_pressure_mpa / pressure_mpa) ** (1.0 / 3.0)


# Ours (the paper names the fan angles only). Both tips the same ISO 10625 size 02 (yellow,
# 0.80 L/min at 0.3 MPa): one pump, one pressure, the tips swapped between the two tests.
# Droplets: a standard 110 deg 02 tip at 0.3 MPa sprays a fine-to-medium spectrum, VMD about
# 200 um; the narrow 40 deg fan of the same size makes a thicker sheet and coarser drops, VMD
# about 260 um (assumptions, typical of makers' droplet-size classes for these tips).
NOZZLE_110 = Nozzle("110-02 flat fan", 110.0, 0.80, 0.3, vmd_um=200.0, span=1.1)
NOZZLE_40 = Nozzle("40-02 flat fan", 40.0, 0.80, 0.3, vmd_um=260.0, span=1.0)


@dataclass(frozen=True)
class SprayConditions:
    """The spraying conditions: the paper's pressure and speed; ours the nozzle height, the wind
    and the fan's break-up figures (the paper gives none of them)."""

    pressure_mpa: float = 0.27      # sec. 2.4.6
    speed_m_s: float = 0.5          # sec. 2.4.6
    # the nozzles at the chassis' height, 1.2 m above the ground (sec. 2.1: chassis 1.2 m, the
    # boom at most 1.4 m; the paper gives the nozzles' height nowhere)
    height_m: float = 1.2
    # a crosswind blowing to the right (+y): light air, the calm a deposition test is run in
    # (the paper gives none)
    wind_m_s: float = 0.3
    breakup_m: float = 0.05         # where the fan sheet breaks into drops
    velocity_coeff: float = 0.8     # drop speed at break-up / Bernoulli speed
    max_flight_s: float = 20.0      # aloft longer: airborne drift
    # the air's lateral velocity fluctuation (sd) near the ground, from the wind's gusts and the
    # sprayer's own wake (ours)
    turbulence_m_s: float = 0.2
    half_width_m: float = 15.0      # the ground strip: +-15 m about the boom's centre

    def __post_init__(self) -> None:
        checks = (("pressure_mpa", 0.01, 2.0), ("speed_m_s", 0.05, 5.0),
                  ("height_m", 0.1, 3.0), ("wind_m_s", -10.0, 10.0),
                  ("breakup_m", 0.005, 0.3), ("velocity_coeff", 0.1, 1.0),
                  ("max_flight_s", 1.0, 600.0), ("half_width_m", 2.0, 100.0),
                  ("turbulence_m_s", 0.0, 3.0))
        for name, lo, hi in checks:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"spray condition {name} = {v!r} is outside {lo}..{hi}")
        if self.breakup_m >= self.height_m:
            raise ValueError(f"break-up length {self.breakup_m} m is not below the nozzle "
                             f"height {self.height_m} m")


def _classes(vmd_um: float, span: float, n: int) -> np.ndarray:
    """Diameters (m) of ``n`` equal-volume classes of a log-normal volume distribution with
    median ``vmd_um`` and relative span ``span`` (the class medians)."""
    z90 = NormalDist().inv_cdf(0.9)
    s = math.asinh(span / 2.0) / z90          # span = exp(z90 s) - exp(-z90 s)
    q = (np.arange(n) + 0.5) / n
    z = np.array([NormalDist().inv_cdf(float(x)) for x in q])
    return vmd_um * 1e-6 * np.exp(s * z)


@dataclass(frozen=True)
class Pattern:
    """A nozzle's lateral deposit pattern: ``density[j]`` is the share of the emitted volume
    landing per metre around ``y_m[j]`` (grid ``dy_m``), relative to the nozzle; ``airborne``
    the share that never lands in the strip."""

    y_m: np.ndarray
    density: np.ndarray
    dy_m: float
    airborne: float

    @property
    def landed(self) -> float:
        return float(self.density.sum() * self.dy_m)


def lateral_pattern(nozzle: Nozzle, cond: SprayConditions, sideways_m_s: float = 0.0,
                    dy_m: float = 0.01, n_classes: int = 16, n_dirs: int = 121) -> Pattern:
    """The lateral pattern of ``nozzle`` under ``cond`` when the nozzle moves sideways at
    ``sideways_m_s`` (see the module's text for the model). The travel speed plays no part in
    it (the deposit per area divides by it later)."""
    if not 0.001 <= dy_m <= 0.1:
        raise ValueError(f"pattern grid {dy_m} m is outside 0.001..0.1 m")
    if not -2.0 <= sideways_m_s <= 2.0:
        raise ValueError(f"sideways speed {sideways_m_s} m/s is outside -2..2 m/s")
    if not 2 <= n_classes <= 200 or not 3 <= n_dirs <= 2000:
        raise ValueError(f"droplet classes ({n_classes}) must be in 2..200 and fan directions "
                         f"({n_dirs}) in 3..2000")
    return _pattern(nozzle, replace(cond, speed_m_s=0.5), float(sideways_m_s), float(dy_m),
                    int(n_classes), int(n_dirs))


@lru_cache(maxsize=64)
def _pattern(nozzle: Nozzle, cond: SprayConditions, sideways_m_s: float, dy_m: float,
             n_classes: int, n_dirs: int) -> Pattern:
    p = cond.pressure_mpa
    nozzle.check_pressure(p)
    d = _classes(nozzle.vmd_um_at(p), nozzle.span, n_classes)
    half = math.radians(nozzle.fan_deg / 2.0)
    phi1 = (np.arange(n_dirs) + 0.5) / n_dirs * 2.0 * half - half
    w_phi = np.cos(0.5 * math.pi * phi1 / half)
    w_phi /= w_phi.sum()
    n = d.size * n_dirs
    dia = np.repeat(d, n_dirs)
    phi = np.tile(phi1, d.size)
    vol = np.repeat(np.full(d.size, 1.0 / d.size), n_dirs) * np.tile(w_phi, d.size)
    v0 = cond.velocity_coeff * math.sqrt(2.0 * p * 1e6 / RHO_WATER)
    sin_p, cos_p = np.sin(phi), np.cos(phi)
    r0 = cond.breakup_m
    # state: lateral y, height z above the ground, velocities; start at the break-up point
    y = r0 * sin_p
    z = cond.height_m - r0 * cos_p
    vy = v0 * sin_p + sideways_m_s
    vz = -v0 * cos_p
    land = np.full(n, np.nan)
    flight = np.zeros(n)
    idx = np.arange(n)
    t = 0.0
    wind = cond.wind_m_s
    while idx.size and t < cond.max_flight_s:
        dt = 2e-4 if t < 0.05 else (1e-3 if t < 0.5 else 5e-3)
        r = np.maximum(np.hypot(y, cond.height_m - z), r0)
        u_sheet = v0 * r0 / r
        sp, cp = sin_p[idx], cos_p[idx]
        ay = wind + u_sheet * sp
        az = -u_sheet * cp
        ry, rz = vy - ay, vz - az
        vr = np.hypot(ry, rz)
        dd = dia[idx]
        re = np.maximum(RHO_AIR * vr * dd / MU_AIR, 1e-12)
        cd = 24.0 / re * (1.0 + 0.15 * re ** 0.687)
        k = 0.75 * RHO_AIR * cd * vr / (RHO_WATER * dd)      # 1/s
        # drag implicit in the velocity: stable for the smallest drops at any step
        vy = (vy + dt * k * ay) / (1.0 + k * dt)
        vz = (vz + dt * (k * az - G)) / (1.0 + k * dt)
        yn, zn = y + vy * dt, z + vz * dt
        hit = zn <= 0.0
        if hit.any():
            f = z[hit] / (z[hit] - zn[hit])
            land[idx[hit]] = y[hit] + f * (yn[hit] - y[hit])
            flight[idx[hit]] = t + f * dt
        keep = ~hit & (np.abs(yn) <= cond.half_width_m)
        idx, y, z, vy, vz = idx[keep], yn[keep], zn[keep], vy[keep], vz[keep]
        t += dt
    nb = int(round(2 * cond.half_width_m / dy_m))
    edges = (np.arange(nb + 1) - nb / 2) * dy_m
    dens = np.zeros(nb)
    beyond = 0.0
    ok = ~np.isnan(land) & (np.abs(land) <= cond.half_width_m)
    for c in range(d.size):
        sel = slice(c * n_dirs, (c + 1) * n_dirs)
        ly, lv, lk = land[sel], vol[sel], ok[sel]
        if not lk.any():
            continue
        ly, lv = ly[lk], lv[lk]
        order = np.argsort(ly)
        ly, lv = ly[order], lv[order]
        # each direction's volume spread evenly between the midpoints to its neighbours
        mid = np.concatenate(([ly[0] - 0.5 * (ly[1] - ly[0]) if ly.size > 1 else ly[0] - dy_m],
                              0.5 * (ly[1:] + ly[:-1]),
                              [ly[-1] + 0.5 * (ly[-1] - ly[-2]) if ly.size > 1
                               else ly[0] + dy_m]))
        mid = np.clip(mid, edges[0], edges[-1])
        cum = np.concatenate(([0.0], np.cumsum(lv)))
        part = np.diff(np.interp(edges, mid, cum))
        # turbulent dispersion (Taylor, short times): the drops spread by sigma_v * flight time
        sig = cond.turbulence_m_s * float(np.average(flight[sel][lk], weights=lv))
        if sig > dy_m / 2:
            k = int(np.ceil(4 * sig / dy_m))
            g = np.exp(-0.5 * (np.arange(-k, k + 1) * dy_m / sig) ** 2)
            before = float(part.sum())
            part = np.convolve(part, g / g.sum(), mode="same")
            # what the spread carries past the strip's edges never lands on it
            beyond += before - float(part.sum())
        dens += part
    airborne = float(vol[~ok].sum()) + beyond
    centres = 0.5 * (edges[1:] + edges[:-1])
    return Pattern(centres, dens / dy_m, dy_m, airborne)


@dataclass(frozen=True)
class Boom:
    """Nozzles of one kind at ``positions_m`` across the boom (relative to its centre)."""

    nozzle: Nozzle
    positions_m: tuple[float, ...]
    name: str = ""

    def __post_init__(self) -> None:
        if not self.positions_m:
            raise ValueError(f"boom {self.name!r} has no nozzles")


def full_boom(nozzle: Nozzle = NOZZLE_110, width_m: float = PAPER_BOOM_WIDTH_M,
              count: int = PAPER_BOOM_LOCATIONS) -> Boom:
    """Full coverage: ``count`` nozzles evenly over ``width_m`` (the paper's 22 spraying
    locations on 12.2 m: 0.555 m apart), centred on the vehicle."""
    if count < 1 or width_m <= 0:
        raise ValueError(f"a boom needs nozzles ({count}) and a width ({width_m} m)")
    s = width_m / count
    return Boom(nozzle, tuple((k - (count - 1) / 2.0) * s for k in range(count)), "full")


def row_boom(nozzle: Nozzle = NOZZLE_40, row_spacing_m: float = ROW_SPACING_M,
             width_m: float = PAPER_BOOM_WIDTH_M) -> Boom:
    """Row-oriented: one nozzle over every row the boom spans, rows ``row_spacing_m`` apart and
    the boom's centre midway between two rows (the vehicle drives between rows)."""
    if not 0.1 <= row_spacing_m <= 2.0:
        raise ValueError(f"row spacing {row_spacing_m} m is outside 0.1..2 m")
    n = int(width_m / row_spacing_m + 1e-9)
    n -= n % 2
    return Boom(nozzle, tuple((k + 0.5 - n / 2) * row_spacing_m for k in range(n)), "row")


def _boom_pattern(boom: Boom, cond: SprayConditions, sideways_m_s: float, pad_m: float = 0.0
                  ) -> Pattern:
    """The boom's nozzles side by side, on the nozzle's grid widened by ``pad_m`` either side
    (so that shifting the boom by up to ``pad_m`` brings in what the strip's edge cut)."""
    one = lateral_pattern(boom.nozzle, cond, round(sideways_m_s, 6))
    k = int(np.ceil(pad_m / one.dy_m))
    y = np.concatenate((one.y_m[0] - one.dy_m * np.arange(k, 0, -1), one.y_m,
                        one.y_m[-1] + one.dy_m * np.arange(1, k + 1)))
    total = np.zeros_like(y)
    for pos in boom.positions_m:
        total += np.interp(y - pos, one.y_m, one.density, left=0.0, right=0.0)
    return Pattern(y, total, one.dy_m, one.airborne * len(boom.positions_m))


def _beyond(one: Pattern, shifts: np.ndarray, edge_m: float) -> np.ndarray:
    """The share of one nozzle's volume that lands beyond +-``edge_m`` when it stands at
    ``shifts`` (cells x nozzles), summed over the nozzles of each cell: from the pattern's
    cumulative volume."""
    c = np.concatenate(([0.0], np.cumsum(one.density) * one.dy_m))
    e = np.concatenate(([one.y_m[0] - one.dy_m / 2], one.y_m + one.dy_m / 2))
    hi = np.interp(edge_m - shifts, e, c)
    lo = np.interp(-edge_m - shifts, e, c)
    return np.sum(c[-1] - hi + lo, axis=1)


@dataclass
class StripDeposit:
    """What a boom laid on a strip of ground: ``ml_m2[i, j]`` (mL/m^2) at travel ``x_m[i]`` and
    lateral ``u_m[j]`` (relative to the layout's reference line), and the volume balance of
    what the nozzles emitted while over the strip."""

    x_m: np.ndarray
    u_m: np.ndarray
    ml_m2: np.ndarray
    emitted_ml: float
    landed_ml: float
    airborne_ml: float
    outside_ml: float

    def at(self, x_m: float, u_m: float) -> float:
        i = int(np.clip(np.searchsorted(self.x_m, x_m), 0, self.x_m.size - 1))
        return float(np.interp(u_m, self.u_m, self.ml_m2[i]))


# the boom's sideways speeds at which patterns are computed; between them, linear blending
SIDEWAYS_GRID_M_S = (-0.5, -0.25, 0.0, 0.25, 0.5)


def deposit_strip(boom: Boom, cond: SprayConditions, x_m: np.ndarray, offset_m: np.ndarray,
                  sideways_m_s: np.ndarray | None = None, u_range_m: tuple[float, float] | None
                  = None) -> StripDeposit:
    """The deposit of ``boom`` moving along the travel at ``cond.speed_m_s`` over the cells
    ``x_m`` (equally spaced, m): at each, the boom's centre stands ``offset_m`` (m) beside the
    reference line and moves sideways at ``sideways_m_s`` (m/s, default 0). ``u_range_m``
    limits the lateral cells kept (the balance always covers the whole strip)."""
    x_m = np.asarray(x_m, dtype=float)
    offset_m = np.asarray(offset_m, dtype=float)
    if x_m.ndim != 1 or x_m.size < 2 or offset_m.shape != x_m.shape:
        raise ValueError("deposit_strip needs at least two travel cells and one offset each")
    dx = np.diff(x_m)
    if np.any(dx <= 0) or np.ptp(dx) > 1e-9 * max(1.0, float(dx.mean())):
        raise ValueError("travel cells must be equally spaced and increasing")
    if not np.all(np.isfinite(offset_m)) or np.max(np.abs(offset_m)) > 5.0:
        raise ValueError("boom offsets must be finite and within +-5 m")
    side = (np.zeros_like(x_m) if sideways_m_s is None
            else np.clip(np.asarray(sideways_m_s, dtype=float), SIDEWAYS_GRID_M_S[0],
                         SIDEWAYS_GRID_M_S[-1]))
    ones = [lateral_pattern(boom.nozzle, cond, s) for s in SIDEWAYS_GRID_M_S]
    pad = float(np.max(np.abs(offset_m))) + 0.02
    pats = [_boom_pattern(boom, cond, s, pad) for s in SIDEWAYS_GRID_M_S]
    y = ones[0].y_m
    dy = ones[0].dy_m
    y_ext = pats[0].y_m
    edge = y[-1] + dy / 2
    positions = np.asarray(boom.positions_m)
    cell = float(dx[0])
    q_l_s = boom.nozzle.flow_l_min(cond.pressure_mpa) / 60.0
    per_area = q_l_s / cond.speed_m_s * 1000.0           # mL/m^2 per unit pattern density
    keep = slice(None) if u_range_m is None else (y >= u_range_m[0]) & (y <= u_range_m[1])
    u = y[keep]
    out = np.empty((x_m.size, u.size))
    grid = np.asarray(SIDEWAYS_GRID_M_S)
    jb = np.clip(np.searchsorted(grid, side) - 1, 0, grid.size - 2)
    fb = (side - grid[jb]) / (grid[jb + 1] - grid[jb])
    landed = 0.0
    for i in range(x_m.size):
        j, f = int(jb[i]), float(fb[i])
        dens = ((1.0 - f) * np.interp(y - offset_m[i], y_ext, pats[j].density, 0.0, 0.0)
                + f * np.interp(y - offset_m[i], y_ext, pats[j + 1].density, 0.0, 0.0))
        row = per_area * dens
        landed += float(row.sum()) * dy * cell
        out[i] = row[keep]
    # each sideways pattern's weight in every cell, for the airborne and off-strip volume
    weight = np.zeros((grid.size, x_m.size))
    np.add.at(weight, (jb, np.arange(x_m.size)), 1.0 - fb)
    np.add.at(weight, (jb + 1, np.arange(x_m.size)), fb)
    shifts = positions[None, :] + offset_m[:, None]
    airborne = outside = 0.0
    for b in range(grid.size):
        if not weight[b].any():
            continue
        airborne += float(weight[b].sum()) * pats[b].airborne * per_area * cell
        outside += float(weight[b] @ _beyond(ones[b], shifts, edge)) * per_area * cell
    # what the nozzles emitted while over the cells: flow times the time over each cell
    emitted = q_l_s * 1000.0 * positions.size * x_m.size * cell / cond.speed_m_s
    return StripDeposit(x_m, u, out, emitted, landed, airborne, outside)
