"""Classifier and scheduler cases at their boundaries, one behaviour a test (added after the
mutation run of docs/testing.md showed no fast test pinned them down)."""

from plc.soybean import (M_HEIGHT, M_HEIGHT_DIAMETER, M_UNOPTIMIZED, AvoidanceScheduler,
                         SoybeanClassifier)
from tests.test_soybean_fbs import Feed


def test_two_records_meet_the_diameter_condition_with_height():
    for model in (M_HEIGHT_DIAMETER, M_UNOPTIMIZED):
        f = Feed(model)
        assert f.run([(1000, 1010)], [(1000, 1010)], 3000) == [1005]      # c = 2
        f = Feed(model)
        assert f.run([(1000, 1000)], [(1000, 1000)], 3000) == []          # c = 1
        f = Feed(model)
        assert f.run([(1000, 1010)], [], 3000) == []                      # no height


def test_the_spacing_window_includes_a_and_b():
    c = SoybeanClassifier(model=M_UNOPTIMIZED, a_cnt=700, b_cnt=1300, skips=0)
    assert c._spacing_from(700, 0) and c._spacing_from(1300, 0)
    assert not c._spacing_from(699, 0) and not c._spacing_from(1301, 0)
    c2 = SoybeanClassifier(model=M_UNOPTIMIZED, a_cnt=700, b_cnt=1300, skips=2)
    assert c2._spacing_from(2000, 0) and c2._spacing_from(3300, 0)   # one and two missed
    assert not c2._spacing_from(2000, 0, skips=0)                    # none bridged if asked


def test_two_plants_decided_in_one_call_are_both_reported():
    """The classifier is called when a run ends; if the belt has moved past both of two
    waiting candidates by its next call, it judges both then and reports both."""
    f = Feed(M_HEIGHT, m_cnt=90)
    c = f.c
    for pos in range(0, 1070, 10):
        on = 1000 <= pos <= 1010 or 1040 <= pos <= 1050
        f.lo(200.0 if on else 300.0, True, pos)
        f.up(200.0 if on else 300.0, True, pos)
        if f.lo.done or f.up.done:
            assert c(pos, f.lo, f.up) == 0        # both still within m: waiting
    assert c.pend_n == 2 and c.plants == 0
    f.lo(300.0, True, 2000)
    f.up(300.0, True, 2000)
    assert c(2000, f.lo, f.up) == 2 and c.n_new == 2
    assert c.new_pos == [1005, 1045] and c.plants == 2


def test_the_scheduler_reports_a_closed_comb_as_false():
    sch = AvoidanceScheduler()
    assert sch(0, [0, 0], 0, 300.0) is False and sch.comb_open is False
    sch(1, [100, 0], 100, 300.0)
    assert sch(0, [0, 0], 100 + 1000 - 200, 300.0) is True and sch.comb_open is True


def test_the_parameter_cross_checks_name_both_parameters_exactly():
    import re

    import pytest

    from plc.soybean_params import ParameterError, SoybeanParams

    SoybeanParams(spacing_a_mm=130, spacing_b_mm=130)            # a = b: a window of one
    SoybeanParams(d_min_mm=120, d_max_mm=121)
    for values, message in (
            (dict(d_min_mm=200, d_max_mm=200),
             "parameter d_min_mm = 200 must be below d_max_mm = 200"),
            (dict(spacing_a_mm=140, spacing_b_mm=130),
             "parameter spacing_a_mm = 140 must not exceed spacing_b_mm = 130"),
            (dict(c_min=4, c_leaf=4), "parameter c_min = 4 must be below c_leaf = 4")):
        with pytest.raises(ParameterError, match=f"^{re.escape(message)}$"):
            SoybeanParams(**values)
