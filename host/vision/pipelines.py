"""One call for every pipeline, and image files read with a clear refusal of what is not an
image."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from host.infile import MiB, read_limited
from host.vision.localize import camera_for
from host.vision.ours import detect_ours
from host.vision.paper import detect_paper
from host.vision.result import Detection, VisionError
from sim.camera import CameraGeometry

__all__ = ["PIPELINES", "detect", "load_image", "IMAGE_SUFFIXES", "sequence_params",
           "MAX_IMAGE_BYTES"]

#: an image file larger than this is refused (a 16-bit colour TIFF of 8000x8000 is 384 MiB;
#: OpenCV decodes at most 2^30 pixels): /dev/zero or an endless pipe must not fill the memory
MAX_IMAGE_BYTES = 1024 * MiB

PIPELINES = ("ours", "paper")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")

try:        # OpenCV's own warnings about broken files go to stderr otherwise
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
except AttributeError:      # pragma: no cover - builds without the logging module
    pass


def _truncated(data: bytes) -> str | None:
    if data[:3] == b"\xff\xd8\xff":
        tail = data.rstrip(b"\x00")[-2:]
        if tail != b"\xff\xd9":
            return "JPEG without its end marker (truncated)"
    elif data[:8] == b"\x89PNG\r\n\x1a\n":
        if b"IEND" not in data[-16:]:
            return "PNG without its IEND chunk (truncated)"
    return None


def load_image(path: str | Path) -> np.ndarray:
    """The image at ``path`` as BGR uint8; VisionError names what is wrong with it."""
    p = Path(path)
    data = read_limited(p, MAX_IMAGE_BYTES, "an image", VisionError)
    if not data:
        raise VisionError(f"{p}: empty file")
    why = _truncated(data)
    if why:
        raise VisionError(f"{p}: {why}")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.size == 0:
        raise VisionError(f"{p}: not an image OpenCV can decode (corrupt or another format)")
    return img


def sequence_params(pipeline: str) -> dict:
    """What a pipeline is given for a frame sequence whose guidance a tracker filters (``vision
    video``, the closed loop, the Kalman test): ours follows the rows' bend (``rows="curved"``,
    host.vision.ours step 4); the paper's takes the same parameters as for one frame."""
    return {"rows": "curved"} if pipeline == "ours" else {}


def detect(image: np.ndarray, pipeline: str = "ours", geometry: CameraGeometry | None = None,
           plane_z_m: float | None = None, **params) -> Detection:
    """The guidance of one BGR frame by ``pipeline`` (``ours`` or ``paper``); ``geometry`` the
    camera (the paper's by default, scaled to the frame), ``plane_z_m`` the height of the plane
    the rows are localized in (mid-canopy). ``params`` go to the pipeline (``thr`` for the
    paper's, ``rows`` for ours: host.vision.ours.detect_ours)."""
    if pipeline not in PIPELINES:
        raise VisionError(f"pipeline {pipeline!r} is not one of {', '.join(PIPELINES)}")
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise VisionError("a frame must be a uint8 array, grey (h, w) or colour (h, w, 3)")
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    elif image.shape[2] != 3:
        raise VisionError(f"a colour frame needs 3 channels, this one has {image.shape[2]}")
    if "thr" in params and not 1 <= int(params["thr"]) <= 10000:
        raise VisionError(f"accumulated threshold {params['thr']} is outside 1..10000")
    t0 = time.perf_counter()
    h, w = image.shape[:2]
    try:
        geo = camera_for(geometry, w, h)     # (the pipelines take it as it is: this size)
    except ValueError as exc:
        # (the camera's view cannot be fitted to this frame's shape: no guidance, and why)
        geo, why = None, f"the camera cannot be fitted to a {w}x{h} frame: {exc}"
    if geo is None:
        det = Detection(w, h, reason=why)
    elif h < 8 or w < 8:
        det = Detection(w, h, reason=f"image {w}x{h} is too small to find crop rows in")
    elif pipeline == "paper":
        det = detect_paper(image, geo, 0.0 if plane_z_m is None else plane_z_m, **params)
    else:
        det = detect_ours(image, geo, plane_z_m, **params)
    det.ms = (time.perf_counter() - t0) * 1000.0
    return det
