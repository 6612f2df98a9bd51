"""The guidance over a frame sequence (Zheng et al. 2023, sec. 2.2.1 and 2.2.4): the distortion
rule (a frame whose heading exceeds 5 deg or whose offset exceeds 20 cm is distorted and the
previous frame's guidance stands in for it) and a Kalman filter on heading and offset, each a
random walk (A = H = 1) with R = 0.1, Q = 0.001 and P0 = 0.1."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ScalarKalman", "GuidanceTracker", "FilteredGuidance"]


class ScalarKalman:
    """Formula (4) for a scalar random walk: predict x, P + Q; gain K = P / (P + R); correct."""

    def __init__(self, r: float = 0.1, q: float = 0.001, p0: float = 0.1) -> None:
        if r <= 0 or q < 0 or p0 < 0:
            raise ValueError(f"Kalman R {r} must be > 0, Q {q} and P0 {p0} >= 0")
        self.r, self.q, self.p0 = r, q, p0
        self.x: float | None = None
        self.p = p0

    def update(self, z: float) -> float:
        if self.x is None:
            self.x, self.p = float(z), self.p0
            return self.x
        p = self.p + self.q
        k = p / (p + self.r)
        self.x += k * (float(z) - self.x)
        self.p = (1.0 - k) * p
        return self.x

    def reset(self) -> None:
        self.x, self.p = None, self.p0


@dataclass(frozen=True)
class FilteredGuidance:
    heading_deg: float | None
    offset_cm: float | None
    raw_heading_deg: float | None
    raw_offset_cm: float | None
    distorted: bool
    valid: bool
    fresh: bool          # False when the frame found nothing and the previous guidance stands


class GuidanceTracker:
    """Frame by frame: a frame beyond ``max_heading_deg`` / ``max_offset_cm`` is replaced by the
    previous good frame (sec. 2.2.1), the result goes through the two Kalman filters. A frame
    with no guidance at all leaves the filtered guidance as it was and is reported not fresh;
    after ``max_missing`` such frames in a row the guidance is invalid (the ECU must not act on
    a stale line)."""

    def __init__(self, r: float = 0.1, q: float = 0.001, p0: float = 0.1,
                 max_heading_deg: float = 5.0, max_offset_cm: float = 20.0,
                 max_missing: int = 5) -> None:
        self.heading = ScalarKalman(r, q, p0)
        self.offset = ScalarKalman(r, q, p0)
        self.max_heading_deg, self.max_offset_cm = max_heading_deg, max_offset_cm
        self.max_missing = max_missing
        self._prev: tuple[float, float] | None = None
        self.missing = 0
        self.distorted = 0

    def update(self, heading_deg: float | None, offset_cm: float | None) -> FilteredGuidance:
        if heading_deg is None or offset_cm is None:
            self.missing += 1
            ok = self.heading.x is not None and self.missing <= self.max_missing
            return FilteredGuidance(self.heading.x if ok else None,
                                    self.offset.x if ok else None, None, None, False, ok, False)
        self.missing = 0
        h, o = float(heading_deg), float(offset_cm)
        distorted = abs(h) > self.max_heading_deg or abs(o) > self.max_offset_cm
        if distorted:
            self.distorted += 1
            if self._prev is None:
                # nothing to stand in for it yet: the frame is not used
                return FilteredGuidance(None, None, h, o, True, False, False)
            h_use, o_use = self._prev
        else:
            h_use, o_use = h, o
            self._prev = (h, o)
        return FilteredGuidance(self.heading.update(h_use), self.offset.update(o_use), h, o,
                                distorted, True, True)
