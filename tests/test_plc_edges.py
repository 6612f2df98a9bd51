"""Edges of plc/'s function blocks that the mutation run showed no other test pinned down:
each test names the behaviour at a boundary (a threshold met exactly, a counter at its wrap,
a queue at its size)."""

import pytest

from plc.boom import (BOOM_HOLDING, BOOM_INIT, BOOM_RETURNING, BOOM_TRACKING, BoomLoop,
                      DelayCycle, GuidanceFilter, TravelWindow, speed_boundary_mm_s, t_theory_ms)

# -- GuidanceFilter (sec. 2.4.3) ----------------------------------------------------------------


@pytest.mark.parametrize("heading, offset, accepted", [
    (5.0, 0.0, True), (-5.0, 0.0, True), (0.0, 20.0, True), (0.0, -20.0, True),
    (5.01, 0.0, False), (-5.01, 0.0, False), (0.0, 20.01, False), (0.0, -20.01, False),
])
def test_a_frame_at_5_deg_or_20_cm_is_still_good(heading, offset, accepted):
    f = GuidanceFilter()
    f(True, True, 1.0, 2.0, 0, 0)
    assert f(True, True, heading, offset, 1, 10) is accepted
    assert (f.accepted, f.replaced) == ((2, 0) if accepted else (1, 1))
    assert (f.heading, f.offset) == ((heading, offset) if accepted else (1.0, 2.0))


def test_a_frame_without_a_line_is_neither_used_nor_replaced():
    f = GuidanceFilter(hold_ms=300, lost_ms=2000)
    assert f.lost and f.holding is False and f.fresh is False
    f(True, True, 1.0, 2.0, 7, 0)
    assert f.fresh and not f.lost and not f.holding and f.last_ok_ms == 0
    assert f(True, False, 3.0, 4.0, 8, 100) is False
    assert (f.heading, f.offset, f.accepted, f.replaced) == (1.0, 2.0, 1, 0)
    assert f.last_counter == 8 and f.skipped == 0 and f.repeated == 0
    f(False, True, 3.0, 4.0, 8, 299)          # no new frame: nothing counts
    assert not f.holding and f.accepted == 1
    f(False, True, 3.0, 4.0, 8, 300)
    assert f.holding and not f.lost


def test_the_frame_counter_wraps_at_256():
    f = GuidanceFilter()
    for k, counter in enumerate((254, 255, 0, 1, 1, 3)):
        f(True, True, 0.0, 0.0, counter, 10 * k)
    assert (f.skipped, f.repeated) == (1, 1)
    g = GuidanceFilter()
    g(True, True, 0.0, 0.0, 200, 0)           # the first frame: nothing to compare with
    assert (g.skipped, g.repeated, g.have_counter) == (0, 0, True)


def test_filter_parameters_are_checked():
    with pytest.raises(ValueError, match=r"hold_ms \(0\) must be positive"):
        GuidanceFilter(hold_ms=0, lost_ms=10)
    GuidanceFilter(hold_ms=10, lost_ms=10)    # equal is allowed


# -- DelayCycle (formula 7) ------------------------------------------------------------------------


def test_the_cycle_starts_from_20_mm_s_and_rounds_t_to_the_ms():
    c = DelayCycle(l1_mm=2000.0)
    c(True, 5.0, 19.99, False, 0)
    assert c.state == DelayCycle.WAIT
    c(True, 5.0, 20.0, False, 0)
    assert c.state == DelayCycle.DELAY and c.delay.PT == 100_000
    c = DelayCycle(l1_mm=2000.0)
    c(True, 5.0, 3000.0, False, 0)             # 666.67 ms
    assert c.delay.PT == 667
    c(False, 0.0, 3000.0, False, 660)
    assert c.state == DelayCycle.DELAY
    c(False, 0.0, 3000.0, False, 667)
    assert c.state == DelayCycle.MOVE and c.move_start == 667 and c.target == 5.0


def test_too_fast_from_the_boundary_on():
    c = DelayCycle(l1_mm=2000.0)
    v = speed_boundary_mm_s(2000.0, t_theory_ms())
    c(False, 0.0, v, False, 0)
    assert c.too_fast
    c(False, 0.0, v - 0.01, False, 10)
    assert not c.too_fast


def test_a_move_times_out_exactly_at_move_timeout_ms():
    c = DelayCycle(l1_mm=200.0, move_timeout_ms=500)
    c(True, 1.0, 1000.0, False, 0)
    c(False, 0.0, 1000.0, False, 200)
    assert c.state == DelayCycle.MOVE and c.move_start == 200
    c(False, 0.0, 1000.0, False, 699)
    assert c.state == DelayCycle.MOVE
    c(False, 0.0, 1000.0, False, 700)
    assert c.state == DelayCycle.WAIT and c.move_timeouts == 1 and c.cycles == 0
    c(True, 2.0, 1000.0, False, 710)
    c(False, 0.0, 1000.0, False, 910)
    c(False, 0.0, 1000.0, True, 920)
    c(False, 0.0, 1000.0, False, 930)
    assert c.cycles == 1 and c.move_timeouts == 1


def test_delay_cycle_parameters_are_checked():
    with pytest.raises(ValueError, match="l1_mm must be positive, got 0"):
        DelayCycle(l1_mm=0.0)


# -- TravelWindow (ours) ----------------------------------------------------------------------------


def test_a_full_window_queue_drops_the_oldest_frame():
    w = TravelWindow(l1_mm=2000.0, half_window_mm=10.0, vision_lag_ms=0.0, lead_ms=0.0)
    for k in range(TravelWindow.SIZE + 3):
        w(True, float(k), 0.0, 0.0)            # standing: all due at 2000
    assert w.count == TravelWindow.SIZE and w.dropped == 3
    assert w.q_target[w.head] == 3.0
    assert w(False, 0.0, 2000.0, 0.0) == pytest.approx(sum(range(3, TravelWindow.SIZE + 3)) /
                                                       TravelWindow.SIZE)


def test_frames_stay_in_order_of_their_ground_points():
    w = TravelWindow(l1_mm=2000.0, half_window_mm=10.0, vision_lag_ms=1000.0, lead_ms=0.0)
    w(True, 1.0, 0.0, 0.0)                     # due at 2000
    w(True, 2.0, 100.0, 1000.0)                # due at 100 + 2000 - 1000 = 1100: kept at 2000
    assert w.q_due[(w.head + 1) % w.SIZE] == 2000.0
    assert w(False, 0.0, 2000.0, 0.0) == 1.5 and w.n == 2


def test_the_window_edges_and_the_lead():
    w = TravelWindow(l1_mm=1000.0, half_window_mm=100.0, vision_lag_ms=0.0, lead_ms=100.0)
    w(True, 7.0, 0.0, 0.0)                     # due at 1000
    # the window is centred lead ahead: at 500 mm/s that is 50 mm
    assert w(False, 0.0, 850.0, 500.0) == 7.0 and w.n == 1     # 1000 - 900 = 100: inside
    w2 = TravelWindow(l1_mm=1000.0, half_window_mm=100.0, vision_lag_ms=0.0, lead_ms=100.0)
    w2(True, 7.0, 0.0, 0.0)
    w2(False, 0.0, 849.0, 500.0)
    assert w2.n == 0 and not w2.has_target                      # 101 ahead: not yet
    w(False, 0.0, 1050.0, 500.0)                                # centre 1100: 1000 is the edge
    assert w.n == 1
    w(False, 0.0, 1051.0, 500.0)                                # past it: dropped
    assert w.count == 0 and w.n == 0 and w.target == 7.0        # the last target stands


def test_a_line_needs_three_frames_spread_over_the_window():
    w = TravelWindow(l1_mm=1000.0, half_window_mm=100.0, vision_lag_ms=0.0, lead_ms=0.0)
    for travel, target in ((0.0, 10.0), (50.0, 20.0)):
        w(True, target, travel, 0.0)
    assert w(False, 0.0, 1000.0, 0.0) == 15.0                   # two: their mean
    for travel, target in ((100.0, 30.0),):
        w(True, target, travel, 0.0)
    assert w(False, 0.0, 1080.0, 0.0) == pytest.approx(26.0)    # a line: 10 + 0.2 * 80
    bunched = TravelWindow(l1_mm=1000.0, half_window_mm=100.0, vision_lag_ms=0.0, lead_ms=0.0)
    for travel, target in ((0.0, 10.0), (1.0, 20.0), (2.0, 30.0)):
        bunched(True, target, travel, 0.0)
    assert bunched(False, 0.0, 1050.0, 0.0) == pytest.approx(20.0)  # too close: the mean


def test_window_parameters_are_checked():
    with pytest.raises(ValueError, match="must be positive"):
        TravelWindow(l1_mm=0.0)
    with pytest.raises(ValueError, match="must be positive"):
        TravelWindow(half_window_mm=0.0)


# -- BoomLoop (sec. 2.3.3) ----------------------------------------------------------------------------


def test_the_target_counts_as_reached_within_the_tolerance():
    b = BoomLoop(tolerance_mm=2.0)
    b(True, 250.0, 0.0)                        # init at mid
    assert b.state == BOOM_TRACKING
    b(True, 300.0, 302.0)
    assert b.at_target and not (b.left or b.right) and b.pwm == 0
    b(True, 300.0, 302.01)
    assert b.right and not b.at_target and b.pwm == 100
    b(True, 300.0, 297.99)
    assert b.left and not b.right


def test_the_soft_limits_and_the_switches_stop_the_boom():
    b = BoomLoop(stroke_mm=500.0, soft_margin_mm=2.0)
    b(True, 250.0, 0.0)
    b(True, 498.0, 600.0)                      # at the soft limit: no further right
    assert b.goal == 498.0 and not b.right and b.at_target
    b(True, 495.0, 600.0)
    assert b.right
    b(True, 495.0, 600.0, limit_right=True)
    assert not b.right and not b.left
    b(True, 2.0, -50.0)
    assert b.goal == 2.0 and not b.left
    b(True, 5.0, -50.0, limit_left=True)
    assert not b.left
    b(True, 5.0, -50.0)
    assert b.left


def test_return_mid_wins_over_hold_and_init_goes_to_mid_first():
    b = BoomLoop()
    b(True, 100.0, 400.0)
    assert b.state == BOOM_INIT and b.goal == 250.0 and b.right
    b(True, 250.0, 400.0, hold=True, return_mid=True)
    assert b.state == BOOM_TRACKING            # init ends at mid: the next call decides
    b(True, 260.0, 400.0, hold=True, return_mid=True)
    assert b.state == BOOM_RETURNING and b.goal == 250.0 and b.left
    b(True, 260.0, 400.0, hold=True)
    assert b.state == BOOM_HOLDING and b.goal == 260.0 and not (b.left or b.right)


def test_loop_parameters_are_checked():
    with pytest.raises(ValueError, match="must exceed twice soft_margin_mm"):
        BoomLoop(stroke_mm=4.0, soft_margin_mm=2.0)


# -- EM AE04 scaling, PV range, addresses -----------------------------------------------------------

from plc.analog import (RAW_NOMINAL, RAW_OVERFLOW, RAW_OVERSHOOT, RAW_UNDERSHOOT,  # noqa: E402
                        AnalogRangeError, ma_to_raw, raw_to_ma)
from plc.iec import CTU  # noqa: E402
from plc.image import ProcessImage, parse_address  # noqa: E402


def test_the_last_overshoot_and_undershoot_values_are_still_readings():
    assert ma_to_raw(RAW_OVERSHOOT / RAW_NOMINAL * 20.0) == 32496         # 32511 to the step
    assert ma_to_raw(4.0 + RAW_UNDERSHOOT / RAW_NOMINAL * 16.0, "4-20") == RAW_UNDERSHOOT


def test_the_no_value_message_is_exact():
    with pytest.raises(AnalogRangeError,
                       match=r"^raw 32767: overflow / wire break, there is no current value$"):
        raw_to_ma(RAW_OVERFLOW)


def test_pv_takes_the_whole_int_range():
    assert CTU(PV=-32768).PV == -32768 and CTU(PV=32767).PV == 32767
    for bad in (-32769, 32768):
        with pytest.raises(ValueError, match=rf"PV must be an INT in -32768\.\.32767, got {bad}"):
            CTU(PV=bad)


def test_an_address_past_the_area_names_the_areas_last_byte():
    with pytest.raises(Exception, match=r"^address 'VD16382' is out of range: area V has bytes "
                                        r"0\.\.16383$"):
        parse_address("VD16382")
    with pytest.raises(Exception, match=r"area I has bytes 0\.\.31$"):
        parse_address("IW31")


def test_the_dword_helper_writes_four_bytes_in_place():
    img = ProcessImage()
    img.V[100:110] = bytes(range(1, 11))
    img.set_dword("V", 102, 0xA1B2C3D4)
    assert len(img.V) == 16384
    assert list(img.V[100:110]) == [1, 2, 0xA1, 0xB2, 0xC3, 0xD4, 7, 8, 9, 10]


# -- the soybean program at its edges -----------------------------------------------------------------

from plc.soybean_params import SoybeanParams  # noqa: E402
from plc.soybean_program import (FAULT_LOWER_BROKEN, FAULT_LOWER_STUCK,  # noqa: E402
                                 FAULT_QUEUE, FAULT_UPPER_BROKEN, FAULT_UPPER_STUCK,
                                 SoybeanProgram)
from tests.feeds import raw_for_mm  # noqa: E402
from tests.test_soybean_program import FAR, NEAR, STATUS, RawFeed, feed_plants  # noqa: E402


def test_the_wire_break_threshold_is_a_reading_and_32767_never_is():
    """With d_min 50 mm and d_max 400 mm both raw values would be in range if they were read
    as distances: raw = wire_break_raw (116 mm) is one, 32767 (317 mm) is not."""
    f = RawFeed(model="height", d_min_mm=50, d_max_mm=400)
    wb = f.prog.wire_break_raw
    f.scan(wb, FAR, 30)
    assert f.prog.lower.c == 1 and f.log[-1][1] == 0
    f.scan(RAW_OVERFLOW, RAW_OVERFLOW, 30)
    assert f.prog.lower.c == 0 and f.prog.upper.c == 0
    assert f.log[-1][1] == FAULT_LOWER_BROKEN | FAULT_UPPER_BROKEN


def test_faults_add_up_bit_by_bit():
    f = RawFeed(model="height")
    for _ in range(20):                         # both beams blocked: both stuck
        f.scan(NEAR, NEAR, 30)
    assert f.log[-1][1] == FAULT_LOWER_STUCK | FAULT_UPPER_STUCK
    f.scan(0, 0, 30)
    assert f.log[-1][1] == FAULT_LOWER_BROKEN | FAULT_UPPER_BROKEN


def test_the_paper_models_read_ob1_and_ignore_an_int0_call():
    f = RawFeed(model="paper-optimized")
    assert f.prog.interrupt_period_ms == 0
    f.scan(FAR, FAR, 30)
    prog, img = f.prog, f.img
    img.AIW[8] = NEAR
    prog.interrupt(img, 12)                      # not wired for this model, called anyway
    img.AIW[8] = FAR
    f.scan(FAR, FAR, 30)
    assert prog.lower.c == 0                     # the scan's own reading only


def test_the_adaptive_model_records_every_int0_sample():
    f = RawFeed(model="adaptive")
    f.scan(FAR, FAR, 0)
    prog, img = f.prog, f.img
    img.AIW[9] = FAR
    for k in range(5):
        img.HC[0] = 100 + 6 * k
        img.AIW[8] = NEAR
        prog.interrupt(img, 12 + 2 * k)
    assert (prog.lower.c, prog.lower.first, prog.lower.last) == (5, 100, 124)
    img.update_system_bits(False, 20)
    prog.scan(img, 20)                           # the scan adds no record of its own
    assert (prog.lower.c, prog.lower.first, prog.lower.last) == (5, 100, 124)


def test_the_adaptive_model_without_int0_runs_on_the_scans_readings():
    """A runtime that cannot run timed interrupts: the adaptive model still classifies, one
    record a scan (as the paper's models do)."""
    f = RawFeed(model="adaptive")
    assert f.prog.interrupt_period_ms == 2         # the program asks for INT0 ...
    f.prog.interrupt = lambda image, t: None      # ... and never gets it
    step = 20
    for plant in range(4):
        for k in range(50):                     # 100 mm a plant, 3 records on its stem
            raw = NEAR if k < 3 else FAR
            f.scan(raw, raw, step)
    assert f.prog.classifier.objects == 4 and f.log[-1][1] == 0


def test_a_withdrawn_weed_has_its_comb_window_cancelled():
    """Adaptive: a stem-like weed 80 mm after a plant fits the spacing and is taken; the plant
    20 mm after it fits the grid of the plant before better: the weed is withdrawn and its
    comb window cancelled before it opens (issue 3's retract rule)."""
    f = RawFeed(model="adaptive")
    step = 30                                    # 3 mm a scan
    # objects at 100, 200 (a plant each), 280 (the weed), 300 (the plant) mm: scan numbers
    starts = {round(x * 10 / step) for x in (100, 200, 280, 300)}
    for k in range(200):
        on = any(s <= k < s + 2 for s in starts)
        f.scan(NEAR if on else FAR, NEAR if on else FAR, step)
    c, s = f.prog.classifier, f.prog.scheduler
    assert c.plants == 4 and c.retracted == 1
    assert s.cancelled == 1
    assert c.retract_pos[c.retracted & 3] == c.recent_pos[3]   # the weed's decision
    assert s.cancel_id[s.cancelled & 3] == c.recent_pos[3]


def test_a_weed_withdrawn_after_its_window_opened_counts_as_taken():
    """A withdrawal that comes after the weed's comb window opened cannot close the comb on
    it: the comb opens for the weed, and the bench counts the weed as taken for a plant (found
    by hypothesis: the weed 70 mm after a plant, the next plant 62 mm after the weed)."""
    from host.experiments.soybean import run_pass
    from sim.plants import Stem

    def stem(kind, x, ident, lat=185.0, h=190.0, d=(4.0, 3.0)):
        return Stem(kind=kind, x_mm=x, lateral_mm=lat, height_mm=h, d_lower_mm=d[0],
                    d_upper_mm=d[1], lean=0.0, leaves=(), ident=ident, lean_lateral=0.0)

    objs = [stem("plant", 130.5, 0), stem("weed", 200.5, 1001, 170.0, 170.0, (2.5, 1.25)),
            stem("plant", 262.0, 2), stem("plant", 350.0, 3)]
    outs, bench, prog, _ = run_pass(objs, 0.3, "adaptive", 22, origin=0, ai_model="instant")
    c, s = prog.classifier, prog.scheduler
    assert c.retracted == 1 and s.cancelled == 0       # withdrawn, but too late to cancel
    weed = next(o for o in outs if o.kind == "weed")
    assert weed.recognised and not weed.weeded
    # the weed's decision is kept among the withdrawn-late detections, not the standing ones
    assert len(bench.detections_mm) == 3 and len(bench.late_mm) == 1
    assert abs(bench.late_mm[0] - 200.5) < 5.0
    assert bench.comb.commands == 4


def test_a_standing_or_reversing_belt_adds_no_travel_to_the_window():
    from plc.soybean import AvoidanceScheduler

    for speed in (0.0, 0.5, -300.0):
        sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=80, open_ms=1000,
                                 lag_ms=100, counts_per_mm=10.0)
        sch(1, [5000, 0], 5000, speed)
        i = sch.head
        if speed > 0:
            assert sch.q_open[i] == 5000 + 1000 - 180 - int(speed / 100.0 * 1010)
        else:
            assert (sch.q_plant[i], sch.q_open[i], sch.q_close[i]) == (5000, 5820, 6180)


def _range_end_blocks(cls):
    """One block per parameter end (lo and hi) that passes the block's cross checks."""
    from plc.params import ParameterError
    for p in cls.TABLE:
        for v in (p.lo, p.hi):
            try:
                yield p.name, v, cls(**{p.name: v})
            except ParameterError:
                continue     # that end needs another parameter moved too (a cross check)


def test_every_parameter_at_either_end_of_its_range_survives_its_own_v_block():
    """The program publishes its block on the first scan and reads it back on the next: a
    value at either end of its documented range must come back as itself, not be refused
    (a V word is a signed INT: a range beyond 32767 read back negative)."""
    from plc.boom_params import BoomParams
    from plc.boom_program import BoomProgram

    for cls, program in ((SoybeanParams, SoybeanProgram), (BoomParams, BoomProgram)):
        checked = 0
        for name, v, block in _range_end_blocks(cls):
            prog = program(block)
            img = ProcessImage()
            for k in range(2):
                img.update_system_bits(k == 0, 10 * k)
                prog.scan(img, 10 * k)
            assert prog.param_errors == 0, f"{cls.__name__}.{name} = {v} refused"
            assert getattr(prog.params, name) == v
            checked += 1
        assert checked >= len(cls.TABLE)       # nearly every end is reachable on its own


def test_a_parameter_range_a_v_word_cannot_hold_is_refused_where_it_is_declared():
    from plc.params import Param

    with pytest.raises(ValueError, match=r"parameter lost_ms: range 10\.\.60000 .* signed INT"):
        Param("lost_ms", "ms", 2000, 10, 60000, "")
    with pytest.raises(ValueError, match="parameter x: range -40000"):
        Param("x", "", 0, -40000, 10, "")
    with pytest.raises(ValueError, match="default 20 does not fit"):
        Param("y", "", 20, 0, 10, "")
    Param("z", "", -32768, -32768, 32767, "")
    Param("lo", "", 0, -32768, 0, "")
    Param("hi", "", 32767, 0, 32767, "")              # default at the top of its range
    with pytest.raises(ValueError, match="parameter a: range -32769"):
        Param("a", "", 0, -32769, 0, "")
    with pytest.raises(ValueError, match=r"parameter b: range 0\.\.32768"):
        Param("b", "", 0, 0, 32768, "")


# -- RecordCounter with settling points (the adaptive model's counters) -------------------------

def _records(rc, ds):
    """Feed distances at positions 0, 10, 20 ...; the runs it reports, as they end."""
    runs = []
    for k, d in enumerate(ds):
        rc(d, True, 10 * k)
        if rc.done:
            runs.append((rc.run_c, rc.run_first, rc.run_last, rc.run_d_ok))
    return runs


def test_a_held_record_exactly_n_from_the_next_starts_a_new_object():
    """After a jump the held record is compared with the next one: within n (9 mm, exactly 9
    included) the two begin a new object; the run before it ends as it was."""
    from plc.soybean import RecordCounter

    runs = _records(RecordCounter(settle=True), [200.0, 200.0, 200.0, 230.0, 221.0, 300.0])
    assert runs == [(3, 0, 20, True), (2, 30, 40, False)]
    runs = _records(RecordCounter(settle=True), [200.0, 200.0, 200.0, 230.0, 220.5, 300.0])
    assert runs[0][:3] == (3, 0, 40)      # 9.5 mm: both were settling points of the run


def test_at_the_interrupt_rate_a_run_knows_its_distance_from_three_records():
    """Two records may both be conversions that straddled an edge (run_d_ok FALSE), three
    hold one that lay wholly on the object, settling points joined or not: 200, 200(, 200),
    then 230 and 250 jump (230 joins the run), 255 begins the next object with 250."""
    from plc.soybean import RecordCounter

    runs = _records(RecordCounter(settle=True), [200.0, 200.0, 230.0, 250.0, 255.0, 300.0])
    assert runs[0] == (2, 0, 20, False)
    assert runs[1][:3] == (2, 30, 40)
    runs = _records(RecordCounter(settle=True),
                    [200.0, 200.0, 200.0, 230.0, 250.0, 255.0, 300.0])
    assert runs[0] == (3, 0, 30, True)
    assert _records(RecordCounter(), [200.0, 300.0]) == [(1, 0, 0, True)]


def test_the_record_value_saturates_at_the_top_of_an_int():
    from plc.soybean import RecordCounter

    rc = RecordCounter()
    for k in range(32770):
        rc(200.0, True, k)
    assert rc.c == 32767
    rc(300.0, True, 32770)
    assert rc.done and rc.run_c == 32767


def test_adaptive_an_upper_detection_on_the_edge_of_a_leaf_is_inside_it():
    """A stem seen by the upper beam exactly above the first (or last) record of a leaf-wide
    lower run is inside the run: distance 0, not half the leaf away."""
    from tests.test_classifier_cases import AFeed

    for upper in ((990, 1010, 200.0), (1290, 1310, 200.0)):
        f = AFeed()
        assert f.run([(1000, 1300, 200.0)], [upper], 4000) == [(upper[0] + upper[1]) // 2]


def test_the_nominal_spacing_is_a_whole_number_of_counts():
    """s = (a + b) / 2 in DINT: at 5 counts/mm a = 71 mm and b = 130 mm are 355 and 650
    counts, and s is 502 counts, not 502.5 (a REAL would move every bridged window)."""
    prog = SoybeanProgram(SoybeanParams(counts_per_m=5000, spacing_a_mm=71))
    c = prog.classifier
    assert (c.a_cnt, c.b_cnt) == (355, 650)
    assert c.s_cnt == 502 and isinstance(c.s_cnt, int)


def test_the_program_writes_only_q0_0_and_q0_1_of_its_output_byte():
    """Q0.2-Q0.7 belong to other parts of a real program: the comb and fault bits are set and
    cleared without touching them, open or closed (and Q1 is not Q0)."""
    f = RawFeed(model="height")
    f.img.Q[0], f.img.Q[1] = 0xF0, 0x00
    f.scan(FAR, FAR, 30)
    assert f.img.Q[0] == 0xF0
    f.scan(0, FAR, 30)                                   # lower wire broken: comb open, lamp
    assert f.img.Q[0] == 0xF3
    f.img.Q[0] = 0xA8
    f.scan(0, FAR, 30)
    assert f.img.Q[0] == 0xAB


def test_the_queue_fault_clears_once_the_queue_has_room():
    f = RawFeed(model="height", sensor_to_comb_mm=2000)
    for _ in range(5):
        f.scan(FAR, FAR, 30)
    feed_plants(f, 20, 30)
    assert any(r[1] & FAULT_QUEUE for r in f.log)
    for _ in range(1500):                                # 4.5 m: every window has passed
        f.scan(FAR, FAR, 30)
    assert f.log[-1][1] == 0 and f.prog.scheduler.count == 0
    assert f.log[-1][2] == 0                             # comb closed again


def test_a_lower_sensor_in_range_for_exactly_stuck_mm_is_not_stuck_yet():
    """stuck_mm = 45 mm = 450 counts: the run from the first in-range record is stuck only
    once the belt is more than 450 counts past it."""
    f = RawFeed(model="height")
    f.scan(FAR, FAR, 10)
    start = len(f.log)
    for _ in range(47):
        f.scan(NEAR, FAR, 10)
    faults = [r[1] & FAULT_LOWER_STUCK for r in f.log[start:]]
    assert faults[:46] == [0] * 46 and faults[46] == FAULT_LOWER_STUCK   # 450 / 460 counts


def test_a_lower_stuck_sensor_and_a_broken_upper_one_show_both_bits():
    f = RawFeed(model="height")
    for _ in range(60):
        f.scan(NEAR, 0, 10)
    assert f.log[-1][1] == FAULT_UPPER_BROKEN | FAULT_LOWER_STUCK


# -- the boom's FBs and program at their boundaries ---------------------------------------------

def test_every_delay_cycle_and_every_move_timeout_is_counted():
    c = DelayCycle(l1_mm=200.0, move_timeout_ms=500)
    t = 0
    for k in range(2):                                   # two moves that time out
        c(True, 1.0, 1000.0, False, t)
        c(False, 0.0, 1000.0, False, t + 200)
        c(False, 0.0, 1000.0, False, t + 700)
        t += 710
    assert c.move_timeouts == 2 and c.cycles == 0
    for k in range(2):                                   # two that reach their target
        c(True, 2.0, 1000.0, False, t)
        c(False, 0.0, 1000.0, False, t + 200)
        c(False, 0.0, 1000.0, True, t + 210)
        c(False, 0.0, 1000.0, False, t + 220)
        t += 230
    assert c.cycles == 2 and c.move_timeouts == 2


def test_the_fbs_accept_the_smallest_values_of_their_ranges():
    GuidanceFilter(hold_ms=1, lost_ms=1)
    TravelWindow(l1_mm=1.0, half_window_mm=1.0)
    DelayCycle(l1_mm=1.0)
    BoomLoop(stroke_mm=300.0, soft_margin_mm=100.0)      # more than twice the margin
    with pytest.raises(ValueError, match="must exceed twice soft_margin_mm"):
        BoomLoop(stroke_mm=200.0, soft_margin_mm=100.0)


def test_a_disabled_loop_reports_false_not_just_falsy():
    loop = BoomLoop()
    loop(True, 100.0, 400.0)
    assert loop.right is True
    loop(False, 100.0, 400.0)
    assert loop.left is False and loop.right is False and loop.at_target is False
    assert loop.pwm == 0


def test_the_travel_window_fits_a_slope_only_beyond_a_tenth_of_the_window_of_spread():
    """Four frames due 0, 0, 90 and 90 mm from the nozzle point (standard deviation 45 mm, a
    tenth of the 450 mm half window): not enough spread for a slope, the target is their
    mean; a little more spread and the fitted line's value at the nozzle point is taken."""
    for spread, want in ((90.0, 150.0), (92.0, 100.0)):
        tw = TravelWindow(l1_mm=2000.0, half_window_mm=450.0)
        tw.lead_ms = 0.0
        for travel, y in ((0.0, 100.0), (0.0, 100.0), (spread, 200.0), (spread, 200.0)):
            tw(True, y, travel, 0.0)
        tw(False, 0.0, 2000.0, 0.0)                     # the nozzle point: due 2000 + 0
        assert tw.n == 4 and abs(tw.target - want) < 1e-9


def test_boom_hold_ms_may_equal_lost_ms_and_the_refusal_names_both():
    from plc.boom_params import BoomParams
    from plc.params import ParameterError

    BoomParams(hold_ms=2000, lost_ms=2000)
    with pytest.raises(ParameterError,
                       match=r"^parameter hold_ms = 2001 must not exceed lost_ms = 2000$"):
        BoomParams(hold_ms=2001, lost_ms=2000)


@pytest.mark.parametrize("boom_mm, moves", [(254.0, False), (255.0, True), (246.0, False),
                                            (245.5, True)])
def test_the_improved_loop_starts_only_beyond_twice_its_tolerance(boom_mm, moves):
    """Tolerance 2 mm: at rest on its target (mid-stroke, 250 mm, until the first frame is
    due) the improved program does not start for an error of 4 mm, and does for 4.5 mm."""
    from tests.test_boom_program import BoomFeed
    from sim.strategies import GuidanceFrame

    f = BoomFeed(controller="improved", boom_mm=250.0)
    for k in range(12):
        f.scan(500.0, GuidanceFrame(0.0, 0.0, k) if k % 3 == 0 else None)
    assert f.prog.loop.state == BOOM_TRACKING and not f.prog.moving
    f.boom_mm = boom_mm
    for k in range(12, 24):
        f.scan(500.0, GuidanceFrame(0.0, 0.0, k) if k % 3 == 0 else None)
        assert f.prog.target_mm == 250.0
        assert bool(f.img.Q[0] & 0x0C) is moves


# -- what the last mutation run left ----------------------------------------------------------

def test_encoder_speed_first_call_dt_and_equal_times():
    """While the window fills the speed is from the first sample; a call at the same ms as
    the sample it is measured from keeps the last speed (no division by zero); 1 ms apart is
    enough."""
    from plc.soybean import EncoderSpeed

    e = EncoderSpeed(counts_per_mm=10.0, window=4)
    assert e(5000, 1000) == 0.0                       # one sample: no speed yet
    assert e(5000, 1000) == 0.0                       # the same ms again
    assert e(5010, 1001) == 1000.0                    # 1 mm in 1 ms
    assert e(5100, 1010) == 1000.0                    # 10 mm in 10 ms from the first sample
    e2 = EncoderSpeed(counts_per_mm=10.0, window=2)
    for hc, t in ((0, 0), (10, 10), (20, 20), (20, 20)):
        e2(hc, t)
    assert e2(20, 20) == 100.0                        # full: 0 ms from its oldest sample
    assert e2(22, 21) == 200.0                        # 1 ms after it


def test_a_new_image_is_all_zero_and_words_read_unsigned_unless_asked():
    img = ProcessImage()
    assert img.AQW == [0] * len(img.AQW) and img.AIW == [0] * len(img.AIW)
    img.set_word("V", 10, -1)
    assert img.get_word("V", 10) == 65535 and img.get_word("V", 10, signed=True) == -1


@pytest.mark.parametrize("first, t, sm0", [(True, 0, 0x03), (False, 500, 0x21),
                                           (False, 30000, 0x11), (True, 30500, 0x33),
                                           (False, 29999, 0x21), (False, 60000, 0x01)])
def test_the_system_bits_of_smb0(first, t, sm0):
    img = ProcessImage()
    img.update_system_bits(first, t)
    assert img.SM[0] == sm0


def test_a_name_outside_a_parameters_choices_is_refused_with_the_choices_listed():
    import re

    from plc.params import ParameterError
    from plc.soybean_params import MODELS

    message = "model 'weedy' is not one of " + ", ".join(MODELS)
    with pytest.raises(ParameterError, match=f"^{re.escape(message)}$"):
        SoybeanParams(model="weedy")


def test_a_full_queue_forces_out_the_oldest_candidate_of_the_adaptive_model_too():
    from plc.soybean import M_ADAPTIVE
    from tests.test_classifier_cases import AFeed

    f = AFeed(model=M_ADAPTIVE)
    lower = [(1000, 1000, 200.0), (1030, 1030, 200.0), (1060, 1060, 200.0),
             (1090, 1090, 200.0), (1120, 1120, 200.0)]
    f.run(lower, [(990, 1000, 200.0), (1020, 1500, 200.0)], 1140)
    assert f.c.objects == 1 and f.c.pend_n == 4        # forced out at 1130, thin: no plant


def test_adaptive_a_run_whose_distance_is_unknown_keeps_that_after_the_queue_moves_up():
    """1140-1160 is one record and a settling point (its distance is not known): the upper run
    above it at 15 mm more still vouches for it once 1010 ahead of it has been decided (at
    1220, when that upper run has ended); a sample wider there than 1000's, it is the stem of
    the two and withdraws 1000 in the same call, so 1000 is never reported."""
    from tests.test_classifier_cases import AFeed

    f = AFeed(q=20)
    lower = [(990, 1010, 200.0), (1140, 1140, 200.0), (1160, 1160, 215.0)]
    upper = [(990, 1010, 200.0), (1100, 1200, 215.0)]
    assert f.run(lower, upper, 2000) == [1150]
    assert [c for c in f.calls if c[2]] == [(1220, 1, 1)] and f.retracted == []
    assert (f.c.objects, f.c.plants, f.c.rejected) == (2, 1, 1)


@pytest.mark.parametrize("l_first, decided_at", [(1190, 1410), (1200, 1310)])
def test_a_candidate_waits_for_a_lower_run_that_began_within_2m_of_it(l_first, decided_at):
    """1010 is held by the upper run in progress from 1100 (within m); when that ends (1310) a
    lower run is in progress: begun within 2m = 180 of 1010 it may be nearer to an upper
    detection, so 1010 waits for it (decided at 1410); begun 190 after, it is not waited for."""
    from plc.soybean import M_HEIGHT
    from tests.test_classifier_cases import AFeed

    f = AFeed(model=M_HEIGHT)
    lower = [(1000, 1020, 200.0), (l_first, 1400, 200.0)]
    f.run(lower, [(1000, 1010, 200.0), (1100, 1300, 200.0)], 1500)
    decided = [pos for pos, n, _ in f.calls if n]
    assert f.plants[:1] == [1010] and decided[0] == decided_at


def test_a_frame_pushed_after_the_queue_emptied_is_not_ordered_behind_a_dropped_one():
    """The queue keeps its entries in travel order by lifting a new entry's due point to the
    last one's. Once the queue is empty there is no last one: a frame whose ground point is
    already behind the nozzle (a fast vehicle braking hard) is dropped, not lifted to the due
    point of an entry that left the queue, and so it makes no target later."""
    tw = TravelWindow(l1_mm=100.0, half_window_mm=10.0)
    tw.vision_lag_ms, tw.lead_ms = 358.0, 30.0
    tw(True, 10.0, 0.0, 0.0)              # due at 100
    tw(False, 0.0, 50.0, 3000.0)          # nozzle point 140: the entry has passed
    assert tw.count == 0
    tw(True, 20.0, 50.0, 1000.0)          # due at 50 + 100 - 358: long behind
    tw(False, 0.0, 100.0, 0.0)            # nozzle point 100
    assert tw.count == 0 and tw.has_target is False


def _adaptive_bench(break_scan: int, scans: int = 700):
    """The adaptive program at 0.3 m/s (INT0 every 2 ms sampling both channels), stems 4.5 mm
    wide every 100 mm, the comb 2 m behind the sensors (20 plants in flight: more than the
    queue holds); at ``break_scan`` the upper wire breaks for the scan's last sample (the
    scan's own AIW18 reads it). The faults word of every scan."""
    prog = SoybeanProgram(SoybeanParams(model="adaptive", sensor_to_comb_mm=2000))
    img = ProcessImage()
    near = raw_for_mm(200.0)
    faults, hc, now = [], 0, 0
    for s in range(scans):
        for t in range(2, 11, 2):                      # INT0; the last sample is the scan's
            pos = hc + 30 * t // 10
            raw = near if 300 <= pos % 1000 < 345 else FAR
            up = 0 if (s == break_scan and t == 10) else raw
            img.HC[0], img.AIW[8], img.AIW[9] = pos, raw, up
            prog.interrupt(img, now + t)
        hc += 30
        now += 10
        img.update_system_bits(s == 0, now)
        prog.scan(img, now)
        faults.append(img.read(f"VW{STATUS['faults']}"))
    return faults


def test_a_queue_overflow_in_the_scan_a_wire_breaks_shows_both_bits():
    """INT0's samples are classified in OB1, so a plant can be decided on a healthy sample of
    a scan whose own reading is a broken wire: when that plant finds the queue full, the
    faults word shows both (2 + 16), neither hides the other."""
    dry = _adaptive_bench(-1)
    s = next(k for k, f in enumerate(dry) if f & FAULT_QUEUE)
    assert dry[s] == FAULT_QUEUE
    assert _adaptive_bench(s)[s] == FAULT_QUEUE | FAULT_UPPER_BROKEN


# -- session 17's mutation run: the survivors that were behaviour ---------------------------------

@pytest.mark.parametrize("program", ["soybean", "boom"])
def test_a_block_that_breaks_a_relation_at_its_edge_is_refused_in_the_scan(program):
    """In the PLC (plc.params.block_valid, what the program runs on a block written to V
    memory) as in the host's ParameterError: '<' refuses equality, '<=' takes it, one more
    is refused either way; a field out of its range is refused."""
    from plc.params import block_valid
    from plc.boom_program import BoomProgram
    from plc.soybean_program import SoybeanProgram

    vw = (SoybeanProgram() if program == "soybean" else BoomProgram()).vw
    assert block_valid(vw)
    for a, rel, b in vw.RELATIONS:
        s = vw.copy()
        setattr(s, a, getattr(s, b))
        assert block_valid(s) is (rel == "<="), (a, rel, b)
        s = vw.copy()
        setattr(s, a, getattr(s, b) + 1)
        assert block_valid(s) is False, (a, rel, b)
    p = vw.TABLE[0]
    s = vw.copy()
    setattr(s, p.name, p.hi + 1)
    assert block_valid(s) is False


def test_the_scheduler_counts_every_plant_it_had_no_room_for():
    from plc.soybean import AvoidanceScheduler
    sch = AvoidanceScheduler()
    for k in range(AvoidanceScheduler.SIZE):
        sch(1, [1000 + 10 * k, 0], 1000 + 10 * k, 300.0)
    assert not sch.overflow and sch.overflows == 0
    sch(2, [2000, 2010], 2010, 300.0)
    sch(1, [2020, 0], 2020, 300.0)
    assert sch.overflow and sch.overflows == 3


def test_the_scheduler_serves_a_plant_recognised_at_position_0():
    """Position 0 is a position like any other (the encoder starts there): the scheduler
    called without a withdrawal queues its window and opens the comb for it."""
    from plc.soybean import AvoidanceScheduler
    sch = AvoidanceScheduler()
    sch(1, [0, 0], 0, 300.0)
    assert sch(0, [0, 0], 100, 300.0) is False        # a scan before its window opens
    assert sch.count == 1 and sch.cancelled == 0
    assert sch(0, [0, 0], 1000 - 200, 300.0) is True


def test_a_classifier_reset_forgets_every_upper_detection():
    from plc.soybean import M_ADAPTIVE, SoybeanClassifier
    c = SoybeanClassifier(model=M_ADAPTIVE)
    c.up_valid[:] = [True, True, True, True]
    c.pend_n = 2
    c.reset()
    assert c.up_valid == [False, False, False, False] and c.pend_n == 0


def test_a_class_without_a_section_declares_nothing_there():
    from plc.decl import INT, declared
    only_var = type("OnlyVar", (), {"VAR": {"a": INT}})
    assert declared(only_var) == {"a": ("VAR", INT)}


# -- the target's integer arithmetic and types (plc.decl), as the S7-200 SMART computes ------

def test_integer_division_truncates_toward_zero_as_the_cpu_does():
    import math

    from plc.decl import idiv, imod
    for a in range(-23, 24):
        for b in (-7, -3, -2, -1, 1, 2, 3, 7):
            q = math.trunc(a / b)
            assert idiv(a, b) == q, (a, b)
            assert imod(a, b) == a - b * q, (a, b)          # the sign of the dividend
    assert idiv(2 ** 31 - 1, 3) == 715827882 and imod(-(2 ** 31), 7) == -2


@pytest.mark.parametrize("name, v, wrapped", [
    ("INT", 32767, 32767), ("INT", 32768, -32768), ("INT", -32769, 32767), ("INT", 65536, 0),
    ("DINT", 2 ** 31, -(2 ** 31)), ("DINT", -(2 ** 31) - 1, 2 ** 31 - 1),
    ("SINT", 128, -128), ("UINT", -1, 65535), ("UINT", 65536, 0), ("WORD", 70000, 4464),
    ("TIME", 2 ** 31, -(2 ** 31)),
])
def test_an_integer_type_wraps_as_its_width_and_sign_say(name, v, wrapped):
    import plc.decl as d
    assert getattr(d, name).wrap(v) == wrapped
    assert d.wrap_dint(v) == d.DINT.wrap(v)


def test_image_io_binds_a_memory_bit_and_names_an_address_it_cannot_bind():
    from plc.decl import BOOL, INT, REAL
    from plc.image import ProcessImage
    from plc.program_io import ImageIO

    class Prog:
        LOCATED = {"flag": (None, BOOL, "M2.3", "in"), "out": (None, BOOL, "Q0.1", "out")}
        VAR = {"flag": BOOL, "out": BOOL}

    io = ImageIO(Prog)
    assert io.inputs == [("flag", "M", 2, 3)] and io.outputs == [("out", "Q", 0, 1)]
    img, p = ProcessImage(), Prog()
    img.write("M2.3", True)
    io.read(p, img, 0)
    assert p.flag is True

    class Bad:
        LOCATED = {"x": (None, REAL, "VD100", "in")}
        VAR = {"x": REAL}
    with pytest.raises(ValueError, match=r"^Bad\.x: VD100 is not bound$"):
        ImageIO(Bad)

    class WordBit:
        LOCATED = {"x": (None, INT, "V10.1", "in")}
        VAR = {"x": INT}
    with pytest.raises(ValueError, match=r"^WordBit\.x: V10\.1 is not bound$"):
        ImageIO(WordBit)


def test_encoder_speed_takes_a_window_of_one_scan_and_refuses_none():
    from plc.soybean import EncoderSpeed
    sp = EncoderSpeed(window=1)
    sp(0, 0)
    assert sp(100, 10) == pytest.approx(1000.0)        # 100 counts = 10 mm in 10 ms
    with pytest.raises(ValueError, match=r"^window must be 1\.\.10 scans, got 0$"):
        EncoderSpeed(window=0)


def test_image_io_writes_every_output_whatever_their_order():
    from plc.decl import BOOL, INT
    from plc.image import ProcessImage
    from plc.program_io import ImageIO

    class Prog:
        LOCATED = {"count": (None, INT, "VW20", "out"), "lamp": (None, BOOL, "Q1.2", "out")}
        VAR = {"count": INT, "lamp": BOOL}
    p, img = Prog(), ProcessImage()
    p.count, p.lamp = -2, True
    ImageIO(Prog).write(p, img)
    assert img.read("VW20", signed=True) == -2 and img.read("Q1.2") is True


# -- the bench's matching of decisions to objects (sim.soybean_bench.SoybeanBench.outcomes) ----

def _bench(objects):
    import numpy as np
    from sim.soybean_bench import SoybeanBench
    return SoybeanBench(objects, 0.8, np.random.default_rng(0))


def _obj(kind, x, ident, d=4.8, leaves=()):
    from sim.plants import Stem
    return Stem(kind=kind, x_mm=x, lateral_mm=200.0, height_mm=250.0 if kind == "plant" else 85.0,
                d_lower_mm=d, d_upper_mm=d * 0.8, lean=0.0, leaves=leaves, ident=ident)


def _taken(bench):
    return sorted(o.ident for o in bench.outcomes() if o.recognised)


def test_a_second_decision_on_a_plants_leaf_is_not_a_weed_taken():
    """Seed 21 at 0.8 m/s: a plant's low leaf (232-254 mm) decided first, withdrawn too late by
    its stem's decision (248.8), a weed 5 mm behind the stem. The stem's decision is the plant's
    (the nearer of the two to it), and the leaf's lies on the plant's own leaf, nearer to it
    than to the weed's stalk: a duplicate on the plant, not a weed taken for a plant."""
    from sim.plants import Leaf
    leaf = Leaf(x_lo_mm=-10.6, x_hi_mm=11.2, h_lo_mm=67.6, h_hi_mm=78.7, lateral_mm=16.3)
    bench = _bench([_obj("plant", 244.9, 1, leaves=(leaf,)), _obj("weed", 250.3, 1001, d=1.9)])
    bench.detections_mm, bench.late_mm = [248.8], [240.8]
    assert _taken(bench) == [1] and bench.duplicates == 1 and bench.spurious == 0
    # without the leaf in the beam the same decision at 240.8 lies on nothing of the plant's:
    # 4.1 mm from its stem's axis, 1.7 mm beyond its edge, nearer than the weed (8.6 mm beyond
    # its stalk), so still the plant's
    bench = _bench([_obj("plant", 244.9, 1), _obj("weed", 250.3, 1001, d=1.9)])
    bench.detections_mm, bench.late_mm = [248.8], [240.8]
    assert _taken(bench) == [1] and bench.duplicates == 1


def test_a_weeds_decision_ahead_of_a_plant_is_taken_whichever_came_first():
    """A weed 11 mm ahead of a plant (seed 2, pass 7 at 0.8 m/s): the weed's decision (235.2)
    came first and was withdrawn too late by the plant's (246.4). Each plant takes the decision
    nearest to it, so the weed's decision is not credited to the plant ahead of the plant's
    own (in time order it was, and the plant's own fell to nothing), and the weed is taken."""
    objs = [_obj("weed", 231.4, 1001, d=1.6), _obj("plant", 242.4, 3, d=4.8)]
    for standing, late in (([246.4], [235.2]), ([235.2, 246.4], [])):
        bench = _bench(objs)
        bench.detections_mm, bench.late_mm = standing, late
        assert _taken(bench) == [3, 1001] and bench.duplicates == 0 and bench.spurious == 0


def test_a_decision_on_nothing_near_is_spurious_and_ties_go_to_the_weed():
    """Beyond match_mm of every object: spurious. Exactly as far from a plant's stem as from a
    weed's stalk (a plant already served): the weed is taken (the bench does not flatter the
    classifier)."""
    bench = _bench([_obj("plant", 200.0, 1, d=4.0), _obj("weed", 214.0, 1001, d=2.0)])
    bench.detections_mm = [200.0, 260.0]
    assert _taken(bench) == [1] and bench.spurious == 1
    bench.detections_mm = [200.0, 207.5]      # 5.5 mm beyond the stem, 5.5 mm beyond the stalk
    assert _taken(bench) == [1, 1001] and bench.duplicates == 0
    bench.detections_mm = [200.0, 207.4]      # 0.1 mm nearer the stem
    assert _taken(bench) == [1] and bench.duplicates == 1


def test_a_late_withdrawal_is_kept_and_a_cancelled_one_forgotten():
    """withdraw_detection: a cancelled window forgets the detection; one withdrawn after its
    window opened moves to late_mm (the comb opened for it); a withdrawal that matches no
    detection (more than 1 mm off) changes nothing."""
    bench = _bench([_obj("plant", 200.0, 1)])
    cpm = bench.encoder.counts_per_mm
    now = bench.encoder.count(bench.conveyor.travel_mm(500))
    to_count = lambda x: now - int(round((bench.conveyor.travel_mm(500) - x) * cpm))
    for x in (150.0, 200.0, 250.0):
        bench.record_detection(to_count(x), now, 500)
    bench.withdraw_detection(to_count(150.0), now, 500)
    bench.withdraw_detection(to_count(250.0), now, 500, late=True)
    bench.withdraw_detection(to_count(300.0), now, 500, late=True)
    assert [round(d, 1) for d in bench.detections_mm] == [200.0]
    assert [round(d, 1) for d in bench.late_mm] == [250.0]
