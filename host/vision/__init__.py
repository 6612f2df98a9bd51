"""Vision: the crop-row guidance line from camera frames (Zheng et al. 2023, sec. 2.2-2.3.1).

Two pipelines behind one call, :func:`detect`: ``paper`` (sec. 2.2 exactly: coupled excess-green
grey, Otsu, morphology, ROI, 8 strips of contour centroids, Hough on their neighbourhoods,
slope-sign split, Algorithm 1, the tangent formula (2), localization by formulas (5) and (6)) and
``ours`` (the default: a periodic row model fitted band by band, rows followed as curves, exact
pinhole localization). :mod:`host.vision.kalman` filters a frame sequence (sec. 2.2.4),
:mod:`host.vision.baseline` is the classic whole-frame method the bench compares against.
"""

from host.vision.result import Detection, VisionError
from host.vision.pipelines import PIPELINES, detect, load_image

__all__ = ["Detection", "VisionError", "PIPELINES", "detect", "load_image"]
