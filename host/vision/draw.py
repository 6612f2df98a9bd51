"""The frame with what a pipeline found drawn on it (``fieldplc vision detect --draw``)."""

from __future__ import annotations

import cv2
import numpy as np

from host.vision.result import Detection

__all__ = ["draw_detection"]


def _seg(img, seg, colour, t):
    if seg is not None:
        x1, y1, x2, y2 = (int(round(v)) for v in seg)
        cv2.line(img, (x1, y1), (x2, y2), colour, t, cv2.LINE_AA)


def draw_detection(frame: np.ndarray, det: Detection, truth_px=None) -> np.ndarray:
    """A copy of ``frame``: rows thin yellow (their polylines where followed), the auxiliary
    lines blue, the guidance line red, the truth (when given) white; heading, offset and
    confidence written in the corner."""
    img = frame.copy() if frame.ndim == 3 else cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    t = max(1, int(round(img.shape[0] / 360)))
    if det.row_polylines:
        for pl in det.row_polylines:
            cv2.polylines(img, [np.asarray(pl).round().astype(np.int32)], False, (0, 230, 255),
                          t, cv2.LINE_AA)
    else:
        for r in det.rows:
            _seg(img, r, (0, 230, 255), t)
    _seg(img, det.left, (255, 120, 0), 2 * t)
    _seg(img, det.right, (255, 120, 0), 2 * t)
    if det.guidance_polyline:
        cv2.polylines(img, [np.asarray(det.guidance_polyline).round().astype(np.int32)], False,
                      (0, 0, 255), 2 * t, cv2.LINE_AA)
    else:
        _seg(img, det.guidance, (0, 0, 255), 2 * t)
    if truth_px is not None and len(truth_px) >= 2:
        cv2.polylines(img, [np.asarray(truth_px).round().astype(np.int32)], False,
                      (255, 255, 255), t, cv2.LINE_AA)
    text = ("no guidance: " + (det.reason or "?")) if not det.valid else \
        f"heading {det.heading_deg:+.2f} deg  offset {det.offset_cm:+.2f} cm  " \
        f"confidence {det.confidence:.2f}"
    cv2.putText(img, text, (8 * t, 18 * t), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * t, (0, 0, 0),
                3 * t, cv2.LINE_AA)
    cv2.putText(img, text, (8 * t, 18 * t), cv2.FONT_HERSHEY_SIMPLEX, 0.5 * t,
                (255, 255, 255), t, cv2.LINE_AA)
    return img
