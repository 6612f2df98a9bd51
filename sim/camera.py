"""A synthetic camera over seedling maize (Zheng et al. 2023, sec. 2.1-2.2, 2.4.1-2.4.3, Table 1).

The camera is a pinhole at the vehicle's front centre, ``height_m`` above the ground, its optical
axis ``depression_deg`` below the horizontal, ``hfov_deg`` across (the paper: 1920x1080, 90 deg
view, 1.2 m; we read its 60 deg tilt as the axis' depression, which puts the top edge of the
view 2.0 m ahead, the paper's D_max of formula (5) and its aiming point).

Coordinates: ground ``X`` lateral (positive right), ``Y`` forward, ``Z`` up, in metres, in the
vehicle's frame with the camera's foot at the origin. The world is the field's ``x`` along the
travel and ``y`` lateral (mm, as in sim.boom_world); the vehicle pose (x, y, heading) places the
camera in it.

What a frame holds (every number with its source or ``ours``):
- Crop rows ``row_spacing_m`` apart (0.6 m, the paper's maize) either side of the guidance line
  (``guidance_y_mm(x)``: the centre line between two rows, the line the vehicle should follow);
  a plant every ``plant_spacing_m`` (0.25 m, ours: a common maize sowing) with 2 cm scatter and
  5 % gaps.
- Plants at the three growth heights of Table 1 (30, 40, 80 cm) as 3-D leaves (maize is
  distichous: the leaves alternate in one plane, ours), more leaves and larger with height, their
  size calibrated (``LEAF_SCALE``) so that the frames' target pixel ratio falls in the middle of
  Table 1's range at each stage (7.4, 9.8 and 12.7 %); at 80 cm nine leaves a plant, long and
  narrow, their tips reaching the middle of the inter-row where the neighbouring row's meet them
  (sec. 3.1: "overlapped with each other, close to ridge sealing").
- Weeds at ``weeds_per_m2`` (Table 1: 11-44 plants/m^2) as small rosettes.
- Soil with the paper's colour statistics (sec. 2.2.2, Figure 4a: soil B above R and G),
  texture and clods.
- Light: the three bands of Table 1 (4.57-6.09, 7.43-8.54, 10.27-11.36 wLux) as exposure gains
  proportional to the band's illuminance at a fixed exposure; the top band over-exposes (clipping
  and glare, sec. 3.1): the camera's fixed exposure (``EXPOSURE``) is the one at which the
  maize leaf's green channel reaches full scale at the top band's lower bound, so the top band
  clips the leaves (their green stops at 255 while red and blue still grow: a paler leaf) and
  the two lower bands do not (until session 25 the exposure put that leaf at 192-213 in the top
  band, nothing clipped but the glare's far field, and the top band cost the paper's pipeline
  one point where Table 1 shows five to ten); cast shadows of the vehicle.
- Vibration: pitch and roll of the camera each frame (``vibration_deg`` sd, ours); wind moves
  the leaves (``wind_m_s``: 2.89 m/s in the Kalman test, sec. 2.4.3).

Every frame comes with its truth: the guidance line on the ground (heading to the vehicle's axis,
lateral offset at the aiming point) and the same line and the crop rows in the image. The same
seed and pose draw the same frame, bit for bit (each metre of field draws its plants from its own
seed, so the field does not depend on which frames were rendered before).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import cv2
import numpy as np

__all__ = ["CameraGeometry", "SceneSpec", "FrameTruth", "SyntheticCamera", "LIGHT_BANDS",
           "GROWTH_HEIGHTS_CM", "LEAF_SCALE", "leaf_scale", "straight_rows", "curved_rows"]

GROWTH_HEIGHTS_CM = (30, 40, 80)           # Table 1's three stages
# Table 1's illumination bands (wLux = 10^4 lux): name -> (low, high)
LIGHT_BANDS = {"low": (4.57, 6.09), "mid": (7.43, 8.54), "high": (10.27, 11.36)}


@dataclass(frozen=True)
class CameraGeometry:
    """The camera's mounting and optics; ``project`` and ``ground`` map between the ground (or a
    plane ``plane_z_m`` above it) and the image. ``pitch_deg`` and ``roll_deg`` perturb the
    mounting (vibration)."""

    width: int = 1920
    height: int = 1080
    height_m: float = 1.2
    depression_deg: float = 60.0
    hfov_deg: float = 90.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size {self.width}x{self.height} must be at least 1x1")
        if not 0.2 <= self.height_m <= 10.0:
            raise ValueError(f"camera height {self.height_m} m is outside 0.2..10 m")
        if not 0.0 < self.hfov_deg <= 150.0:
            # (a narrow portrait frame's view across is a degree or two: scaled())
            raise ValueError(f"horizontal field of view {self.hfov_deg} deg is outside "
                             f"(0, 150]")
        if self.depression_deg - self.vfov_deg / 2 <= 1.0 or self.depression_deg > 90.0:
            raise ValueError(f"a depression of {self.depression_deg} deg with a vertical view of "
                             f"{self.vfov_deg:.1f} deg does not keep the horizon out of the image")

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.focal_px))

    def scaled(self, width: int, height: int) -> "CameraGeometry":
        """The same camera at another resolution: the field of view stays on the image's longer
        side. For a landscape frame that is its width (``hfov_deg`` as given); a portrait frame
        is the camera turned on its side, the view across its width then the narrower one (a
        phone's 1080x1920 with 90 deg across its width would see 121 deg from top to bottom,
        the horizon with it, and was refused)."""
        if height <= width or self.height > self.width:
            return replace(self, width=width, height=height)
        long_half = math.tan(math.radians(self.hfov_deg) / 2.0)
        hfov = math.degrees(2.0 * math.atan(long_half * width / height))
        return replace(self, width=width, height=height, hfov_deg=hfov)

    def _basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = math.radians(self.depression_deg + self.pitch_deg)
        z = np.array([0.0, math.cos(d), -math.sin(d)])          # optical axis
        y = np.array([0.0, -math.sin(d), -math.cos(d)])         # image down
        x = np.array([1.0, 0.0, 0.0])                           # image right
        r = math.radians(self.roll_deg)
        if r:
            x, y = math.cos(r) * x + math.sin(r) * y, -math.sin(r) * x + math.cos(r) * y
        return x, y, z

    def project(self, X, Y, Z=0.0):
        """Pixel (u, v) of ground points (arrays, metres) and their depth along the axis."""
        bx, by, bz = self._basis()
        X, Y, Z = np.broadcast_arrays(np.asarray(X, float), np.asarray(Y, float),
                                      np.asarray(Z, float) - self.height_m)
        xc = bx[0] * X + bx[1] * Y + bx[2] * Z
        yc = by[0] * X + by[1] * Y + by[2] * Z
        zc = bz[0] * X + bz[1] * Y + bz[2] * Z
        f = self.focal_px
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.width / 2.0 + f * xc / zc
            v = self.height / 2.0 + f * yc / zc
        return u, v, zc

    def ground(self, u, v, plane_z_m: float = 0.0):
        """Ground (X, Y) in metres of pixels (u, v) on the plane ``plane_z_m`` above the ground;
        NaN where the ray does not meet the plane ahead."""
        bx, by, bz = self._basis()
        f = self.focal_px
        a = (np.asarray(u, float) - self.width / 2.0) / f
        b = (np.asarray(v, float) - self.height / 2.0) / f
        rx = a * bx[0] + b * by[0] + bz[0]
        ry = a * bx[1] + b * by[1] + bz[1]
        rz = a * bx[2] + b * by[2] + bz[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (plane_z_m - self.height_m) / rz
            t = np.where(t > 0, t, np.nan)
        return t * rx, t * ry

    def row_at_distance(self, y_m: float, plane_z_m: float = 0.0) -> float:
        """The image row (v) where the ground ``y_m`` ahead appears on the centre column."""
        _, v, _ = self.project(0.0, y_m, plane_z_m)
        return float(v)

    @property
    def d_min_m(self) -> float:
        """Formula (5)'s D_min: ground distance of the image's bottom edge."""
        return float(self.ground(self.width / 2.0, self.height)[1])

    @property
    def d_max_m(self) -> float:
        """Formula (5)'s D_max: ground distance of the image's top edge (the aiming point)."""
        return float(self.ground(self.width / 2.0, 0.0)[1])


def straight_rows(offset_mm: float = 0.0, heading_deg: float = 0.0) -> Callable[[float], float]:
    """A straight guidance line ``offset_mm`` beside the camera at x = 0 and at ``heading_deg``
    to the travel (an oblique row)."""
    k = math.tan(math.radians(heading_deg))
    return lambda x_mm: offset_mm + k * x_mm


def curved_rows(offset_mm: float = 0.0, heading_deg: float = 0.0, radius_m: float = 8.0,
                start_mm: float = 0.0) -> Callable[[float], float]:
    """A guidance line straight up to ``start_mm`` (``offset_mm`` beside the camera at x = 0, at
    ``heading_deg``), bending from there on with ``radius_m`` (positive: to the right)."""
    k = math.tan(math.radians(heading_deg))
    r = radius_m * 1000.0

    def y(x_mm: float) -> float:
        b = x_mm - start_mm
        return offset_mm + k * x_mm + (b * b / (2.0 * r) if b > 0 else 0.0)

    return y


@dataclass(frozen=True)
class SceneSpec:
    """What the field and the light look like (module docstring for the sources)."""

    growth_cm: float = 30.0
    light: str = "mid"
    lux_w: float | None = None          # a value inside the band; drawn from it when None
    weeds_per_m2: float = 20.0
    row_spacing_m: float = 0.6
    plant_spacing_m: float = 0.25
    vibration_deg: float = 0.4
    wind_m_s: float = 1.0
    shadow: bool = True
    clods_per_m2: float = 6.0

    def __post_init__(self) -> None:
        if not 5.0 <= self.growth_cm <= 120.0:
            raise ValueError(f"growth height {self.growth_cm} cm is outside 5..120 cm")
        if self.light not in LIGHT_BANDS:
            raise ValueError(f"light band {self.light!r} is not one of {', '.join(LIGHT_BANDS)}")
        if not 0.0 <= self.weeds_per_m2 <= 400.0:
            raise ValueError(f"weed density {self.weeds_per_m2} /m^2 is outside 0..400")
        if not 0.2 <= self.row_spacing_m <= 2.0 or not 0.05 <= self.plant_spacing_m <= 1.0:
            raise ValueError(f"row spacing {self.row_spacing_m} m (0.2..2) or plant spacing "
                             f"{self.plant_spacing_m} m (0.05..1) out of range")
        if not 0.0 <= self.vibration_deg <= 10.0 or not 0.0 <= self.wind_m_s <= 30.0:
            raise ValueError(f"vibration {self.vibration_deg} deg (0..10) or wind "
                             f"{self.wind_m_s} m/s (0..30) out of range")


@dataclass
class FrameTruth:
    """The frame's truth: the guidance line on the ground in the vehicle's frame (heading to the
    axis, positive to the right; offset at the aiming point ``aim_m`` ahead of the camera,
    positive to the right) and in the image (``guidance_px``: the stems' line at the plane
    ``plane_z_m``, through the actual, vibrating camera)."""

    heading_deg: float
    offset_cm: float
    aim_m: float
    plane_z_m: float
    guidance_px: list = field(default_factory=list)     # [[u, v], ...] top to bottom
    rows_px: list = field(default_factory=list)         # per crop row [[u, v], ...]
    target_pixel_ratio: float = 0.0
    lux_w: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def as_json(self) -> dict:
        return {"heading_deg": round(self.heading_deg, 4), "offset_cm": round(self.offset_cm, 4),
                "aim_m": round(self.aim_m, 4), "target_pixel_ratio":
                round(self.target_pixel_ratio, 5), "lux_w": round(self.lux_w, 3)}


# the scene's colours, BGR, at _MID_LUX before the camera's exposure (sec. 2.2.2, Figure 4a:
# soil B > R, G; maize G >> R, B)
_SOIL_BGR = np.array([128.0, 122.0, 121.0], dtype=np.float32)
_LEAF_BGR = np.array([58.0, 150.0, 92.0], dtype=np.float32)
_WEED_BGR = np.array([62.0, 128.0, 104.0], dtype=np.float32)
_MID_LUX = 8.0
#: the camera's fixed exposure: the leaf's green at full scale (255) at the top band's lower
#: bound, 10.27 wLux (module docstring, "Light"); 1.324
EXPOSURE = 255.0 / (float(_LEAF_BGR[1]) * LIGHT_BANDS["high"][0] / _MID_LUX)

# Leaf size against growth height: (growth cm, factor on the leaves' length, factor on their
# width), linear in between, constant outside. Without it (factors 1: leaves 0.7 of the plant's
# height long, 2 cm + 5 % of it wide, a common maize habit) the frames held 10.5, 15.9 and
# 52.9 % target pixels at the three stages, where Table 1 reports 5.2-9.57, 6.7-12.9 and
# 9.1-16.3 % (over its light bands): the paper's 80 cm maize covers a seventh of its frames,
# not half. So: at 30 and 40 cm one factor on both, calibrated so that the frames' mean ratio
# falls in the middle of Table 1's range (7.4 and 9.8 %); at 80 cm the length from sec. 3.1
# ("obviously enlarged, and overlapped with each other, close to ridge sealing": the longest
# leaf's tip reaches the middle of the inter-row, 0.3 m from its stem) and the width calibrated
# to the middle of the range (12.7 %). Calibrated on seed 1's frames; tests/test_camera.py
# checks the ratio on another seed's.
LEAF_SCALE = ((30.0, 0.82, 0.82), (40.0, 0.76, 0.76), (80.0, 0.58, 0.25))


def leaf_scale(growth_cm: float) -> tuple[float, float]:
    """The factors on leaf length and on leaf width at ``growth_cm`` (``LEAF_SCALE``)."""
    hs, kl, kw = zip(*LEAF_SCALE)
    return float(np.interp(growth_cm, hs, kl)), float(np.interp(growth_cm, hs, kw))


class SyntheticCamera:
    """Renders frames of a maize field. ``guidance_y_mm(x_mm)`` is the field's guidance line
    (world coordinates, see the module docstring); ``render(x_mm, y_mm, heading_rad)`` the frame
    from a vehicle whose camera stands at (x_mm, y_mm) heading ``heading_rad`` (the slope of its
    path), with the frame's truth."""

    def __init__(self, guidance_y_mm: Callable[[float], float], scene: SceneSpec = SceneSpec(),
                 geometry: CameraGeometry | None = None, seed: int = 1,
                 size: tuple[int, int] = (1920, 1080)) -> None:
        self.guidance_y_mm = guidance_y_mm
        self.scene = scene
        if geometry is None:
            # formula (5)'s H is the camera's height above the canopy: 1.2 m above the crop
            # (scaled: the view of 90 deg stays on the longer side, a portrait size too)
            geometry = CameraGeometry(height_m=1.2 + scene.growth_cm / 100.0).scaled(*size)
        self.geometry = geometry
        self._cache: dict = {}
        self.seed = int(seed) & 0xFFFFFFFF
        g = geometry
        rng = np.random.default_rng([self.seed, 7])
        # soil texture: a fixed grain field twice the frame, cut at a place that moves with the
        # travel; low-frequency brightness from a coarse grid
        self._grain = rng.normal(0.0, 7.0, (2 * g.height // 4 + 4, 2 * g.width // 4 + 4)
                                 ).astype(np.float32)
        self._frame_no = 0

    # -- the field -------------------------------------------------------------------------
    def _tile_plants(self, tile: int) -> np.ndarray:
        """Plants of the metre ``tile`` of travel: rows of (x_mm, crop row j, lateral offset mm
        from the row line, plant seed); crop row j (-4..3) lies at the guidance line +
        (j + 0.5) * spacing."""
        key = ("p", tile)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        s = self.scene
        out = []
        step = s.plant_spacing_m * 1000.0
        first = math.ceil(tile * 1000.0 / step)
        last = math.floor((tile + 1) * 1000.0 / step - 1e-9)
        ks = np.arange(first, last + 1)
        for j in range(-4, 4):
            rng = np.random.default_rng([self.seed, 1, tile + 100000, j + 10])
            n = ks.size
            x = ks * step + rng.normal(0.0, 0.08 * step, n)
            lat = rng.normal(0.0, 20.0, n)
            keep = rng.random(n) >= 0.05                # 5 % gaps
            seeds = rng.integers(2**31, size=n)
            out.append(np.stack([x, np.full(n, j), lat, seeds], 1)[keep])
        arr = np.concatenate(out) if out else np.zeros((0, 4))
        # every plant draws its leaves from its own seed (so a plant looks the same in every
        # frame): drawn once, with its tile, as the columns after the four above
        m = 3 + 6 * self._n_leaves_max()
        draws = np.stack([np.random.default_rng(int(sd)).random(m) for sd in arr[:, 3]]) \
            if len(arr) else np.zeros((0, m))
        arr = np.concatenate([arr, draws], 1)
        self._cache[key] = arr
        return arr

    def _tile_ground(self, tile: int, half_width_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Weeds (x_mm, lateral mm from the guidance line, seed) and clods (x, lateral, radius
        mm, shade) of the metre ``tile``."""
        key = ("g", tile)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        s = self.scene
        rng = np.random.default_rng([self.seed, 2, tile + 100000])
        area = 2 * half_width_mm / 1000.0
        n_w = int(rng.poisson(s.weeds_per_m2 * area))
        weeds = np.stack([tile * 1000.0 + rng.uniform(0, 1000.0, n_w),
                          rng.uniform(-half_width_mm, half_width_mm, n_w),
                          rng.integers(2**31, size=n_w).astype(float)], 1)
        # each weed's shape from its own seed, drawn once: the columns after the three above
        shape = np.stack([np.random.default_rng(int(sd)).random(12) for sd in weeds[:, 2]]) \
            if n_w else np.zeros((0, 12))
        weeds = np.concatenate([weeds, shape], 1)
        n_c = int(rng.poisson(s.clods_per_m2 * area))
        clods = np.stack([tile * 1000.0 + rng.uniform(0, 1000.0, n_c),
                          rng.uniform(-half_width_mm, half_width_mm, n_c),
                          rng.uniform(15.0, 60.0, n_c), rng.uniform(-0.25, 0.2, n_c)], 1)
        self._cache[key] = (weeds, clods)
        if len(self._cache) > 64:
            self._cache.pop(next(iter(self._cache)))
        return weeds, clods

    # -- rendering -------------------------------------------------------------------------
    def render(self, x_mm: float, y_mm: float = 0.0, heading_rad: float = 0.0,
               frame_seed: int | None = None) -> tuple[np.ndarray, FrameTruth]:
        """The BGR uint8 frame and its truth. ``frame_seed`` draws the frame's own randomness
        (vibration, wind, light within the band, the shadow); by default the frame counter."""
        s = self.scene
        fs = self._frame_no if frame_seed is None else int(frame_seed)
        self._frame_no += 1
        frng = np.random.default_rng([self.seed, 3, fs & 0xFFFFFFFF])
        pitch = float(frng.normal(0.0, s.vibration_deg)) if s.vibration_deg else 0.0
        roll = float(frng.normal(0.0, s.vibration_deg)) if s.vibration_deg else 0.0
        g = replace(self.geometry, pitch_deg=pitch, roll_deg=roll)
        lo, hi = LIGHT_BANDS[s.light]
        lux = s.lux_w if s.lux_w is not None else float(frng.uniform(lo, hi))
        gain = lux / _MID_LUX * EXPOSURE
        cos_h, sin_h = math.cos(heading_rad), math.sin(heading_rad)
        W, H = g.width, g.height
        # the field drawn around the view of the camera at rest (the tiles must not depend on
        # a frame's vibration: a metre of field looks the same in every frame)
        nominal = self.geometry
        d_far = nominal.d_max_m + 0.5
        half_w_m = (math.hypot(d_far, nominal.height_m) + 0.3) * \
            math.tan(math.radians(nominal.hfov_deg) / 2) * 1.1

        def to_cam(xw, yw):
            dx, dy = xw - x_mm, yw - y_mm
            return (-dx * sin_h + dy * cos_h) / 1000.0, (dx * cos_h + dy * sin_h) / 1000.0

        def in_view(X, Y, margin):
            return (Y > -margin) & (Y < d_far + margin) & (np.abs(X) < half_w_m + margin)

        # soil: base colour, a fixed grain that moves with the travel, low-frequency brightness
        gh, gw = self._grain.shape
        sh_, sw_ = H // 4 + 1, W // 4 + 1
        oy = int((x_mm / 4.0) % max(1, gh - sh_))
        ox = int(fs * 37 % max(1, gw - sw_))
        lum = self._grain[oy:oy + sh_, ox:ox + sw_] + cv2.resize(
            frng.normal(0.0, 9.0, (6, 10)).astype(np.float32), (sw_, sh_),
            interpolation=cv2.INTER_CUBIC)
        lum = cv2.resize(lum, (W, H), interpolation=cv2.INTER_LINEAR)
        img = cv2.merge([lum + float(c) for c in _SOIL_BGR])
        t0 = int(math.floor((x_mm - 800.0 - half_w_m * 1000 * abs(sin_h)) / 1000.0))
        t1 = int(math.floor((x_mm + (d_far + 0.8) * 1000.0 + half_w_m * 1000 * abs(sin_h))
                            / 1000.0))
        tiles = range(t0, t1 + 1)
        ground = [self._tile_ground(t, half_w_m * 1000.0 + 800.0) for t in tiles]
        # clods: darker or lighter patches on the ground
        clods = np.concatenate([c for _, c in ground]) if ground else np.zeros((0, 4))
        if clods.size:
            X, Y = to_cam(clods[:, 0], self._line(clods[:, 0]) + clods[:, 1])
            sel = in_view(X, Y, 0.1)
            ang = np.linspace(0, 2 * np.pi, 9)[:-1]
            r = clods[sel, 2:3] / 1000.0
            u, v, zc = g.project(X[sel, None] + r * np.cos(ang), Y[sel, None] + r * 0.7 *
                                 np.sin(ang))
            self._paint(img, None, u, v, zc, _SOIL_BGR[None, :] * (1.0 + clods[sel, 3:4]))
        # weeds, then the crop over them
        weeds = np.concatenate([w for w, _ in ground]) if ground else np.zeros((0, 3))
        if weeds.size:
            X, Y = to_cam(weeds[:, 0], self._line(weeds[:, 0]) + weeds[:, 1])
            sel = in_view(X, Y, 0.1)
            Xs, Ys, Zs, col = self._weeds(X[sel], Y[sel], weeds[sel, 3:])
            u, v, zc = g.project(Xs, Ys, Zs)
            self._paint(img, None, u, v, zc, col)
        plants = np.concatenate([self._tile_plants(t) for t in tiles])
        mask = np.zeros((H, W), dtype=np.uint8)
        if plants.size:
            yw = self._line(plants[:, 0]) + (plants[:, 1] + 0.5) * s.row_spacing_m * 1000.0 \
                + plants[:, 2]
            X, Y = to_cam(plants[:, 0], yw)
            sel = in_view(X, Y, 0.9)
            Xs, Ys, Zs, col, depth = self._leaves(X[sel], Y[sel], plants[sel, 4:], frng)
            order = np.argsort(-depth, kind="stable")     # far to near
            u, v, zc = g.project(Xs[order], Ys[order], Zs[order])
            self._paint(img, mask, u, v, zc, col[order])
        # the vehicle's shadow: a dark band over one side of the near field (lit by the sky
        # only, so bluer)
        if s.shadow and frng.random() < 0.5:
            side = 1 if frng.random() < 0.5 else -1
            x0 = W / 2 + side * W * float(frng.uniform(0.15, 0.45))
            x1 = W / 2 + side * W * float(frng.uniform(0.6, 0.9))
            v0 = H * float(frng.uniform(0.35, 0.7))
            poly = np.array([[x0, H], [x1, H], [x1 + side * 0.1 * W, v0],
                             [x0 + side * 0.05 * W, v0]], dtype=np.int32)
            shade = np.zeros((H, W), dtype=np.float32)
            cv2.fillPoly(shade, [poly], 1.0)
            shade = cv2.GaussianBlur(shade, (0, 0), 6.0 * W / 1920.0 + 0.5)
            tint = (0.62, 0.55, 0.5)
            img = cv2.multiply(img, cv2.merge([1.0 - shade * (1.0 - t) for t in tint]))
        if s.light == "high":
            # over-exposure: glare from the low sun over the far field, the sensor clips
            ys = np.linspace(1.0, 0.0, H, dtype=np.float32)[:, None]
            glare = np.broadcast_to(70.0 / gain * ys ** 2 * float(frng.uniform(0.7, 1.2)),
                                    (H, W)).astype(np.float32)
            img = cv2.add(img, cv2.merge([glare, glare, glare]))
        frame = cv2.convertScaleAbs(img, alpha=gain)      # the exposure; saturates at 255
        truth = self._truth(g, x_mm, heading_rad, to_cam, mask, lux)
        return frame, truth

    def _line(self, x_mm: np.ndarray) -> np.ndarray:
        f = self.guidance_y_mm
        return np.array([f(float(x)) for x in x_mm]) if x_mm.size else np.zeros(0)

    @staticmethod
    def _paint(img, mask, u, v, zc, colours) -> None:
        """Fill polygons (rows of u, v) in their order with their colours; ``mask`` marks the
        crop's pixels."""
        ok = np.all(zc > 0.08, axis=1) & np.all(np.isfinite(u) & np.isfinite(v), axis=1)
        lim = 8 * max(img.shape[:2])
        ok &= (np.abs(u).max(axis=1) < lim) & (np.abs(v).max(axis=1) < lim)
        h, w = img.shape[:2]
        ok &= (u.max(axis=1) >= 0) & (u.min(axis=1) < w) & (v.max(axis=1) >= 0) & \
              (v.min(axis=1) < h)
        pts = np.stack([u, v], 2).round().astype(np.int32)
        cols = np.asarray(colours, dtype=float).tolist()
        for k in np.flatnonzero(ok):
            cv2.fillPoly(img, [pts[k]], cols[k])
            if mask is not None:
                cv2.fillPoly(mask, [pts[k]], 1)

    def _n_leaves_max(self) -> int:
        return 4 + int(round(4 * min(1.0, max(0.0, (self.scene.growth_cm - 20) / 60.0)))) + 1

    def _leaves(self, X, Y, draws, frng):
        """The leaves of the maize plants standing at (X, Y), each with its row of ``draws``
        (``_tile_plants``): 3-D polygons of 14 vertices (see the module docstring) with their
        colours and depths, in arrays."""
        s = self.scene
        n_max = self._n_leaves_max()
        P = X.size
        h = s.growth_cm / 100.0 * (0.85 + 0.3 * draws[:, 0])
        n = np.where(draws[:, 1] < 0.5, n_max - 1, n_max)
        plane = draws[:, 2] * 2.0 * math.pi
        d = draws[:, 3:].reshape(P, n_max, 6)
        i = np.arange(n_max)[None, :]
        az = plane[:, None] + np.where(i % 2 == 1, math.pi, 0.0) + (d[..., 0] - 0.5) * 0.5
        az = az + s.wind_m_s * 0.03 * frng.normal(0.0, 1.0, az.shape)      # wind
        k, kw = leaf_scale(s.growth_cm)
        length = (h * 0.7 * k)[:, None] * (0.85 + 0.15 * d[..., 1]) * (0.55 + 0.45 * (i + 1) /
                                                                       n[:, None])
        z0 = h[:, None] * (0.08 + 0.55 * i / np.maximum(1, n[:, None] - 1)) * 0.8
        rise = 0.5 + 0.5 * d[..., 2]
        droop = (0.6 + 0.5 * d[..., 3]) * (1.0 + s.wind_m_s * 0.02)
        width = ((0.02 + 0.05 * h) * kw)[:, None] * (0.7 + 0.4 * d[..., 4])
        t = np.linspace(0.0, 1.0, 7)
        r = length[..., None] * t * 0.92
        z = np.maximum(z0[..., None] + length[..., None] * (rise[..., None] * t - droop[..., None]
                                                            * t * t) * 0.6, 0.0)
        wd = width[..., None] * np.sin(np.pi * np.clip(t, 0.02, 1.0)) ** 0.6
        ca, sa = np.cos(az)[..., None], np.sin(az)[..., None]
        cx, cy = X[:, None, None] + r * ca, Y[:, None, None] + r * sa
        Xs = np.concatenate([cx - sa * wd / 2, (cx + sa * wd / 2)[..., ::-1]], -1)
        Ys = np.concatenate([cy + ca * wd / 2, (cy - ca * wd / 2)[..., ::-1]], -1)
        Zs = np.concatenate([z, z[..., ::-1]], -1)
        real = i < n[:, None]
        shade = 0.82 + 0.3 * d[..., 5]
        col = _LEAF_BGR[None, None, :] * shade[..., None]
        depth = cy[..., 3]
        return (Xs[real], Ys[real], Zs[real], col[real], depth[real])

    def _weeds(self, X, Y, draws):
        """Small rosettes of 5 leaves (4-vertex polygons) at (X, Y), each with its row of
        ``draws`` (``_tile_ground``)."""
        k = np.arange(5)[None, :]
        az = 2 * math.pi * k / 5 + (draws[:, :5] - 0.5) * 0.6
        L = (0.02 + 0.04 * draws[:, 5:6]) * (0.6 + 0.4 * draws[:, 6:7])
        w = L * 0.45
        ca, sa = np.cos(az), np.sin(az)
        X0, Y0 = X[:, None] + 0 * az, Y[:, None] + 0 * az
        Xs = np.stack([X0, X0 + ca * L * 0.5 - sa * w / 2, X0 + ca * L,
                       X0 + ca * L * 0.5 + sa * w / 2], -1)
        Ys = np.stack([Y0, Y0 + sa * L * 0.5 + ca * w / 2, Y0 + sa * L,
                       Y0 + sa * L * 0.5 - ca * w / 2], -1)
        Zs = np.broadcast_to(np.array([0.01, 0.02, 0.005, 0.02]), Xs.shape)
        col = _WEED_BGR[None, None, :] * (0.8 + 0.35 * draws[:, 7:8, None]) + 0 * az[..., None]
        return Xs.reshape(-1, 4), Ys.reshape(-1, 4), Zs.reshape(-1, 4), col.reshape(-1, 3)

    def plane_z_m(self) -> float:
        """The plane in which the rows' centre lines appear: mid-canopy (ours: the leaf area of a
        young maize plant is spread from the ground to its height)."""
        return 0.5 * self.scene.growth_cm / 100.0

    def _truth(self, g: CameraGeometry, x_mm, heading_rad, to_cam, mask, lux) -> FrameTruth:
        s = self.scene
        nominal = replace(g, pitch_deg=0.0, roll_deg=0.0)
        aim = nominal.d_max_m
        cos_h = math.cos(heading_rad)
        # guidance line sampled along the travel; choose the row gap the camera stands in
        ys = np.linspace(0.0, aim + 0.5, 60)

        def line_at(m):
            pts = []
            for yf in ys:
                # world point yf ahead of the camera along the vehicle's axis, then the
                # guidance line's lateral position there (one fixed-point step for the heading)
                xw = x_mm + yf * 1000.0 * cos_h
                yw = self.guidance_y_mm(xw) + m * s.row_spacing_m * 1000.0
                pts.append(to_cam(xw, yw))
            return np.array(pts)

        base = line_at(0)
        # the gap the camera looks into: the one around its centre line at the image's bottom
        x0 = float(np.interp(nominal.d_min_m, base[:, 1], base[:, 0]))
        m = -round(x0 / s.row_spacing_m)
        line = line_at(m) if m else base
        Xg = float(np.interp(aim, line[:, 1], line[:, 0]))
        dX = np.gradient(line[:, 0], line[:, 1])
        heading = math.degrees(math.atan(float(np.interp(aim, line[:, 1], dX))))
        pz = self.plane_z_m()
        sel = line[:, 1] > 0.05
        u, v, zc = g.project(line[sel, 0], line[sel, 1], pz)
        keep = (zc > 0) & (v >= -0.5) & (v <= g.height + 0.5)
        guid = [[float(a), float(b)] for a, b in zip(u[keep], v[keep])][::-1]
        rows = []
        for j in range(-4, 4):
            off = (j + 0.5) * s.row_spacing_m
            u, v, zc = g.project(line[sel, 0] + off, line[sel, 1], pz)
            keep = (zc > 0) & (v >= -0.5) & (v <= g.height + 0.5) & (u > -0.5 * g.width) & \
                   (u < 1.5 * g.width)
            if keep.sum() >= 2:
                rows.append([[float(a), float(b)] for a, b in zip(u[keep], v[keep])][::-1])
        ratio = float(mask.mean())
        return FrameTruth(heading, Xg * 100.0, aim, pz, guid, rows, ratio, lux,
                          g.pitch_deg, g.roll_deg)
