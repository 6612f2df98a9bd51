"""The vision experiments (Zheng et al. 2023, sec. 2.4.1-2.4.3, Tables 1 and 2, Figure 18) on the
synthetic camera (sim.camera), for both pipelines.

Protocol, as the paper's: a frame's reference is the true guidance line drawn on the frame (the
paper's "manually extracted guidance line", sec. 2.4.2), through the camera as it actually stood
(vibration and all), localized by the same formulas as the pipeline's own line; a frame is
identified accurately when the heading differs by less than 5 deg and the offset by less than
5 cm, both lines' offsets taken at the reference's aiming point. The true line is the stems' (``FrameTruth.guidance_px``), not a fit through the plants the
frame shows: with some ten plants of each row in view such a fit is itself a degree and
centimetres off, and the sprayer needs the stems. Table 1's success is the same criterion (the paper counted a frame successful when two
auxiliary lines and a guidance line came out; we also require that line to be right, and report
the share that merely came out as ``found``).

Frames (ours, the paper gives only Table 1's ranges): the vehicle between two rows, 8 cm or less
off their centre line and heading within 2.5 deg of it, and the guidance at the aiming point
inside the distortion rule's 20 cm and 5 deg (a frame beyond is drawn again: the paper's rule
would not pass it to the ECU),
weeds at 11-44 plants/m^2 (Table 1), vibration 0.4 deg sd, wind 0-3 m/s. Rows straight or
oblique (the row's own heading 2-4 deg) in equal shares, as the paper's field video; curved rows
(radius 20-50 m) are for the pipelines that follow curves (``draw_frame(curved=True)``, the
closed loop's S-shaped track).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np

from host.vision import detect
from host.vision.kalman import GuidanceTracker
from host.vision.localize import heading_offset
from host.vision.pipelines import sequence_params
from sim.camera import (GROWTH_HEIGHTS_CM, LIGHT_BANDS, SceneSpec, SyntheticCamera,
                        curved_rows, straight_rows)

__all__ = ["DEFAULT_SEED", "THRESHOLDS", "PAPER_TABLE1", "PAPER_TABLE2", "draw_frame",
           "detect_frame", "frame_errors", "vision_accuracy", "vision_robustness", "vision_kalman",
           "accuracy_bars", "robustness_bars"]

DEFAULT_SEED = 20230691
THRESHOLDS = (25, 35, 45)
# Table 1: (height cm, band) -> (target pixel ratio % low, high, time ms low, high, success %)
PAPER_TABLE1 = {(30, "low"): (5.20, 9.46, 36, 40, 95), (30, "mid"): (5.5, 8.18, 34, 39, 100),
                (30, "high"): (6.89, 9.57, 33, 44, 90), (40, "low"): (6.7, 8.2, 34.5, 41.3, 100),
                (40, "mid"): (8.5, 11.8, 35.5, 38.9, 100),
                (40, "high"): (7.0, 12.9, 35.1, 40.1, 95),
                (80, "low"): (9.1, 13.8, 30.9, 36.4, 85), (80, "mid"): (12, 15.5, 31.3, 35.7, 90),
                (80, "high"): (11.6, 16.3, 32.5, 36.1, 80)}
# Table 2: thr -> (angle sd deg, angle mean deg, offset sd cm, offset mean cm, accuracy %)
PAPER_TABLE2 = {25: (2.45, 2.7, 3.8, 2.6, 88.3), 35: (0.74, 0.9, 1.8, 1.1, 93.3),
                45: (2.80, 3.6, 4.2, 3.2, 86.0)}
ACCURATE_DEG, ACCURATE_CM = 5.0, 5.0


def draw_frame(rng: np.random.Generator, growth_cm: float | None = None,
               light: str | None = None, size=(1920, 1080), curved: bool = False, **scene):
    """One random frame of the experiments' field (module docstring): (frame, truth, camera);
    ``curved`` lets a third of the frames have curved rows."""
    growth = float(growth_cm if growth_cm is not None else rng.choice([30, 40]))
    band = light if light is not None else str(rng.choice(list(LIGHT_BANDS)))
    spec = SceneSpec(growth_cm=growth, light=band, weeds_per_m2=float(rng.uniform(11, 44)),
                     wind_m_s=float(rng.uniform(0.0, 3.0)), **scene)
    cam = SyntheticCamera(straight_rows(), spec, seed=int(rng.integers(2**31)), size=size)
    # a frame of the guidance the paper's rule passes (5 deg, 20 cm at the aiming point); the
    # vehicle and the row drawn again until it does
    for _ in range(50):
        kind = int(rng.integers(3 if curved else 2))
        offset_mm = float(rng.uniform(-80.0, 80.0))
        veh_heading = math.radians(float(rng.uniform(-2.5, 2.5)))
        x0 = float(rng.uniform(2000.0, 50000.0))
        if kind == 0:
            line = straight_rows(0.0, 0.0)
        elif kind == 1:
            line = straight_rows(0.0, float(rng.choice([-1, 1]) * rng.uniform(2.0, 4.0)))
        else:
            # the row starts to bend at the camera (radius 20-50 m; the S of the sand track
            # bends with 16 m at its sharpest)
            r = float(rng.choice([-1, 1]) * rng.uniform(20.0, 50.0))
            line = curved_rows(0.0, 0.0, r, start_mm=x0)
        cam.guidance_y_mm = line
        # the vehicle stands offset from the guidance line at x0
        frame, truth = cam.render(x0, line(x0) - offset_mm, veh_heading,
                                  frame_seed=int(rng.integers(2**31)))
        if abs(truth.heading_deg) <= 5.0 and abs(truth.offset_cm) <= 20.0:
            break
    return frame, truth, cam


def detect_frame(frame, truth, cam, pipeline: str, **params):
    """One drawn frame through ``pipeline`` as the experiments run it: the Detection. The
    paper's localizes on the canopy's middle, which its operator knows (formula (5)'s H is
    measured from the canopy); ours finds the rows' plane from their known spacing."""
    return detect(frame, pipeline, geometry=cam.geometry,
                  plane_z_m=truth.plane_z_m if pipeline == "paper" else None, **params)


def frame_errors(frame, truth, cam, pipeline: str, **params) -> dict:
    """One frame through ``pipeline``: its result against the reference (module docstring)."""
    method = "paper" if pipeline == "paper" else "exact"
    geo = cam.geometry
    det = detect_frame(frame, truth, cam, pipeline, **params)
    g = np.asarray(truth.guidance_px, dtype=float)
    ref_h, ref_o, ref_aim = heading_offset(replace(geo, pitch_deg=0.0, roll_deg=0.0), g[:, 0],
                                           g[:, 1], method, truth.plane_z_m)
    out = {"found": det.valid, "ms": det.ms, "target_pixel_ratio": truth.target_pixel_ratio,
           "true_heading_deg": truth.heading_deg, "true_offset_cm": truth.offset_cm}
    if det.valid:
        # both lines at the same ground point, the reference's aiming point: a pipeline that
        # finds the canopy's plane itself (ours) reports its offset at the top edge of its view
        # on that plane, which lies ahead or short of the reference's by as much as the plane
        # is off (session 12: ours about 12 cm further, for a plane some 7 cm low); the
        # paper's is given the true plane and so the same point
        do = det.offset_ahead(ref_aim) - ref_o
        dh = det.heading_deg - ref_h
        out.update(angle_err=abs(dh), offset_err=abs(do),
                   accurate=abs(dh) < ACCURATE_DEG and abs(do) < ACCURATE_CM)
    else:
        out.update(angle_err=None, offset_err=None, accurate=False)
    return out


def _summary(rows: list) -> dict:
    found = [r for r in rows if r["found"]]
    a = np.array([r["angle_err"] for r in found]) if found else np.zeros(0)
    o = np.array([r["offset_err"] for r in found]) if found else np.zeros(0)

    def st(x, f):
        return round(float(f(x)), 3) if x.size else None

    return {"accuracy": round(sum(r["accurate"] for r in rows) / len(rows), 4),
            "angle_err_deg_mean": st(a, np.mean), "angle_err_deg_std": st(a, np.std),
            "offset_err_cm_mean": st(o, np.mean), "offset_err_cm_std": st(o, np.std),
            "found": round(len(found) / len(rows), 4), "frames": len(rows),
            "ms_median": round(float(np.median([r["ms"] for r in rows])), 2)}


def vision_accuracy(seed: int = DEFAULT_SEED, frames: int = 60, thresholds=THRESHOLDS,
                    progress: Callable[[], None] | None = None,
                    keep: list | None = None) -> dict:
    """Table 2: the same ``frames`` frames through the paper's pipeline at each accumulated
    threshold and through ours. ``keep``: a list the first two frames are appended to, as
    (frame, truth, camera), for a figure."""
    if not 1 <= frames <= 2000:
        raise ValueError(f"frames must be in 1..2000, got {frames}")
    rng = np.random.default_rng(seed)
    paper = {t: [] for t in thresholds}
    ours = []
    for _ in range(frames):
        frame, truth, cam = draw_frame(rng)
        if keep is not None and len(keep) < 2:
            keep.append((frame, truth, cam))
        for t in thresholds:
            paper[t].append(frame_errors(frame, truth, cam, "paper", thr=t))
        ours.append(frame_errors(frame, truth, cam, "ours"))
        if progress:
            progress()
    return {"paper": {"thresholds": {str(t): _summary(r) for t, r in paper.items()}},
            "ours": _summary(ours), "seed": seed, "frames": frames}


def vision_robustness(seed: int = DEFAULT_SEED, frames: int = 20,
                      progress: Callable[[], None] | None = None) -> dict:
    """Table 1: ``frames`` frames in every cell of growth height x light band, both pipelines
    (the paper's at threshold 35)."""
    if not 1 <= frames <= 500:
        raise ValueError(f"frames must be in 1..500, got {frames}")
    root = np.random.SeedSequence(seed)
    out = {"paper": {}, "ours": {}}
    cells = [(h, b) for h in GROWTH_HEIGHTS_CM for b in LIGHT_BANDS]
    for (h, b), seq in zip(cells, root.spawn(len(cells))):
        rng = np.random.default_rng(seq)
        rows = {"paper": [], "ours": []}
        for _ in range(frames):
            frame, truth, cam = draw_frame(rng, growth_cm=h, light=b)
            rows["paper"].append(frame_errors(frame, truth, cam, "paper", thr=35))
            rows["ours"].append(frame_errors(frame, truth, cam, "ours"))
            if progress:
                progress()
        for p, r in rows.items():
            out[p].setdefault(str(h), {})[b] = {
                "success": round(sum(x["accurate"] for x in r) / len(r), 4),
                "found": round(sum(x["found"] for x in r) / len(r), 4),
                "target_pixel_ratio": round(float(np.mean([x["target_pixel_ratio"] for x in r])),
                                            4),
                "ms": round(float(np.median([x["ms"] for x in r])), 2)}
    out["seed"], out["frames"] = seed, frames
    return out


def vision_kalman(seed: int = DEFAULT_SEED, frames: int = 50, speed_m_s: float = 0.5,
                  pipeline: str = "ours", progress: Callable[[], None] | None = None) -> dict:
    """Sec. 2.4.3 / Figure 18: ``frames`` consecutive video frames (30 fps) at ``speed_m_s`` with
    wind 2.89 m/s and 7.43 wLux, the vehicle steering gently; the raw guidance of every frame
    against the Kalman-filtered one, and both against the truth."""
    if not 2 <= frames <= 5000:
        raise ValueError(f"frames must be in 2..5000, got {frames}")
    rng = np.random.default_rng(seed)
    spec = SceneSpec(growth_cm=40.0, light="mid", lux_w=7.43, weeds_per_m2=34.0, wind_m_s=2.89,
                     vibration_deg=0.8)
    x = float(rng.uniform(2000.0, 20000.0))
    # a row bending gently from here on (radius 60-120 m), the vehicle weaving about it by
    # 4 cm over 5 m of travel (a driver's corrections)
    line = curved_rows(0.0, 0.0, float(rng.choice([-1, 1]) * rng.uniform(60.0, 120.0)),
                       start_mm=x)
    cam = SyntheticCamera(line, spec, seed=int(rng.integers(2**31)))
    tracker = GuidanceTracker()
    dt_ms = 1000.0 / 30.0
    y_off = float(rng.uniform(-40.0, 40.0))
    phase = float(rng.uniform(0.0, 2 * math.pi))
    wave_mm = 5000.0
    series = []
    for k in range(frames):
        arg = 2 * math.pi * x / wave_mm + phase
        off = y_off + 40.0 * math.sin(arg)
        d_off = 40.0 * 2 * math.pi / wave_mm * math.cos(arg)
        d_line = (line(x + 1.0) - line(x - 1.0)) / 2.0
        psi = math.atan(d_line - d_off)           # the vehicle's path: y = line(x) - off(x)
        frame, truth = cam.render(x, line(x) - off, psi, frame_seed=k)
        # a video, as ``vision video`` runs it
        det = detect(frame, pipeline, geometry=cam.geometry,
                     plane_z_m=truth.plane_z_m if pipeline == "paper" else None,
                     **sequence_params(pipeline))
        # the offset at the truth's aiming point (as vision-accuracy compares it)
        raw_o = det.offset_ahead(truth.aim_m) if det.valid else None
        f = tracker.update(det.heading_deg, raw_o)
        series.append({"frame": k, "true_heading_deg": truth.heading_deg,
                       "true_offset_cm": truth.offset_cm, "raw_heading_deg": det.heading_deg,
                       "raw_offset_cm": raw_o, "heading_deg": f.heading_deg,
                       "offset_cm": f.offset_cm, "distorted": f.distorted})
        x += speed_m_s * dt_ms
        if progress:
            progress()

    def mean_abs(a, b):
        d = [abs(r[a] - r[b]) for r in series if r[a] is not None and r[b] is not None]
        return round(float(np.mean(d)), 3) if d else None

    def sd_step(a):
        v = np.array([r[a] for r in series if r[a] is not None], dtype=float)
        return round(float(np.std(np.diff(v))), 3) if v.size > 2 else None

    return {"frames": frames, "pipeline": pipeline, "speed_m_s": speed_m_s, "seed": seed,
            "raw_vs_filtered_offset_cm": mean_abs("raw_offset_cm", "offset_cm"),
            "raw_vs_filtered_heading_deg": mean_abs("raw_heading_deg", "heading_deg"),
            "raw_offset_err_cm": mean_abs("raw_offset_cm", "true_offset_cm"),
            "filtered_offset_err_cm": mean_abs("offset_cm", "true_offset_cm"),
            "raw_heading_err_deg": mean_abs("raw_heading_deg", "true_heading_deg"),
            "filtered_heading_err_deg": mean_abs("heading_deg", "true_heading_deg"),
            "raw_offset_jitter_cm": sd_step("raw_offset_cm"),
            "filtered_offset_jitter_cm": sd_step("offset_cm"),
            "distorted_frames": sum(r["distorted"] for r in series), "series": series}


def accuracy_bars(res: dict) -> list[str]:
    """Issue 12's bars on vision-accuracy (empty when all hold)."""
    fails = []
    th = res["paper"]["thresholds"]
    if "35" in th and all(k in th for k in ("25", "45")):
        best = max(th, key=lambda k: th[k]["accuracy"])
        if th["35"]["accuracy"] < th[best]["accuracy"]:
            fails.append(f"paper: threshold {best} beats 35 ({th[best]['accuracy']:.3f} > "
                         f"{th['35']['accuracy']:.3f})")
        if abs(th["35"]["accuracy"] - 0.933) > 0.10:
            fails.append(f"paper at 35: accuracy {th['35']['accuracy']:.3f}, not within 10 "
                         f"points of 0.933")
    o = res["ours"]
    if o["accuracy"] < 0.97:
        fails.append(f"ours: accuracy {o['accuracy']:.3f} < 0.97")
    if o["angle_err_deg_mean"] is None or o["angle_err_deg_mean"] > 0.9:
        fails.append(f"ours: mean angle error {o['angle_err_deg_mean']} > 0.9 deg")
    if o["offset_err_cm_mean"] is None or o["offset_err_cm_mean"] > 1.1:
        fails.append(f"ours: mean offset error {o['offset_err_cm_mean']} > 1.1 cm")
    return fails


def robustness_bars(res: dict) -> list[str]:
    """Issue 12's bars on vision-robustness: ours >= 95 % in every cell; the paper's lowest at
    the 80 cm stage and in the top light band."""
    fails = []
    for h, bands in res["ours"].items():
        for b, c in bands.items():
            if c["success"] < 0.95:
                fails.append(f"ours at {h} cm, {b} light: {c['success']:.2f} < 0.95")
    p = res["paper"]
    by_h = {h: round(float(np.mean([c["success"] for c in bands.values()])), 3)
            for h, bands in p.items()}
    by_b = {b: round(float(np.mean([p[h][b]["success"] for h in p])), 3) for b in LIGHT_BANDS}
    if min(by_h, key=by_h.get) != "80":
        fails.append(f"paper: lowest stage is {min(by_h, key=by_h.get)} cm, not 80 cm ({by_h})")
    if min(by_b, key=by_b.get) != "high":
        fails.append(f"paper: lowest band is {min(by_b, key=by_b.get)}, not high ({by_b})")
    return fails
