"""The spraying boom's world (Zheng et al. 2023, sec. 2.3-2.4): the sliding boom on a DC linear
actuator with a Hall encoder and end limits, the vehicle with its speed encoder and steering
wobble, crop rows (parallel, oblique, S-shaped, a field section) and the camera's guidance
measurements.

Coordinates: ``x_mm`` along the travel, ``y_mm`` lateral (positive to the right). The boom's
nozzle sits at lateral ``vehicle_y + (boom_pos - stroke / 2)``; the camera's aiming point is
``l1_mm`` ahead of the nozzle. Every random part takes a numpy Generator (seeded by the caller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ActuatorSpec", "LinearActuator", "RowLayout", "Vehicle", "GuidanceCamera",
           "CameraSpec", "LAYOUTS"]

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
    """The crop row's lateral position y(x) for the sand-track layouts (sec. 2.4.4) and a field
    section: ``parallel`` a straight row offset from the path, ``oblique`` a straight row at an
    angle, ``s-shape`` a sine, ``field`` a gently wandering row."""

    def __init__(self, kind: str, rng: np.random.Generator | None = None,
                 offset_mm: float = 60.0, angle_deg: float = 2.0,
                 amplitude_mm: float = 120.0, wavelength_mm: float = 8000.0) -> None:
        if kind not in LAYOUTS:
            raise ValueError(f"row layout {kind!r} is not one of {', '.join(LAYOUTS)}")
        self.kind = kind
        self.offset_mm, self.angle_deg = offset_mm, angle_deg
        self.amplitude_mm, self.wavelength_mm = amplitude_mm, wavelength_mm
        rng = rng if rng is not None else np.random.default_rng(0)
        # field: a sum of a few slow sines with random phases
        self._waves = [(float(rng.uniform(20.0, 60.0)), float(rng.uniform(6000.0, 20000.0)),
                        float(rng.uniform(0.0, 2 * math.pi))) for _ in range(3)]

    def y_mm(self, x_mm: float) -> float:
        if self.kind == "parallel":
            return self.offset_mm
        if self.kind == "oblique":
            return math.tan(math.radians(self.angle_deg)) * x_mm
        if self.kind == "s-shape":
            return self.amplitude_mm * math.sin(2 * math.pi * x_mm / self.wavelength_mm)
        return sum(a * math.sin(2 * math.pi * x_mm / w + p) for a, w, p in self._waves)

    def heading_deg(self, x_mm: float, dx: float = 10.0) -> float:
        return math.degrees(math.atan2(self.y_mm(x_mm + dx) - self.y_mm(x_mm - dx), 2 * dx))


class Vehicle:
    """Constant speed along x; lateral wobble from steering, an Ornstein-Uhlenbeck process of
    standard deviation ``wobble_sd_mm`` and correlation length ``wobble_len_mm`` (navigation
    off: the driver's steering; on: a much smaller residual)."""

    def __init__(self, speed_m_s: float, rng: np.random.Generator, wobble_sd_mm: float = 0.0,
                 wobble_len_mm: float = 3000.0, encoder_counts_per_mm: float = 1.0) -> None:
        if not 0.05 <= speed_m_s <= 3.0:
            raise ValueError(f"vehicle speed {speed_m_s} m/s is outside 0.05..3 m/s")
        self.speed_m_s = speed_m_s
        self.rng = rng
        self.wobble_sd_mm, self.wobble_len_mm = wobble_sd_mm, wobble_len_mm
        self.counts_per_mm = encoder_counts_per_mm
        self.x_mm = 0.0
        self.y_mm = 0.0

    def step(self, dt_ms: float) -> None:
        dx = self.speed_m_s * dt_ms
        self.x_mm += dx
        if self.wobble_sd_mm > 0:
            a = math.exp(-dx / self.wobble_len_mm)
            self.y_mm = a * self.y_mm + self.wobble_sd_mm * math.sqrt(1 - a * a) * float(
                self.rng.standard_normal())

    @property
    def counts(self) -> int:
        return int(math.floor(self.x_mm * self.counts_per_mm))


@dataclass(frozen=True)
class CameraSpec:
    fps: float = 30.0               # video at 30 fps (sec. 2.1)
    latency_ms: float = 42.0        # 42 ms per frame (sec. 3.1)
    offset_sd_cm: float = 1.1       # offset error of the extractor (Table 2)
    heading_sd_deg: float = 0.9     # angle error (Table 2)
    distorted_share: float = 0.02   # frames thrown off by shaking, leaves, light


class GuidanceCamera:
    """Guidance measurements: each frame measures the row at the aiming point (``l1_mm`` ahead
    of the nozzle) relative to the vehicle centre line, with the extractor's error, and delivers
    it ``latency_ms`` later. A share of frames is distorted (large errors), as in the field.
    A frame due between two polls is taken at the poll (poll every scan: within 10 ms)."""

    def __init__(self, rows: RowLayout, vehicle: Vehicle, rng: np.random.Generator,
                 l1_mm: float = 1000.0, spec: CameraSpec = CameraSpec()) -> None:
        self.rows, self.vehicle, self.rng = rows, vehicle, rng
        self.l1_mm, self.spec = l1_mm, spec
        self.period_ms = 1000.0 / spec.fps
        self.next_frame_ms = 0.0
        self.counter = 0
        self._pending: list[tuple[float, float, float, int]] = []

    def poll(self, now_ms: float) -> list[tuple[float, float, int]]:
        """Frames taken up to ``now_ms`` are queued; returns the (heading_deg, offset_cm,
        counter) that became available by ``now_ms``."""
        s = self.spec
        while self.next_frame_ms <= now_ms:
            x_p = self.vehicle.x_mm + self.l1_mm
            off = (self.rows.y_mm(x_p) - self.vehicle.y_mm) / 10.0
            head = self.rows.heading_deg(x_p)
            if self.rng.random() < s.distorted_share:
                off += float(self.rng.normal(0.0, 25.0))
                head += float(self.rng.normal(0.0, 8.0))
            else:
                off += float(self.rng.normal(0.0, s.offset_sd_cm))
                head += float(self.rng.normal(0.0, s.heading_sd_deg))
            self._pending.append((self.next_frame_ms + s.latency_ms, head, off, self.counter))
            self.counter = (self.counter + 1) & 0xFF
            self.next_frame_ms += self.period_ms
        out = [(h, o, c) for t, h, o, c in self._pending if t <= now_ms]
        self._pending = [p for p in self._pending if p[0] > now_ms]
        return out


class BoomBench:
    """The boom's world as one runtime driver: HC1 (actuator Hall encoder), HC2 (vehicle
    encoder), I0.4/I0.5 (end limits) in; Q0.0/Q0.2/Q0.3 (PWM, left, right) out. Camera frames go
    to ``on_frame(heading_deg, offset_cm, counter)`` (the host sends them over CAN). After each
    scan it records the deviation between the nozzle and the row at the nozzle."""

    name = "boom-bench"

    def __init__(self, rows: RowLayout, vehicle: Vehicle, camera: GuidanceCamera,
                 actuator: LinearActuator, on_frame=None, record_from_mm: float = 2000.0) -> None:
        self.rows, self.vehicle, self.camera, self.actuator = rows, vehicle, camera, actuator
        self.on_frame = on_frame
        self.record_from_mm = record_from_mm
        self.deviation_mm: list[float] = []
        self.track: list[tuple[float, float, float]] = []   # (x, row y, nozzle y)
        self._last_ms: int | None = None

    def nozzle_y_mm(self) -> float:
        a = self.actuator
        return self.vehicle.y_mm + (a.pos_mm - a.spec.stroke_mm / 2)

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
        row = self.rows.y_mm(x)
        noz = self.nozzle_y_mm()
        if x >= self.record_from_mm:
            self.deviation_mm.append(noz - row)
            if len(self.track) < 100000:
                self.track.append((x, row, noz))

    def close(self) -> None:
        pass
