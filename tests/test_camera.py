"""The synthetic camera (sim/camera.py): its geometry, its truth and its determinism."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.camera import (LEAF_SCALE, CameraGeometry, SceneSpec, SyntheticCamera, curved_rows,
                        leaf_scale, straight_rows)

SMALL = (640, 360)


@given(st.floats(-1.5, 1.5), st.floats(0.3, 2.4), st.floats(0.0, 0.4),
       st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
@settings(max_examples=200, deadline=None)
def test_a_ground_point_comes_back_from_its_pixel(x, y, z, pitch, roll):
    g = CameraGeometry(height_m=1.5, pitch_deg=pitch, roll_deg=roll)
    u, v, zc = g.project(x, y, z)
    assert zc > 0
    gx, gy = g.ground(u, v, z)
    assert abs(float(gx) - x) < 1e-9 and abs(float(gy) - y) < 1e-9


def test_the_paper_camera_sees_from_under_it_to_two_metres_ahead():
    g = CameraGeometry()                # 1.2 m, 60 deg below the horizontal, 90 deg across
    assert g.focal_px == pytest.approx(960.0)
    assert g.vfov_deg == pytest.approx(2 * math.degrees(math.atan(540 / 960)))
    # the top edge's ray is 60 - vfov/2 = 30.64 deg below the horizontal
    assert g.d_max_m == pytest.approx(1.2 / math.tan(math.radians(60 - g.vfov_deg / 2)))
    assert g.d_min_m == pytest.approx(1.2 * math.tan(math.radians(30 - g.vfov_deg / 2)), abs=1e-9)
    # the centre column's pixel at the optical axis meets the ground 1.2 / tan 60 ahead
    assert float(g.ground(960, 540)[1]) == pytest.approx(1.2 / math.tan(math.radians(60)))


@pytest.mark.parametrize("kw, words", [
    ({"hfov_deg": 170}, "field of view"), ({"height_m": 0.0}, "camera height"),
    ({"depression_deg": 20}, "horizon"), ({"width": 0}, "image size")])
def test_impossible_cameras_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        CameraGeometry(**kw)


@pytest.mark.parametrize("kw, words", [
    ({"light": "noon"}, "light band"), ({"growth_cm": 300}, "growth height"),
    ({"weeds_per_m2": -1}, "weed density"), ({"row_spacing_m": 0.0}, "row spacing")])
def test_impossible_scenes_are_refused(kw, words):
    with pytest.raises(ValueError, match=words):
        SceneSpec(**kw)


def test_same_seed_same_frame_other_seed_other_frame():
    a, ta = SyntheticCamera(straight_rows(), seed=5, size=SMALL).render(4000.0, frame_seed=3)
    b, tb = SyntheticCamera(straight_rows(), seed=5, size=SMALL).render(4000.0, frame_seed=3)
    c, _ = SyntheticCamera(straight_rows(), seed=6, size=SMALL).render(4000.0, frame_seed=3)
    assert a.tobytes() == b.tobytes() and ta.as_json() == tb.as_json()
    assert a.tobytes() != c.tobytes()


def test_a_frame_does_not_depend_on_the_frames_before_it():
    cam = SyntheticCamera(straight_rows(), seed=5, size=SMALL)
    cam.render(1000.0, frame_seed=1)
    cam.render(9000.0, frame_seed=2)
    a, _ = cam.render(4000.0, frame_seed=3)
    b, _ = SyntheticCamera(straight_rows(), seed=5, size=SMALL).render(4000.0, frame_seed=3)
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("offset_mm, heading_deg", [(0.0, 0.0), (80.0, 0.0), (-50.0, 2.0)])
def test_the_truth_is_the_guidance_line_in_the_vehicles_frame(offset_mm, heading_deg):
    cam = SyntheticCamera(straight_rows(), SceneSpec(vibration_deg=0.0), size=SMALL)
    _, t = cam.render(5000.0, -offset_mm, math.radians(heading_deg))
    # the row line is at y = 0; the vehicle stands -offset beside it heading h: the line is
    # offset to its right and turns by -h; at the aiming point D ahead the offset grows by
    # -D tan(h)
    assert t.heading_deg == pytest.approx(-heading_deg, abs=1e-6)
    d = t.aim_m
    expect = (offset_mm / 1000.0 / math.cos(math.radians(heading_deg))
              - d * math.tan(math.radians(heading_deg))) * 100.0
    assert t.offset_cm == pytest.approx(expect, abs=0.05)
    # the truth's line in the image runs from the top to the bottom, left-right of the centre
    us = [u for u, _ in t.guidance_px]
    assert len(us) > 5 and min(v for _, v in t.guidance_px) < 30


def test_curved_rows_turn_at_the_aiming_point():
    cam = SyntheticCamera(curved_rows(0.0, 0.0, 20.0, start_mm=5000.0),
                          SceneSpec(vibration_deg=0.0), size=SMALL)
    _, t = cam.render(5000.0, 0.0, 0.0)
    # radius 20 m from the camera on: the tangent at D ahead is atan(D / 20 m)
    assert t.heading_deg == pytest.approx(math.degrees(math.atan(t.aim_m / 20.0)), abs=0.2)


def test_taller_maize_covers_more_of_the_frame():
    ratios = []
    for h in (30, 40, 80):
        cam = SyntheticCamera(straight_rows(), SceneSpec(growth_cm=h, weeds_per_m2=0), seed=2,
                              size=SMALL)
        ratios.append(cam.render(5000.0, frame_seed=1)[1].target_pixel_ratio)
    assert ratios[0] < ratios[1] < ratios[2]      # Table 1: the ratio grows with the stage


@pytest.mark.parametrize("growth_cm, lo, hi", [(30, 5.2, 9.57), (40, 6.7, 12.9),
                                                (80, 9.1, 16.3)])
def test_target_pixel_ratio_falls_in_table_1s_range(growth_cm, lo, hi):
    """The leaves' size (``LEAF_SCALE``) puts the mean target pixel ratio of the experiments'
    full-HD frames at each stage inside the range Table 1 reports for that stage over its light
    bands, away from its edges (frames of a seed the calibration did not use)."""
    from host.experiments.vision import draw_frame
    rng = np.random.default_rng(77)
    r = [draw_frame(rng, growth_cm=growth_cm, light="mid")[1].target_pixel_ratio * 100.0
         for _ in range(6)]
    margin = 0.15 * (hi - lo)
    assert lo + margin < float(np.mean(r)) < hi - margin, r


def test_leaf_scale_is_linear_between_the_stages_and_constant_outside():
    assert leaf_scale(30.0) == LEAF_SCALE[0][1:] and leaf_scale(80.0) == LEAF_SCALE[-1][1:]
    assert leaf_scale(10.0) == leaf_scale(30.0) and leaf_scale(120.0) == leaf_scale(80.0)
    length, width = leaf_scale(60.0)
    assert length == pytest.approx((LEAF_SCALE[1][1] + LEAF_SCALE[2][1]) / 2.0)
    assert width == pytest.approx((LEAF_SCALE[1][2] + LEAF_SCALE[2][2]) / 2.0)


def test_at_80_cm_the_leaves_reach_the_middle_of_the_inter_row():
    """Sec. 3.1: at 80 cm "the leaves were obviously enlarged, and overlapped with each other,
    close to ridge sealing": the longest leaf's tip reaches half the 0.6 m row spacing, and the
    leaves are longer than at 40 cm (narrower, so that the pixel ratio stays Table 1's)."""
    reach = lambda h: 0.7 * h * leaf_scale(h * 100)[0] * 0.92    # _leaves: r = length t 0.92
    assert reach(0.8) == pytest.approx(0.3, abs=0.01)
    assert reach(0.8) > 1.4 * reach(0.4)


def test_the_top_light_band_overexposes():
    mid, _ = SyntheticCamera(straight_rows(), SceneSpec(light="mid", shadow=False), seed=2,
                             size=SMALL).render(5000.0, frame_seed=1)
    high, _ = SyntheticCamera(straight_rows(), SceneSpec(light="high", shadow=False), seed=2,
                              size=SMALL).render(5000.0, frame_seed=1)
    assert (high == 255).mean() > 10 * max((mid == 255).mean(), 1e-4)
    assert high.mean() > mid.mean() * 1.2


@pytest.mark.parametrize("lux_w, clips", [(10.27, True), (11.36, True), (8.54, False),
                                          (4.57, False)])
def test_the_exposure_clips_the_leaves_in_the_top_band_only(lux_w, clips):
    """The camera's fixed exposure puts the maize leaf's green at full scale at the top band's
    lower bound (sim.camera.EXPOSURE): from 10.27 wLux the brighter leaves' green stops at 255
    while their red and blue stay below it (a paler leaf); at the mid band's top, 8.54 wLux, no
    leaf pixel clips (the near field, where the top band's glare does not reach)."""
    from sim.camera import EXPOSURE, LIGHT_BANDS
    band = next(b for b, (lo, hi) in LIGHT_BANDS.items() if lo <= lux_w <= hi)
    frame, _ = SyntheticCamera(straight_rows(), SceneSpec(light=band, lux_w=lux_w, shadow=False,
                                                          weeds_per_m2=0.0), seed=3,
                               size=SMALL).render(5000.0, frame_seed=2)
    # the bottom third of the frame, below the top band's glare over the far field
    near = frame[2 * frame.shape[0] // 3:]
    b, g, r = (near[..., k].astype(int) for k in range(3))
    leaf = (g > r + 25) & (g > b + 25)
    assert leaf.mean() > 0.03
    clipped = leaf & (g == 255)
    if clips:
        assert clipped.mean() > 0.05 * leaf.mean()
        assert (r[clipped] < 250).all() and (b[clipped] < 250).all()
    else:
        assert not clipped.any()
    assert EXPOSURE == pytest.approx(255.0 / (150.0 * 10.27 / 8.0))
