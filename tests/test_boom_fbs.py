"""Boom FBs: guidance validation, the paper's delay cycle (formula 7), our travel window,
position loop."""

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from plc.decl import f32
from plc.boom import (BOOM_FAULT, BOOM_HOLDING, BOOM_INIT, BOOM_RETURNING, BOOM_TRACKING,
                      BoomLoop, DelayCycle, GuidanceFilter, TravelWindow, speed_boundary_mm_s,
                      t_theory_ms)
from tests.budget import examples


def test_formula_7_numbers():
    assert t_theory_ms() == pytest.approx(32 + 1 + 2083.33, abs=0.01)
    assert speed_boundary_mm_s(1000.0, t_theory_ms()) == pytest.approx(1000.0 / 2.11633, rel=1e-4)
    # the default l1 = 2 m keeps the paper's fastest run (0.71 m/s) inside the boundary
    assert 710.0 < speed_boundary_mm_s(2000.0, t_theory_ms()) < 1000.0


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


def test_delay_cycle_applies_one_frame_after_l1_over_v_then_takes_the_next():
    c = DelayCycle(l1_mm=2000.0)
    c(True, 42.0, 500.0, False, 0)            # 2 m at 0.5 m/s: 4 s later
    assert c.state == DelayCycle.DELAY and not c.has_target
    for now in range(10, 4000, 10):           # frames during the delay are not used
        c(True, 99.0, 500.0, False, now)
    assert not c.has_target
    assert c(True, 99.0, 500.0, False, 4000) == 42.0 and c.state == DelayCycle.MOVE
    c(True, 99.0, 500.0, False, 4010)         # still moving: the next frame waits
    assert c.state == DelayCycle.MOVE and c.target == 42.0
    c(True, 77.0, 500.0, True, 4020)          # reached: the next frame starts a new cycle
    assert c.state == DelayCycle.DELAY and c.latched == 77.0 and c.cycles == 1
    assert not c.too_fast                     # 500 mm/s is inside l1 / t_theory = 945 mm/s
    c(False, 0.0, 1000.0, False, 4030)
    assert c.too_fast


def test_delay_cycle_standing_still_and_move_timeout():
    c = DelayCycle(l1_mm=2000.0, move_timeout_ms=500)
    c(True, 1.0, 0.0, False, 0)               # standing: t = l1 / v undefined, no cycle
    assert c.state == DelayCycle.WAIT
    c(True, 1.0, 1000.0, False, 0)
    c(False, 0.0, 1000.0, False, 2000)
    assert c.state == DelayCycle.MOVE
    c(False, 0.0, 1000.0, False, 2500)        # never reached (a stalled actuator)
    assert c.state == DelayCycle.WAIT and c.move_timeouts == 1


@given(st.lists(st.tuples(st.booleans(), st.floats(0, 500), st.floats(0, 2000),
                          st.booleans()), min_size=60, max_size=150))
@settings(max_examples=examples(300))
def test_delay_cycle_only_ever_applies_a_latched_frame(steps):
    """Only latched frames are applied, and each latched frame is applied: a fresh frame
    while waiting (or at the end of a move) is latched, and exactly t = l1 / v later (formula
    (7), v at the latch, rounded to the ms; the first scan at or past it) it becomes the
    target and the boom moves to it."""
    c = DelayCycle(l1_mm=300.0, move_timeout_ms=300)      # short: delays end within a trace
    pushed = set()
    latched = None            # (target, due time) of the frame waiting for its delay
    for k, (fresh, target, speed, reached) in enumerate(steps):
        now = 10 * k
        before, move_start = c.state, c.move_start
        idle = before == DelayCycle.WAIT or (before == DelayCycle.MOVE and (
            reached or now - move_start >= 300))
        if fresh and idle and speed >= DelayCycle.MIN_SPEED_MM_S:
            pushed.add(target)
        c(fresh, target, speed, reached, now)
        assert c.state in (DelayCycle.WAIT, DelayCycle.DELAY, DelayCycle.MOVE)
        assert not c.has_target or c.target in pushed
        if fresh and idle and speed >= DelayCycle.MIN_SPEED_MM_S:
            assert c.state == DelayCycle.DELAY and c.latched == target
            # (in REAL arithmetic, as the PLC computes it)
            latched = (target, now + int(f32(f32(f32(300.0 / speed) * 1000.0) + 0.5)))
        elif latched is not None:
            if now >= latched[1]:
                assert c.state == DelayCycle.MOVE and c.target == latched[0]
                assert c.move_start == now
                latched = None
            else:
                assert c.state == DelayCycle.DELAY


def test_travel_window_places_frames_at_their_ground_point_and_averages():
    w = TravelWindow(l1_mm=2000.0, half_window_mm=100.0, vision_lag_ms=0.0, lead_ms=0.0)
    w(True, 7.0, 0.0, 500.0)                  # taken at travel 0: it measured ground 2000
    assert w(False, 0.0, 1899.0, 500.0) == 0.0 and not w.has_target
    assert w(False, 0.0, 1900.0, 500.0) == 7.0 and w.n == 1
    w1 = TravelWindow(l1_mm=2000.0, half_window_mm=100.0, vision_lag_ms=0.0, lead_ms=0.0)
    for k in range(200):                      # 50 +- 10 alternating: the window's mean is 50
        w1(True, 50.0 + (10.0 if k % 2 else -10.0), float(k * 20), 500.0)
    assert w1(False, 0.0, 4000.0, 500.0) == pytest.approx(50.0, abs=2.0)
    assert w1.n == 11                         # due 3900..4100 inclusive
    w2 = TravelWindow(l1_mm=2000.0, half_window_mm=100.0, vision_lag_ms=0.0, lead_ms=0.0)
    for k in range(300):                      # a ramp: the line through the window is exact
        x = float(k * 20)
        w2(True, 0.5 * (x + 2000.0), x, 500.0)
    assert w2(False, 0.0, 6000.0, 500.0) == pytest.approx(0.5 * 6000.0, abs=1e-6)
    assert w2.n == 11


def test_travel_window_takes_the_vision_lag_off():
    w = TravelWindow(l1_mm=2000.0, half_window_mm=50.0, vision_lag_ms=400.0, lead_ms=0.0)
    w(True, 123.0, 0.0, 500.0)                # due at 0 + 2000 - 0.5 * 400 = 1800
    assert w(False, 0.0, 1740.0, 500.0) == 0.0 and not w.has_target
    assert w(False, 0.0, 1760.0, 500.0) == 123.0


@given(st.lists(st.tuples(st.booleans(), st.floats(-1e4, 1e4), st.floats(0, 50),
                          st.floats(0, 3000)), min_size=1, max_size=400))
@example(steps=[(True, 64.54708517733889, 0.0, 2028.0), (False, 0.0, 50.0, 48.0),
                (False, 0.0, 47.0, 28.0), (False, 10.0, 50.0, 33.0), (False, 27.0, 50.0, 0.0)]
         + [(False, 0.0, 50.0, 0.0)] * 40)      # the REAL rounding hypothesis found in CI
@settings(max_examples=150)
def test_travel_window_never_overflows_and_stays_in_the_range_of_its_targets(steps):
    w = TravelWindow()
    travel = 0.0
    seen = []
    for push, target, dx, speed in steps:
        travel += dx
        if push:
            seen.append(f32(target))         # the targets as the PLC holds them: REAL
        w(push, target, travel, speed)
        assert 0 <= w.count <= TravelWindow.SIZE
        if w.has_target and w.n > 0 and w.n < 3:
            # within the targets' range up to the REAL arithmetic of the window (a few units
            # in the last place: 64.547085 is held as 64.547089)
            lo, hi = min(seen), max(seen)
            tol = 1e-6 + 4 * 2.0 ** -23 * max(abs(lo), abs(hi))
            assert lo - tol <= w.target <= hi + tol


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
    b(False, 100.0, 300.0)                  # disabled before it ever ran: still at init
    assert b.state == BOOM_INIT and not (b.left or b.right) and b.pwm == 0
    b(True, 100.0, 300.0)
    assert b.right and b.state == BOOM_INIT  # to mid-stroke first
    b(False, 100.0, 300.0)                  # disabled on the way: stops, init not done
    assert not (b.left or b.right) and b.pwm == 0 and b.state == BOOM_INIT
    b(True, 250.0, 300.0)                   # mid-stroke reached: tracking from now on
    assert b.state == BOOM_TRACKING
    b(True, 260.0, 300.0)
    assert b.right and b.pwm == 100
    b(False, 260.0, 300.0)                  # disabled while tracking: the fault state
    assert not (b.left or b.right) and b.pwm == 0 and not b.at_target
    assert b.state == BOOM_FAULT
    b(True, 260.0, 300.0)                   # enabled again: it tracks the target
    assert b.state == BOOM_TRACKING and b.right and b.pwm == 100


def test_hold_keeps_position():
    b = BoomLoop()
    b(True, 250.0, 250.0)            # init reached
    b(True, 300.0, 100.0, hold=True)
    assert b.state == BOOM_HOLDING and not (b.left or b.right)
