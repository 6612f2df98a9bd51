"""The test conveyor and its tacho-wheel quadrature encoder (HSC0 on I0.0 / I0.1).

Bench (sec. 2.1.1, Figure 2): belt 3670 x 660 mm, 0.1-2 m/s in 0.05 m/s steps. The tacho wheel
rides on the belt; its encoder's A/B phases go to I0.0/I0.1 and HSC0 counts them in quadrature
(x4) in hardware between scans. HC0 is a signed 32-bit value that wraps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ConveyorSpec", "Conveyor", "TachoEncoder", "wrap_dint"]


def wrap_dint(n: int) -> int:
    return ((n + 0x80000000) & 0xFFFFFFFF) - 0x80000000


@dataclass(frozen=True)
class ConveyorSpec:
    length_mm: float = 3670.0
    width_mm: float = 660.0
    speed_min_m_s: float = 0.1
    speed_max_m_s: float = 2.0
    speed_step_m_s: float = 0.05


class Conveyor:
    """Belt travel ``travel_mm(t_ms) = start_mm + v * t`` (v in m/s is mm/ms)."""

    def __init__(self, speed_m_s: float, spec: ConveyorSpec = ConveyorSpec(),
                 start_mm: float = 0.0, check_steps: bool = False) -> None:
        if not spec.speed_min_m_s <= speed_m_s <= spec.speed_max_m_s:
            raise ValueError(f"belt speed {speed_m_s} m/s is outside the conveyor's "
                             f"{spec.speed_min_m_s}-{spec.speed_max_m_s} m/s")
        if check_steps:
            steps = speed_m_s / spec.speed_step_m_s
            if abs(steps - round(steps)) > 1e-9:
                raise ValueError(f"belt speed {speed_m_s} m/s is not a multiple of "
                                 f"{spec.speed_step_m_s} m/s")
        self.spec = spec
        self.speed_m_s = speed_m_s
        self.start_mm = start_mm

    def travel_mm(self, t_ms: float) -> float:
        return self.start_mm + self.speed_m_s * t_ms

    def time_at_travel(self, x_mm: float) -> float:
        return (x_mm - self.start_mm) / self.speed_m_s


class TachoEncoder:
    """A wheel of ``circumference_mm`` with ``ppr`` pulses per revolution, counted x4."""

    def __init__(self, ppr: int = 500, circumference_mm: float = 200.0, origin: int = 0,
                 quadrature: int = 4) -> None:
        if ppr <= 0 or circumference_mm <= 0:
            raise ValueError("encoder ppr and wheel circumference must be positive")
        self.counts_per_mm = ppr * quadrature / circumference_mm
        self.origin = origin

    def count(self, travel_mm: float) -> int:
        return wrap_dint(self.origin + math.floor(travel_mm * self.counts_per_mm))

    @staticmethod
    def phases(count: int) -> tuple[bool, bool]:
        """(A, B) levels for a x4 count: 00 -> 10 -> 11 -> 01 going forward."""
        return ((False, False), (True, False), (True, True), (False, True))[count & 3]
