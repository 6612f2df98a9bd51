"""Figures of the vision experiments: both pipelines on the accuracy experiment's first frames,
the Kalman test like the paper's Figure 18 and the closed loop's boom tracks."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["detect_figure", "kalman_figure", "closed_loop_figures"]


def detect_figure(frames: list, path: str, thr: int = 35, tile=(640, 360)) -> str:
    """Each of ``frames`` (the accuracy experiment's (frame, truth, camera)) once through ours
    (left) and once through the paper's pipeline at threshold ``thr`` (right), drawn as
    ``vision detect --draw`` draws them with the true guidance line in white, one row of tiles
    a frame, written as a JPEG."""
    import cv2
    import numpy as np

    from host.experiments.vision import detect_frame
    from host.vision.draw import draw_detection
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    rows = []
    for frame, truth, cam in frames:
        tiles = []
        for pipeline, params in (("ours", {}), ("paper", {"thr": thr})):
            det = detect_frame(frame, truth, cam, pipeline, **params)
            img = draw_detection(frame, det, truth.guidance_px)
            tiles.append(cv2.resize(img, tile, interpolation=cv2.INTER_AREA))
        rows.append(np.hstack(tiles))
    if not cv2.imwrite(path, np.vstack(rows), [cv2.IMWRITE_JPEG_QUALITY, 85]):
        raise OSError(0, "OpenCV could not write the image", path)
    return path


def kalman_figure(res: dict, path: str) -> str:
    """Heading (a) and offset (b), raw against Kalman-filtered, frame by frame, with the
    truth (Figure 18)."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    s = res["series"]
    k = [r["frame"] for r in s]
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for a, key, unit in ((ax[0], "heading_deg", "heading / deg"),
                         (ax[1], "offset_cm", "offset / cm")):
        a.plot(k, [r["raw_" + key] for r in s], "o-", ms=3, lw=0.8, label="raw")
        a.plot(k, [r[key] for r in s], "-", lw=1.8, label="Kalman filtered")
        a.plot(k, [r["true_" + key] for r in s], "k--", lw=1.0, label="truth")
        a.set_ylabel(unit)
        a.grid(alpha=0.3)
    ax[0].legend(loc="best", fontsize=8)
    ax[1].set_xlabel("frame")
    fig.suptitle(f"Kalman filter over {len(s)} frames at {res['speed_m_s']} m/s "
                 f"(mean |raw - filtered| offset {res['raw_vs_filtered_offset_cm']} cm)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def closed_loop_figures(tracks: dict, folder: str) -> list[str]:
    """One figure per layout and speed: the row and both controllers' nozzle tracks
    (``tracks``: (layout, speed, controller) -> [(travel, row, nozzle mm), ...])."""
    os.makedirs(folder, exist_ok=True)
    out = []
    keys = sorted({(name, v) for name, v, _ in tracks})
    for name, v in keys:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        first = True
        for ctl in ("paper", "improved"):
            track = tracks.get((name, v, ctl))
            if not track:
                continue
            x = [t[0] / 1000.0 for t in track]
            if first:
                ax.plot(x, [t[1] / 10.0 for t in track], "k-", lw=1.5, label="row")
                first = False
            ax.plot(x, [t[2] / 10.0 for t in track], lw=1.0, label=f"nozzle, {ctl}")
        ax.set_xlabel("travel / m")
        ax.set_ylabel("lateral / cm")
        ax.set_title(f"closed loop, {name} at {v:g} m/s")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = os.path.join(folder, f"closed-loop-{name}-{v:g}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        out.append(path)
    return out
