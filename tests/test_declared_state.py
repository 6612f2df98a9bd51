"""Every function block and program of plc/ starts in its declared state: the initial values
of its VAR, VAR_OUTPUT and parameters (the ST port declares them; a wrong one is a different
first scan), each of its declared type (BOOL is not 0, REAL is not INT)."""

import pytest

from plc.boom import BoomLoop, DelayCycle, GuidanceFilter, TravelWindow
from plc.boom_program import BoomProgram
from plc.examples import BlinkCounter
from plc.soybean import AvoidanceScheduler, EncoderSpeed, RecordCounter, SoybeanClassifier
from plc.soybean_program import SoybeanProgram

DECLARED = {
    BlinkCounter: {
        "now": 0, "first_scan": False, "int0": False, "reset_in": False, "lamp": False,
        "blinks_out": 0, "half_ms": 500,
    },
    RecordCounter: {
        "d_min": 120.0, "d_max": 280.0, "n": 9.0, "settle": False, "x": False, "c": 0,
        "done": False, "run_c": 0, "run_first": 0, "run_last": 0, "run_d_mm": 0.0,
        "run_d_ok": True, "d_prev": 0.0, "prev_in": False, "first": 0, "last": 0, "d_near": 0.0,
        "absorbed": False, "held": False, "held_pos": 0, "held_d": 0.0,
    },
    SoybeanClassifier: {
        "model": 4, "m_cnt": 90, "a_cnt": 700, "b_cnt": 1300, "s_cnt": 1000, "skips": 2,
        "c_min": 2, "c_leaf": 4, "stem_min_cnt": 39, "leaf_max_cnt": 130, "n_new": 0,
        "new_pos": [0, 0, 0, 0, 0], "objects": 0, "plants": 0, "rejected": 0, "pend_n": 0,
        "pend_c": [0, 0, 0, 0], "pend_centre": [0, 0, 0, 0], "pend_first": [0, 0, 0, 0],
        "pend_last": [0, 0, 0, 0], "pend_d": [0.0, 0.0, 0.0, 0.0],
        "pend_dok": [True, True, True, True], "up_centre": [0, 0, 0, 0],
        "up_d": [0.0, 0.0, 0.0, 0.0], "up_dok": [True, True, True, True],
        "up_width": [0, 0, 0, 0], "upper_min_cnt": 33, "dz_mm": 9.0,
        "up_valid": [False, False, False, False], "up_i": 0, "has_ref": False, "ref_pos": 0,
        "ref_strong": False, "has_ref2": False, "ref2_pos": 0,
        "recent_pos": [0, 0, 0, 0, 0, 0, 0, 0], "retracted": 0, "retract_pos": [0, 0, 0, 0],
        "n_retract": 0, "dec_why": [0] * 16, "dec_pos": [0] * 16, "dec_c": [0] * 16,
        "dec_width": [0] * 16, "dec_up_width": [0] * 16, "last_why": 0,
    },
    EncoderSpeed: {
        "counts_per_mm": 10.0, "window": 10, "hist_c": [0] * 10, "hist_t": [0] * 10, "i": 0,
        "filled": 0, "mm_per_s": 0.0,
    },
    AvoidanceScheduler: {
        "L_cnt": 1000, "zone_cnt": 200, "margin_cnt": 80, "open_ms": 60, "lag_ms": 5,
        "scan_ms": 10, "counts_per_mm": 10.0, "q_open": [0] * 16, "q_close": [0] * 16,
        "q_plant": [0] * 16, "q_id": [0] * 16, "head": 0, "count": 0, "comb_open": False,
        "overflow": False, "overflows": 0, "served": 0, "cancelled": 0,
    },
    GuidanceFilter: {
        "max_heading_deg": 5.0, "max_offset_cm": 20.0, "hold_ms": 300, "lost_ms": 2000,
        "heading": 0.0, "offset": 0.0, "fresh": False, "holding": False, "lost": True,
        "accepted": 0, "replaced": 0, "skipped": 0, "repeated": 0, "last_counter": 0,
        "have_counter": False, "last_ok_ms": 0, "have_ok": False,
    },
    DelayCycle: {
        "l1_mm": 2000.0, "t_theory": 2116.333251953125, "move_timeout_ms": 3000, "state": 0,
        "latched": 0.0, "move_start": 0, "target": 0.0, "has_target": False, "too_fast": False,
        "cycles": 0, "move_timeouts": 0,
    },
    TravelWindow: {
        "l1_mm": 2000.0, "half_window_mm": 450.0, "vision_lag_ms": 358.0, "lead_ms": 30.0,
        "q_due": [0.0] * 512, "q_target": [0.0] * 512, "head": 0, "count": 0, "target": 0.0,
        "has_target": False, "n": 0, "dropped": 0,
    },
    BoomLoop: {
        "stroke_mm": 500.0, "tolerance_mm": 2.0, "soft_margin_mm": 2.0, "left": False,
        "right": False, "pwm": 0, "state": 0, "at_target": False, "goal": 250.0,
    },
    SoybeanProgram: {
        "now": 0, "first_scan": False, "int0": False, "hc0": 0, "raw_lo": 0, "raw_up": 0,
        "q_comb": False, "q_fault": False, "status": [0] * 13, "int0_ran": False,
        "q_cnt": 0, "faults": 0,
        "fault_events": 0, "hold_active": False, "hold_from": 0, "param_errors": 0,
        "comb_open": False, "lower_stuck": False, "upper_stuck": False, "overflows_seen": 0,
        "counts_per_mm": 10.0, "slope": 0.00723899994045496, "intercept": 80.05000305175781,
        "stuck_cnt": 450, "hold_cnt": 1500, "wire_break_raw": 4976, "sensor_ms": 4,
        "adaptive": False,
    },
    BoomProgram: {
        "now": 0, "first_scan": False, "int0": False, "hc1": 0, "hc2": 0, "limit_left": False,
        "limit_right": False, "g_heading": 0, "g_offset": 0, "g_counter": 0, "g_valid": False,
        "g_new": False, "q_pwm": False, "q_left": False, "q_right": False, "status": [0] * 9,
        "travel0": 0, "have_travel0": False, "faults": 0, "moving": False, "param_errors": 0,
        "target_mm": 250.0, "improved": False, "boom_cpm": 4.0, "wheel_cpm": 1.0,
        "mid_mm": 250.0, "lo_mm": 2.0, "hi_mm": 498.0, "tol_mm": 2.0,
    },
}


def _same(got, want):
    if isinstance(want, list):
        return isinstance(got, list) and len(got) == len(want) and all(
            _same(g, w) for g, w in zip(got, want))
    return type(got) is type(want) and (got == want or (want != want and got != got))


@pytest.mark.parametrize("cls", list(DECLARED), ids=lambda c: c.__name__)
def test_declared_initial_state(cls):
    obj = cls()
    wrong = {k: getattr(obj, k) for k, v in DECLARED[cls].items()
             if not _same(getattr(obj, k), v)}
    assert wrong == {}


def _kind(v):
    if isinstance(v, list):
        return ("ARRAY", len(v), tuple(sorted({type(x).__name__ for x in v})))
    return type(v).__name__


@pytest.mark.parametrize("table, k", [("classifier", k) for k in range(12)] +
                         [("soybean", k) for k in range(6)] + [("boom", k) for k in range(4)])
def test_every_declared_variable_keeps_its_type_through_a_run(table, k):
    """Through the decision tables' scenarios (faults, parameter writes, every model and
    controller), every declared variable of every FB keeps its declared IEC type: a BOOL is
    TRUE or FALSE (never None or 0), an INT/DINT stays whole, a REAL stays REAL, an ARRAY
    keeps its length. The ST port and the Modbus image read them as declared."""
    from tests import decision_tables as dt

    want = {cls: {name: _kind(v) for name, v in fields.items()}
            for cls, fields in DECLARED.items()}
    wrong = {}

    def watch(i, *fbs):
        if i % 5:
            return
        for fb in fbs:
            for name, kind in want[type(fb)].items():
                got = _kind(getattr(fb, name))
                if got != kind and (type(fb).__name__, name) not in wrong:
                    wrong[(type(fb).__name__, name)] = f"{got} at call {i}, declared {kind}"

    make, run = dt.RUNNERS[table]
    run(make(k), watch=watch)
    assert wrong == {}


def _holds(t, v) -> bool:
    """v is a value of IEC type t as the Python holds it."""
    from plc.decl import Array, IecType
    if isinstance(t, Array):
        return isinstance(v, list) and len(v) == t.size and all(_holds(t.elem, x) for x in v)
    if isinstance(t, IecType):
        if t.kind == "bool":
            return type(v) is bool
        if t.kind == "real":
            return type(v) is float
        return type(v) is int
    return isinstance(v, t)


@pytest.mark.parametrize("cls", list(DECLARED), ids=lambda c: c.__name__)
def test_every_variable_holds_its_declared_type_from_the_start(cls):
    """The declarations of plc/decl.py (which the ST export reads) match what a default
    instance holds: every declared variable exists, of its declared type; every stored one is
    declared (nothing the ST would lose)."""
    from plc import decl
    obj = cls()
    d = decl.declared(cls)
    body = cls.__dict__.get("body") or cls.__dict__.get("__call__")
    import inspect
    passed = set(list(inspect.signature(body).parameters)[1:])
    wrong = {n: type(getattr(obj, n, None)).__name__ for n, (sec, t) in d.items()
             if not (sec == "VAR_INPUT" and n in passed) and not _holds(t, getattr(obj, n, None))}
    assert wrong == {}
    slots = set(getattr(cls, "__slots__", ()))
    assert slots <= set(d) | {"_io"}, slots - set(d)
