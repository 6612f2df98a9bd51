"""What a pipeline finds in one frame, in the JSON of DESIGN.md section 6."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Detection", "VisionError"]


class VisionError(ValueError):
    """An input the vision cannot use (not an image, empty, truncated ...); the text says why."""


def _r(x, nd=2):
    return None if x is None else round(float(x), nd)


def _line(seg):
    return None if seg is None else [round(float(v), 2) for v in seg]


@dataclass
class Detection:
    """Rows as [x1, y1, x2, y2] (top point first, pixels), left to right; ``left``/``right`` the
    auxiliary lines beside the path and ``guidance`` the guidance line, None where not found;
    heading (deg, positive: the line turns to the right ahead) and offset (cm at the aiming point,
    positive: to the right) on the ground; ``aim_m`` that aiming point's distance ahead (the top
    edge of the view on the plane the pipeline localized on: it moves with the crop's height,
    host.vision.localize.offset_at moves the offset to a fixed point); ``confidence`` 0..1;
    ``ms`` the time it took."""

    width: int
    height: int
    rows: list = field(default_factory=list)
    left: list | None = None
    right: list | None = None
    guidance: list | None = None
    heading_deg: float | None = None
    offset_cm: float | None = None
    confidence: float = 0.0
    ms: float = 0.0
    row_polylines: list | None = None
    guidance_polyline: list | None = None
    plane_z_m: float | None = None
    aim_m: float | None = None          # the distance ahead (ground, m) offset_cm applies at
    reason: str = ""

    @property
    def valid(self) -> bool:
        return self.guidance is not None and self.offset_cm is not None

    def offset_ahead(self, to_m: float) -> float:
        """The guidance line's offset (cm) ``to_m`` ahead instead of at ``aim_m``
        (host.vision.localize.offset_at)."""
        from host.vision.localize import offset_at
        return offset_at(self.heading_deg, self.offset_cm, self.aim_m, to_m)

    def as_json(self) -> dict:
        out = {"width": self.width, "height": self.height,
               "rows": [_line(r) for r in self.rows], "left": _line(self.left),
               "right": _line(self.right), "guidance": _line(self.guidance),
               "heading_deg": _r(self.heading_deg, 3), "offset_cm": _r(self.offset_cm, 3),
               "confidence": round(float(self.confidence), 3), "ms": round(float(self.ms), 3),
               "aim_m": _r(self.aim_m, 4)}
        if self.row_polylines is not None:
            out["row_polylines"] = [[[round(float(x), 1), round(float(y), 1)] for x, y in pl]
                                    for pl in self.row_polylines]
        if not self.valid:
            out["reason"] = self.reason or "no guidance line found"
        return out
