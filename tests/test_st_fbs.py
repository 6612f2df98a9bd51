"""Every FB and FUNCTION of plc/ runs like its generated ST: both are called side by side on
hypothesis-generated inputs and every output and state variable is equal after every call
(tests/st_harness.py); REALs bit for bit."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plc import boom as bm
from plc import iec
from plc import soybean as sb
from plc.decl import f32, wrap_dint
from tests.budget import examples
from tests.st_harness import Pair, st_program

# -- plc/iec.py ------------------------------------------------------------------------------------

@settings(max_examples=examples(60), deadline=None)
@pytest.mark.parametrize("cls", [iec.TP, iec.TON, iec.TOF])
@given(data=st.data())
def test_timers_run_like_their_st(cls, data):
    pair = Pair(cls)
    now = data.draw(st.integers(0, 10**6))
    for k in range(data.draw(st.integers(1, 40))):
        now += data.draw(st.sampled_from([0, 1, 10, 10, 10, 50, 1000]))
        pt = data.draw(st.one_of(st.none(), st.integers(0, 200)))
        inputs = {"IN": data.draw(st.booleans()), "now": now}
        if pt is not None:
            inputs["PT"] = pt
        pair.step(**inputs)
        pair.check(f"after call {k}")


_BOOLS = {iec.R_TRIG: ("CLK",), iec.F_TRIG: ("CLK",), iec.SR: ("S1", "R"), iec.RS: ("S", "R1"),
          iec.CTU: ("CU", "R"), iec.CTD: ("CD", "LD"), iec.CTUD: ("CU", "CD", "R", "LD")}


@settings(max_examples=examples(60), deadline=None)
@pytest.mark.parametrize("cls", list(_BOOLS), ids=lambda c: c.__name__)
@given(data=st.data())
def test_edges_counters_and_bistables_run_like_their_st(cls, data):
    pair = Pair(cls)
    for k in range(data.draw(st.integers(1, 60))):
        inputs = {n: data.draw(st.booleans()) for n in _BOOLS[cls]}
        if "PV" in cls.VAR_INPUT and data.draw(st.booleans()):
            inputs["PV"] = data.draw(st.integers(-5, 8) | st.sampled_from([-32768, 32767]))
        pair.step(**inputs)
        pair.check(f"after call {k}")



# -- plc/soybean.py ---------------------------------------------------------------------------------


_F = dict(width=32, allow_nan=False, allow_infinity=False)


def _positions(data, n, step_max=40):
    """n HSC0 positions moving forward (some standing still), from anywhere, across the wrap."""
    pos = data.draw(st.integers(-2**31, 2**31 - 1) | st.just(2**31 - 200))
    out = []
    for _ in range(n):
        pos = wrap_dint(pos + data.draw(st.integers(0, step_max)))
        out.append(pos)
    return out


def _distances(data, n):
    """Ranging distances (mm) that form runs: near the previous one, or a jump."""
    d = data.draw(st.floats(100, 300, **_F))
    out = []
    for _ in range(n):
        if data.draw(st.booleans()):
            d = f32(d + data.draw(st.floats(-12, 12, **_F)))
        else:
            d = data.draw(st.floats(90, 320, **_F))
        out.append(d)
    return out


@settings(max_examples=examples(60), deadline=None)
@given(data=st.data())
def test_the_record_counter_runs_like_its_st(data):
    rc = sb.RecordCounter(n=data.draw(st.sampled_from([9.0, 4.5, 0.0, 20.25])),
                          settle=data.draw(st.booleans()))
    pair = Pair(sb.RecordCounter, rc)
    n = data.draw(st.integers(1, 80))
    for k, (d, pos) in enumerate(zip(_distances(data, n), _positions(data, n))):
        pair.step(d_mm=d, ok=data.draw(st.booleans() | st.just(True)), pos=pos)
        pair.check(f"after call {k}")


@settings(max_examples=examples(40), deadline=None)
@given(data=st.data())
def test_the_classifier_runs_like_its_st(data):
    model = data.draw(st.integers(0, 5))
    c = sb.SoybeanClassifier(model=model, skips=data.draw(st.integers(0, 3)),
                             m_cnt=data.draw(st.sampled_from([90, 30, 200])))
    settle = model == sb.M_ADAPTIVE
    lower, upper = sb.RecordCounter(settle=settle), sb.RecordCounter(settle=settle)
    pair = Pair(sb.SoybeanClassifier, c)
    n = data.draw(st.integers(1, 150))
    lo, up = _distances(data, n), _distances(data, n)
    for k, pos in enumerate(_positions(data, n, step_max=60)):
        lower(lo[k], True, pos)
        upper(up[k], data.draw(st.booleans() | st.just(True)), pos)
        pair.step(pos=pos, enable=data.draw(st.just(True) | st.booleans()),
                  q_cnt=data.draw(st.integers(0, 40)),
                  l_done=lower.done, l_c=lower.c, l_first=lower.first, l_run_c=lower.run_c,
                  l_run_first=lower.run_first, l_run_last=lower.run_last,
                  l_run_d_mm=lower.run_d_mm, l_run_d_ok=lower.run_d_ok,
                  u_done=upper.done, u_c=upper.c, u_first=upper.first,
                  u_run_first=upper.run_first, u_run_last=upper.run_last,
                  u_run_d_mm=upper.run_d_mm, u_run_d_ok=upper.run_d_ok)
        pair.check(f"after call {k}")


@settings(max_examples=examples(60), deadline=None)
@given(data=st.data())
def test_the_encoder_speed_runs_like_its_st(data):
    e = sb.EncoderSpeed(counts_per_mm=data.draw(st.sampled_from([10.0, 4.0, f32(0.3), 2.5])),
                        window=data.draw(st.integers(1, 10)))
    pair = Pair(sb.EncoderSpeed, e)
    now = data.draw(st.integers(0, 10**6))
    n = data.draw(st.integers(1, 40))
    for k, hc in enumerate(_positions(data, n, step_max=500)):
        now += data.draw(st.sampled_from([0, 2, 10, 10, 10, 37]))
        pair.step(hc=hc, now=now)
        pair.check(f"after call {k}")


@settings(max_examples=examples(60), deadline=None)
@given(data=st.data())
def test_the_avoidance_scheduler_runs_like_its_st(data):
    pair = Pair(sb.AvoidanceScheduler)
    n = data.draw(st.integers(1, 80))
    queued = []
    for k, pos in enumerate(_positions(data, n, step_max=80)):
        new = [wrap_dint(pos - data.draw(st.integers(0, 50))) for _ in range(
            data.draw(st.integers(0, 5)))] if data.draw(st.booleans()) else []
        queued += new
        cancel = bool(queued) and data.draw(st.booleans())
        spans = data.draw(st.lists(st.integers(0, 400), min_size=10, max_size=10))
        pair.step(n_new=len(new), new_pos=new + [0] * (5 - len(new)), pos=pos,
                  speed_mm_s=data.draw(st.floats(-50, 1200, **_F)), cancel_now=cancel,
                  cancel_pos=data.draw(st.sampled_from(queued)) if cancel else 0,
                  new_early=spans[:5], new_late=spans[5:])
        pair.check(f"after call {k}")


@settings(max_examples=examples(100), deadline=None)
@given(a=st.integers(-2**31, 2**31 - 1), b=st.integers(-2**31, 2**31 - 1),
       s=st.integers(0, 3000), skips=st.integers(0, 3))
def test_the_soybean_functions_compute_like_their_st(a, b, s, skips):
    prog = st_program()
    assert prog.function("dint_diff", a, b) == sb.dint_diff(a, b)
    d = sb.dint_diff(a, b) // 2**20
    assert prog.function("spacing_fits", d, 700, 1300, s, skips) == \
        sb.spacing_fits(d, 700, 1300, s, skips)


# -- plc/boom.py --------------------------------------------------------------------------------------

@settings(max_examples=examples(60), deadline=None)
@given(data=st.data())
def test_the_guidance_filter_runs_like_its_st(data):
    pair = Pair(bm.GuidanceFilter, bm.GuidanceFilter(hold_ms=data.draw(st.integers(10, 300)),
                                                     lost_ms=data.draw(st.integers(300, 2000))))
    now = data.draw(st.integers(0, 10**6))
    counter = data.draw(st.integers(0, 255))
    for k in range(data.draw(st.integers(1, 60))):
        now += data.draw(st.sampled_from([10, 10, 50, 400]))
        counter = (counter + data.draw(st.sampled_from([0, 1, 1, 1, 2, 7]))) & 0xFF
        pair.step(new_frame=data.draw(st.booleans()), valid=data.draw(st.booleans() |
                                                                      st.just(True)),
                  heading_deg=data.draw(st.floats(-8, 8, **_F)),
                  offset_cm=data.draw(st.floats(-30, 30, **_F)),
                  counter=data.draw(st.just(counter) | st.integers(-32768, 32767)), now=now)
        pair.check(f"after call {k}")


@settings(max_examples=examples(60), deadline=None)
@given(data=st.data())
def test_the_delay_cycle_runs_like_its_st(data):
    pair = Pair(bm.DelayCycle, bm.DelayCycle(l1_mm=data.draw(st.sampled_from([2000.0, 500.0,
                                                                             1234.5]))))
    now = data.draw(st.integers(0, 10**6))
    for k in range(data.draw(st.integers(1, 80))):
        now += 10
        pair.step(fresh=data.draw(st.booleans()), target_mm=data.draw(st.floats(0, 500, **_F)),
                  speed_mm_s=data.draw(st.floats(0, 2500, **_F)),
                  reached=data.draw(st.booleans()), now=now)
        pair.check(f"after call {k}")


@settings(max_examples=examples(40), deadline=None)
@given(data=st.data())
def test_the_travel_window_runs_like_its_st(data):
    # a short l1 and long steps bring the frames due within the calls (least squares on
    # several frames, the window sliding, the queue wrapping)
    pair = Pair(bm.TravelWindow, bm.TravelWindow(
        l1_mm=data.draw(st.sampled_from([2000.0, 300.0, 50.0])),
        half_window_mm=data.draw(st.sampled_from([450.0, 100.0, 37.5])),
        vision_lag_ms=data.draw(st.sampled_from([358.0, 0.0, 1000.0]))))
    travel = data.draw(st.floats(0, 10**5, **_F))
    for k in range(data.draw(st.integers(1, 120))):
        v = data.draw(st.floats(0, 2000, **_F))
        travel = f32(travel + data.draw(st.floats(0, 60, **_F)))
        pair.step(push=data.draw(st.booleans()), target_mm=data.draw(st.floats(0, 500, **_F)),
                  travel_mm=travel, speed_mm_s=v)
        pair.check(f"after call {k}")


@settings(max_examples=examples(60), deadline=None)
@given(data=st.data())
def test_the_boom_loop_runs_like_its_st(data):
    pair = Pair(bm.BoomLoop)
    for k in range(data.draw(st.integers(1, 60))):
        pair.step(enable=data.draw(st.just(True) | st.booleans()),
                  pos_mm=data.draw(st.floats(-5, 505, **_F)),
                  target_mm=data.draw(st.floats(-50, 550, **_F)),
                  limit_left=data.draw(st.booleans()), limit_right=data.draw(st.booleans()),
                  hold=data.draw(st.booleans()), return_mid=data.draw(st.booleans()))
        pair.check(f"after call {k}")


@settings(max_examples=examples(100), deadline=None)
@given(a=st.floats(1, 5000, **_F), b=st.floats(1, 5000, **_F), c=st.floats(1, 2000, **_F),
       d=st.floats(1, 1000, **_F))
def test_the_boom_functions_compute_like_their_st(a, b, c, d):
    prog = st_program()
    assert prog.function("t_theory_ms", a, b, c, d) == bm.t_theory_ms(a, b, c, d)
    assert prog.function("speed_boundary_mm_s", a, b) == bm.speed_boundary_mm_s(a, b)


@pytest.mark.parametrize("lower, upper, plants, kept", [
    # the stem 8 mm behind a weed under one upper run: the trial withdraws the weed's plant
    ([(980, 1020, 200.0), (1060, 1100, 200.0)], [(1055, 1095, 200.0)], 1, True),
    # the newcomer under the plant's upper run but farther from it: the trial is not kept, its
    # own wider upper run comes later and it withdraws the plant in a later call
    ([(980, 1020, 200.0), (1060, 1100, 200.0)], [(990, 1010, 200.0), (1150, 1190, 200.0)], 2,
     False),
    # a leaf-wide run with its upper run within it, judged as soon as it has ended, and one
    # with its upper run beyond its end, judged m past it
    ([(700, 1000, 200.0)], [(840, 880, 200.0)], 1, True),
    ([(700, 1000, 200.0)], [(1030, 1050, 200.0)], 1, True),
])
def test_the_classifiers_trial_runs_like_its_st(lower, upper, plants, kept):
    """The adaptive classifier's early decisions (a candidate judged under the upper run of the
    plant decided in the same call, kept and not kept; a leaf-wide run at its end), call by
    call in both."""
    c = sb.SoybeanClassifier(model=sb.M_ADAPTIVE)
    lo, up = sb.RecordCounter(settle=True), sb.RecordCounter(settle=True)
    pair = Pair(sb.SoybeanClassifier, c)

    def d(runs, pos):
        return next((dd for a, b, dd in runs if a <= pos <= b), 300.0)
    for pos in range(0, 3001, 10):
        lo(d(lower, pos), True, pos)
        up(d(upper, pos), True, pos)
        pair.step(pos=pos, enable=True, q_cnt=10, l_done=lo.done, l_c=lo.c, l_first=lo.first,
                  l_run_c=lo.run_c, l_run_first=lo.run_first, l_run_last=lo.run_last,
                  l_run_d_mm=lo.run_d_mm, l_run_d_ok=lo.run_d_ok, u_done=up.done, u_c=up.c,
                  u_first=up.first, u_run_first=up.run_first, u_run_last=up.run_last,
                  u_run_d_mm=up.run_d_mm, u_run_d_ok=up.run_d_ok)
        pair.check(f"at {pos}")
    assert c.plants == plants and (c.retracted == 0) is kept
