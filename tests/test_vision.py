"""The guidance-line pipelines (host/vision): known lines, curves, weeds, light, the paper's
building blocks, the Kalman tracker, localization, CRDA and inputs that are not images."""

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.vision import VisionError, detect, load_image
from host.vision.crda import crda, rows_u_from_polylines
from host.vision.kalman import GuidanceTracker, ScalarKalman
from host.vision.localize import exact_point, heading_offset, offset_at, paper_point
from host.vision.result import Detection
from host.vision.paper import (coupled_grey, image_slope, slope_outlier_filter,
                               tangent_bisector)
from sim.camera import CameraGeometry, SceneSpec, SyntheticCamera, curved_rows, straight_rows


def _frame(offset_mm=0.0, heading_deg=0.0, line=None, size=(960, 540), seed=3, **scene):
    spec = SceneSpec(**{"vibration_deg": 0.0, "shadow": False, **scene})
    line = line or straight_rows()
    cam = SyntheticCamera(line, spec, seed=seed, size=size)
    x = 6000.0 + 701.0 * seed
    frame, truth = cam.render(x, line(x) - offset_mm, math.radians(heading_deg), frame_seed=seed)
    return frame, truth, cam


def _errors(pipeline, frame, truth, cam, **kw):
    det = detect(frame, pipeline, geometry=cam.geometry,
                 plane_z_m=None if pipeline == "ours" else truth.plane_z_m, **kw)
    assert det.valid, det.reason
    g = np.asarray(truth.guidance_px)
    rh, ro, _ = heading_offset(cam.geometry, g[:, 0], g[:, 1],
                               "exact" if pipeline == "ours" else "paper", truth.plane_z_m)
    return det, det.heading_deg - rh, det.offset_cm - ro


# -- ours -----------------------------------------------------------------------------------

@pytest.mark.parametrize("offset_mm, heading_deg", [(0.0, 0.0), (60.0, 0.0), (-60.0, 0.0),
                                                    (0.0, 2.0), (40.0, -2.0)])
def test_ours_finds_known_lines(offset_mm, heading_deg):
    errs = []
    for seed in (3, 4, 5):
        _, dh, do = _errors("ours", *_frame(offset_mm, heading_deg, seed=seed))
        errs.append((abs(dh), abs(do)))
    e = np.mean(errs, axis=0)
    assert e[0] < 1.5 and e[1] < 2.5, errs
    assert max(a for a, _ in errs) < 5.0 and max(b for _, b in errs) < 5.0


def test_ours_reports_the_rows_left_to_right_and_the_two_beside_the_path():
    frame, truth, cam = _frame(30.0, 1.0)
    det = detect(frame, "ours", geometry=cam.geometry)
    assert len(det.rows) >= 4 and len(det.row_polylines) == len(det.rows)
    # left to right: wherever two neighbours are both in view, the first is left of the second
    for a, b in zip(det.row_polylines, det.row_polylines[1:]):
        a, b = np.asarray(a), np.asarray(b)
        v = np.intersect1d(a[:, 1], b[:, 1])
        assert v.size and np.all(np.interp(v, a[:, 1], a[:, 0]) < np.interp(v, b[:, 1], b[:, 0]))
    # the auxiliary lines straddle the image centre at the bottom, the guidance between them
    assert det.left[2] < frame.shape[1] / 2 < det.right[2]
    assert det.left[2] < det.guidance[2] < det.right[2]
    assert 0.0 < det.confidence <= 1.0
    j = det.as_json()
    for key in ("width", "height", "rows", "left", "right", "guidance", "heading_deg",
                "offset_cm", "confidence", "ms", "row_polylines"):
        assert key in j


@pytest.mark.xfail(strict=True, reason="issue 12 open: the straight row model (one frame's "
                   "default) takes a 20 m curve for a straight row on most frames (the bend's "
                   "1-3 cm sagitta over the view is within the plants' own scatter: a bent model "
                   "leaves 0.86-1.22 of a straight one's residuals on curved rows and 0.85-1.17 "
                   "on straight ones); rows='curved' follows it (the test below), with more "
                   "scatter per frame")
@pytest.mark.parametrize("radius_m", [20.0, -20.0])
def test_ours_follows_curved_rows(radius_m):
    for seed in (3, 4, 5, 6):
        line = curved_rows(0.0, 0.0, radius_m, start_mm=6000.0 + 701.0 * seed)
        frame, truth, cam = _frame(line=line, seed=seed)
        det = detect(frame, "ours", geometry=cam.geometry)
        assert det.valid, det.reason
        # the guidance polyline bends the way the rows do: its top leans off its straight chord
        g = np.asarray(det.guidance_polyline)
        chord = g[0, 0] + (g[-1, 0] - g[0, 0]) * (g[:, 1] - g[0, 1]) / (g[-1, 1] - g[0, 1])
        assert np.max(np.abs(g[:, 0] - chord)) > 3.0, seed
        # and it lies on the true line within a few pixels where both are
        t = np.asarray(truth.guidance_px)
        tu = np.interp(g[:, 1], t[:, 1], t[:, 0])
        assert np.median(np.abs(g[:, 0] - tu)) < 0.01 * frame.shape[1], seed
        assert abs(det.heading_deg - truth.heading_deg) < 3.0, seed


@pytest.mark.parametrize("radius_m", [20.0, -20.0])
def test_ours_curved_row_model_follows_a_bend_to_the_aiming_point(radius_m):
    """``rows="curved"`` (the closed loop's and vision video's model): on 20 m curves the
    guidance polyline bends the rows' way, lies on the true line within 1 % of the width, and
    its top end, the aiming point, is nearer the true line than the straight model's (whose end
    lies about L^2 / 12R off, ours docstring)."""
    top = {"straight": [], "curved": []}
    bends, true_bends = [], []

    def bow(g):                     # the polyline's largest distance from its chord, px
        chord = g[0, 0] + (g[-1, 0] - g[0, 0]) * (g[:, 1] - g[0, 1]) / (g[-1, 1] - g[0, 1])
        b = g[:, 0] - chord
        return b, float(np.max(np.abs(b)))

    for seed in (3, 4, 5, 6):
        line = curved_rows(0.0, 0.0, radius_m, start_mm=6000.0 + 701.0 * seed)
        frame, truth, cam = _frame(line=line, seed=seed)
        t = np.asarray(truth.guidance_px)
        true_bends.append(bow(t)[1])
        for rows in top:
            det = detect(frame, "ours", geometry=cam.geometry, rows=rows)
            assert det.valid, det.reason
            g = np.asarray(det.guidance_polyline)
            tu = np.interp(g[:, 1], t[:, 1], t[:, 0])
            top[rows].append(abs(g[0, 0] - tu[0]))
            if rows == "curved":
                bend, size = bow(g)
                bends.append(size)
                # a row bending right (positive radius) bows the polyline's middle left of
                # its chord in the image, and the other way
                assert np.sign(bend[len(bend) // 2]) == -np.sign(radius_m), seed
                assert np.median(np.abs(g[:, 0] - tu)) < 0.01 * frame.shape[1], seed
    # the bow is the rows' (some 9 px at 960x540 here), give or take the plants' scatter
    assert np.mean(bends) > 0.4 * np.mean(true_bends), (bends, true_bends)
    assert np.mean(top["curved"]) < 0.6 * np.mean(top["straight"]), top


def test_a_row_model_that_is_not_one_is_refused():
    frame, _, cam = _frame()
    with pytest.raises(VisionError, match="row model 'bent' is not one of straight, curved"):
        detect(frame, "ours", geometry=cam.geometry, rows="bent")


@pytest.mark.parametrize("scene", [{"weeds_per_m2": 44.0}, {"light": "high"},
                                   {"light": "low", "shadow": True}])
def test_ours_holds_in_weeds_light_and_shadow(scene):
    errs = []
    for seed in (3, 4):
        _, dh, do = _errors("ours", *_frame(30.0, 1.0, seed=seed, **scene))
        errs.append((abs(dh), abs(do)))
    assert max(a for a, _ in errs) < 5.0 and max(b for _, b in errs) < 5.0, errs


@pytest.mark.parametrize("seed, index", [(101, 29), (7, 37)])
def test_ours_is_not_sheared_onto_the_neighbouring_rows(seed, index):
    """Two frames of the accuracy experiment (40 cm maize in low light, weeds) where the row
    centre's phase straddles half a period: unwrapped along a line through two noisy bands,
    the bands after stepped a period at a time onto the neighbouring rows (a sheared lattice:
    guidance 87 cm off on the first, none on the second). Unwrapped next to the bands below,
    the lattice is the rows'."""
    from host.experiments.vision import draw_frame, frame_errors
    rng = np.random.default_rng(seed)
    for _ in range(index + 1):
        frame, truth, cam = draw_frame(rng)
    e = frame_errors(frame, truth, cam, "ours")
    assert e["found"] and e["accurate"], e


@pytest.mark.parametrize("further_m", [0.12, -0.2])
def test_the_experiments_compare_both_lines_at_the_same_ground_point(monkeypatch, further_m):
    """A pipeline that reports the true line, but at an aiming point of its own (its plane
    found a little off the canopy's), is exact: its offset is taken where the reference's is.
    Compared at two different points, a 4 deg line would be ``further_m`` x tan(4 deg) off."""
    import host.experiments.vision as V
    from dataclasses import replace as _replace
    frame, truth, cam = _frame(40.0, 4.0, size=(960, 540))
    geo = cam.geometry
    g = np.asarray(truth.guidance_px, dtype=float)
    rh, ro, aim = heading_offset(_replace(geo, pitch_deg=0.0, roll_deg=0.0), g[:, 0], g[:, 1],
                                 "exact", truth.plane_z_m)
    assert abs(rh) > 3.0
    det = Detection(960, 540, guidance=[0.0, 0.0, 1.0, 540.0], heading_deg=rh,
                    offset_cm=offset_at(rh, ro, aim, aim + further_m), aim_m=aim + further_m)
    assert abs(det.offset_cm - ro) > 0.5          # the two points' offsets differ
    monkeypatch.setattr(V, "detect", lambda *a, **k: det)
    e = V.frame_errors(frame, truth, cam, "ours")
    assert e["angle_err"] == pytest.approx(0.0, abs=1e-9)
    assert e["offset_err"] == pytest.approx(0.0, abs=1e-9)


def test_ours_in_tall_maize_never_guides_onto_another_row():
    """At 80 cm the leaves close over the rows (sec. 3.1): a line the rows hardly support is
    withheld, and a line given is the path's, not a neighbour's (half a row spacing is 30 cm;
    the accuracy there is weaker, docs/vision.md)."""
    for seed in (3, 4, 5):
        frame, truth, cam = _frame(30.0, 1.0, seed=seed, growth_cm=80.0)
        det = detect(frame, "ours", geometry=cam.geometry)
        if not det.valid:
            assert "confidence" in det.reason or det.reason
            continue
        g = np.asarray(truth.guidance_px)
        rh, ro, _ = heading_offset(cam.geometry, g[:, 0], g[:, 1], "exact", truth.plane_z_m)
        assert abs(det.heading_deg - rh) < 5.0 and abs(det.offset_cm - ro) < 10.0


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 3), st.integers(0, 2**31 - 1), st.booleans())
def test_ours_least_squares_is_numpys_polyfit(deg, seed, weighted):
    """The lattice fits' polynomial least squares (centred normal equations, host.vision.ours)
    gives numpy.polyfit's polynomial, weights multiplying the residuals as there."""
    from host.vision.ours import _polyfit, _polyval
    rng = np.random.default_rng(seed)
    n = int(rng.integers(deg + 2, 40))
    x = np.sort(rng.choice(np.arange(0.0, 400.0), size=n, replace=False)) + rng.uniform(0, 0.5)
    y = rng.normal(0.0, 50.0, n) + 0.01 * x ** 2
    w = rng.uniform(0.05, 1.0, n) if weighted else None
    ours = _polyfit(x, y, deg, w)
    ref = np.polyfit(x, y, deg, w=w)
    assert ours.shape == ref.shape
    assert np.allclose(_polyval(ours, x), np.polyval(ref, x), rtol=1e-7, atol=1e-6)


def test_offset_at_moves_the_offset_along_the_line():
    from host.vision.localize import offset_at
    assert offset_at(45.0, 10.0, 2.0, 3.0) == pytest.approx(110.0)
    assert offset_at(-45.0, 10.0, 2.0, 1.5) == pytest.approx(60.0)
    assert offset_at(3.0, -7.0, 2.4, 2.4) == -7.0


def test_the_offset_at_the_cameras_aiming_point_is_the_trues():
    """A pipeline reports its offset at the top edge of its view on the plane it localized on
    (``aim_m``, nearer than the top edge on the ground when the crop stands); moved to the
    camera's aiming point on the ground (``CameraGeometry.d_max_m``) it is the true offset
    there, without the bias of tan(heading) x the distance between the two (about 0.9 cm on
    rows 4 deg oblique)."""
    from host.vision.localize import offset_at
    errs = []
    for heading in (4.0, -4.0):
        for seed in (3, 4, 5, 6):
            line = straight_rows(0.0, heading)
            frame, truth, cam = _frame(line=line, seed=seed)
            det = detect(frame, "ours", geometry=cam.geometry)
            assert det.valid and det.aim_m < cam.geometry.d_max_m - 0.05
            at_aim = offset_at(det.heading_deg, det.offset_cm, det.aim_m, cam.geometry.d_max_m)
            errs.append(math.copysign(1.0, heading) * (at_aim - truth.offset_cm))
    assert abs(np.mean(errs)) < 0.5, errs


def test_ours_works_at_any_size():
    frame, truth, cam = _frame(size=(1920, 1080))
    ref = detect(frame, "ours", geometry=cam.geometry)
    for w, h in ((1280, 720), (640, 360), (333, 187)):
        small = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
        det = detect(small, "ours", geometry=cam.geometry.scaled(w, h))
        assert det.valid, (w, h, det.reason)
        assert det.width == w and det.height == h
        assert abs(det.offset_cm - ref.offset_cm) < 3.0


def _verge_frame(seed: int) -> np.ndarray:
    """320x240: faint seedlings (excess green 60) in rows u = w/2 + d/2 + i d(v), d(v) = 30 +
    (v - 60) / 2 from image row 60 down, on soil (excess green about 5), and a dense, bright
    grass verge beyond the field in the top left corner (excess green 255), as in CRBD's
    crop_row_275."""
    rng = np.random.default_rng(seed)
    h, w = 240, 320
    img = np.empty((h, w, 3), np.float32)
    img[:] = (100, 120, 135)
    img += rng.normal(0.0, 4.0, (h, w, 1))
    for v in range(60, h, 3):
        d = 30 + 0.5 * (v - 60)
        for i in range(-5, 6):
            u = w / 2 + 0.5 * d + i * d + rng.normal(0.0, 1.0)
            if 0 <= u < w and rng.random() < 0.8:
                cv2.circle(img, (int(u), v), max(1, int(round(1 + v / 120))), (100, 140, 120), -1)
    cv2.fillPoly(img, [np.array([[0, 0], [200, 0], [120, 45], [0, 70]], np.int32)], (40, 200, 90))
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ours_finds_faint_rows_beside_a_bright_verge(seed):
    """Otsu's two classes split the verge from everything else and leave the seedlings out of
    the mask (the rows too faint to guide by); Otsu again within the lower class gives them
    back, and the guidance lies between the two rows beside the path."""
    import host.vision.ours as O
    frame = _verge_frame(seed)
    exg = O.excess_green(frame)
    t_otsu, _ = cv2.threshold(exg, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    alone = O._detect_on_mask(Detection(320, 240), O.vegetation_mask(frame, exg, t_otsu),
                              O.camera_for(None, 320, 240), 24, 0.6, 1, None)
    assert alone.confidence < O._MIN_CONFIDENCE          # the premise: Otsu's mask fails
    det = detect(frame, "ours")
    assert det.valid, det.reason
    d_top, d_bot = 30 + 0.5 * (55.5 - 60), 30 + 0.5 * (239.5 - 60)
    for line, i in ((det.left, -1), (det.right, 0)):
        assert line[1] == pytest.approx(55.5) and line[3] == pytest.approx(239.5)
        assert line[0] == pytest.approx(160 + (i + 0.5) * d_top, abs=2.0)
        assert line[2] == pytest.approx(160 + (i + 0.5) * d_bot, abs=2.0)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 80), st.integers(20, 100), st.integers(20, 120), st.integers(50, 2000),
       st.integers(20, 600), st.integers(50, 3000))
def test_otsu_within_the_lower_class_splits_soil_from_crop(soil, gap1, gap2, n_soil, n_crop,
                                                             n_verge):
    """Three populations, soil < crop < verge: where Otsu's two classes split the verge from
    the rest, Otsu again within the lower class splits the crop from the soil; where they
    split the soil from the rest, the lower class is one value and has no split."""
    from host.vision.ours import lower_class_threshold
    crop = soil + gap1
    verge = min(255, crop + gap2)
    img = np.concatenate([np.full(n_soil, soil), np.full(n_crop, crop),
                          np.full(n_verge, verge)]).astype(np.uint8).reshape(1, -1)
    t, _ = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    t_low = lower_class_threshold(img, t)
    if crop <= t < verge:
        assert t_low is not None and soil <= t_low < crop
    else:
        assert soil <= t < crop and t_low is None


@pytest.mark.parametrize("u0", [-20.0, 0.0, 13.0, 30.0])
def test_a_row_that_fills_its_columns_is_placed_at_its_middle(u0):
    """Rows 20 px wide that the vegetation fills (the band's profile at 1 across them) fold to
    a flat top; its phase is the middle of the top, not the top's first bin (which left the
    row some 7 px off, and a mirrored photograph's rows as far the other way)."""
    from host.vision.ours import _fold_phase
    w, d = 320, 64.0
    u = np.arange(w) - w / 2.0
    dist = np.abs((u - u0 + d / 2.0) % d - d / 2.0)
    prof = np.clip(10.5 - dist, 0.0, 1.0)[None, :]      # 1 over 20 px, ramps of a pixel
    phase, _ = _fold_phase(prof, np.array([d]))
    assert abs(((phase[0] - u0) + d / 2.0) % d - d / 2.0) < 1.5


@pytest.mark.parametrize("on, middle", [
    ([0, 1, 1, 1, 0, 0], 2.0), ([1, 0, 0, 0, 1, 1], 5.0), ([1, 1, 0, 1, 0, 1], 0.0),
    ([0, 1, 1, 0, 1, 1, 1, 1], 5.5), ([1, 1, 1, 1], 1.5), ([0, 0, 1, 0], 2.0)])
def test_the_middle_of_the_longest_circular_run(on, middle):
    from host.vision.ours import _middle_of_longest_run
    assert _middle_of_longest_run(np.array(on, dtype=bool)) == pytest.approx(middle)


# -- the paper's pipeline -------------------------------------------------------------------

def test_algorithm_1_drops_the_farthest_slope_until_all_are_within_t():
    slopes = [0.10, 0.12, 0.11, 0.9, 0.13, -0.5]
    keep = slope_outlier_filter(slopes, 0.2)
    assert sorted(keep) == [0, 1, 2, 4]
    assert slope_outlier_filter([0.1, 0.2, 0.25], 0.2) == [0, 1, 2]
    assert slope_outlier_filter([], 0.2) == []


def test_algorithm_1_filters_the_slopes_as_the_images_dy_dx():
    """Rows near the vertical: three lines at 80 deg from the horizontal and one at 77 deg. As
    dy/dx (5.67 and 4.33) T = 0.2 drops the odd one; as dx/dy (0.176 and 0.231) it would not."""
    k_dxdy = [1 / math.tan(math.radians(a)) for a in (80.0, 80.0, 80.0, 77.0)]
    assert slope_outlier_filter(k_dxdy, 0.2) == [0, 1, 2, 3]
    assert slope_outlier_filter([image_slope(k) for k in k_dxdy], 0.2) == [0, 1, 2]
    assert image_slope(-0.25) == -4.0 and image_slope(0.0) == 1e6


@given(st.floats(-2, 2), st.floats(-2, 2))
def test_the_tangent_formula_bisects_the_two_lines(k1, k2):
    k = tangent_bisector(k1, k2)
    a1 = abs(math.atan(k) - math.atan(k1))
    a2 = abs(math.atan(k) - math.atan(k2))
    assert a1 == pytest.approx(a2, abs=1e-9)                    # formula (2)
    assert min(k1, k2) - 1e-12 <= k <= max(k1, k2) + 1e-12


def test_coupled_grey_is_bright_for_green_and_dark_for_soil():
    img = np.zeros((2, 2, 3), np.uint8)
    img[0, 0] = (60, 160, 80)        # maize (BGR)
    img[0, 1] = (140, 130, 125)      # soil, B above R and G (Figure 4a)
    img[1, 0] = (255, 255, 255)      # over-exposed
    g = coupled_grey(img)
    assert g[0, 0] > 60 and g[0, 1] == 0 and g[1, 0] == 0


def _drawn_rows(offset_mm, heading_deg):
    """Soil with the crop rows of a frame drawn as even green bands: what the paper's pipeline
    is built for, with the frame's truth."""
    _, truth, cam = _frame(offset_mm, heading_deg, size=(1920, 1080), weeds_per_m2=0.0)
    img = np.full((1080, 1920, 3), (120, 125, 130), np.uint8)
    for r in truth.rows_px:
        cv2.polylines(img, [np.asarray(r).round().astype(np.int32)], False, (50, 170, 70), 40)
    return img, truth, cam


@pytest.mark.parametrize("offset_mm, heading_deg", [(0.0, 0.0), (40.0, 1.0), (-60.0, -1.5)])
def test_the_paper_pipeline_finds_clean_rows(offset_mm, heading_deg):
    img, truth, cam = _drawn_rows(offset_mm, heading_deg)
    det, dh, do = _errors("paper", img, truth, cam, thr=35)
    # within the paper's criterion for an accurate frame (5 cm) and two of the Hough
    # transform's 1 deg bins: Algorithm 1 (T = 0.2 on dy/dx) keeps the lines of one bin, and
    # a line can cross all eight neighbourhoods of a clean row at two or three
    assert abs(dh) < 2.0 and abs(do) < 5.0
    assert det.left[2] < 960 < det.right[2]
    # ours on the same frame
    _, dh, do = _errors("ours", img, truth, cam)
    assert abs(dh) < 0.5 and abs(do) < 1.0


def test_the_paper_pipeline_works_on_the_frame_at_540_rows_whatever_its_size():
    """Any frame is resampled to 540 rows first (host.vision.paper.WORK_ROWS), so the
    accumulated threshold means the same on every size: a 1920x1080 frame gives exactly the
    guidance of its own 960x540 copy, in its own pixels (twice the copy's coordinates)."""
    from host.vision import paper
    assert paper.WORK_ROWS == 540
    img, truth, cam = _drawn_rows(40.0, 1.0)
    small = cv2.resize(img, (960, 540), interpolation=cv2.INTER_AREA)
    big = detect(img, "paper", geometry=cam.geometry, plane_z_m=truth.plane_z_m, thr=35)
    half = detect(small, "paper", geometry=cam.geometry.scaled(960, 540),
                  plane_z_m=truth.plane_z_m, thr=35)
    assert big.valid and half.valid
    assert (big.width, big.height, half.width, half.height) == (1920, 1080, 960, 540)
    assert big.guidance == pytest.approx([2.0 * v for v in half.guidance], abs=1e-6)
    assert big.left == pytest.approx([2.0 * v for v in half.left], abs=1e-6)
    assert big.heading_deg == pytest.approx(half.heading_deg, abs=1e-6)
    assert big.offset_cm == pytest.approx(half.offset_cm, abs=1e-6)


def test_a_threshold_nothing_reaches_gives_no_guidance():
    frame, truth, cam = _frame(size=(960, 540))
    det = detect(frame, "paper", geometry=cam.geometry, thr=5000)
    assert not det.valid and "threshold" in det.reason
    with pytest.raises(VisionError, match="threshold"):
        detect(frame, "paper", thr=0)


# -- localization ----------------------------------------------------------------------------

def test_formulas_5_and_6_by_hand():
    g = CameraGeometry()
    H, d_min, d_max = 1.2, g.d_min_m, g.d_max_m
    # top edge, centre column: y1 = H tan(alpha + theta) = D_max, x1 = 0
    x1, y1 = paper_point(g, 960.0, 0.0)
    assert float(y1) == pytest.approx(d_max) and float(x1) == 0.0
    # bottom edge: y1 = H tan(alpha) = D_min
    assert float(paper_point(g, 960.0, 1080.0)[1]) == pytest.approx(d_min)
    # half way: alpha + theta / 2, linear in the pixel row
    alpha = math.atan(d_min / H)
    theta = math.atan(d_max / H) - alpha
    assert float(paper_point(g, 960.0, 540.0)[1]) == pytest.approx(H * math.tan(alpha + theta / 2))
    # formula (6) at the top edge: W / 2 = D_max tan(45 deg); the right edge is W / 2 out
    assert float(paper_point(g, 1920.0, 0.0)[0]) == pytest.approx(d_max)
    assert float(paper_point(g, 1440.0, 0.0)[0]) == pytest.approx(d_max / 2)


def test_exact_localization_is_the_pinhole():
    g = CameraGeometry()
    u, v, _ = g.project(0.3, 1.5)
    x, y = exact_point(g, u, v)
    assert (float(x), float(y)) == pytest.approx((0.3, 1.5))
    # a guidance line 10 cm right of the camera and parallel to the travel
    ys = np.linspace(0.2, 2.5, 12)
    uu, vv, _ = g.project(np.full_like(ys, 0.1), ys)
    h, o, aim = heading_offset(g, uu, vv, "exact")
    assert h == pytest.approx(0.0, abs=1e-6) and o == pytest.approx(10.0, abs=1e-6)
    assert aim == pytest.approx(g.d_max_m)


# -- the Kalman tracker ----------------------------------------------------------------------

def test_the_kalman_filter_converges_on_a_constant():
    k = ScalarKalman()
    for _ in range(300):
        x = k.update(7.0 + 0.0)
    assert x == pytest.approx(7.0)
    k = ScalarKalman()
    k.update(0.0)
    rng = np.random.default_rng(1)
    xs = [k.update(5.0 + float(rng.normal(0, 1.0))) for _ in range(400)]
    assert abs(np.mean(xs[200:]) - 5.0) < 0.3
    assert np.std(xs[200:]) < 0.35          # far below the input's 1.0


def test_the_kalman_lag_on_a_ramp_is_bounded():
    k = ScalarKalman()
    lag = []
    for i in range(400):
        x = k.update(0.02 * i)
        lag.append(0.02 * i - x)
    # the steady-state lag of a random walk filter on a ramp is slope (1 - K) / K, K its gain
    assert 0.0 < lag[-1] < 0.02 * 15
    assert abs(lag[-1] - lag[-50]) < 1e-3     # it no longer grows


def test_one_outlier_does_not_throw_the_guidance():
    t = GuidanceTracker()
    for _ in range(30):
        t.update(1.0, 5.0)
    f = t.update(40.0, 90.0)              # a distorted frame: the previous one stands
    assert f.distorted and f.offset_cm == pytest.approx(5.0, abs=0.05)
    f = t.update(1.0, 5.0)
    assert f.offset_cm == pytest.approx(5.0, abs=0.05)


def test_a_frame_without_guidance_is_not_fresh_and_a_run_of_them_invalidates():
    t = GuidanceTracker(max_missing=3)
    t.update(1.0, 2.0)
    for i in range(3):
        f = t.update(None, None)
        assert f.valid and not f.fresh
    f = t.update(None, None)
    assert not f.valid and f.offset_cm is None


@given(st.lists(st.floats(-20, 20), min_size=1, max_size=60))
@settings(max_examples=200)
def test_the_filtered_offset_stays_within_what_was_seen(zs):
    t = GuidanceTracker()
    for z in zs:
        f = t.update(0.0, z)
        assert min(zs) - 1e-9 <= f.offset_cm <= max(zs) + 1e-9


# -- CRDA ------------------------------------------------------------------------------------

def _gt(h=240, c=5.0, d0=20.0, d1=120.0):
    v = np.arange(h, dtype=float)
    return np.stack([np.full(h, c), d0 + (d1 - d0) * v / (h - 1)], 1)


def test_crda_is_one_for_the_truth_and_zero_a_tenth_of_a_period_off():
    gt = _gt()
    rows = np.stack([gt[:, 0] + i * gt[:, 1] + 160 for i in (-1, 0, 1)], 1)
    assert crda(rows, gt, 320, 240) == pytest.approx(1.0)
    assert crda(rows + 0.1 * gt[:, 1:2], gt, 320, 240) == pytest.approx(0.0, abs=1e-9)
    half = crda(rows + 0.05 * gt[:, 1:2], gt, 320, 240)
    assert half == pytest.approx(0.75)
    # any three adjacent ground-truth rows count (the best placement)
    shifted = rows + gt[:, 1:2]
    assert crda(shifted, gt, 320, 240) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="one line per image row"):
        crda(rows[:10], gt, 320, 240)


def test_crda_from_polylines_takes_the_three_rows_about_the_centre():
    gt = _gt()
    v = np.arange(240.0)
    pls = [[[float(gt[int(y), 0] + i * gt[int(y), 1] + 160), float(y)] for y in v[::20]]
           for i in (-2, -1, 0, 1, 2)]
    u = rows_u_from_polylines(pls, 320, 240)
    assert u.shape == (240, 3)
    assert crda(u, gt, 320, 240) > 0.99


# -- what is not an image --------------------------------------------------------------------

def test_files_that_are_not_images_are_refused_clearly(tmp_path):
    good = _frame(size=(320, 180))[0]
    ok, png = cv2.imencode(".png", good)
    ok, jpg = cv2.imencode(".jpg", good)
    cases = {"empty.png": (b"", "empty file"),
             "notes.jpg": (b"this is not an image\n", "not an image"),
             "cut.jpg": (jpg.tobytes()[: len(jpg) // 2], "truncated"),
             "cut.png": (png.tobytes()[: len(png) // 2], "truncated"),
             "noise.png": (bytes(range(256)) * 8, "not an image")}
    for name, (data, words) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(VisionError, match=words):
            load_image(p)
    with pytest.raises(VisionError, match="folder"):
        load_image(tmp_path)
    with pytest.raises(VisionError, match="cannot be read"):
        load_image(tmp_path / "missing.png")


@pytest.mark.parametrize("pipeline", ["ours", "paper"])
@pytest.mark.parametrize("img", [np.zeros((360, 640, 3), np.uint8),
                                 np.full((360, 640, 3), (40, 200, 40), np.uint8),
                                 np.zeros((1, 1, 3), np.uint8),
                                 np.zeros((2, 500, 3), np.uint8),
                                 np.full((240, 320), 128, np.uint8)],
                         ids=["black", "all-green", "1x1", "2x500", "grey"])
def test_frames_without_rows_give_no_guidance(pipeline, img):
    det = detect(img, pipeline)
    assert not det.valid and det.reason
    j = det.as_json()
    assert j["guidance"] is None and j["heading_deg"] is None and j["offset_cm"] is None


def test_frames_of_the_wrong_kind_are_refused():
    with pytest.raises(VisionError, match="uint8"):
        detect(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(VisionError, match="3 channels"):
        detect(np.zeros((10, 10, 2), np.uint8))
    with pytest.raises(VisionError, match="pipeline"):
        detect(np.zeros((10, 10, 3), np.uint8), "magic")


def test_robustness_bars_name_each_missed_cell_in_plain_numbers():
    from host.experiments.vision import robustness_bars

    def cells(s30, s80, high=None):
        return {"30": {"low": {"success": s30}, "mid": {"success": s30},
                       "high": {"success": s30 if high is None else high}},
                "80": {"low": {"success": s80}, "mid": {"success": s80},
                       "high": {"success": s80 if high is None else high}}}
    good = {"ours": cells(1.0, 0.95), "paper": cells(0.9, 0.5, high=0.4)}
    assert robustness_bars(good) == []
    bad = {"ours": cells(1.0, 0.3), "paper": {"30": {"low": {"success": 0.5},
                                                       "mid": {"success": 0.3},
                                                       "high": {"success": 0.6}},
                                                "80": {"low": {"success": 0.1},
                                                       "mid": {"success": 0.2 / 3},
                                                       "high": {"success": 0.0}}}}
    fails = robustness_bars(bad)
    assert "ours at 80 cm, low light: 0.30 < 0.95" in fails
    assert "paper: lowest band is mid, not high ({'low': 0.3, 'mid': 0.183, 'high': 0.3})" \
        in fails
    assert not any("np." in f for f in fails)


def test_the_curved_models_bend_is_the_cameras_image_of_a_ground_parabola():
    """Rows bending on the ground as a parabola (sim.camera.curved_rows, 16 m): their image is
    ``a + b v + k g(v)`` exactly (host.vision.ours._Bend), where a quadratic in v leaves tens of
    times the residual at full HD."""
    from host.vision.ours import _bend_basis
    cam = SyntheticCamera(curved_rows(0.0, 0.0, 16.0, start_mm=0.0),
                          SceneSpec(vibration_deg=0.0), seed=3)
    _, truth = cam.render(0.0, 0.0, 0.0, frame_seed=1)
    t = np.asarray(truth.guidance_px)
    v, u = t[:, 1] - 0.5, t[:, 0]
    g = _bend_basis(cam.geometry, 1.0, cam.geometry.height)
    A = np.stack([g(v), v, np.ones_like(v)], 1)
    bent = u - A @ np.linalg.lstsq(A, u, rcond=None)[0]
    quad = u - np.polyval(np.polyfit(v, u, 2), v)
    assert np.max(np.abs(bent)) < 0.05, np.max(np.abs(bent))
    assert np.max(np.abs(quad)) > 20 * np.max(np.abs(bent)), (np.max(np.abs(quad)),
                                                              np.max(np.abs(bent)))


def test_a_portrait_frame_is_the_camera_on_its_side():
    # a phone's 1080x1920 with 90 deg across its width would see 121 deg from top to bottom,
    # the horizon with it: the geometry refused it and `vision detect` ended in a traceback
    from sim.camera import CameraGeometry
    g = CameraGeometry().scaled(1080, 1920)
    assert abs(g.vfov_deg - 90.0) < 1e-9 and g.hfov_deg < 60.0
    assert CameraGeometry().scaled(1280, 720).hfov_deg == 90.0        # landscape: as given
    from host.experiments.vision import frame_errors
    for offset_mm, heading in ((40.0, 1.5), (-60.0, -2.0)):
        frame, truth, cam = _frame(offset_mm=offset_mm, heading_deg=heading, size=(540, 960))
        e = frame_errors(frame, truth, cam, "ours")       # as the experiments judge a frame
        assert e["accurate"] and e["angle_err"] < 1.0 and e["offset_err"] < 2.0, e
    for shape in ((2000, 20), (3000, 1), (1, 3000)):      # no camera fits: no guidance, and why
        d = detect(np.zeros((*shape, 3), np.uint8), "ours")
        assert not d.valid and d.reason


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 72), st.integers(1, 72), st.sampled_from(["noise", "green", "black",
                                                               "stripes"]),
       st.sampled_from(["ours", "paper"]), st.integers(0, 2 ** 32 - 1))
def test_any_small_frame_gives_a_result_never_a_traceback(h, w, kind, pipeline, seed):
    # (the property behind the random small images that found the portrait traceback)
    rng = np.random.default_rng(seed)
    if kind == "noise":
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    else:
        img = np.zeros((h, w, 3), np.uint8)
        if kind == "green":
            img[:] = (30, 200, 40)
        elif kind == "stripes":
            img[:, ::max(1, w // 5)] = (30, 200, 40)
    det = detect(img, pipeline)
    out = det.as_json()
    assert out["width"] == w and out["height"] == h
    assert det.valid or det.reason
