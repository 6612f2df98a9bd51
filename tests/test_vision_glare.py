"""Ours' vegetation mask under glare (host/vision/ours.py ``vegetation_mask``): where the
sensor clips, a strip's own Otsu threshold keeps the leaves that the frame's would lose."""

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import host.vision.ours as O
from host.experiments.vision import draw_frame

SOIL = (120, 118, 117)          # BGR: excess green 0 (clipped from -1)
STRIP = 12                      # a leaf's width (px); its colour fades toward its edges


def _scene(h=160, w=200):
    """Soil with leaves in columns, their excess green highest along their middles (220); the
    top quarter under glare: the soil white, each leaf pale (its green at full scale, red and
    blue risen: excess green at most 85)."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = SOIL
    img[: h // 4] = 255
    fade = np.concatenate([np.linspace(0.2, 1, STRIP // 2), np.linspace(1, 0.2, STRIP // 2)])
    for x0 in range(10, w - STRIP, 40):
        for j, p in enumerate(fade):
            img[h // 4:, x0 + j] = (int(240 - 140 * p), 240, int(240 - 80 * p))
            img[: h // 4, x0 + j] = (int(255 - 75 * p), 255, int(255 - 10 * p))
    return img


def _frame_threshold(img):
    t, _ = cv2.threshold(O.excess_green(img), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return int(t)


def test_the_leaves_under_glare_stay_in_the_mask():
    img = _scene()
    exg = O.excess_green(img)
    t = _frame_threshold(img)
    assert exg[:40].max() <= t < exg[40:].max()   # the frame's threshold alone loses them
    plain = (exg > max(t, O._FLOOR)).astype(np.float32)
    assert plain[:40].max() == 0.0
    mask = O.vegetation_mask(img, exg, t)
    for x0 in range(10, 200 - STRIP, 40):
        # the glared leaves' middles kept, as the unglared leaves' are
        assert mask[:40, x0 + 3:x0 + STRIP - 3].min() == 1.0
        assert mask[40:, x0 + 3:x0 + STRIP - 3].min() == 1.0
        # and the white soil beside them is not
        assert mask[:, x0 + STRIP:x0 + 40].max() == 0.0
    assert np.array_equal(mask[40:], plain[40:])   # nothing changed below the glare


def test_without_clipping_the_mask_is_the_frames_threshold_alone():
    img = _scene()
    img[: 40] = np.minimum(img[: 40], 240)       # nothing at full scale
    exg = O.excess_green(img)
    t = _frame_threshold(img)
    assert O._glare_thresholds(img, exg, max(t, O._FLOOR)) is None
    _, plain = cv2.threshold(exg, max(t, O._FLOOR), 1.0, cv2.THRESH_BINARY)
    assert np.array_equal(O.vegetation_mask(img, exg, t), plain.astype(np.float32))


def test_a_strip_that_glare_does_not_reach_keeps_the_frames_threshold():
    img = _scene()
    exg = O.excess_green(img)
    t = max(_frame_threshold(img), O._FLOOR)
    rows = O._glare_thresholds(img, exg, t)
    assert rows is not None
    strip = img.shape[0] // O._GLARE_STRIPS
    assert (rows[: strip] < t).all()          # the glared strip: its own, lower
    assert (rows[2 * strip:] == t).all()      # below the glare: the frame's


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 255))
def test_a_strips_threshold_is_never_above_the_frames_nor_below_the_floor(seed, t):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (48, 40, 3), dtype=np.uint8)
    img[rng.random((48, 40)) < 0.5] = 255      # much of it clipped
    exg = O.excess_green(img)
    t = max(t, O._FLOOR)
    rows = O._glare_thresholds(img, exg, t)
    if rows is not None:
        assert rows.shape == (48,)
        assert (rows <= t).all() and (rows >= O._FLOOR).all()


def _masks(light, frames=6):
    """(glare-aware mask, the frame's threshold alone) of 80 cm frames in ``light``."""
    rng = np.random.default_rng(11)
    for _ in range(frames):
        frame, _, _ = draw_frame(rng, growth_cm=80, light=light)
        small = cv2.resize(frame, (320, 180), interpolation=cv2.INTER_LINEAR)
        exg = O.excess_green(small)
        t, _ = cv2.threshold(exg, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        yield O.vegetation_mask(small, exg, t), (exg > max(int(t), O._FLOOR)).astype(np.float32)


def test_on_the_cameras_top_light_band_the_far_fields_leaves_come_back():
    top = np.mean([(m[:30].mean(), p[:30].mean()) for m, p in _masks("high")], axis=0)
    assert top[0] > top[1] * 1.15             # the top sixth of the frame: its leaves
    for m, p in _masks("mid"):                # nothing clipped: the same mask
        assert np.array_equal(m, p)
