"""From the image to the ground (Zheng et al. 2023, sec. 2.3.1).

:func:`paper_point` is formulas (5) and (6) as the paper writes them: the pixel row maps to a
view angle linearly between the bottom edge (D_min) and the top edge (D_max), the pixel column
linearly across the view's width W at the point's distance (at the aiming point on the top edge,
W / 2 = D_max tan(beta / 2), formula (6)). :func:`exact_point` is the pinhole camera
(sim.camera.CameraGeometry) met with the plane ``plane_z_m`` above the ground. Both give ground
(x lateral, y forward) in metres; :func:`heading_offset` turns an image line into the guidance
heading and offset at the aiming point, the top edge of the view (the paper's aiming point P).
"""

from __future__ import annotations

import math

import numpy as np

from sim.camera import CameraGeometry

__all__ = ["paper_point", "exact_point", "heading_offset", "camera_for", "localize_guidance",
           "offset_at"]


def camera_for(geometry: CameraGeometry | None, width: int, height: int) -> CameraGeometry:
    """``geometry`` at this image size; the paper's camera (1.2 m above the canopy, 60 deg
    depression, 90 deg across) when None: what an image of unknown origin is localized with."""
    geo = geometry or CameraGeometry()
    if geo.width == width and geo.height == height:
        return geo                  # frozen: the same camera (replace() would validate it again)
    return geo.scaled(width, height)


def paper_point(geo: CameraGeometry, x0, y0, plane_z_m: float = 0.0):
    """Formulas (5) and (6): pixel (x0, y0) -> ground (x1, y1) in metres. H is the camera's
    height above the plane (the canopy, as the paper measures it)."""
    H = geo.height_m - plane_z_m
    d_min = float(geo.ground(geo.width / 2.0, geo.height, plane_z_m)[1])
    d_max = float(geo.ground(geo.width / 2.0, 0.0, plane_z_m)[1])
    alpha = math.atan(d_min / H)                                    # (5)
    theta = math.atan(d_max / H) - alpha
    dtheta = (geo.height - np.asarray(y0, float)) / geo.height * theta
    y1 = H * np.tan(alpha + dtheta)
    beta = math.radians(geo.hfov_deg)
    W = 2.0 * y1 * math.tan(beta / 2.0)                             # (6), W at the point
    x1 = W * (np.asarray(x0, float) - geo.width / 2.0) / geo.width
    return x1, y1


def exact_point(geo: CameraGeometry, x0, y0, plane_z_m: float = 0.0):
    return geo.ground(x0, y0, plane_z_m)


def heading_offset(geo: CameraGeometry, xs, ys, method: str = "exact",
                   plane_z_m: float = 0.0) -> tuple[float, float, float]:
    """Heading (deg) and offset (cm) of the guidance line given as image points (xs, ys), at the
    aiming point on the top edge of the view; returns (heading, offset, aim distance m). The
    heading is the line's direction on the ground near the aiming point (the upper half of the
    points' span)."""
    f = paper_point if method == "paper" else exact_point
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    gx, gy = f(geo, xs, ys, plane_z_m)
    ok = np.isfinite(gx) & np.isfinite(gy)
    if ok.sum() < 2:
        raise ValueError("the guidance line does not meet the ground in front of the camera")
    gx, gy = gx[ok], gy[ok]
    order = np.argsort(gy)
    gx, gy = gx[order], gy[order]
    aim = float(f(geo, geo.width / 2.0, 0.0, plane_z_m)[1])
    near = gy >= gy.min() + 0.5 * (gy.max() - gy.min())
    if near.sum() < 2:
        near = np.ones_like(gy, dtype=bool)
    # the least-squares line x = k y + b (closed form: numpy.polyfit's result, without its
    # overhead, which is a tenth of a frame's time in the pipelines)
    yn, xn = gy[near], gx[near]
    ym, xm = float(yn.mean()), float(xn.mean())
    syy = float(((yn - ym) ** 2).sum())
    k = float(((yn - ym) * (xn - xm)).sum()) / syy if syy > 0.0 else 0.0
    b = xm - k * ym
    if gy.max() >= aim - 1e-6:
        x_aim = float(np.interp(aim, gy, gx))
    else:
        x_aim = float(k * aim + b)
    return math.degrees(math.atan(k)), x_aim * 100.0, aim


def offset_at(heading_deg: float, offset_cm: float, from_m: float, to_m: float) -> float:
    """The offset (cm) the guidance line given by ``heading_deg`` and ``offset_cm`` at
    ``from_m`` ahead has at ``to_m`` ahead (the line taken straight between them). A pipeline
    reports its offset at the top edge of its view on the plane it localized on (``Detection.
    aim_m``: the paper's D_max, whose H is measured from the canopy), and that point moves with
    the crop's height; a controller whose aiming point is a fixed distance ahead of its nozzle
    needs the offset there."""
    return offset_cm + math.tan(math.radians(heading_deg)) * (to_m - from_m) * 100.0


def localize_guidance(det, geo: CameraGeometry, xs, ys, method: str,
                      plane_z_m: float = 0.0) -> bool:
    """Sets ``det``'s heading and offset from its guidance line's image points (xs, ys); when
    the line does not meet the ground ahead, clears its guidance and gives the reason."""
    try:
        det.heading_deg, det.offset_cm, det.aim_m = heading_offset(geo, xs, ys, method,
                                                                  plane_z_m)
    except ValueError as exc:
        det.guidance = None
        det.reason = str(exc)
        return False
    return True
