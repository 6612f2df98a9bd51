"""Boom FBs: guidance validation, delay line (formula 7), position loop."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plc.boom import (BOOM_HOLDING, BOOM_RETURNING, BOOM_TRACKING, BoomLoop,
                      DelayLine, GuidanceFilter, speed_boundary_mm_s, t_theory_ms)


def test_formula_7_numbers():
    assert t_theory_ms() == pytest.approx(32 + 1 + 2083.33, abs=0.01)
    assert speed_boundary_mm_s(1000.0, t_theory_ms()) == pytest.approx(1000.0 / 2.11633, rel=1e-4)


def test_distorted_frames_are_replaced_by_the_previous_one():
    f = GuidanceFilter()
    f(True, True, 1.0, 3.0, 0, 0)
    assert (f.heading, f.offset, f.fresh) == (1.0, 3.0, True)
    f(True, True, 6.0, 3.0, 1, 40)          # angle > 5 deg
    assert (f.heading, f.offset, f.fresh, f.replaced) == (1.0, 3.0, False, 1)
    f(True, True, 1.0, 25.0, 2, 80)         # offset > 20 cm
    assert (f.offset, f.replaced) == (3.0, 2)


def test_frame_counter_skips_and_repeats_are_counted():
    f = GuidanceFilter()
    for k in (0, 1, 1, 4, 5, 255, 0):
        f(True, True, 0.0, 0.0, k, 0)
    assert f.repeated == 1
    assert f.skipped == 2 + 249


def test_timeout_holds_then_loses():
    f = GuidanceFilter(hold_ms=300, lost_ms=2000)
    f(True, True, 0.0, 1.0, 0, 0)
    f(False, False, 0, 0, 0, 290)
    assert not f.holding
    f(False, False, 0, 0, 0, 300)
    assert f.holding and not f.lost
    f(False, False, 0, 0, 0, 2000)
    assert f.lost


def test_bad_filter_parameters():
    with pytest.raises(ValueError, match="hold_ms"):
        GuidanceFilter(hold_ms=500, lost_ms=100)


def test_delay_line_releases_after_l1_over_v():
    d = DelayLine(l1_mm=1000.0)
    d(True, 42.0, 0.0, 500.0, 0)             # 1 m at 0.5 m/s: 2 s later
    assert d(False, 0, 0, 500.0, 1990) == 0.0 and not d.released
    assert d(False, 0, 0, 500.0, 2000) == 42.0 and d.released
    assert d.too_fast  # 500 mm/s is beyond l1 / t_theory = 472 mm/s


def test_delay_line_by_travel():
    d = DelayLine(l1_mm=1000.0, by_travel=True)
    d(True, 7.0, 100.0, 500.0, 0)
    assert d(False, 0, 1099.0, 500.0, 10) == 0.0
    assert d(False, 0, 1100.0, 500.0, 20) == 7.0


def _actuator(loop, pos, speed_mm_s=240.0, dt_ms=10):
    if loop.right:
        pos += speed_mm_s * dt_ms / 1000.0
    elif loop.left:
        pos -= speed_mm_s * dt_ms / 1000.0
    return min(max(pos, 0.0), 500.0)


def test_start_goes_to_mid_stroke_then_tracks():
    b = BoomLoop()
    pos = 20.0
    for _ in range(300):
        b(True, pos, 400.0)
        pos = _actuator(b, pos)
        if b.state == BOOM_TRACKING:
            break
    assert abs(pos - 250.0) <= 2.4 + 2.0
    for _ in range(300):
        b(True, pos, 400.0)
        pos = _actuator(b, pos)
    assert abs(pos - 400.0) <= 2.0 + 2.4 and b.at_target and not (b.left or b.right)


@given(st.lists(st.tuples(st.floats(-100, 600), st.floats(0, 500), st.booleans(), st.booleans(),
                          st.booleans(), st.booleans()), min_size=1, max_size=200))
@settings(max_examples=300)
def test_never_both_ways_never_past_an_end(steps):
    b = BoomLoop()
    for target, pos, ll, lr, hold, ret in steps:
        b(True, pos, target, ll, lr, hold, ret)
        assert not (b.left and b.right)
        if b.right:
            assert pos < 500.0 - b.soft_margin_mm and not lr
        if b.left:
            assert pos > b.soft_margin_mm and not ll
        assert b.pwm in (0, 100) and (b.pwm == 100) == (b.left or b.right)


@given(st.floats(0, 500), st.floats(0, 500))
@settings(max_examples=200)
def test_constant_target_settles_within_tolerance_and_stays(start, target):
    b = BoomLoop()
    pos = start
    for _ in range(500):
        b(True, pos, target)
        pos = _actuator(b, pos)
    goal = min(max(target, 2.0), 498.0)
    for _ in range(50):
        b(True, pos, target)
        pos = _actuator(b, pos)
        assert abs(pos - goal) <= b.tolerance_mm + 2.4   # one scan of travel at 240 mm/s


@given(st.floats(0, 500))
def test_guidance_lost_always_ends_at_mid_stroke(start):
    b = BoomLoop()
    f = GuidanceFilter(hold_ms=300, lost_ms=1000)
    pos = start
    f(True, True, 0.0, 15.0, 0, 0)
    for k in range(400):
        now = 10 * k
        f(False, False, 0, 0, 0, now)
        b(True, pos, 250.0 + 10 * f.offset, hold=f.holding and not f.lost, return_mid=f.lost)
        pos = _actuator(b, pos)
    assert b.state == BOOM_RETURNING and abs(pos - 250.0) <= 2.0 + 2.4


def test_disabled_loop_stops():
    b = BoomLoop()
    b(True, 100.0, 300.0)
    assert b.right
    b(False, 100.0, 300.0)
    assert not (b.left or b.right) and b.pwm == 0


def test_hold_keeps_position():
    b = BoomLoop()
    b(True, 250.0, 250.0)            # init reached
    b(True, 300.0, 100.0, hold=True)
    assert b.state == BOOM_HOLDING and not (b.left or b.right)
