"""CRDA, the crop row detection accuracy of the Crop Row Benchmark Dataset (Vidovic, Cupec and
Hocenski 2016), and readers for its ground truth (``.crp``) and TMGEM result (``.tmg``) files.

Ground truth: one line ``c_v d_v`` per image row from ``v0 = height - lines`` to the bottom; crop
row ``i`` lies at ``u = c_v + i * d_v + width / 2``. A detection is ``m`` adjacent rows given as
their ``u`` in every image row ``v``. Each (row, image row) scores
``max(0, 1 - ((u_gt - u) / (0.1 * d_v)) ** 2)``; the mean over rows and image rows is taken for
every placement of the ``m`` detected rows on ``m`` adjacent rows of the ground truth's nine
(``i = -4 .. 4``) and the best placement counts.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from host.infile import MiB, read_limited

__all__ = ["read_crp", "read_tmg", "crda", "GT_ROWS"]

#: a ground-truth or TMGEM file is some kilobytes of numbers a row
MAX_TEXT_BYTES = 64 * MiB
GT_ROWS = 9          # the ground truth's rows i = -4 .. 4


def read_crp(path: str | Path) -> np.ndarray:
    """The ground truth: an (n, 2) array of (c_v, d_v) for the last n image rows."""
    try:
        a = np.loadtxt(io.BytesIO(read_limited(path, MAX_TEXT_BYTES, "a CRBD ground-truth "
                                               "file")), dtype=float, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: not a CRBD ground-truth file ({exc})") from None
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] == 0:
        raise ValueError(f"{path}: expected lines of 'c_v d_v', got shape {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a).all(axis=1) | ~(a[:, 1] > 0))
    if bad.size:
        # (a NaN or a spacing of 0 scored as a row not found: a silently lower CRDA)
        raise ValueError(f"{path} line {bad[0] + 1}: c_v {float(a[bad[0], 0])!r}, d_v "
                         f"{float(a[bad[0], 1])!r}: the ground truth needs a finite c_v and a "
                         f"spacing d_v above 0")
    return a


def read_tmg(path: str | Path) -> np.ndarray:
    """A TMGEM result: an (height, m) array of the detected rows' u in every image row."""
    try:
        a = np.loadtxt(io.BytesIO(read_limited(path, MAX_TEXT_BYTES, "a CRBD TMGEM result "
                                               "file")), dtype=float, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: not a CRBD TMGEM result file ({exc})") from None
    return a


def crda(rows_u: np.ndarray, gt: np.ndarray, width: int, height: int) -> float:
    """CRDA of ``rows_u`` ((height, m) array: the u of m adjacent detected rows, left to right,
    in every image row; NaN where a row is not found, which scores 0) against the ground truth
    ``gt`` (read_crp)."""
    rows_u = np.asarray(rows_u, dtype=float)
    if rows_u.ndim != 2 or rows_u.shape[0] != height:
        raise ValueError(f"detection must have one line per image row ({height}), "
                         f"got shape {rows_u.shape}")
    n = gt.shape[0]
    if n > height:
        raise ValueError(f"ground truth has {n} lines for an image {height} rows high")
    m = rows_u.shape[1]
    if not 1 <= m <= GT_ROWS:
        raise ValueError(f"CRDA needs 1..{GT_ROWS} detected rows, got {m}")
    det = rows_u[height - n:]                           # (n, m)
    c, d = gt[:, 0:1], gt[:, 1:2]
    best = 0.0
    half = GT_ROWS // 2
    for first in range(-half, half - m + 2):
        idx = np.arange(first, first + m)[None, :]
        u_gt = c + idx * d + width / 2.0
        s = 1.0 - ((u_gt - det) / (0.1 * d)) ** 2
        s = np.where(np.isfinite(s), np.maximum(s, 0.0), 0.0)
        best = max(best, float(s.mean()))
    return best


def rows_u_from_polylines(polylines: list, width: int, height: int, m: int = 3) -> np.ndarray:
    """The u of the ``m`` adjacent detected rows around the image centre in every image row,
    from a detection's ``row_polylines`` (left to right): the row nearest the centre at the
    bottom and its neighbours; each polyline interpolated, and extended beyond its ends along
    its end segments. NaN where fewer than ``m`` rows were found."""
    v = np.arange(height, dtype=float)
    if not polylines or len(polylines) < m:
        return np.full((height, m), np.nan)
    us = []
    for pl in polylines:
        a = np.asarray(pl, dtype=float)
        a = a[np.argsort(a[:, 1])]
        if a.shape[0] < 2:
            us.append(np.full(height, np.nan))
            continue
        u = np.interp(v, a[:, 1], a[:, 0])
        k0 = (a[1, 0] - a[0, 0]) / max(a[1, 1] - a[0, 1], 1e-9)
        k1 = (a[-1, 0] - a[-2, 0]) / max(a[-1, 1] - a[-2, 1], 1e-9)
        u = np.where(v < a[0, 1], a[0, 0] + k0 * (v - a[0, 1]), u)
        u = np.where(v > a[-1, 1], a[-1, 0] + k1 * (v - a[-1, 1]), u)
        us.append(u)
    us = np.array(us)
    centre = int(np.nanargmin(np.abs(us[:, -1] - width / 2.0)))
    first = min(max(0, centre - (m - 1) // 2), len(us) - m)
    return us[first:first + m].T
