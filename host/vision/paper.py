"""The paper's guidance-line pipeline (Zheng et al. 2023, sec. 2.2), step by step.

1. Formula (1): normalized r, g, b; the grey is the coupled excess green (g - r) + (g - b).
2. Otsu's threshold on the grey, then morphology: an opening (noise) and a closing (holes).
3. ROI: the central part of the frame the vehicle's path runs through (``roi_width`` of it).
4. Feature points: the ROI cut into m = 8 horizontal strips; in each strip the vertical
   projection, its independent segments, the centroid of each (sec. 2.2.3 and the abstract's
   "vertical projection method").
5. Hough transform of the feature points' neighbourhoods (every pixel within ``radius_px`` of a
   feature point votes, 5 px at the working resolution below; d rho = 1 px, d theta = 1 deg)
   with the accumulated threshold ``thr`` (35 best of 25 / 35 / 45, Table 2).
6. Lines that run through the ROI (over the middle four fifths of the height) split into the left and right sets by the sign of their
   slope, Algorithm 1 on each (T = 0.2: the element farthest from the set's mean is dropped
   while it is farther than T) on the slopes as the image's dy/dx, the slope's usual sense and
   formula (2)'s eta: on rows seen near the vertical (dy/dx some 4-20) T = 0.2 keeps the lines
   of nearly one direction, the "preferring small" the paper chose it by (on dx/dy, 0.2 is some
   11 deg and passed lines through a few chance-aligned points: 45.0-61.7 % accurate at
   threshold 35 on three seeds where dy/dx gives 55.0-68.3 %, and threshold 25 then best on
   one of them); each auxiliary line is the mean of its set's inliers, each weighted by its
   accumulated votes.
7. The guidance line bisects the two auxiliary lines: the tangent formula (2) gives its slope,
   it runs through their intersection.
8. Heading and offset at the aiming point by formulas (5) and (6).

The pipeline works on the frame at half the camera's resolution (``WORK_ROWS`` = 540 rows:
960x540 for the paper's 1920x1080; any frame is resampled to it, so the accumulated threshold
means the same on every size); the points and lines it reports are the input's. The paper
names neither the working resolution nor the neighbourhood radius, and the two go together:
the threshold counts the votes of about (2R + 1) pixels per neighbourhood a line runs through,
so 35 asks a line to pass three neighbourhoods of R = 5 px (33 votes), and the neighbourhood
must cover how far the feature points lie off their row (sd some 12-35 px on the full frame,
docs/vision.md). At 1080 rows a radius that covers that gives a single neighbourhood the
threshold's votes; at 540 rows 5 px covers 10 px of the full frame. Chosen on the
development frames of seeds 98 and 99, which no table uses (docs/vision.md has the figures).
Slopes are dx/dy (pixels across per pixel down): near-vertical rows, a left row negative.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from host.vision.localize import camera_for, localize_guidance
from host.vision.result import Detection
from sim.camera import CameraGeometry

__all__ = ["detect_paper", "coupled_grey", "feature_points", "slope_outlier_filter",
           "image_slope", "tangent_bisector"]

WORK_ROWS = 540


def coupled_grey(bgr: np.ndarray) -> np.ndarray:
    """Formula (1) and the coupled G-R / G-B grey, scaled to 0..255 (uint8)."""
    f = bgr.astype(np.float32)
    s = f.sum(axis=2)
    s[s == 0] = 1.0
    b, g, r = f[..., 0] / s, f[..., 1] / s, f[..., 2] / s
    grey = (g - r) + (g - b)                 # -1 .. 2 in theory; plants well above 0
    return np.clip(grey * 255.0, 0, 255).astype(np.uint8)


def segment(grey: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Otsu, then an opening and a closing with kernels that scale with the frame."""
    _, binary = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    k_open = max(1, int(round(3 * scale))) | 1
    k_close = max(1, int(round(15 * scale))) | 1
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_open, k_open)))
    return cv2.morphologyEx(binary, cv2.MORPH_CLOSE,
                            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_close, k_close)))


def feature_points(binary: np.ndarray, strips: int = 8, level: float = 0.5) -> list:
    """Sec. 2.2.3: each of ``strips`` horizontal strips projected vertically (the plant pixels of
    every column counted); the projection, smoothed over a twentieth of the width, cut at
    ``level`` of its maximum into independent segments, each segment's centroid a feature
    point (x, the strip's middle row). Strip by strip from the top, left to right."""
    h, w = binary.shape
    dh = h / strips
    k = max(1, int(round(w / 20)))
    box = np.ones(k) / k
    out = []
    for i in range(strips):
        y0, y1 = int(round(i * dh)), int(round((i + 1) * dh))
        proj = (binary[y0:y1] > 0).sum(axis=0).astype(np.float64)
        proj = np.convolve(proj, box, mode="same")
        top = proj.max()
        pts = []
        if top > 0:
            on = np.concatenate([[False], proj >= level * top, [False]])
            starts = np.flatnonzero(on[1:] & ~on[:-1])
            ends = np.flatnonzero(~on[1:] & on[:-1])
            xs = np.arange(w, dtype=np.float64)
            for a, b in zip(starts, ends):
                if b - a > w / 4:            # a band of green wider than a row is no row
                    continue
                m = proj[a:b]
                pts.append((float((xs[a:b] * m).sum() / m.sum()) + 0.5, (y0 + y1) / 2.0))
        out.append(pts)
    return out


def slope_outlier_filter(slopes: list, t: float = 0.2) -> list:
    """Algorithm 1: indices of the inliers of ``slopes``."""
    idx = list(range(len(slopes)))
    while idx:
        mean = sum(slopes[i] for i in idx) / len(idx)
        dev = [abs(slopes[i] - mean) for i in idx]
        j = max(range(len(idx)), key=dev.__getitem__)
        if dev[j] > t:
            idx.pop(j)
        else:
            break
    return idx


def image_slope(k_dxdy: float) -> float:
    """The line's slope as the image's y over x (formula (2)'s and Algorithm 1's eta) from our
    dx/dy; a vertical line (dx/dy 0) as +-1e6, the sign of the set it was put in (right)."""
    if abs(k_dxdy) < 1e-6:
        return math.copysign(1e6, k_dxdy) if k_dxdy else 1e6
    return 1.0 / k_dxdy


def tangent_bisector(k1: float, k2: float) -> float:
    """Formula (2) for slopes in dx/dy: the slope whose angle is equally far from both lines,
    the bisector that lies between them (near the vertical)."""
    a = (math.atan(k1) + math.atan(k2)) / 2.0
    return math.tan(a)


def _line_x(rho: float, theta: float, y: float) -> float:
    return (rho - y * math.sin(theta)) / math.cos(theta)


def detect_paper(bgr: np.ndarray, geometry: CameraGeometry | None = None,
                 plane_z_m: float = 0.0, thr: int = 35, strips: int = 8,
                 outlier_t: float = 0.2, roi_width: float = 0.4,
                 radius_px: int = 5) -> Detection:
    h0, w0 = bgr.shape[:2]
    s = WORK_ROWS / h0
    work = cv2.resize(bgr, (max(1, int(round(w0 * s))), WORK_ROWS),
                      interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR) \
        if s != 1 else bgr
    h, w = work.shape[:2]
    det = Detection(w0, h0)
    binary = segment(coupled_grey(work), w / 1920.0)
    x_lo = int(round(w * (0.5 - roi_width / 2)))
    x_hi = int(round(w * (0.5 + roi_width / 2)))
    roi = np.zeros_like(binary)
    roi[:, x_lo:x_hi] = binary[:, x_lo:x_hi]
    pts = [p for strip in feature_points(roi, strips) for p in strip]
    if len(pts) < 2:
        det.reason = "no plants in the region of interest"
        return det
    disks = np.zeros_like(binary)
    for x, y in pts:
        cv2.circle(disks, (int(round(x)), int(round(y))), radius_px, 255, -1)
    lines = cv2.HoughLinesWithAccumulator(disks, 1, math.pi / 180.0, int(thr))
    if lines is None or len(lines) == 0:
        det.reason = f"no line reaches the accumulated threshold {thr}"
        return det
    left, right = [], []
    for rho, theta, votes in np.asarray(lines).reshape(-1, 3):
        c = math.cos(theta)
        if abs(c) < 0.7:                 # more than 45 deg off the vertical: not a crop row
            continue
        k = -math.tan(theta)             # dx/dy of x cos(theta) + y sin(theta) = rho
        seg = (_line_x(rho, theta, 0.0), _line_x(rho, theta, float(h)))
        # a candidate row runs through the ROI (over the middle four fifths of the height)
        if not (x_lo <= _line_x(rho, theta, 0.1 * h) <= x_hi and
                x_lo <= _line_x(rho, theta, 0.9 * h) <= x_hi):
            continue
        (left if k < 0 else right).append((k, seg, float(votes)))
    for side in (left, right):
        for k, (xt, xb), _ in side:
            det.rows.append([xt / s, 0.0, xb / s, h0])
    det.rows.sort(key=lambda r: r[0] + r[2])
    if not left or not right:
        det.reason = "no auxiliary line on the " + ("left" if not left else "right")
        return det
    aux = []
    for side in (left, right):
        keep = slope_outlier_filter([image_slope(k) for k, _, _ in side], outlier_t)
        wts = [side[i][2] for i in keep]           # each line as strong as its votes
        xt = float(np.average([side[i][1][0] for i in keep], weights=wts))
        xb = float(np.average([side[i][1][1] for i in keep], weights=wts))
        aux.append((xt, xb))
    (lt, lb), (rt, rb) = aux
    # two rows either side of the path, not one line twice
    if not (lb < w / 2.0 < rb) or rb - lb < 0.05 * w:
        det.reason = "the auxiliary lines do not straddle the path"
        return det
    det.left = [lt / s, 0.0, lb / s, float(h0)]
    det.right = [rt / s, 0.0, rb / s, float(h0)]
    k1, k2 = (lb - lt) / h, (rb - rt) / h
    k = tangent_bisector(k1, k2)
    # through the auxiliary lines' intersection (their vanishing point), or, were they
    # parallel, midway between them
    if abs(k1 - k2) > 1e-9:
        yv = (rt - lt) / (k1 - k2)
        xv = lt + k1 * yv
    else:
        yv, xv = 0.0, (lt + rt) / 2.0
    gt, gb = xv + k * (0.0 - yv), xv + k * (h - yv)
    det.guidance = [gt / s, 0.0, gb / s, float(h0)]
    ys = np.linspace(0.0, h0, 9)
    xs = gt / s + (gb - gt) / s * ys / h0
    if not localize_guidance(det, camera_for(geometry, w0, h0), xs, ys, "paper", plane_z_m):
        return det
    n_l, n_r = len(left), len(right)
    det.confidence = min(1.0, min(n_l, n_r) / 3.0)
    return det
