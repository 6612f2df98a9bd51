"""The boom program on the simulated field with guidance over a virtual CAN bus."""

import pytest

from host.boom_session import run_tracking
from plc.boom_params import BoomParams
from plc.soybean_params import ParameterError
from tests.budget import examples


def test_tracks_a_parallel_row_and_never_commands_both_ways():
    m, bench, prog = run_tracking("parallel", "paper", 0.5, 12.0, 3)
    assert m["both_commanded"] == 0
    assert m["mean_abs_cm"] < 3.0 and m["within_15cm"] == 1.0
    assert prog.filter.accepted > 300


@pytest.mark.parametrize("controller", ["paper", "improved"])
def test_same_seed_same_run(controller):
    a = run_tracking("s-shape", controller, 0.5, 8.0, 11)
    b = run_tracking("s-shape", controller, 0.5, 8.0, 11)
    assert a[0] == b[0] and a[1].deviation_mm == b[1].deviation_mm
    # and what it produced: the boom followed the S-shaped row over the 8 m recorded (a
    # point a plant, every 25 cm; the paper's sand track: 5.0 cm mean deviation)
    m = a[0]
    assert m["points"] >= 30 and m["both_commanded"] == 0
    assert m["mean_abs_cm"] < (7.0 if controller == "paper" else 2.0)
    assert m["within_15cm"] == 1.0


@pytest.mark.parametrize("controller", ["paper", "improved"])
def test_guidance_lost_returns_to_mid_stroke(controller):
    m, bench, prog = run_tracking("parallel", controller, 0.5, 5.0, 2, camera_off_ms=3000)
    assert prog.filter.lost and prog.loop.state == 3
    assert abs(bench.actuator.pos_mm - 250.0) <= 2.0 + 2.4 + 0.5


def test_boom_parameters_are_validated():
    with pytest.raises(ParameterError, match="l1_mm = 50 is out of range"):
        BoomParams(l1_mm=50)
    with pytest.raises(ParameterError, match="controller 'pid'"):
        BoomParams(controller="pid")
    with pytest.raises(ParameterError, match="hold_ms"):
        BoomParams(hold_ms=5000, lost_ms=1000)


def test_boom_parameters_in_v_memory_are_applied_or_refused():
    from host.runtime import Runtime
    from plc.boom_program import BoomProgram

    prog = BoomProgram()
    rt = Runtime(prog)
    rt.run(scans=2)
    a = BoomParams.address_of("l1_mm")
    assert rt.image.read(f"VW{a}") == 2000
    rt.image.write(f"VW{a}", 1500)
    rt.run(scans=1)
    assert prog.params.l1_mm == 1500 and prog.cycle.l1_mm == prog.window.l1_mm == 1500.0
    rt.image.write(f"VW{a}", 10)               # out of range: refused, block restored
    rt.run(scans=1)
    assert prog.params.l1_mm == 1500 and rt.image.read(f"VW{a}") == 1500
    assert prog.param_errors == 1


# -- the whole program under random guidance, speeds and limit switches ---------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from sim.strategies import GuidanceFrame, guidance_streams, write_guidance  # noqa: E402

@given(st.sampled_from(["paper", "improved"]), st.floats(0, 500), guidance_streams(),
       st.data())
@settings(max_examples=examples(80), deadline=None)
def test_program_never_both_ways_never_past_the_stroke(controller, start, stream, data):
    """Any guidance (out of range, repeated counters, invalid), any speed, limit switches that
    close anywhere: the boom is never commanded both ways and never driven past an end."""
    from host.runtime import Runtime
    from plc.boom_program import BoomProgram
    from sim.boom_world import LinearActuator

    prog = BoomProgram(BoomParams(controller=controller))
    act = LinearActuator(start_mm=start)
    rt = Runtime(prog)
    travel = 0.0
    img = rt.image
    for frame in stream:
        speed = data.draw(st.floats(0, 2000))
        ll, lr = data.draw(st.booleans()), data.draw(st.booleans())
        travel += speed * 0.01
        img.HC[1] = act.counts
        img.HC[2] = int(travel)
        img.I[0] = (0x10 if (ll or act.limit_left) else 0) | (0x20 if (lr or act.limit_right)
                                                                else 0)
        write_guidance(img, frame)
        rt.run(scans=1)
        q = img.Q[0]
        left, right = bool(q & 0x04), bool(q & 0x08)
        assert not (left and right)
        pos = act.counts / 4.0                 # what the Hall encoder told the program
        if right:                              # never toward an end it is at (soft limit 2 mm)
            assert not (lr or act.limit_right) and pos < 498.0
        if left:
            assert not (ll or act.limit_left) and pos > 2.0
        act.step(left, right, 100 if q & 0x01 else 0, 10)
    assert act.both_commanded == 0
    frames = [f for f in stream if f is not None]
    assert prog.filter.accepted + prog.filter.replaced <= len(frames)
    assert prog.filter.accepted <= sum(1 for f in frames if f.valid and abs(f.heading_deg) <= 5
                                       and abs(f.offset_cm) <= 20)


@given(st.sampled_from(["paper", "improved"]), st.floats(0, 500), st.floats(-20, 20),
       st.floats(0.2, 1.5))
@settings(max_examples=examples(40), deadline=None)
def test_constant_guidance_settles_within_the_deadband_and_stays(controller, start, offset, v):
    """Frames of one offset at 30 fps while the vehicle drives: the boom ends within the
    tolerance of mid + 10 * offset (inside the soft limits) and then does not move again."""
    from host.runtime import Runtime
    from plc.boom_program import BoomProgram
    from sim.boom_world import LinearActuator

    prog = BoomProgram(BoomParams(controller=controller))
    act = LinearActuator(start_mm=start)
    rt = Runtime(prog)
    img = rt.image
    goal = min(max(250.0 + 10.0 * round(offset, 2), 2.0), 498.0)
    tol = prog.loop.tolerance_mm
    settle = int((2000.0 / v + 2 * 2500.0 + 3000.0) / 10)   # l1 / v, two moves, margin
    moves_after = 0
    for k in range(settle + 300):
        img.HC[1] = act.counts
        img.HC[2] = int(k * 10 * v)                           # 1 count per mm
        write_guidance(img, GuidanceFrame(0.0, offset, k // 3) if k % 3 == 0 else None)
        rt.run(scans=1)
        q = img.Q[0]
        if k >= settle and q & 0x0C:
            moves_after += 1
        act.step(bool(q & 0x04), bool(q & 0x08), 100 if q & 0x01 else 0, 10)
    assert abs(act.pos_mm - goal) <= 2 * tol + 2.4 + act.spec.coast_mm
    assert moves_after == 0


def test_guidance_streams_cover_what_they_promise():
    from hypothesis import Phase, find

    from sim.strategies import guidance_streams

    def has(pred):
        # the first stream that has it: shrinking it to the smallest one would only cost time
        return find(guidance_streams(min_size=20, max_size=60), pred,
                    settings=settings(phases=[Phase.generate], max_examples=2000,
                                      database=None, derandomize=True))

    has(lambda s: any(f and not f.valid for f in s))
    has(lambda s: any(f and (abs(f.heading_deg) > 5 or abs(f.offset_cm) > 20) for f in s))
    has(lambda s: any(a and b and a.counter == b.counter
                      for a, b in zip([f for f in s if f], [f for f in s if f][1:])))
    has(lambda s: any(a and b and (b.counter - a.counter) & 0xFF > 1
                      for a, b in zip([f for f in s if f], [f for f in s if f][1:])))


# -- the status words (VW1400...) -------------------------------------------------------------------

from plc.boom_params import BOOM_STATUS_BASE, BOOM_STATUS_WORDS  # noqa: E402
from plc.boom_program import FAULT_LIMIT, FAULT_LOST, FAULT_TOO_FAST  # noqa: E402

BOOM_STATUS = {name: BOOM_STATUS_BASE + 2 * i for i, (name, _, _) in enumerate(BOOM_STATUS_WORDS)}


class BoomFeed:
    """BoomProgram on a bare process image: the vehicle drives ``speed_mm_s`` (HC2 at 1 count
    per mm), the boom stands at ``boom_mm`` (HC1 at 4 counts per mm) unless moved."""

    def __init__(self, controller="paper", boom_mm=250.0):
        from plc.boom_program import BoomProgram

        self.prog = BoomProgram(BoomParams(controller=controller))
        self.img = ProcessImage()
        self.now = 0
        self.travel = 0.0
        self.boom_mm = boom_mm
        self.first = True

    def scan(self, speed_mm_s=500.0, frame=None, limit_left=False, limit_right=False):
        img = self.img
        self.travel += speed_mm_s * 0.01
        img.HC[1] = int(self.boom_mm * 4)
        img.HC[2] = int(self.travel)
        img.I[0] = (0x10 if limit_left else 0) | (0x20 if limit_right else 0)
        write_guidance(img, frame)
        img.update_system_bits(self.first, self.now)
        self.first = False
        self.prog.scan(img, self.now)
        self.now += 10

    def word(self, name):
        return self.img.read(f"VW{BOOM_STATUS[name]}")


from plc.image import ProcessImage  # noqa: E402


def test_status_words_show_position_speed_and_frame_counters():
    f = BoomFeed(boom_mm=123.5)
    for k, frame in enumerate([GuidanceFrame(1.0, 2.0, 10), None, GuidanceFrame(9.0, 2.0, 11),
                               GuidanceFrame(1.0, 3.0, 11), GuidanceFrame(1.0, 3.0, 15)]):
        f.scan(600.0, frame)
    for _ in range(20):
        f.scan(600.0)
    assert f.word("position_x10_mm") == 1235
    assert f.word("speed_mm_s") == 600
    assert (f.word("accepted"), f.word("replaced"), f.word("repeated"), f.word("skipped")) == (
        3, 1, 1, 3)
    assert f.word("state") == f.prog.loop.state


def test_an_end_limit_switch_sets_bit_1_while_it_is_closed():
    f = BoomFeed()
    f.scan(500.0, GuidanceFrame(0.0, 0.0, 1))
    assert f.word("faults") & FAULT_LIMIT == 0
    f.scan(500.0, GuidanceFrame(0.0, 0.0, 2), limit_left=True)
    assert f.word("faults") & FAULT_LIMIT
    f.scan(500.0, GuidanceFrame(0.0, 0.0, 3), limit_right=True)
    assert f.word("faults") & FAULT_LIMIT
    f.scan(500.0, GuidanceFrame(0.0, 0.0, 4))
    assert f.word("faults") == 0


def test_guidance_lost_sets_bit_2_until_a_valid_frame_and_after_lost_ms():
    f = BoomFeed()
    f.scan(500.0)
    assert f.word("faults") == FAULT_LOST        # no frame yet: nothing to steer by
    f.scan(500.0, GuidanceFrame(0.0, 5.0, 1))
    assert f.word("faults") == 0
    lost_ms = f.prog.params.lost_ms
    t_frame = f.now - 10
    while f.now - t_frame <= lost_ms:
        assert f.word("faults") == 0
        f.scan(500.0, GuidanceFrame(0.0, 5.0, 2, valid=False))   # frames with no line
    assert f.word("faults") == FAULT_LOST and f.now - 10 - t_frame == lost_ms
    assert f.prog.loop.state == 3                # returning to mid-stroke


@pytest.mark.parametrize("l1_mm", [2000, 1000])
def test_beyond_the_speed_boundary_the_paper_program_sets_bit_4(l1_mm):
    """Formula (7): the delay compensation holds only while v < l1 / t_theory. At or beyond it
    the paper's program raises its too-fast bit (VW1406 bit 2, for the HMI and the driver); it
    goes on applying each frame t = l1 / v after it was taken. Our controller queues frames by
    travel and does not have that boundary."""
    from plc.boom import speed_boundary_mm_s, t_theory_ms

    boundary = speed_boundary_mm_s(float(l1_mm), t_theory_ms())
    for controller in ("paper", "improved"):
        f = BoomFeed(controller)
        a = BoomParams.address_of("l1_mm")
        f.scan(0.0)
        f.img.write(f"VW{a}", l1_mm)
        for speed in (boundary - 30.0, boundary + 30.0, boundary - 30.0):
            for _ in range(15):                  # the encoder's speed window fills
                f.scan(speed)
            too_fast = bool(f.word("faults") & FAULT_TOO_FAST)
            assert too_fast == (controller == "paper" and speed > boundary), (controller, speed)
    # beyond the boundary the cycle still runs: a frame applies l1 / v after it was latched
    f = BoomFeed("paper")
    v = speed_boundary_mm_s(2000.0, t_theory_ms()) + 100.0
    for _ in range(15):
        f.scan(v)
    f.scan(v, GuidanceFrame(0.0, 10.0, 1))
    t_latch = f.now - 10
    assert f.prog.cycle.state == f.prog.cycle.DELAY and f.word("faults") & FAULT_TOO_FAST
    k = 1
    while not f.prog.cycle.has_target:           # frames go on at 30 fps (not used meanwhile)
        k += 1
        f.scan(v, GuidanceFrame(0.0, -10.0, k) if k % 3 == 0 else None)
    assert f.now - 10 - t_latch == pytest.approx(2000.0 / v * 1000.0, abs=10)
    assert f.prog.target_mm == 350.0 and f.word("target_x10_mm") == 3500


def test_every_boom_parameter_reaches_its_function_block():
    from plc.boom import t_theory_ms
    from plc.boom_program import BoomProgram

    p = BoomParams(controller="improved", stroke_mm=600, actuator_mm_s=300, l1_mm=1800,
                   t1_ms=40, t2_ms=2, tolerance_x10_mm=25, soft_margin_mm=3,
                   max_heading_x10_deg=60, max_offset_cm=25, hold_ms=400, lost_ms=2500,
                   half_window_mm=500, vision_lag_ms=300, lead_ms=40,
                   boom_counts_per_mm_x10=50, wheel_counts_per_m=2000)

    def check(prog):
        f = prog.filter
        assert (f.max_heading_deg, f.max_offset_cm, f.hold_ms, f.lost_ms) == (6.0, 25.0, 400,
                                                                              2500)
        assert prog.improved
        c = prog.cycle
        assert c.l1_mm == 1800.0 and c.t_theory == t_theory_ms(40, 2, 600, 300)
        assert c.move_timeout_ms == 2000 + 500
        w = prog.window
        assert (w.l1_mm, w.half_window_mm, w.vision_lag_ms, w.lead_ms) == (1800.0, 500.0,
                                                                           300.0, 40.0)
        lp = prog.loop
        assert (lp.stroke_mm, lp.tolerance_mm, lp.soft_margin_mm) == (600.0, 2.5, 3.0)
        assert prog.boom_cpm == 5.0 and prog.wheel_cpm == prog.speed.counts_per_mm == 2.0

    check(BoomProgram(p))
    prog = BoomProgram()
    img = ProcessImage()
    img.update_system_bits(True, 0)
    prog.scan(img, 0)
    for i, w in enumerate(p.to_words()):
        img.set_word("V", 1300 + 2 * i, w)
    img.update_system_bits(False, 10)
    prog.scan(img, 10)
    assert prog.params.as_dict() == p.as_dict() and prog.param_errors == 0
    check(prog)
    assert not BoomProgram().improved


@pytest.mark.parametrize("tolerances, moves", [(1.5, False), (2.5, True)])
def test_the_improved_controller_starts_only_beyond_twice_its_tolerance(tolerances, moves):
    """Its hysteresis: at rest, a target within twice the tolerance is left alone (no hunting
    about a target the boom already meets), one beyond it is driven to."""
    f = BoomFeed("improved", boom_mm=250.0)
    tol = f.prog.loop.tolerance_mm
    moved = 0
    for k in range(900):
        f.scan(500.0, GuidanceFrame(0.0, tolerances * tol / 10.0, k // 3) if k % 3 == 0 else None)
        moved += bool(k > 100 and f.img.Q[0] & 0x0C)
    assert f.prog.target_mm == pytest.approx(250.0 + tolerances * tol, abs=0.01)
    assert (moved > 0) is moves
