"""The spraying boom's world (Zheng et al. 2023, sec. 2.3-2.4): the sliding boom on a DC linear
actuator with a Hall encoder and end limits, the vehicle with its speed encoder and steering
wobble, crop rows (parallel, oblique, S-shaped, a field section) and the camera's guidance
measurements.

Coordinates: ``x_mm`` along the travel, ``y_mm`` lateral (positive to the right). The vehicle's
reference point is on its centre line at the boom; its heading ``psi`` (rad) is the slope of its
path. The nozzle sits at lateral ``vehicle_y + (boom_pos - stroke / 2)``; the camera's aiming
point is ``l1_mm`` ahead of the nozzle along the vehicle's axis, so a yaw of the vehicle moves it
by ``l1 * psi``. Every random part takes a numpy Generator (seeded by the caller).

What the paper gives and what is ours: stroke, actuator speed, 30 fps video, 42 ms per frame,
the extractor's angle and offset errors (Table 2), the visual deviation of every field run
(Table 3, mean and standard deviation of the guidance against the RTK-surveyed plants) and the
Kalman filter's constants (R = 0.1, Q = 0.001) are the paper's; the row geometry of the sand
track, the plant scatter, the vehicle's steering wobble and l1 are our assumptions (the paper
gives none of them) and are the same for both controllers.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["ActuatorSpec", "LinearActuator", "RowLayout", "Vehicle", "WobbleSpec",
           "GuidanceCamera", "CameraSpec", "BoomBench", "LAYOUTS", "kalman_gain"]

LAYOUTS = ("parallel", "oblique", "s-shape", "field")


@dataclass(frozen=True)
class ActuatorSpec:
    stroke_mm: float = 500.0        # sec. 2.3.2: 500 mm stroke
    speed_mm_s: float = 240.0       # theoretical speed 240 mm/s
    counts_per_mm: float = 4.0      # Hall encoder resolution
    coast_mm: float = 0.5           # travel after the PWM stops (motor inertia)


class LinearActuator:
    """Moves at ``speed * duty`` toward the commanded side; stops hard at the ends, where the
    limit switches close. Commanding both directions at once is a wiring fault: it stops."""

    def __init__(self, spec: ActuatorSpec = ActuatorSpec(), start_mm: float = 0.0) -> None:
        if not 0.0 <= start_mm <= spec.stroke_mm:
            raise ValueError(f"start_mm {start_mm} is outside the stroke 0..{spec.stroke_mm}")
        self.spec = spec
        self.pos_mm = start_mm
        self._moving = 0
        self.both_commanded = 0

    def step(self, left: bool, right: bool, duty_pct: int, dt_ms: float) -> None:
        s = self.spec
        if left and right:
            self.both_commanded += 1
            left = right = False
        direction = 1 if right else (-1 if left else 0)
        v = s.speed_mm_s * max(0, min(duty_pct, 100)) / 100.0
        if direction == 0 and self._moving:
            self.pos_mm += self._moving * s.coast_mm
        self.pos_mm += direction * v * dt_ms / 1000.0
        self.pos_mm = min(max(self.pos_mm, 0.0), s.stroke_mm)
        self._moving = direction

    @property
    def counts(self) -> int:
        return int(math.floor(self.pos_mm * self.spec.counts_per_mm))

    @property
    def limit_left(self) -> bool:
        return self.pos_mm <= 0.0

    @property
    def limit_right(self) -> bool:
        return self.pos_mm >= self.spec.stroke_mm


class RowLayout:
    """The crop row: its centre line ``y_mm(x)`` and the plants along it.

    Sand-track layouts (sec. 2.4.4; the paper gives no dimensions, these are ours and fit in the
    500 mm stroke and the guidance filter's +-20 cm): ``parallel`` a straight row ``offset_mm``
    beside the path; ``oblique`` a straight row at ``angle_deg`` that crosses the path at
    ``centre_mm``, from ``-half_span_mm`` to ``+half_span_mm`` (straight before and after); ``s-shape`` one S, a sine of ``amplitude_mm`` and ``wavelength_mm`` starting
    at ``start_mm``; ``field`` a seeder's row that wanders gently (a few sines, random phases).
    Plants stand every ``spacing_mm`` with a lateral scatter of ``scatter_mm`` (sd) about the
    line; the deviation is measured at them, as the paper measured it at the plants.
    """

    def __init__(self, kind: str, rng: np.random.Generator | None = None,
                 offset_mm: float = 80.0, angle_deg: float = 2.0, centre_mm: float = 8000.0,
                 amplitude_mm: float = 120.0, wavelength_mm: float = 12000.0,
                 start_mm: float = 3000.0, half_span_mm: float = 180.0,
                 spacing_mm: float = 250.0,
                 scatter_mm: float = 5.0, length_mm: float = 40000.0) -> None:
        if kind not in LAYOUTS:
            raise ValueError(f"row layout {kind!r} is not one of {', '.join(LAYOUTS)}")
        if spacing_mm <= 0 or scatter_mm < 0:
            raise ValueError(f"plant spacing {spacing_mm} mm must be positive and scatter "
                             f"{scatter_mm} mm not negative")
        self.kind = kind
        self.offset_mm, self.angle_deg, self.centre_mm = offset_mm, angle_deg, centre_mm
        self.amplitude_mm, self.wavelength_mm, self.start_mm = amplitude_mm, wavelength_mm, start_mm
        self.half_span_mm = half_span_mm
        rng = rng if rng is not None else np.random.default_rng(0)
        self._slope = math.tan(math.radians(angle_deg))
        # field: a sum of a few slow sines with random phases (a seeder's row is nearly straight)
        self._waves = [(float(rng.uniform(10.0, 25.0)), float(rng.uniform(8000.0, 25000.0)),
                        float(rng.uniform(0.0, 2 * math.pi))) for _ in range(3)]
        n = int(length_mm // spacing_mm) + 1
        xs = spacing_mm * np.arange(n) + rng.uniform(-0.1, 0.1, n) * spacing_mm
        self.plants = [(float(x), self.y_mm(float(x)) + float(e))
                       for x, e in zip(xs, rng.normal(0.0, scatter_mm, n) if scatter_mm else
                                       np.zeros(n))]

    def y_mm(self, x_mm: float) -> float:
        if self.kind == "parallel":
            return self.offset_mm
        if self.kind == "oblique":
            # laid across the section at the angle, straight lead-in and lead-out of
            # ``half_span_mm`` either side
            return max(-self.half_span_mm, min(self.half_span_mm,
                                               self._slope * (x_mm - self.centre_mm)))
        if self.kind == "s-shape":
            if x_mm <= self.start_mm:
                return 0.0
            return self.amplitude_mm * math.sin(2 * math.pi * (x_mm - self.start_mm)
                                                / self.wavelength_mm)
        return sum(a * math.sin(2 * math.pi * x_mm / w + p) for a, w, p in self._waves)

    def heading_deg(self, x_mm: float, dx: float = 10.0) -> float:
        return math.degrees(math.atan2(self.y_mm(x_mm + dx) - self.y_mm(x_mm - dx), 2 * dx))


@dataclass(frozen=True)
class WobbleSpec:
    """The vehicle's steering wobble: its path's lateral deviation is a damped second-order
    process in travel distance (the driver, or the navigation system, steers back to the line),
    of standard deviation ``sd_mm`` and natural wavelength ``wavelength_mm``."""

    sd_mm: float = 0.0
    wavelength_mm: float = 10000.0
    damping: float = 0.7


#: the speeds a vehicle can drive at, m/s
VEHICLE_SPEED_M_S = (0.05, 3.0)


class Vehicle:
    """Constant speed along x, lateral position ``y_mm`` and heading ``psi`` (rad, the slope of
    its path) from the steering wobble; a speed encoder of ``encoder_counts_per_mm``."""

    def __init__(self, speed_m_s: float, rng: np.random.Generator,
                 wobble: WobbleSpec = WobbleSpec(), encoder_counts_per_mm: float = 1.0) -> None:
        lo, hi = VEHICLE_SPEED_M_S
        if not lo <= speed_m_s <= hi:
            raise ValueError(f"vehicle speed {speed_m_s} m/s is outside {lo:g}..{hi:g} m/s")
        if wobble.sd_mm < 0 or wobble.wavelength_mm <= 0 or wobble.damping <= 0:
            raise ValueError(f"wobble {wobble} needs sd >= 0, wavelength > 0, damping > 0")
        self.speed_m_s = speed_m_s
        self.rng = rng
        self.wobble = wobble
        self.counts_per_mm = encoder_counts_per_mm
        self.x_mm = 0.0
        w = 2 * math.pi / wobble.wavelength_mm
        self._w, self._z = w, wobble.damping
        # stationary start: y ~ N(0, sd), psi ~ N(0, sd * w)
        self._noise = wobble.sd_mm * math.sqrt(4 * wobble.damping * w ** 3)
        self.y_mm = float(rng.normal(0.0, wobble.sd_mm)) if wobble.sd_mm else 0.0
        self.psi = float(rng.normal(0.0, wobble.sd_mm * w)) if wobble.sd_mm else 0.0

    def step(self, dt_ms: float) -> None:
        dx = self.speed_m_s * dt_ms
        self.x_mm += dx
        if self.wobble.sd_mm > 0:
            # y'' = -w^2 y - 2 z w y' + noise, integrated per millimetre-sized substeps
            n = max(1, int(math.ceil(dx / 5.0)))
            h = dx / n
            w, z = self._w, self._z
            g = self._noise * math.sqrt(h)
            for e in self.rng.standard_normal(n):
                self.psi += (-w * w * self.y_mm - 2 * z * w * self.psi) * h + g * float(e)
                self.y_mm += self.psi * h

    @property
    def counts(self) -> int:
        return int(math.floor(self.x_mm * self.counts_per_mm))


def kalman_gain(r: float = 0.1, q: float = 0.001) -> float:
    """Steady-state gain of the paper's scalar Kalman filter (random walk, R, Q; sec. 2.2.4)."""
    p = (q + math.sqrt(q * q + 4 * q * r)) / 2      # a-priori variance at steady state
    return p / (p + r)


@dataclass(frozen=True)
class CameraSpec:
    fps: float = 30.0               # video at 30 fps (sec. 2.1)
    latency_ms: float = 42.0        # 42 ms per frame (sec. 3.1)
    # the extractor's error on one frame (Table 2: mean errors 0.9 deg, 1.1 cm; a mean absolute
    # error of a normal error is 0.8 sd)
    raw_offset_sd_cm: float = 1.4
    raw_heading_sd_deg: float = 1.1
    distorted_share: float = 0.02   # frames thrown off by shaking, leaves, light
    kalman_r: float = 0.1           # sec. 2.2.4: R = 0.1, Q = 0.001, P0 = 0.1
    kalman_q: float = 0.001
    kalman_p0: float = 0.1
    # the guidance line against the plants after the filter: the visual deviation of Table 3
    # (vehicle vibration and leaves), a slow error of this sd and bias over ``visual_ms``
    visual_sd_cm: float = 1.2
    visual_bias_cm: float = 0.0
    visual_ms: float = 300.0


class GuidanceCamera:
    """The vision computer's guidance: each frame measures the row at the aiming point
    (``l1_mm`` ahead of the nozzle along the vehicle's axis) in the vehicle's frame, with the
    extractor's error; a share of frames is distorted. As in the paper, distorted frames
    (beyond 5 deg / 20 cm) are replaced by the previous frame and the Kalman filter smooths
    heading and offset; the visual deviation (Table 3) is added to the filtered line. Each
    frame is delivered ``latency_ms`` after it was taken; a frame due between two polls is
    taken at the poll (poll every scan: within 10 ms)."""

    def __init__(self, rows: RowLayout, vehicle: Vehicle, rng: np.random.Generator,
                 l1_mm: float = 2000.0, spec: CameraSpec = CameraSpec()) -> None:
        if spec.visual_sd_cm < 0 or spec.visual_ms <= 0 or spec.fps <= 0:
            raise ValueError(f"camera {spec} needs fps > 0, visual_sd >= 0, visual_ms > 0")
        self.rows, self.vehicle, self.rng = rows, vehicle, rng
        self.l1_mm, self.spec = l1_mm, spec
        self.period_ms = 1000.0 / spec.fps
        self.next_frame_ms = 0.0
        self.counter = 0
        self._pending: deque[tuple[float, float, float, int]] = deque()
        self._kf: list[float] | None = None   # heading, offset, P heading, P offset
        self._prev_raw: tuple[float, float] | None = None
        self._slow = float(rng.normal(0.0, spec.visual_sd_cm))
        self._a = math.exp(-self.period_ms / spec.visual_ms)
        self.frames = 0

    def true_guidance(self) -> tuple[float, float]:
        """(heading deg, offset cm) of the row at the aiming point in the vehicle's frame."""
        v = self.vehicle
        x_a = v.x_mm + self.l1_mm * math.cos(v.psi)
        y_a = v.y_mm + self.l1_mm * math.sin(v.psi)
        off = (self.rows.y_mm(x_a) - y_a) * math.cos(v.psi) / 10.0
        head = self.rows.heading_deg(x_a) - math.degrees(v.psi)
        return head, off

    def _frame(self) -> tuple[float, float]:
        s = self.spec
        head, off = self.true_guidance()
        if self.rng.random() < s.distorted_share:
            off += float(self.rng.normal(0.0, 25.0))
            head += float(self.rng.normal(0.0, 8.0))
        else:
            off += float(self.rng.normal(0.0, s.raw_offset_sd_cm))
            head += float(self.rng.normal(0.0, s.raw_heading_sd_deg))
        if abs(head) > 5.0 or abs(off) > 20.0:
            if self._prev_raw is not None:
                head, off = self._prev_raw          # distorted: the previous frame stands
        else:
            self._prev_raw = (head, off)
        if self._kf is None:
            self._kf = [head, off, s.kalman_p0, s.kalman_p0]
        else:
            kf = self._kf
            for i, z in ((0, head), (1, off)):
                p = kf[2 + i] + s.kalman_q
                k = p / (p + s.kalman_r)
                kf[i] += k * (z - kf[i])
                kf[2 + i] = (1 - k) * p
        self._slow = self._a * self._slow + s.visual_sd_cm * math.sqrt(1 - self._a ** 2) * float(
            self.rng.standard_normal())
        return self._kf[0], self._kf[1] + s.visual_bias_cm + self._slow

    def poll(self, now_ms: float) -> list[tuple[float, float, int]]:
        """Frames taken up to ``now_ms`` are queued; returns the (heading_deg, offset_cm,
        counter) that became available by ``now_ms``."""
        s = self.spec
        while self.next_frame_ms <= now_ms:
            head, off = self._frame()
            self._pending.append((self.next_frame_ms + s.latency_ms, head, off, self.counter))
            self.counter = (self.counter + 1) & 0xFF
            self.frames += 1
            self.next_frame_ms += self.period_ms
        # one latency for every frame: the queue is in delivery order
        out = []
        while self._pending and self._pending[0][0] <= now_ms:
            _, h, o, c = self._pending.popleft()
            out.append((h, o, c))
        return out


class BoomBench:
    """The boom's world as one runtime driver: HC1 (actuator Hall encoder), HC2 (vehicle
    encoder), I0.4/I0.5 (end limits) in; Q0.0/Q0.2/Q0.3 (PWM, left, right) out. Camera frames go
    to ``on_frame(heading_deg, offset_cm, counter)`` (the host sends them over CAN).

    The deviation is measured where the paper measured it: at each plant between
    ``record_from_mm`` and ``record_to_mm``, the nozzle's lateral position when it passes the
    plant minus the plant's (``deviation_mm``); ``track`` keeps (x, row y, nozzle y) every scan
    for the plots."""

    name = "boom-bench"

    def __init__(self, rows: RowLayout, vehicle: Vehicle, camera: GuidanceCamera,
                 actuator: LinearActuator, on_frame=None, record_from_mm: float = 2000.0,
                 record_to_mm: float = math.inf) -> None:
        self.rows, self.vehicle, self.camera, self.actuator = rows, vehicle, camera, actuator
        self.on_frame = on_frame
        self.record_from_mm, self.record_to_mm = record_from_mm, record_to_mm
        self.deviation_mm: list[float] = []
        self.plants_passed: list[tuple[float, float, float]] = []   # (x, plant y, nozzle y)
        self.track: list[tuple[float, float, float]] = []   # (x, row y, nozzle y)
        self._last_ms: int | None = None
        self._plants = [p for p in rows.plants if record_from_mm <= p[0] <= record_to_mm]
        self._next_plant = 0
        self._prev = (vehicle.x_mm, self.nozzle_y_mm())

    def nozzle_y_mm(self) -> float:
        a = self.actuator
        return self.vehicle.y_mm + (a.pos_mm - a.spec.stroke_mm / 2) * math.cos(self.vehicle.psi)

    def open(self, image) -> None:
        pass

    def read_inputs(self, image, now_ms: int) -> None:
        image.HC[1] = self.actuator.counts
        image.HC[2] = self.vehicle.counts
        i0 = image.I[0] & ~0x30 & 0xFF
        if self.actuator.limit_left:
            i0 |= 0x10
        if self.actuator.limit_right:
            i0 |= 0x20
        image.I[0] = i0

    def write_outputs(self, image, now_ms: int) -> None:
        dt = 10.0 if self._last_ms is None else float(now_ms - self._last_ms)
        self._last_ms = now_ms
        q = image.Q[0]
        self.actuator.step(bool(q & 0x04), bool(q & 0x08), 100 if q & 0x01 else 0, dt)
        self.vehicle.step(dt)
        for heading, offset, counter in self.camera.poll(now_ms):
            if self.on_frame is not None:
                self.on_frame(heading, offset, counter)
        x = self.vehicle.x_mm
        noz = self.nozzle_y_mm()
        x0, n0 = self._prev
        plants = self._plants
        while self._next_plant < len(plants) and plants[self._next_plant][0] <= x:
            px, py = plants[self._next_plant]
            f = (px - x0) / (x - x0) if x > x0 else 1.0
            ny = n0 + f * (noz - n0)
            self.deviation_mm.append(ny - py)
            self.plants_passed.append((px, py, ny))
            self._next_plant += 1
        self._prev = (x, noz)
        if self.record_from_mm <= x <= self.record_to_mm and len(self.track) < 200000:
            self.track.append((x, self.rows.y_mm(x), noz))

    def close(self) -> None:
        pass
