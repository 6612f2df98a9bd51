"""IEC standard FBs against the trace-level reference models, plus the corner cases."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plc.iec import CTD, CTU, CTUD, F_TRIG, R_TRIG, RS, SR, TOF, TON, TP
from tests.budget import examples
from tests.reference import (ctd_ref, ctu_ref, ctud_ref, rs_ref, sr_ref, tof_ref, ton_ref,
                             tp_ref)

bools = st.lists(st.booleans(), min_size=1, max_size=120)


@st.composite
def timed_trace(draw):
    """(IN values, monotone scan times in ms, PT) with irregular scan intervals."""
    ins = draw(bools)
    steps = draw(st.lists(st.integers(0, 40), min_size=len(ins), max_size=len(ins)))
    t0 = draw(st.integers(0, 10**9))
    nows, t = [], t0
    for s in steps:
        t += s
        nows.append(t)
    pt = draw(st.integers(0, 300))
    return ins, nows, pt


def _run_timer(cls, ins, nows, pt):
    fb = cls(PT=pt)
    out = []
    for x, now in zip(ins, nows):
        fb(IN=x, now=now)
        out.append((fb.Q, fb.ET))
    return out


@given(timed_trace())
@settings(max_examples=300)
def test_ton_matches_reference(trace):
    ins, nows, pt = trace
    assert _run_timer(TON, ins, nows, pt) == ton_ref(ins, nows, pt)


@given(timed_trace())
@settings(max_examples=300)
def test_tof_matches_reference(trace):
    ins, nows, pt = trace
    assert _run_timer(TOF, ins, nows, pt) == tof_ref(ins, nows, pt)


@given(timed_trace())
@settings(max_examples=300)
def test_tp_matches_reference(trace):
    ins, nows, pt = trace
    assert _run_timer(TP, ins, nows, pt) == tp_ref(ins, nows, pt)


@given(bools)
def test_r_trig_and_f_trig_match_edges(clk):
    r, f = R_TRIG(), F_TRIG()
    prev = False
    for x in clk:
        assert r(CLK=x) == (x and not prev)
        assert f(CLK=x) == (prev and not x)
        prev = x


@st.composite
def two_traces(draw):
    a = draw(bools)
    b = draw(st.lists(st.booleans(), min_size=len(a), max_size=len(a)))
    return a, b


@given(two_traces(), st.integers(-3, 12))
@settings(max_examples=300)
def test_ctu_matches_reference(tr, pv):
    cu, r = tr
    fb = CTU(PV=pv)
    got = []
    for a, b in zip(cu, r):
        fb(CU=a, R=b)
        got.append((fb.Q, fb.CV))
    assert got == ctu_ref(cu, r, pv)


@given(two_traces(), st.integers(-3, 12))
@settings(max_examples=300)
def test_ctd_matches_reference(tr, pv):
    cd, ld = tr
    fb = CTD(PV=pv)
    got = []
    for a, b in zip(cd, ld):
        fb(CD=a, LD=b)
        got.append((fb.Q, fb.CV))
    assert got == ctd_ref(cd, ld, pv)


@st.composite
def four_traces(draw):
    n = draw(st.integers(1, 120))
    mk = lambda p: draw(st.lists(st.booleans() if p is None else  # noqa: E731
                                 st.sampled_from([False] * p + [True]), min_size=n, max_size=n))
    return mk(None), mk(None), mk(9), mk(9)


@given(four_traces(), st.integers(-2, 8))
@settings(max_examples=examples(300))
def test_ctud_matches_reference(tr, pv):
    cu, cd, r, ld = tr
    fb = CTUD(PV=pv)
    got = []
    for a, b, c, d in zip(cu, cd, r, ld):
        fb(CU=a, CD=b, R=c, LD=d)
        got.append((fb.QU, fb.QD, fb.CV))
    assert got == ctud_ref(cu, cd, r, ld, pv)


@given(two_traces())
def test_sr_and_rs_match_reference(tr):
    s, r = tr
    sr, rs = SR(), RS()
    got_sr, got_rs = [], []
    for a, b in zip(s, r):
        got_sr.append(sr(S1=a, R=b))
        got_rs.append(rs(S=a, R1=b))
    assert got_sr == sr_ref(s, r)
    assert got_rs == rs_ref(s, r)


@given(timed_trace())
def test_omitted_inputs_keep_their_last_value(trace):
    """An FB instance's inputs persist between calls, as VAR_INPUT does in ST."""
    ins, nows, pt = trace
    a, b = TON(PT=pt), TON(PT=pt)
    last = None
    for x, now in zip(ins, nows):
        a(IN=x, now=now)
        if x != last:
            b(IN=x, now=now)
        else:
            b(now=now)
        last = x
        assert (a.Q, a.ET) == (b.Q, b.ET)


# -- corner cases -------------------------------------------------------------------------------

def _scans(fb, ins, cycle_ms=10, **kw):
    out = []
    for k, x in enumerate(ins):
        fb(IN=x, now=k * cycle_ms, **kw)
        out.append(fb.Q)
    return out


def test_ton_100ms_rising_at_scan_k_is_true_at_scan_k_plus_10():
    k = 3
    ins = [False] * k + [True] * 20
    q = _scans(TON(PT=100), ins)
    assert q.index(True) == k + 10
    assert all(q[k + 10:])


def test_ton_pt0_is_one_scan_late():
    q = _scans(TON(PT=0), [False, True, True, False, True])
    assert q == [False, False, True, False, False]


def test_ton_resets_when_in_drops():
    t = TON(PT=30)
    q = _scans(t, [True] * 3 + [False] + [True] * 5)
    assert q == [False] * 3 + [False] + [False, False, False, True, True]
    assert t.ET == 30


def test_tp_ignores_retriggers_while_pulsing():
    t = TP(PT=50)
    ins = [True, False, True, False, True, True, True, False, False, True]
    q = _scans(t, ins)
    # the pulse runs from scan 0 to scan 4 (50 ms); the rising edges at 2 and 4 change nothing
    assert q == [True, True, True, True, True, False, False, False, False, True]


def test_tp_pt0_still_pulses_one_scan():
    assert _scans(TP(PT=0), [True, True, False, True]) == [True, False, False, True]


def test_tof_holds_q_for_pt_after_falling_edge():
    q = _scans(TOF(PT=30), [True, False, False, False, False, False])
    assert q == [True, True, True, True, False, False]


def test_f_trig_does_not_pulse_on_first_scan():
    f = F_TRIG()
    assert f(CLK=False) is False
    assert f(CLK=True) is False
    assert f(CLK=False) is True


def test_r_trig_pulses_on_first_scan_if_clk_true():
    assert R_TRIG()(CLK=True) is True


def test_ctu_saturates_at_pv():
    c = CTU(PV=3)
    for _ in range(10):
        c(CU=True)
        c(CU=False)
    assert c.CV == 3 and c.Q
    c(R=True)
    assert c.CV == 0 and not c.Q


def test_ctd_saturates_at_zero():
    c = CTD(PV=2)
    c(LD=True)
    c(LD=False)
    for _ in range(5):
        c(CD=True)
        c(CD=False)
    assert c.CV == 0 and c.Q


def test_ctud_both_edges_at_once_cancel():
    c = CTUD(PV=5)
    c(CU=True, CD=False)
    c(CU=False)
    assert c.CV == 1
    c(CU=True, CD=True)
    assert c.CV == 1
    c(CU=False, CD=False)
    c(CD=True)
    assert c.CV == 0 and c.QD and not c.QU


def test_ctud_reset_beats_load():
    c = CTUD(PV=4)
    c(R=True, LD=True)
    assert c.CV == 0
    c(R=False)
    assert c.CV == 4 and c.QU


def test_sr_set_dominant_rs_reset_dominant():
    assert SR()(S1=True, R=True) is True
    assert RS()(S=True, R1=True) is False


@pytest.mark.parametrize("cls", [TON, TOF, TP])
@pytest.mark.parametrize("bad", [-1, 1.5, "100", True])
def test_timers_refuse_bad_pt(cls, bad):
    with pytest.raises(ValueError, match="PT"):
        cls(PT=bad)
    t = cls(PT=10)
    with pytest.raises(ValueError, match="PT"):
        t(IN=True, PT=bad, now=0)


@pytest.mark.parametrize("cls", [CTU, CTD, CTUD])
@pytest.mark.parametrize("bad", [40000, -40000, 2.0, True])
def test_counters_refuse_bad_pv(cls, bad):
    with pytest.raises(ValueError, match="PV"):
        cls(PV=bad)
    c = cls(PV=3)
    with pytest.raises(ValueError, match="PV"):
        c(PV=bad)


# -- declared initial values, inputs given at a call, the MATIEC STATE encoding -------------------

@pytest.mark.parametrize("cls, declared", [
    (TP, {"IN": False, "PT": 0, "Q": False, "ET": 0, "STATE": 0, "PREV_IN": False,
          "START_TIME": 0}),
    (TON, {"IN": False, "PT": 0, "Q": False, "ET": 0, "STATE": 0, "PREV_IN": False,
           "START_TIME": 0}),
    (TOF, {"IN": False, "PT": 0, "Q": False, "ET": 0, "STATE": 0, "PREV_IN": False,
           "START_TIME": 0}),
    (R_TRIG, {"CLK": False, "Q": False, "M": False}),
    (F_TRIG, {"CLK": False, "Q": False, "M": False}),
    (CTU, {"CU": False, "R": False, "PV": 0, "Q": False, "CV": 0}),
    (CTD, {"CD": False, "LD": False, "PV": 0, "Q": False, "CV": 0}),
    (CTUD, {"CU": False, "CD": False, "R": False, "LD": False, "PV": 0, "QU": False,
            "QD": False, "CV": 0}),
    (SR, {"S1": False, "R": False, "Q1": False}),
    (RS, {"S": False, "R1": False, "Q1": False}),
])
def test_every_fb_starts_at_its_declared_initial_values(cls, declared):
    """Before the first call an instance holds the ST defaults: BOOL FALSE, TIME T#0s, INT 0
    (of their own type: a BOOL is not 0 or None)."""
    fb = cls()
    got = {k: getattr(fb, k) for k in declared}
    assert got == declared
    assert all(type(got[k]) is type(v) for k, v in declared.items())
    for edge in ("CU_T", "CD_T"):
        if hasattr(fb, edge):
            t = getattr(fb, edge)
            assert (t.CLK, t.Q, t.M) == (False, False, False)


@pytest.mark.parametrize("cls", [TP, TON, TOF])
def test_pt_given_at_a_call_is_the_new_preset(cls):
    fb = cls(PT=1000)
    fb(IN=True, PT=30, now=0)
    assert fb.PT == 30
    fb(IN=False if cls is TOF else True, now=10)
    fb(now=40)
    assert fb.ET == 30                      # elapsed to the new preset, not to 1000
    with pytest.raises(ValueError, match="PT must be a non-negative integer"):
        fb(PT=-1, now=50)
    with pytest.raises(ValueError, match="PT must be a non-negative integer"):
        cls(PT=True)


@pytest.mark.parametrize("cls, count", [(CTU, "CU"), (CTD, "CD"), (CTUD, "CU")])
def test_pv_given_at_a_call_is_the_new_preset(cls, count):
    fb = cls(PV=100)
    fb(**{count: False, "PV": 2})
    assert fb.PV == 2
    with pytest.raises(ValueError, match=r"PV must be an INT in -32768\.\.32767"):
        fb(PV=40000)
    with pytest.raises(ValueError, match="PV must be an INT"):
        cls(PV=False)


def test_timer_state_encoding_is_matiecs():
    """STATE (a VAR the ST port keeps): 0 idle, 1 timing, 2 elapsed."""
    for cls, idle_in in ((TP, False), (TON, False)):
        fb = cls(PT=20)
        fb(IN=idle_in, now=0)
        assert fb.STATE == 0
        fb(IN=True, now=10)
        assert fb.STATE == 1 and fb.START_TIME == 10
        fb(IN=True, now=30)
        assert fb.STATE == 2 and fb.ET == 20
        fb(IN=False, now=40)
        assert fb.STATE == 0 and fb.ET == 0 and fb.PREV_IN is False
    fb = TOF(PT=20)
    fb(IN=True, now=0)
    assert fb.STATE == 0 and fb.Q is True and fb.PREV_IN is True
    fb(IN=False, now=10)
    assert fb.STATE == 1 and fb.START_TIME == 10 and fb.Q is True
    fb(IN=False, now=30)
    assert fb.STATE == 2 and fb.ET == 20 and fb.Q is False
    fb(IN=True, now=40)
    assert fb.STATE == 0 and fb.ET == 0 and fb.Q is True


def test_outputs_are_bools():
    """Q of every FB is a BOOL, never a truthy number (the image and the ST port take it as
    BOOL)."""
    for fb, call in ((TP(PT=10), dict(IN=True, now=0)), (TON(PT=0), dict(IN=True, now=0)),
                     (TOF(PT=10), dict(IN=True, now=0)), (CTU(PV=1), dict(CU=True)),
                     (CTD(PV=1), dict(CD=True, LD=True))):
        fb(**call)
        assert type(fb.Q) is bool
    ud = CTUD(PV=1)
    ud(CU=True)
    assert type(ud.QU) is bool and type(ud.QD) is bool
