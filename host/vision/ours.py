"""Our guidance-line extractor: a periodic row model fitted band by band.

On flat ground, seen by a camera without roll, every image row shows the crop rows equally
spaced: row i sits at ``u = w / 2 + c(v) + i * d(v)``, with the spacing d(v) linear in v (the
perspective of a plane) and the centre c(v) linear for straight rows, curved for curved ones
(the model of the CRBD ground truth). So:

1. Excess green ``2G - R - B`` on a copy at most ``work_width`` pixels wide (a bilinear
   reduction), an Otsu threshold with a floor (no threshold to tune): the vegetation mask.
   In a horizontal strip that glare clips (more than ``_GLARE_CLIPPED`` of its pixels at full
   scale in some channel) the strip's own Otsu threshold where it is the lower: glare whitens
   the soil and pales the leaves, whose excess green falls toward the frame's threshold
   (``_glare_thresholds``). Where the rows come out too faint to guide by (confidence below
   ``_MIN_CONFIDENCE``), Otsu's threshold within the mask's lower class
   (``lower_class_threshold``) is tried as well and its rows kept if they are the more
   certain: dense green beyond the field (a verge) is a class of its own, and two classes then
   split it from the crop and the soil together.
2. The mask's column profile in ``bands`` horizontal bands; in each band the row period d and
   phase c from the profile's strongest spatial frequency (a Hann-windowed, zero-padded DFT),
   and the share of the profile that is periodic (the band's strength).
3. d(v) as the line most bands agree with (consensus over pairs of bands), refined to the line
   under which the bands' folded profiles are sharpest; c(v) from each band's folded peak
   (a flat top at the middle of its longest run),
   unwrapped from the bottom band up next to the bands below it (``_unwrap_reference``),
   straight unless bending (up to cubic) halves the residuals.
4. The lattice refined on every row at once: each row's centroid in every band (a mean shift
   within a quarter period), then c and d by weighted least squares, far bands weighing more
   (``_FAR_POWER``); of the comb's lattice and the refined one, the one whose rows lie closer
   to the vegetation's centroids. Every row of the lattice in view is a ``row_polylines``
   entry, its end points a ``rows`` entry. The refined centre c(v) is straight by default
   (``rows="straight"``): one frame cannot tell a bend of a few centimetres within the view
   from the plants' scatter, and a quadratic's far end scatters half as much again. A frame
   sequence whose guidance a tracker filters takes it bending (``rows="curved"``: the
   closed loop and ``vision video``): the tracker averages the scatter away, not the bias a
   straight line has on a bending row (a straight fit's end lies some L^2 / 12R off a row of
   radius R over L of view: a centimetre on the S-shaped track's 16 m). The curved centre is
   not a polynomial in v but the camera's image of a parabola on the ground (``_Bend``: a
   quadratic in v under-bends toward the top of the view, where the aiming point is).
5. The auxiliary lines are the two rows either side of the image centre at the bottom; the
   guidance line is their midpoint row by row (on the ground it is the centre line between
   them, exactly so for a camera without roll); heading and offset at the aiming point by the
   pinhole camera (host.vision.localize.exact_point), on the plane the rows appear in (from
   their known spacing, ``_apparent_plane``).

Confidence: the bands' periodic strength, times the share of the bands strong enough to use,
times how close the vegetation's centroids lie to the final rows; below ``_MIN_CONFIDENCE``
the rows are reported and the guidance withheld.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from host.vision.localize import camera_for, localize_guidance
from host.vision.result import Detection, VisionError
from sim.camera import CameraGeometry

__all__ = ["detect_ours", "vegetation_mask", "excess_green", "lower_class_threshold",
           "band_periods", "ROW_MODELS"]

_MIN_STRENGTH = 0.12
_BEND_GAIN = 0.5      # a bent row model must leave at most this share of a straight one's
# below it the rows are reported but no guidance line: frames without crop rows (weeds only at
# 150 /m^2, or the crop strewn 0.3 m either side of its rows; 12 frames each, session 13)
# measure 0.05 and 0.11 at most, frames of rows 0.19 at least (120 frames of two seeds, all
# right); 0.2 until the frames' leaves were calibrated to Table 1, when rows measured higher
_MIN_CONFIDENCE = 0.15
_FAR_POWER = 2.0       # the joint fit's weight grows with the distance to this power (fit docstring)
_GLARE_STRIPS = 8      # the strips glare is looked for in (vegetation_mask)
_GLARE_CLIPPED = 0.2   # a strip with more of its pixels clipped than this has glare
_FLOOR = 12            # excess green below this is never vegetation (8-bit units)


def excess_green(bgr: np.ndarray) -> np.ndarray:
    """Excess green 2G - R - B, clipped to 0..255: uint8."""
    f = bgr.astype(np.int16)
    return np.clip(2 * f[..., 1] - f[..., 0] - f[..., 2], 0, 255).astype(np.uint8)


def vegetation_mask(bgr: np.ndarray, exg: np.ndarray | None = None,
                    threshold: int | None = None) -> np.ndarray:
    """Excess green (2G - R - B) above Otsu's threshold (or ``threshold``), never below a
    floor: float32 0 / 1. In a horizontal strip where glare clips the sensor (more than
    ``_GLARE_CLIPPED`` of its pixels at full scale in some channel), the strip's own Otsu
    threshold where it is the lower (``_glare_thresholds``)."""
    if exg is None:
        exg = excess_green(bgr)
    if threshold is None:
        threshold, _ = cv2.threshold(exg, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    t = max(int(threshold), _FLOOR)
    rows = _glare_thresholds(bgr, exg, t)
    if rows is None:
        _, mask = cv2.threshold(exg, t, 1.0, cv2.THRESH_BINARY)
        return mask.astype(np.float32)
    return (exg > rows[:, None]).astype(np.float32)


def _glare_thresholds(bgr: np.ndarray, exg: np.ndarray, t: int) -> np.ndarray | None:
    """Each image row's threshold where glare clips the sensor; None where it clips nothing.

    Glare adds light to every channel alike, and the sensor then clips: the soil under it goes
    white (excess green 0) while a leaf's green stops at full scale and its red and blue still
    rise, so the leaf's excess green falls, to half its unglared value under the top light
    band's glare over the far field, near the frame's own Otsu threshold, which the unglared
    leaves set. The strip's own Otsu threshold then splits its leaves from its white soil
    again."""
    h, w = exg.shape
    if bgr.ndim != 3 or int(bgr.max()) < 250:       # nothing at full scale: no glare
        return None
    blue, green, red = cv2.split(bgr)
    top = cv2.max(cv2.max(blue, green), red)        # each pixel's brightest channel
    clipped = cv2.reduce((top >= 250).view(np.uint8), 1, cv2.REDUCE_SUM,
                         dtype=cv2.CV_32S).ravel() / w
    edges = np.linspace(0, h, _GLARE_STRIPS + 1).round().astype(int)
    rows = None
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a or clipped[a:b].mean() <= _GLARE_CLIPPED:
            continue
        t_strip, _ = cv2.threshold(np.ascontiguousarray(exg[a:b]).reshape(1, -1), 0, 255,
                                   cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        if rows is None:
            rows = np.full(h, t, dtype=np.int32)
        rows[a:b] = max(min(int(t_strip), t), _FLOOR)
    return rows


def lower_class_threshold(grey: np.ndarray, t: float) -> int | None:
    """Otsu's threshold among the pixels of ``grey`` (uint8) at or below ``t``: the split of
    the lower class that a split at ``t`` left; None when those pixels hold fewer than two
    values."""
    lower = grey[grey <= t]
    if lower.size == 0 or int(lower.min()) == int(lower.max()):
        return None
    t_low, _ = cv2.threshold(lower.reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return int(t_low)


class _Spectra:
    """The bands' Hann-windowed, finely zero-padded spectra: the fundamental's phase and
    strength at any period by interpolation between bins."""

    def __init__(self, profiles: np.ndarray) -> None:
        nb, w = profiles.shape
        self.w = w
        self.n = 1 << int(math.ceil(math.log2(max(64, w) * 8)))
        win = np.hanning(w)
        self.ws = float(win.sum())
        mean = (profiles * win).sum(axis=1, keepdims=True) / self.ws
        p = profiles - mean
        self.var = (p * p * win).sum(axis=1) / self.ws
        # the rows' spectra by OpenCV's DFT (a third of numpy's time on these short rows):
        # zero-padded to n, the non-negative frequencies as complex64
        padded = np.zeros((nb, self.n), dtype=np.float32)
        padded[:, :w] = p * win
        full = cv2.dft(padded, flags=cv2.DFT_ROWS | cv2.DFT_COMPLEX_OUTPUT, nonzeroRows=nb)
        self.spec = np.ascontiguousarray(full[:, :self.n // 2 + 1]).view(np.complex64)[..., 0]
        # the power spectrum as a share of each band's variance (for harmonic_power)
        amp2 = (np.abs(self.spec) * (2.0 / self.ws)) ** 2 / 2.0
        self.share = np.where(self.var[:, None] > 1e-12,
                              amp2 / np.maximum(self.var, 1e-12)[:, None], 0.0)

    def at(self, d: np.ndarray):
        """Centre phase (relative to the image centre, -d/2..d/2) and strength (share of the
        band's variance in the fundamental) at period ``d`` (one per band, or (K, bands))."""
        d = np.asarray(d, dtype=float)
        k = np.clip(self.n / np.maximum(d, 1e-6), 0, self.spec.shape[1] - 2)
        k0 = np.floor(k).astype(int)
        f = k - k0
        rows = np.arange(self.spec.shape[0])
        rows = np.broadcast_to(rows, d.shape)
        z = self.spec[rows, k0] * (1 - f) + self.spec[rows, k0 + 1] * f
        amp = 2.0 * np.abs(z) / self.ws
        var = np.broadcast_to(self.var, d.shape)
        strength = np.where(var > 1e-12, amp * amp / 2.0 / np.maximum(var, 1e-12), 0.0)
        # p ~ A cos(2 pi u / d - phi), arg z = -phi: peaks at u = -arg(z) d / (2 pi) + m d
        peak = -np.angle(z) / (2 * math.pi) * d
        c = (peak - self.w / 2.0 + d / 2.0) % d - d / 2.0
        return c, np.minimum(strength, 1.0)


    def harmonic_power(self, d: np.ndarray, harmonics: int = 4) -> np.ndarray:
        """Share of each band's variance in the first ``harmonics`` harmonics of period d."""
        d = np.asarray(d, dtype=float)
        rows = np.broadcast_to(np.arange(self.share.shape[0]), d.shape)
        top = self.share.shape[1] - 2
        # all harmonics at once: (harmonics, *d.shape)
        m = np.arange(1, harmonics + 1, dtype=float).reshape((-1,) + (1,) * d.ndim)
        k = self.n * m / np.maximum(d, 1e-6)
        ok = k <= top * 0.8              # below the profile's Nyquist frequency
        kc = np.clip(k, 0, top)
        k0 = kc.astype(int)
        f = kc - k0
        v = self.share[rows, k0] * (1 - f) + self.share[rows, k0 + 1] * f
        return np.where(ok, v, 0.0).sum(axis=0)


def band_periods(spectra: "_Spectra", d_min: float, d_max: float):
    """Each band's strongest period in d_min..d_max (the spectrum's peak), its centre phase and
    strength."""
    k_lo = max(1, int(math.floor(spectra.n / d_max)))
    k_hi = min(spectra.spec.shape[1] - 1, int(math.ceil(spectra.n / d_min)))
    if k_hi <= k_lo:
        nb = spectra.spec.shape[0]
        return np.full(nb, np.nan), np.full(nb, np.nan), np.zeros(nb)
    mag = np.abs(spectra.spec[:, k_lo:k_hi + 1])
    kk = np.argmax(mag, axis=1) + k_lo
    d = spectra.n / kk.astype(float)
    c, st = spectra.at(d)
    st = np.where(mag[np.arange(mag.shape[0]), kk - k_lo] > 0, st, 0.0)
    return d, c, st


_NBINS = 48


class _Bend:
    """The row centre of the curved model: ``c(v) = k g(v) + b v + a``, where ``g`` is the image
    of a parabola on the ground (lateral ``Y^2``, Y the distance ahead) seen through the camera:
    for a camera without roll a lateral ground offset X shows at ``f X / z`` (z the depth along
    the axis), so the ground model ``X = X0 + theta Y + kappa Y^2 / 2`` shows as ``a + b v`` (X0
    and theta Y over z are affine in v on a plane) plus ``kappa / 2 Y^2 / z``, which no
    polynomial in v follows toward the top of the view, where Y grows fastest (a quadratic in v
    under-bends there, at the aiming point). The plane's height only scales g (absorbed in k).
    ``g`` is normalized to span about the image's height over its rows."""

    __slots__ = ("coef", "g")

    def __init__(self, coef, g) -> None:
        self.coef = np.asarray(coef, dtype=float)
        self.g = g

    def __call__(self, v):
        k, b, a = self.coef
        return k * self.g(v) + b * np.asarray(v, dtype=float) + a


def _bend_basis(geo: CameraGeometry, sy: float, h: int):
    """``g(v)`` of :class:`_Bend` for a work image ``sy`` times smaller than ``geo``'s frame."""
    def raw(v):
        vf = (np.asarray(v, dtype=float) + 0.5) * sy
        _, Y = geo.ground(np.full(np.shape(vf), geo.width / 2.0), vf, 0.0)
        _, _, z = geo.project(0.0, Y, 0.0)
        return Y * Y / z
    lo, hi = raw(np.array([h - 1.0, 0.0]))
    scale = (h / (hi - lo)) if np.isfinite(hi - lo) and hi != lo else 0.0
    base = float(lo)
    return lambda v: (raw(v) - base) * scale


def _polyval(p, x):
    """``numpy.polyval`` by Horner's rule, the same operations without its argument handling
    (called some fifty times a frame on a handful of numbers); a :class:`_Bend` evaluates
    itself."""
    if isinstance(p, _Bend):
        return p(x)
    y = 0.0 * np.asarray(x, dtype=float) + p[0]
    for a in p[1:]:
        y = y * x + a
    return y


def _polyfit(x, y, deg: int, w=None) -> np.ndarray:
    """``numpy.polyfit(x, y, deg, w=w)`` (``w`` multiplies the residuals) without its overhead:
    the normal equations on x centred and scaled to -1..1, where they are well conditioned for
    the low degrees used here, and the solution turned back into powers of x."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    lo, hi = float(x.min()), float(x.max())
    m, s = 0.5 * (hi + lo), (0.5 * (hi - lo) or 1.0)
    V = ((x - m) / s)[:, None] ** np.arange(deg, -1, -1)[None, :]
    if w is not None:
        w = np.asarray(w, dtype=float)
    Vw, yw = (V, y) if w is None else (V * w[:, None], y * w)
    try:
        a = np.linalg.solve(Vw.T @ Vw, Vw.T @ yw)
    except np.linalg.LinAlgError:
        return np.polyfit(x, y, deg, w=w)
    c = a[:1]
    lin = np.array([1.0 / s, -m / s])
    for ak in a[1:]:
        c = np.convolve(c, lin)
        c[-1] += ak
    return c


def _fold(prof: np.ndarray, d: np.ndarray, origin: np.ndarray | None = None):
    """Each band's profile folded modulo its period d[b] (phase measured from the image
    centre), smoothed circularly: (bands, _NBINS). The comb of rows matched with all its
    harmonics, sharper than the fundamental alone when few periods are in view."""
    nb, w = prof.shape
    if origin is None:
        origin = np.full(nb, w / 2.0)
    u = np.arange(w, dtype=np.float64)[None, :] - np.asarray(origin, dtype=float)[:, None]
    ph = (u / d[:, None]) % 1.0
    idx = (np.minimum((ph * _NBINS).astype(int), _NBINS - 1) + _NBINS * np.arange(nb)[:, None])
    hist = np.bincount(idx.ravel(), weights=prof.ravel(), minlength=nb * _NBINS).reshape(
        nb, _NBINS)
    cnt = np.bincount(idx.ravel(), minlength=nb * _NBINS).reshape(nb, _NBINS)
    hist = hist / np.maximum(cnt, 1)
    # circular smoothing over +-2 bins (a row is about a tenth of a period wide)
    k = np.array([1.0, 2.0, 3.0, 2.0, 1.0]) / 9.0
    ext = np.concatenate([hist[:, -2:], hist, hist[:, :2]], axis=1)
    return sum(k[i] * ext[:, i:i + _NBINS] for i in range(5))


def _fold_peak(prof: np.ndarray, d: np.ndarray, origin: np.ndarray | None = None):
    """Phase (0..d from ``origin``, the image centre by default) of each band's folded peak at
    period d, and the peak's contrast."""
    f = _fold(prof, d, origin)
    j = np.argmax(f, axis=1)
    r = np.arange(f.shape[0])
    y0, y1, y2 = f[r, (j - 1) % _NBINS], f[r, j], f[r, (j + 1) % _NBINS]
    den = y0 - 2 * y1 + y2
    dj = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1.0), 0.0)
    jj = j + np.clip(dj, -0.5, 0.5)
    # a flat top (columns the vegetation fills, the profile at 1 over several bins): the middle
    # of its longest run of equal bins, not its first bin, which a mirror would move to the
    # run's other end
    flat = f >= y1[:, None] - 1e-12
    for b in np.flatnonzero(flat.sum(axis=1) > 1):
        jj[b] = _middle_of_longest_run(flat[b])
    phase = ((jj + 0.5) / _NBINS) * d
    return phase % d, y1 - f.mean(axis=1)


def _middle_of_longest_run(on: np.ndarray) -> float:
    """The middle (in bins, possibly half-way) of the longest circular run of True in ``on``;
    of equally long runs, the first from bin 0."""
    n = on.size
    if on.all():
        return (n - 1) / 2.0
    start = int(np.flatnonzero(~on)[0]) + 1          # scan from just after a False
    best_len, best_mid, run = 0, 0.0, 0
    for k in range(n):
        i = (start + k) % n
        if on[i]:
            run += 1
            if run > best_len:
                best_len, best_mid = run, (start + k - (run - 1) / 2.0) % n
        else:
            run = 0
    return best_mid


def _fold_phase(prof: np.ndarray, d: np.ndarray):
    """Centre phase (-d/2..d/2 from the image centre) and contrast of each band at period d."""
    phase, contrast = _fold_peak(prof, d)
    return (phase + d / 2.0) % d - d / 2.0, contrast


def _refine_spacing(spectra: "_Spectra", vc: np.ndarray, d_coef: np.ndarray) -> np.ndarray:
    """d(v) as the line under which the bands' folded profiles are sharpest: the power of the
    first four harmonics of the period (a folded profile's variance, by Parseval), two passes
    of a 7 x 7 search over the spacing at the top and at the bottom band."""
    va, vb = float(vc[0]), float(vc[-1])
    da, db = float(_polyval(d_coef, va)), float(_polyval(d_coef, vb))
    for span in (0.12, 0.03):
        g = 1.0 + np.linspace(-span, span, 7)
        A, B = np.meshgrid(da * g, db * g, indexing="ij")
        A, B = A.ravel(), B.ravel()
        dd = A[:, None] + (B - A)[:, None] * (vc[None, :] - va) / (vb - va)
        ok = np.all(dd > 2.0, axis=1)
        score = np.where(ok, spectra.harmonic_power(np.maximum(dd, 2.0)).sum(axis=1), -1.0)
        i = int(np.argmax(score))
        da, db = float(A[i]), float(B[i])
    slope = (db - da) / (vb - va)
    return np.array([slope, da - slope * va])


_UNWRAP_BANDS = 3     # a band's phase is unwrapped next to the mean of this many below it


def _unwrap_reference(cu, sz, recent) -> float:
    """The row centre the next band's phase is unwrapped next to: the strength-weighted mean
    of the last bands unwrapped below it. No slope is extrapolated: a line through a few noisy
    bands (a large plant's leaf in one of them) tilts, and every band after follows the tilt a
    period at a time, a lattice sheared onto the neighbouring rows; the row centre itself moves
    a few pixels a band, far less than the half period a wrong unwrapping needs."""
    ws = [float(sz[a]) for a in recent]
    sw = sum(ws)
    if sw <= 0.0:
        return float(cu[recent[-1]])
    return sum(w * float(cu[a]) for w, a in zip(ws, recent)) / sw


def _wls(x, y, w, deg, drop, rounds=3):
    """Weighted polynomial fit dropping points farther than ``drop(x)`` from it."""
    keep = np.isfinite(y) & (w > 0)
    coef = None
    for _ in range(rounds):
        if keep.sum() < deg + 1:
            return coef, keep
        coef = _polyfit(x[keep], y[keep], deg, w=w[keep])
        res = np.abs(_polyval(coef, x) - y)
        new = keep & (res <= drop(x))
        if new.sum() == keep.sum():
            break
        keep = new if new.sum() >= deg + 1 else keep
    return coef, keep


ROW_MODELS = ("straight", "curved")


def detect_ours(bgr: np.ndarray, geometry: CameraGeometry | None = None,
                plane_z_m: float | None = None, work_width: int = 320, bands: int = 24,
                row_spacing_m: float = 0.6, rows: str = "straight") -> Detection:
    """``rows``: the refined lattice's centre straight (``straight``, for a single frame) or
    bending as the camera shows a parabola on the ground (``curved``, for a frame sequence
    whose guidance a tracker filters: step 4 of the module docstring, ``_Bend``)."""
    if rows not in ROW_MODELS:
        raise VisionError(f"row model {rows!r} is not one of {', '.join(ROW_MODELS)}")
    c_deg = 1 if rows == "straight" else 2
    h0, w0 = bgr.shape[:2]
    det = Detection(w0, h0)
    s = max(1, math.ceil(w0 / work_width))
    # a bilinear reduction: the mask is averaged over bands and smoothed across anyway, and an
    # area resize of a full HD frame costs more than the rest of the pipeline
    small = cv2.resize(bgr, (max(1, w0 // s), max(1, h0 // s)), interpolation=cv2.INTER_LINEAR) \
        if s > 1 else bgr
    h, w = small.shape[:2]
    if w < 16 or h < 16:
        det.reason = f"image {w0}x{h0} is too small to find crop rows in"
        return det
    geo = camera_for(geometry, w0, h0)
    exg = excess_green(small)
    t_otsu, _ = cv2.threshold(exg, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    det = _detect_on_mask(det, vegetation_mask(small, exg, t_otsu), geo, bands, row_spacing_m,
                          c_deg, plane_z_m)
    if det.confidence < _MIN_CONFIDENCE:
        # rows too faint on Otsu's mask: it may have split the wrong classes. Dense green
        # beyond the field (a grass verge, a hedge) is a class of its own, and Otsu's two
        # classes then split it from the crop and the soil together, leaving the crop's
        # seedlings a few pixels each (CRBD's crop_row_275, 005, 006). Otsu again within the
        # lower class splits the crop from the soil; its mask is kept only if its rows are
        # the more certain.
        t_low = lower_class_threshold(exg, t_otsu)
        if t_low is not None and max(t_low, _FLOOR) < max(int(t_otsu), _FLOOR):
            low = _detect_on_mask(Detection(w0, h0), vegetation_mask(small, exg, t_low), geo,
                                  bands, row_spacing_m, c_deg, plane_z_m)
            if low.confidence > det.confidence:
                det = low
    return det


def _detect_on_mask(det: Detection, mask: np.ndarray, geo: CameraGeometry, bands: int,
                    row_spacing_m: float, c_deg: int, plane_z_m: float | None) -> Detection:
    """Steps 2-5 of the module docstring on the vegetation ``mask`` (the work copy's size)
    into ``det`` (the frame's size)."""
    h0, w0 = det.height, det.width
    h, w = mask.shape
    if mask.mean() < 0.002:
        det.reason = "no vegetation in the image"
        return det
    nb = max(4, min(bands, h // 4))
    edges = np.linspace(0, h, nb + 1).round().astype(int)
    vc = (edges[:-1] + edges[1:] - 1) / 2.0
    prof = np.add.reduceat(mask, edges[:-1], axis=0) / np.diff(edges)[:, None]
    prof = cv2.GaussianBlur(prof, (0, 0), sigmaX=1.0, sigmaY=0.01, borderType=cv2.BORDER_CONSTANT)
    spectra = _Spectra(prof)
    d, c, st = band_periods(spectra, 6.0, w / 1.6)
    good = st >= _MIN_STRENGTH
    if good.sum() < 3:
        det.reason = "no periodic crop rows in the image"
        return det
    # the spacing: a line in v, weighted by strength
    d_coef, d_keep = _fit_spacing(vc, d, st, good)
    if d_coef is None:
        det.reason = "crop row spacing not consistent across the image"
        return det
    d_coef = _refine_spacing(spectra, vc, d_coef)
    dm = _polyval(d_coef, vc)
    if np.any(dm[d_keep] <= 2.0):
        det.reason = "crop row spacing not consistent across the image"
        return det
    # the centre: re-evaluate each band's phase at the model's period, then unwrap bottom-up
    _, sz = spectra.at(np.maximum(dm, 3.0))
    cz, _ = _fold_phase(prof, np.maximum(dm, 3.0))
    use = sz >= _MIN_STRENGTH * 0.8
    if use.sum() < 3:
        det.reason = "crop rows too weak to follow"
        return det
    order = np.flatnonzero(use)[::-1]           # bottom band first
    cu = np.full(nb, np.nan)
    cu[order[0]] = cz[order[0]]
    done = [order[0]]
    for b in order[1:]:
        pred = _unwrap_reference(cu, sz, done[-_UNWRAP_BANDS:])
        m = round((pred - cz[b]) / dm[b])
        cu[b] = cz[b] + m * dm[b]
        done.append(b)
    # straight unless bending halves the squared residuals (as for the refined model below)
    c_coef, c_keep, c_ssr = None, use, None
    for deg in range(1, min(3, int(use.sum()) // 3) + 1):
        cf, ck = _wls(vc, cu, sz * use, deg, lambda x: 0.2 * _polyval(d_coef, x))
        if cf is None:
            continue
        r = (_polyval(cf, vc) - cu)[ck]
        ssr = float(np.sum(sz[ck] * r * r) / max(np.sum(sz[ck]), 1e-12))
        if c_ssr is None or ssr < _BEND_GAIN * c_ssr:
            c_coef, c_keep, c_ssr = cf, ck, ssr
    if c_coef is None:
        det.reason = "crop row centre not consistent across the image"
        return det
    keep = use & c_keep
    if keep.sum() < 3:
        det.reason = "crop row centre not consistent across the image"
        return det
    kept = np.flatnonzero(keep)
    v_lo = float(edges[kept.min()])
    v_top = max(0.0, v_lo - 0.5 * (edges[1] - edges[0]))
    # the model refined on every row at once: each row's own centroid in every band, then
    # u - w/2 = c(v) + i d(v) by weighted least squares (linear in the coefficients), twice;
    # straight, c and d linear in v, as straight rows on flat ground are (a bent refit,
    # quadratic c, never halved the straight one's residuals on 56 CRBD photographs, 40
    # experiment frames and 24 frames of 16-20 m curves: a bend within the view is a centimetre
    # or two, inside the plants' scatter; the bends CRBD's rows do show come from the comb's
    # own centre above, up to cubic, on 23 of the 56)
    best = None
    cums = _Cums(prof)
    # every band strong enough takes part: the refinement measures the rows itself
    kept = np.flatnonzero(use)
    if kept.size >= 5:                  # five bands at least (the joint fit counts its points)
        # the straight start (a curved model's v^2 term starts at 0)
        cc = np.concatenate([np.zeros(c_deg - 1),
                             _polyfit(vc[kept], _polyval(c_coef, vc[kept]), 1)])
        if c_deg == 2:
            cc = _Bend(cc, _bend_basis(geo, h0 / h, h))
        dc = _polyfit(vc[kept], _polyval(d_coef, vc[kept]), 1)
        best = _joint_fit(cums, kept, vc, cc, dc, w, c_deg)
    # the refined model, unless the comb's rows lie closer to the vegetation's own centroids
    # around them (a real photograph's rows may not be the even lattice the refinement
    # assumes); both measured the same way
    residual = _lattice_residual(cums, kept, vc, c_coef, d_coef, w)
    if best is not None:
        r_best = _lattice_residual(cums, kept, vc, best[0], best[1], w)
        if residual >= r_best:
            c_coef, d_coef, residual = best[0], best[1], r_best
    i_left = int(math.floor((-_polyval(c_coef, h - 1.0)) / _polyval(d_coef, h - 1.0)))
    if _polyval(d_coef, np.array([v_top, h - 1.0])).min() <= 2.0:
        det.reason = "crop row spacing not consistent across the image"
        return det

    def row_u(i, v):
        return w / 2.0 + _polyval(c_coef, v) + i * _polyval(d_coef, v)

    # pixel index -> the frame's continuous coordinates (pixel i spans [i, i + 1))
    sx, sy = w0 / w, h0 / h

    def full(u, v):
        return [float((u + 0.5) * sx), float((v + 0.5) * sy)]

    # every row of the model in view over the bands it was fitted on
    vv = np.linspace(v_top, h - 1.0, 24)
    c_v, d_v = _polyval(c_coef, vv), _polyval(d_coef, vv)
    i_lo = int(math.ceil(np.min((-w / 2.0 - c_v) / d_v)))
    i_hi = int(math.floor(np.max((w / 2.0 - c_v) / d_v)))
    det.row_polylines = []
    vs_full = ((vv + 0.5) * sy).tolist()
    for i in range(i_lo, i_hi + 1):
        u = w / 2.0 + c_v + i * d_v
        inside = (u >= 0) & (u <= w - 1)
        if inside.sum() < 4:
            continue
        us_full = ((u + 0.5) * sx).tolist()
        pl = [[us_full[k], vs_full[k]] for k in np.flatnonzero(inside)]
        det.rows.append(pl[0] + pl[-1])
        det.row_polylines.append(pl)
    # confidence: how periodic the bands are, how many of them, and how close the vegetation's
    # own centroids lie to the final lattice's rows (1 on them, 0 a tenth of a period off)
    strength = float(np.mean(sz[use]))
    fit = 1.0 - min(1.0, residual / 0.01)
    det.confidence = max(0.0, min(1.0, strength * 1.6 * use.sum() / nb * fit))
    if det.confidence < _MIN_CONFIDENCE:
        # the rows are reported, the guidance is not: a line this weakly supported is more
        # likely leaves or soil than the path (the ECU holds on no guidance, not on a wrong one)
        det.reason = (f"crop rows too faint to guide by (confidence {det.confidence:.2f} < "
                      f"{_MIN_CONFIDENCE})")
        det.model = (c_coef, d_coef, w, h)
        return det
    # the auxiliary rows: the two either side of the image centre at the bottom; the guidance
    # line midway between them, image row by image row
    for side, i in (("left", i_left), ("right", i_left + 1)):
        setattr(det, side, full(row_u(i, v_top), v_top) + full(row_u(i, h - 1.0), h - 1.0))

    def guide_u(v):
        return w / 2.0 + _polyval(c_coef, v) + (i_left + 0.5) * _polyval(d_coef, v)

    gv = np.linspace(v_top, h - 1.0, 16)
    det.guidance_polyline = np.stack([(guide_u(gv) + 0.5) * sx, (gv + 0.5) * sy], 1).tolist()
    det.guidance = full(guide_u(-0.5), -0.5) + full(guide_u(h - 1.0), h - 1.0)
    det.model = (c_coef, d_coef, w, h)
    if plane_z_m is None:
        plane_z_m = _apparent_plane(geo, c_coef, d_coef, i_left, v_top, h, sx, sy,
                                    row_spacing_m)
    det.plane_z_m = plane_z_m
    vv_full = np.linspace(-0.5, h - 1, 24)
    xs, ys = (guide_u(vv_full) + 0.5) * sx, (vv_full + 0.5) * sy
    localize_guidance(det, geo, xs, ys, "exact", plane_z_m)
    return det


def _apparent_plane(geo, c_coef, d_coef, i_left, v_top, h, sx, sy, spacing_m) -> float:
    """The height of the plane the rows appear in: the leaves stand above the ground, so the
    rows look as if they lay on a plane between the ground and the canopy. Two neighbouring
    rows a known ``spacing_m`` apart meet the ground ``dx0`` apart; on a plane z above it the
    same rays are dx0 (H - z) / H apart, so z = H (1 - spacing / dx0), the mean over the rows
    of the view (bounded to the lower nine tenths of the camera's height)."""
    vs = np.linspace(v_top, h - 1.0, 9)
    u0 = geo.width / 2.0 / sx + _polyval(c_coef, vs) + i_left * _polyval(d_coef, vs)
    u1 = u0 + _polyval(d_coef, vs)
    xa, _ = geo.ground((u0 + 0.5) * sx, (vs + 0.5) * sy, 0.0)
    xb, _ = geo.ground((u1 + 0.5) * sx, (vs + 0.5) * sy, 0.0)
    dx0 = np.abs(np.asarray(xb) - np.asarray(xa))
    dx0 = dx0[np.isfinite(dx0) & (dx0 > 0)]
    if dx0.size == 0:
        return 0.0
    z = geo.height_m * (1.0 - spacing_m / float(np.median(dx0)))
    return float(min(max(z, 0.0), 0.9 * geo.height_m))


def _joint_fit(cums, kept, vc, c_coef, d_coef, w, c_deg):
    """Every row's centroid in every kept band (near the model), then the model's coefficients
    by weighted least squares on all of them; points more than a tenth of a period off are
    dropped and the fit repeated. Returns (c, d, weighted mean squared residual) or None when
    too few points are left."""
    vb = vc[kept]
    c_b, d_b = _polyval(c_coef, vb), _polyval(d_coef, vb)
    i_lo = int(math.floor(np.min((-w / 2.0 - c_b) / d_b)))
    i_hi = int(math.ceil(np.max((w / 2.0 - c_b) / d_b)))
    rows = np.arange(i_lo, i_hi + 1, dtype=float)
    u0 = w / 2.0 + c_b[None, :] + rows[:, None] * d_b[None, :]          # (rows, bands)
    u, m = _follow(cums, kept, u0, d_b)
    ok = np.isfinite(u)
    V = np.broadcast_to(vb[None, :], u.shape)[ok]
    I = np.broadcast_to(rows[:, None], u.shape)[ok]
    # weights: a row's centroid in a band is the mean of the plants in it, each off its stem by
    # a few centimetres on the ground; a band far ahead holds more plants (~ distance^2) and
    # shows a centimetre smaller (~ 1 / distance), so by the plants alone its centroid's error
    # in pixels would go with 1 / distance^2 and the inverse-variance weight with distance^4
    # (the distance from the lattice's own spacing, ~ 1 / d). The far rows are also the
    # thinnest, a few pixels wide at the work width, where the mask loses thin leaves: the
    # weight grows with distance^_FAR_POWER, 2 (measured: 2 and 4 equal on the synthetic
    # camera, both better than 0; on the CRBD photographs 0, 2 and 4 within their scatter)
    far = np.broadcast_to(((np.median(d_b) / d_b) ** _FAR_POWER)[None, :], u.shape)
    U, Wt = u[ok] - w / 2.0, m[ok] * far[ok]
    if V.size < c_deg + 4:
        return None
    # columns: v^c_deg .. v^0 for c, then i * v^d_deg .. i for d
    d_deg = len(d_coef) - 1
    g = c_coef.g if isinstance(c_coef, _Bend) else None
    cols = V[:, None] ** np.arange(c_deg, -1, -1)[None, :]
    if g is not None:                   # the curved model's bend as the camera shows it
        cols[:, 0] = g(V)
    A = np.concatenate([cols, I[:, None] * V[:, None] ** np.arange(d_deg, -1, -1)[None, :]],
                       axis=1)
    keep = np.ones(V.size, dtype=bool)
    sol = None
    for _ in range(2):
        if keep.sum() < c_deg + 4:
            return None
        sw = np.sqrt(Wt[keep])
        sol = np.linalg.lstsq(A[keep] * sw[:, None], U[keep] * sw, rcond=None)[0]
        d_here = np.abs(_polyval(sol[c_deg + 1:], V))
        new = np.abs(A @ sol - U) <= 0.1 * np.maximum(d_here, 1.0)
        if np.array_equal(new, keep):
            break
        keep = new
    r = (A @ sol - U)[keep]
    ssr = float(np.sum(Wt[keep] * r * r) / max(np.sum(Wt[keep]), 1e-12))
    c = _Bend(sol[:c_deg + 1], g) if g is not None else sol[:c_deg + 1]
    return c, sol[c_deg + 1:], ssr


def _lattice_residual(cums, kept, vc, c_coef, d_coef, w) -> float:
    """How far the vegetation's centroids lie from a lattice's rows: every row's centroid in
    every kept band within a quarter period of the row, its distance to the row capped at a
    tenth of the period, in periods, squared and averaged by mass; rows the bands do not show
    count as capped. Lower is better."""
    vb = vc[kept]
    c_b, d_b = _polyval(c_coef, vb), _polyval(d_coef, vb)
    if np.any(d_b <= 2.0):
        return math.inf
    i_lo = int(math.floor(np.min((-w / 2.0 - c_b) / d_b)))
    i_hi = int(math.ceil(np.max((w / 2.0 - c_b) / d_b)))
    rows = np.arange(i_lo, i_hi + 1, dtype=float)
    u0 = w / 2.0 + c_b[None, :] + rows[:, None] * d_b[None, :]
    inside = (u0 > 0) & (u0 < w - 1)
    u, m = _follow(cums, kept, u0, d_b)
    r = np.where(np.isfinite(u), np.minimum(np.abs(u - u0) / d_b[None, :], 0.1), 0.1)
    wt = np.where(np.isfinite(u), m, np.median(m[np.isfinite(u)]) if np.isfinite(u).any()
                  else 1.0) * inside
    return float(np.sum(wt * r * r) / max(np.sum(wt), 1e-12))


class _Cums:
    """Running sums of the band profiles (mass and mass x u) for windowed centroids."""

    def __init__(self, prof: np.ndarray) -> None:
        nb, w = prof.shape
        uu = np.arange(w, dtype=np.float64)
        z = np.zeros((nb, 1))
        self.w = w
        self.cs = np.concatenate([z, np.cumsum(prof, axis=1)], axis=1)
        self.csu = np.concatenate([z, np.cumsum(prof * uu[None, :], axis=1)], axis=1)


def _follow(cums: _Cums, kept, u0, d):
    """Centroids of the vegetation within a quarter period of ``u0`` ((rows, kept bands), two
    mean-shift steps) and their mass; NaN where a band has (almost) nothing there."""
    w = cums.w
    cs, csu = cums.cs[kept], cums.csu[kept]
    r = np.broadcast_to(np.arange(len(kept))[None, :], u0.shape)
    half = np.broadcast_to(np.asarray(d, dtype=float)[None, :] / 4.0, u0.shape)
    u = np.array(u0, dtype=float)
    for _ in range(2):
        lo = np.clip(np.floor(u - half), 0, w).astype(int)
        hi = np.clip(np.ceil(u + half) + 1, 0, w).astype(int)
        m0 = cs[r, hi] - cs[r, lo]
        m1 = csu[r, hi] - csu[r, lo]
        u = np.where(m0 > 1e-6, m1 / np.maximum(m0, 1e-9), u)
    dens = m0 / np.maximum(hi - lo, 1)
    ok = (dens >= 0.02) & (u > 0) & (u < w - 1) & (np.abs(u - u0) <= half)
    return np.where(ok, u, np.nan), np.where(ok, m0, 0.0)


def _fit_spacing(vc, d, st, good):
    """d(v) as a line by consensus: of the lines through every two strong bands, the one that
    the most strength agrees with (within 12 %), refitted by least squares on its bands. The
    spacing must stay positive over the image (the perspective of a plane)."""
    idx = np.flatnonzero(good & np.isfinite(d))
    if idx.size < 3:
        return None, good
    i, j = np.triu_indices(idx.size, 1)
    vi, vj, di, dj = vc[idx[i]], vc[idx[j]], d[idx[i]], d[idx[j]]
    slope = (dj - di) / (vj - vi)
    icpt = di - slope * vi
    fit = slope[:, None] * vc[None, idx] + icpt[:, None]          # (pairs, bands)
    agree = np.abs(d[None, idx] - fit) <= 0.12 * np.abs(fit)
    ok_pair = (slope * vc.min() + icpt > 2.0) & (slope * vc.max() + icpt > 2.0)
    score = np.where(ok_pair, (agree * st[None, idx]).sum(axis=1), -1.0)
    best = int(np.argmax(score))
    if score[best] <= 0:
        return None, good
    keep = np.zeros_like(good)
    keep[idx[agree[best]]] = True
    if keep.sum() < 3:
        return None, keep
    coef = _polyfit(vc[keep], d[keep], 1, w=st[keep])
    if _polyval(coef, vc).min() <= 2.0:
        coef = np.array([slope[best], icpt[best]])
    return coef, keep
