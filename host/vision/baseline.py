"""The classic baseline the bench measures against (``fieldplc bench --only vision``):
whole-frame excess green, Otsu, Canny edges and the probabilistic Hough transform, the segments
split left and right of the centre by their slope and averaged into two lines, the guidance
midway. At the frame's own resolution, as such pipelines are usually run."""

from __future__ import annotations

import math

import cv2
import numpy as np

from host.vision.localize import camera_for, localize_guidance
from host.vision.result import Detection
from sim.camera import CameraGeometry

__all__ = ["detect_baseline"]


def detect_baseline(bgr: np.ndarray, geometry: CameraGeometry | None = None,
                    plane_z_m: float = 0.0) -> Detection:
    h, w = bgr.shape[:2]
    det = Detection(w, h)
    f = bgr.astype(np.int16)
    exg = np.clip(2 * f[..., 1] - f[..., 2] - f[..., 0], 0, 255).astype(np.uint8)
    _, binary = cv2.threshold(exg, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    edges = cv2.Canny(binary, 50, 150)
    segs = cv2.HoughLinesP(edges, 1, math.pi / 180.0, threshold=max(20, h // 20),
                           minLineLength=h // 6, maxLineGap=h // 30)
    if segs is None:
        det.reason = "no line segments"
        return det
    sides = {"left": [], "right": []}
    for x1, y1, x2, y2 in segs.reshape(-1, 4):
        if y1 == y2 or abs((x2 - x1) / (y2 - y1)) > 1.0:
            continue
        if y1 > y2:
            x1, y1, x2, y2 = x2, y2, x1, y1
        k = (x2 - x1) / (y2 - y1)
        xb = x1 + k * (h - y1)                       # where it meets the bottom edge
        xt = x1 - k * y1                             # and the top edge
        det.rows.append([float(xt), 0.0, float(xb), float(h)])
        (sides["left"] if xb < w / 2 else sides["right"]).append((xt, xb, math.hypot(
            x2 - x1, y2 - y1)))
    if not sides["left"] or not sides["right"]:
        det.reason = "no segment on one side"
        return det
    lines = {}
    for name, segs_ in sides.items():
        # the side's segments nearest the centre at the bottom, by length
        near = sorted(segs_, key=lambda s: abs(s[1] - w / 2))[:6]
        wts = [s[2] for s in near]
        lines[name] = (float(np.average([s[0] for s in near], weights=wts)),
                       float(np.average([s[1] for s in near], weights=wts)))
        setattr(det, name, [lines[name][0], 0.0, lines[name][1], float(h)])
    gt = (lines["left"][0] + lines["right"][0]) / 2.0
    gb = (lines["left"][1] + lines["right"][1]) / 2.0
    det.guidance = [gt, 0.0, gb, float(h)]
    ys = np.linspace(0.0, h, 9)
    localize_guidance(det, camera_for(geometry, w, h), gt + (gb - gt) * ys / h, ys, "exact",
                      plane_z_m)
    return det
