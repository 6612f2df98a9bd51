"""Classifier and scheduler cases at their boundaries, one behaviour a test (added after the
mutation run of docs/testing.md showed no fast test pinned them down)."""

import pytest

from plc.soybean import (WHY_BORROWED, WHY_HEIGHT, WHY_OFF_GRID, WHY_PLANT, WHY_RETRACT,
                         WHY_SPACING, WHY_THINNER, WHY_TOO_CLOSE, spacing_fits, M_HEIGHT, M_HEIGHT_DIAMETER, M_UNOPTIMIZED, AvoidanceScheduler,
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
    assert spacing_fits(700, 700, 1300, 1000, 0) and spacing_fits(1300, 700, 1300, 1000, 0)
    assert not spacing_fits(699, 700, 1300, 1000, 0)
    assert not spacing_fits(1301, 700, 1300, 1000, 0)
    assert spacing_fits(2000, 700, 1300, 1000, 2) and spacing_fits(3300, 700, 1300, 1000, 2)
    assert not spacing_fits(2000, 700, 1300, 1000, 0)                 # none bridged if asked
    assert not spacing_fits(3301, 700, 1300, 1000, 2)                 # three missed: too many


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
    assert c.new_pos[:2] == [1005, 1045] and c.plants == 2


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


# -- the adaptive model (ours), fed at the sensor's rate ------------------------------------------

class AFeed:
    """A classifier (the adaptive model unless told) behind two record counters (settling ones
    for the adaptive model), called every sensor sample ``q`` counts of travel apart: runs as
    (first, last, distance mm). ``q_cnt``: what the call is told of q (default q; ``"omit"``
    leaves the argument out). ``calls``: every call's (pos, return value, n_new)."""

    def __init__(self, q=10, model=None, q_cnt=None, **kw):
        from plc.soybean import M_ADAPTIVE, RecordCounter
        model = M_ADAPTIVE if model is None else model
        self.c = SoybeanClassifier(model=model, **kw)
        self.q = q
        self.q_cnt = q if q_cnt is None else q_cnt
        settle = model == M_ADAPTIVE
        self.lo, self.up = RecordCounter(settle=settle), RecordCounter(settle=settle)
        self.plants, self.retracted, self.calls, self.spans = [], [], [], []

    @staticmethod
    def _d(runs, pos):
        return next((d for a, b, d in runs if a <= pos <= b), 300.0)

    def run(self, lower, upper, end):
        c = self.c
        for pos in range(0, end + 1, self.q):
            self.lo(self._d(lower, pos), True, pos)
            self.up(self._d(upper, pos), True, pos)
            n = (c(pos, self.lo, self.up, True) if self.q_cnt == "omit" else
                 c(pos, self.lo, self.up, True, self.q_cnt))
            self.calls.append((pos, n, c.n_new))
            self.plants += c.new_pos[:c.n_new]
            self.spans += list(zip(c.new_early[:c.n_new], c.new_late[:c.n_new]))
            if c.n_retract:
                self.retracted.append((pos, c.n_retract, c.retract_pos[c.retracted & 3]))
        return self.plants


def test_adaptive_a_leaf_wide_run_places_the_plant_where_the_upper_beam_saw_the_stem():
    """... and its comb window covers the run as well: the stem crosses the lower beam
    somewhere in it (new_early / new_late from the upper detection to the run's ends); a
    stem-wide run's plant has no span."""
    f = AFeed()
    assert f.run([(1000, 1200, 200.0)], [(1130, 1170, 200.0)], 3000) == [1150]
    assert f.spans == [(150, 50)]
    f = AFeed()                                         # the stem ahead of the whole leaf
    assert f.run([(1000, 1200, 200.0)], [(1200, 1240, 200.0)], 3000) == [1220]
    assert f.spans == [(220, 0)]
    f = AFeed()                                         # a stem-wide run: its own centre
    assert f.run([(1000, 1040, 200.0)], [(1010, 1050, 200.0)], 3000) == [1020]
    assert f.spans == [(0, 0)]


@pytest.mark.parametrize("lower, plants, spans", [
    # one record of the stem between two runs of its leaf 30 mm behind it: one leaf-wide run,
    # the plant at the stem's upper run, its window over the whole leaf
    ([(1000, 1070, 230.0), (1080, 1080, 200.0), (1090, 1170, 230.0)], [1090], [(90, 80)]),
    # the second run 15 mm deeper than the first: two objects, neither a leaf, neither at the
    # upper run's depth
    ([(1000, 1070, 230.0), (1080, 1080, 200.0), (1090, 1170, 245.0)], [], []),
    # a stem crossed by four records makes a run of its own: the stem is the plant
    ([(1000, 1050, 230.0), (1060, 1090, 200.0), (1100, 1170, 230.0)], [1075], [(0, 0)]),
    # one record apart but together no wider than a leaf: left as they are
    ([(1000, 1040, 230.0), (1050, 1050, 200.0), (1060, 1100, 230.0)], [], []),
])
def test_adaptive_a_leaf_split_by_the_stem_in_front_of_it_is_one_leaf(lower, plants, spans):
    """At speed a stem crossing the lower beam in front of its own leaf can leave one record
    (too short for a run): the leaf is seen as two runs either side, each narrower than a
    leaf, at the leaf's depth, not the stem's (seed 727 at 0.8 m/s). Two runs at one depth a
    record apart and together wider than a leaf are one candidate, a leaf."""
    f = AFeed()
    assert f.run(lower, [(1070, 1110, 200.0)], 3000) == plants
    assert f.spans == spans


@pytest.mark.parametrize("stem_min, plant", [(40, True), (41, False)])
def test_adaptive_a_run_thinner_than_the_stem_less_one_sample_is_not_a_plant(stem_min, plant):
    """D = v t: a run of first-to-last 20 counts sampled every 10 is 30 wide, known to 10: it
    is surely thinner than a stem only if 30 + 10 < stem_min."""
    f = AFeed(stem_min_cnt=stem_min)
    assert f.run([(1000, 1020, 200.0)], [(990, 1050, 200.0)], 3000) == ([1010] if plant else [])


@pytest.mark.parametrize("upper_min, plant", [(30, True), (31, False)])
def test_adaptive_a_stalk_thinner_than_a_stem_at_the_upper_beam_is_a_weed(upper_min, plant):
    f = AFeed()
    f.c.upper_min_cnt = upper_min                       # upper width 10 + 2 samples = 30
    assert f.run([(1000, 1040, 200.0)], [(1010, 1020, 200.0)], 3000) == (
        [1020] if plant else [])


@pytest.mark.parametrize("d_upper, plant", [(209.0, True), (191.0, True), (209.5, False),
                                            (190.0, False)])
def test_adaptive_both_beams_must_see_the_object_at_the_same_distance(d_upper, plant):
    """The height condition of the adaptive model also asks the two distances to agree within
    dz (9 mm): an upper detection 10 mm nearer is another object (a weed's leaf)."""
    f = AFeed()
    assert f.run([(1000, 1040, 200.0)], [(1000, 1040, d_upper)], 3000) == (
        [1020] if plant else [])


def test_adaptive_the_widest_upper_run_within_m_vouches_not_the_nearest():
    """A stray upper point right above the candidate must not stand in for the stem's own
    (wider) upper run further off: chosen, it would make the candidate a thin weed."""
    f = AFeed()
    assert f.run([(1000, 1040, 200.0)], [(1020, 1020, 200.0), (1060, 1100, 200.0)],
                 3000) == [1020]


def _stem(x):
    return (x - 20, x + 20, 200.0)


def test_adaptive_a_weed_just_ahead_of_a_plant_on_the_grid_is_withdrawn():
    """Plants at 1000 and 2000, a stem-like weed at 2700 (in the window after 2000), the next
    plant at 3000: 3000 continues the grid of 2000 better than 2700 does, so both open the
    comb and 2700 is withdrawn (its window cancelled if it has not opened)."""
    xs = [1000, 2000, 2700, 3000]
    f = AFeed()
    assert f.run([_stem(x) for x in xs], [_stem(x) for x in xs], 5000) == xs
    assert [(n, r) for _, n, r in f.retracted] == [(1, 2700)]
    assert f.c.retracted == 1 and f.c.ref_pos == 3000


def test_adaptive_too_close_to_a_plant_with_spacing_evidence_is_a_weed():
    xs = [1000, 2000, 2300]
    f = AFeed()
    assert f.run([_stem(x) for x in xs], [_stem(x) for x in xs], 4000) == [1000, 2000]
    assert f.retracted == [] and f.c.rejected == 1


def test_adaptive_too_close_to_a_first_guess_keeps_both():
    """The first plant has no spacing evidence: an object 30 mm after it may be the real one,
    so both open the comb (a weed let through beats a seedling cut)."""
    xs = [1000, 1300]
    f = AFeed()
    assert f.run([_stem(x) for x in xs], [_stem(x) for x in xs], 3000) == xs
    assert f.retracted == []


def test_adaptive_a_chain_lost_for_longer_than_its_windows_starts_again():
    """After b + skips * s + m with no plant the spacing chain is lost: the next object is a
    first plant again, not refused for its distance to the last one."""
    xs = [1000, 6500]            # 550 mm: beyond 130 + 2 * 100 mm and m
    f = AFeed()
    assert f.run([_stem(x) for x in xs], [_stem(x) for x in xs], 8000) == xs
    assert f.c.rejected == 0


def test_adaptive_the_widest_upper_run_wins_whichever_was_seen_first():
    """The stem's own upper run seen first, a stray upper point after it: the stem's still
    vouches (the choice is by width, not by the order of the detection slots)."""
    f = AFeed()
    assert f.run([(1000, 1040, 200.0)], [(980, 1020, 200.0), (1060, 1060, 200.0)],
                 3000) == [1020]


def test_adaptive_of_equally_wide_upper_runs_over_a_leaf_the_first_seen_places_the_plant():
    """A tie is broken by the order the upper runs were seen (also when earlier detections
    have moved the ring of detection slots on)."""
    f = AFeed()
    upper = [(200, 240, 200.0), (1040, 1080, 200.0), (1200, 1240, 200.0)]
    assert f.run([(1000, 1300, 200.0)], upper, 4000) == [1060]


def test_adaptive_a_tie_between_the_two_grids_keeps_the_previous_plant():
    """2300 is 600 from 1700 (too close) and both 1700 and 2300 are 300 off the grid of
    1000: no evidence that 1700 was the weed, so 1700 stays and 2300 is refused."""
    xs = [0, 1000, 1700, 2300]
    f = AFeed()
    assert f.run([_stem(x + 500) for x in xs], [_stem(x + 500) for x in xs], 5000) == [
        500, 1500, 2200]
    assert f.retracted == [] and f.c.rejected == 1


def test_adaptive_every_withdrawal_is_counted_and_kept_in_its_slot():
    xs = [1000, 2000, 2700, 3000, 4000, 4700, 5000]
    f = AFeed()
    assert f.run([_stem(x) for x in xs], [_stem(x) for x in xs], 7000) == xs
    assert [(n, r) for _, n, r in f.retracted] == [(1, 2700), (1, 4700)]
    assert f.c.retracted == 2 and f.c.retract_pos[1] == 2700 and f.c.retract_pos[2] == 4700


def test_adaptive_a_plant_decided_and_withdrawn_in_one_call_is_never_reported():
    """A stem-like run at 1000 and, 8 mm behind it, another under one long upper run (1040 to
    1260, centre 1150): both wait for the upper run to end and are decided in the same call;
    the second is nearer to the upper run, so it withdraws the first. The first was never
    queued: it comes off new_pos (reported with a withdrawal after it, the program queued it
    after the cancel had found nothing, and its comb window opened for the weed), and it is
    counted among the rejected, not the plants: the plant that withdrew it takes its place in
    recent_pos (counted a plant, a host following recent_pos recorded a plant that no window
    was queued for and no withdrawal named; hypothesis found it through the bench)."""
    f = AFeed(m_cnt=150)
    lower = [_stem(1000), (1060, 1100, 200.0)]
    upper = [(1040, 1260, 200.0)]
    assert f.run(lower, upper, 3000) == [1080]
    assert f.retracted == [] and f.c.n_retract == 0
    assert [(p, n) for p, n, _ in f.calls if n] == [(1270, 1)]       # one call decided both
    assert f.c.objects == 2 and bool(f.c.dec_why[2] & WHY_RETRACT)
    assert f.c.plants == 1 and f.c.rejected == 1 and f.c.recent_pos[1] == 1080


def test_adaptive_called_without_q_takes_no_sensor_period_off():
    """q_cnt defaults to 0: a run of first-to-last 20 counts is then 20 wide, under 21."""
    f = AFeed(q_cnt="omit", stem_min_cnt=21)
    assert f.run([(1000, 1020, 200.0)], [(990, 1050, 200.0)], 3000) == []
    f = AFeed(q_cnt="omit", stem_min_cnt=20)
    assert f.run([(1000, 1020, 200.0)], [(990, 1050, 200.0)], 3000) == [1010]


def test_adaptive_with_m_0_an_upper_detection_inside_a_leaf_still_matches():
    f = AFeed(q_cnt=0, m_cnt=0)
    assert f.run([(1000, 1300, 200.0)], [(1100, 1140, 200.0)], 4000) == [1120]


def test_adaptive_the_chain_holds_until_strictly_past_its_last_window():
    """The chain from 1000 is lost only when the belt is more than b + skips*s + m = 3400
    past it: a plant decided at exactly that point (4290, decided at 4400) is still in the
    chain, so an object 300 after it is too close to a plant with spacing evidence."""
    xs = [1000, 4290, 4590]
    f = AFeed()
    assert f.run([_stem(x) for x in xs], [_stem(x) for x in xs], 6000) == [1000, 4290]
    assert f.c.rejected == 1
    assert (4400, 1, 1) in f.calls                    # 4290 decided at 4400


def test_a_full_queue_forces_out_the_oldest_candidate_with_its_height():
    """Four candidates wait while an upper run is in progress; a fifth run ends: the oldest
    is judged then and there, with the upper detection it has (height)."""
    f = AFeed(model=M_HEIGHT)
    lower = [(1000, 1000, 200.0), (1030, 1030, 200.0), (1060, 1060, 200.0),
             (1090, 1090, 200.0), (1120, 1120, 200.0)]
    upper = [(990, 1000, 200.0), (1020, 1500, 200.0)]
    f.run(lower, upper, 1140)
    assert f.plants == [1000]
    assert (1130, 1, 1) in f.calls                    # the fifth run ended at 1130


def test_candidates_behind_a_waiting_one_are_all_judged_in_the_call_that_releases_it():
    """height+diameter: 1005 waits for the upper run in progress; 1100 (one record: too thin)
    and 1155 queue behind it. When the upper run ends (1310) all three are judged in that
    call: 1155 is a plant then, not one call later."""
    f = AFeed(model=M_HEIGHT_DIAMETER)
    lower = [(1000, 1010, 200.0), (1100, 1100, 200.0), (1150, 1160, 200.0)]
    f.run(lower, [(990, 1300, 200.0)], 2000)
    assert f.plants == [1155]
    assert (1310, 1, 1) in f.calls


def test_the_call_returns_the_plants_it_decided_even_when_the_next_one_waits():
    """1005 waits for the lower run in progress from 1060; when it ends (1410) 1005 is decided
    (a plant) and 1035 must then wait for the upper run in progress near it: the call still
    returns 1."""
    f = AFeed(model=M_HEIGHT)
    lower = [(1000, 1010, 200.0), (1030, 1040, 200.0), (1060, 1400, 200.0)]
    upper = [(1000, 1010, 200.0), (1100, 1600, 200.0)]
    f.run(lower, upper, 1420)
    assert f.plants == [1005]
    assert all(n == n_new for _, n, n_new in f.calls)
    assert (1410, 1, 1) in f.calls


@pytest.mark.parametrize("b_upper, kept", [((1280, 1310), False), ((1280, 1320), True)])
def test_adaptive_too_close_to_a_first_guess_and_a_sample_thinner_above_is_the_weed(b_upper,
                                                                                    kept):
    """1300 is too close to the first guess 1000; its upper run is 30 counts first to last
    against 1000's 40: one sample (q = 10) thinner at the upper beam, where a weed's stalk
    never gives as many samples as a stem, so it is the weed (an upper run as wide as 1000's
    keeps both)."""
    f = AFeed()
    lower = [_stem(1000), _stem(1300)]
    upper = [(980, 1020, 200.0), (*b_upper, 200.0)]
    assert f.run(lower, upper, 3000) == ([1000, 1300] if kept else [1000])
    assert f.retracted == [] and f.c.rejected == (0 if kept else 1)
    assert bool(f.c.dec_why[2] & WHY_THINNER) is not kept


@pytest.mark.parametrize("a_upper, withdrawn", [((990, 1020), True), ((980, 1020), False)])
def test_adaptive_a_first_guess_a_sample_thinner_above_than_the_next_is_withdrawn(a_upper,
                                                                                  withdrawn):
    """The first guess 1000 (upper run 30 first to last) and, too close to it, 1300 (40): the
    guess was the weed; it is withdrawn (40 against 40: no evidence, both stay)."""
    f = AFeed()
    lower = [_stem(1000), _stem(1300)]
    upper = [(*a_upper, 200.0), (1280, 1320, 200.0)]
    assert f.run(lower, upper, 3000) == [1000, 1300]
    assert [r[1:] for r in f.retracted] == ([(1, 1000)] if withdrawn else [])
    assert f.c.retracted == (1 if withdrawn else 0)
    assert f.c.ref_up_w == 40


@pytest.mark.parametrize("gap, b_upper, kept", [
    (1350, (2330, 2370), True),      # 135 mm: past b, as wide above as 1000: a plant
    (1350, (2330, 2360), False),     # a sample thinner above: the weed
    (1650, (2630, 2670), True),      # 165 mm: below a + s, still off the grid
    (1750, (2730, 2770), True),      # 175 mm: in the window after a missed plant (on the grid)
])
def test_adaptive_off_the_grid_a_stem_as_wide_above_as_the_last_plant_is_a_plant(gap, b_upper,
                                                                                 kept):
    """A stem both beams confirm, farther than b from the plant 1000 and short of the next
    window (a + s): a planting error past b. It is a plant unless a sample thinner at the upper
    beam than 1000 (then it is the weed); on the grid the spacing condition decides as before."""
    f = AFeed()
    x = 1000 + gap
    lower = [_stem(1000), _stem(x)]
    upper = [(980, 1020, 200.0), (*b_upper, 200.0)]
    assert f.run(lower, upper, 4000) == ([1000, x] if kept else [1000])
    off = 1300 < gap < 1700
    assert bool(f.c.dec_why[2] & WHY_OFF_GRID) is off
    assert bool(f.c.dec_why[2] & WHY_THINNER) is (not kept)


def _withdrawn_in_its_call(f):
    """The first two decisions: a plant, then one that withdrew it in the same call (so the
    first was never reported in new_pos nor counted a plant: it went over to the rejected)."""
    return (bool(f.c.dec_why[1] & WHY_PLANT) and bool(f.c.dec_why[2] & WHY_RETRACT) and
            not f.retracted and f.c.rejected >= 1)


@pytest.mark.parametrize("upper_at, plants, withdrawn", [
    (1010, [1000], False),          # the stem first, a short weed 8 mm after it
    (1075, [1080], True),           # a short weed 8 mm before the stem: the stem takes over
])
def test_adaptive_one_upper_run_vouches_for_one_stem(upper_at, plants, withdrawn):
    """Two lower runs 8 mm apart and one upper run (a short weed beside a stem has none of
    its own): the upper run that vouched for the first plant cannot make a second one; the
    lower run nearer to it is the stem, and if that is the newcomer the first is withdrawn.
    The newcomer's run has ended when the first is decided, and it shares the first one's
    upper run: it is judged in the same call (before m of travel past its centre), so the
    first is withdrawn before its comb window is ever queued."""
    f = AFeed()
    lower = [_stem(1000), (1060, 1100, 200.0)]
    upper = [(upper_at - 20, upper_at + 20, 200.0)]
    assert f.run(lower, upper, 3000) == plants
    assert _withdrawn_in_its_call(f) is withdrawn
    assert f.retracted == []
    assert bool(f.c.dec_why[2] & WHY_BORROWED)
    # both in the call that decided the first: the first call past m beyond its centre
    assert f.c.objects == 2
    assert [p for p, n, _ in f.calls if n] == [1110]


def test_adaptive_a_borrowing_newcomer_seen_after_the_plant_was_decided_withdraws_it_later():
    """The newcomer's run begins after the first plant was decided (m past its centre, the
    upper run ended, nothing in progress): it is judged as soon as its run has ended (a trial,
    1180, not m past its centre, 1260), borrows the upper run (70 counts from it against the
    plant's 80) and withdraws the plant of the earlier call through n_retract (its window, if
    not open yet, is then cancelled)."""
    f = AFeed()
    lower = [_stem(1000), (1130, 1170, 200.0)]
    upper = [(1060, 1100, 200.0)]
    assert f.run(lower, upper, 3000) == [1000, 1150]
    assert f.retracted == [(1180, 1, 1000)]
    assert f.c.dec_why[2] & WHY_BORROWED and f.c.dec_why[2] & WHY_RETRACT
    assert f.c.plants == 2 and f.c.retracted == 1


def test_adaptive_a_newcomer_judged_early_is_kept_only_as_a_withdrawal():
    """The newcomer (8 mm behind the plant at 1000) under the plant's upper run but farther
    from it: judged early it would be rejected, and that verdict is not kept. It waits for m
    past its centre, meanwhile its own upper run comes (1150..1190, a sample wider than the
    plant's): then it is a plant too close to the previous one and wider above, and withdraws
    it in a later call."""
    f = AFeed()
    lower = [_stem(1000), (1060, 1100, 200.0)]
    upper = [(990, 1010, 200.0), (1150, 1190, 200.0)]
    assert f.run(lower, upper, 3000) == [1000, 1080]
    assert [r[1:] for r in f.retracted] == [(1, 1000)]
    assert f.c.objects == 2 and not f.c.dec_why[2] & WHY_BORROWED


def test_adaptive_a_newcomer_under_an_upper_run_of_its_own_is_judged_early_too():
    """Any upper run within m lets a newcomer behind a plant be judged early (a trial): the
    plant at 1000 is decided when the upper run 1090..1130 (out of its reach m, the newcomer's
    own, two samples wider) has ended, and in that same call the newcomer, wider above and too
    close, is a plant and withdraws it, so the plant is never reported (until session 26 the
    newcomer waited for m past its centre and withdrew the plant in a later call, 1190)."""
    f = AFeed()
    lower = [_stem(1000), (1060, 1100, 200.0)]
    upper = [(990, 1010, 200.0), (1090, 1130, 200.0)]
    assert f.run(lower, upper, 3000) == [1080]
    assert _withdrawn_in_its_call(f) and f.retracted == []
    assert [p for p, n, _ in f.calls if n] == [1140]


@pytest.mark.parametrize("real_upper, plants, withdrawn", [
    ((3060, 3100), [1000, 2000, 3080], True),     # 40 wide against 20: the stem
    ((3070, 3090), [1000, 2000, 2950], False),    # as thin as the guess: no evidence
])
def test_adaptive_a_newcomer_a_sample_wider_above_replaces_a_plant_that_fitted_the_grid(
        real_upper, plants, withdrawn):
    """Plants at 1000 and 2000; a stem-like weed at 2950 fits the grid best (a strong plant);
    the real plant at 3080 is too close to it and fits the grid worse, but its upper run is a
    sample wider than the weed's: it is the stem, and the weed is withdrawn. The weed is
    decided when the plant's lower run (begun within 2m of it) has ended, and the plant,
    judged early in that call, withdraws it there: the weed is never reported."""
    f = AFeed()
    lower = [_stem(1000), _stem(2000), _stem(2950), _stem(3080)]
    upper = [(980, 1020, 200.0), (1980, 2020, 200.0), (2940, 2960, 200.0), (*real_upper, 200.0)]
    assert f.run(lower, upper, 5000) == plants
    assert f.retracted == [] and f.c.objects == 4 and f.c.rejected == 1
    assert bool(f.c.dec_why[4] & WHY_RETRACT) is withdrawn


def test_adaptive_the_stem_behind_its_leaf_takes_over_from_the_leaf_decision():
    """A leaf 30 mm wide (lower run 700..1000) just ahead of its stem (1030..1070), one upper
    run at 1070 (the stem leans): the leaf decision is placed at the upper run; the stem's own
    lower run borrows that upper run and, measured from the leaf run's centre (850), is nearer
    to it: it is the plant, placed at the stem, and the leaf decision is withdrawn (seed 82)."""
    f = AFeed()
    lower = [(700, 1000, 200.0), (1030, 1070, 200.0)]
    upper = [(1050, 1090, 200.0)]
    assert f.run(lower, upper, 3000) == [1050]
    assert f.c.dec_pos[1] == 1070 and _withdrawn_in_its_call(f)
    assert bool(f.c.dec_why[2] & WHY_BORROWED)


@pytest.mark.parametrize("depth, plants, withdrawn", [
    (200.0, [1080], True),    # at the stem's depth: the lower run nearer along the row
    (212.0, [1000], False),   # 12 mm deeper (a leaf hanging behind the stem): not it
])
def test_adaptive_of_two_lower_runs_one_upper_run_vouches_for_the_one_nearer_in_space(
        depth, plants, withdrawn):
    """A stem at 1000 and, 8 mm behind it, a lower run that shares its one upper run (at
    1060): along the row the second run is nearer (2 mm against 6); when the beams' distances
    are known, nearness counts in depth too, and a run 12 mm deeper than the upper run (a leaf
    behind the stem, seed 21 with the integrating module) is farther from it than the stem at
    its own depth: the stem stays the plant."""
    f = AFeed()
    f.c.dz_mm = 15.0                     # the program's lean tolerance between the beams
    lower = [_stem(1000), (1060, 1100, depth)]
    upper = [(1040, 1080, 200.0)]
    assert f.run(lower, upper, 3000) == plants
    assert _withdrawn_in_its_call(f) is withdrawn
    assert bool(f.c.dec_why[2] & WHY_BORROWED)


# -- the borrowed-upper-run rule in space, at its edges (the mutation run of session 17) -------

def _borrowed(lower, upper, q=10, cpm=None):
    f = AFeed(q=q)
    f.c.dz_mm = 15.0
    if cpm is not None:
        f.c.counts_per_mm = cpm
    plants = f.run(lower, upper, 3000)
    return f, plants, [r[2] for r in f.retracted]


def test_adaptive_with_the_newcomers_depth_unknown_along_the_row_decides():
    """At 2 mm a sample a two-sample run's distance is not known (a settling record may be
    in it): of the two lower runs under one upper run, the nearer along the row is the stem,
    whatever depth the unknown distance reads; with it known (three samples), 12 mm deeper
    is farther."""
    upper = [(1040, 1080, 200.0)]
    # (a short weed behind them, its distance known, waits in the queue meanwhile)
    weed = (1110, 1170, 150.0)
    f, plants, withdrawn = _borrowed([_stem(1000), (1060, 1080, 212.0), weed], upper, q=20)
    assert plants == [1070] and _withdrawn_in_its_call(f)
    f, plants, withdrawn = _borrowed([_stem(1000), (1060, 1100, 212.0), weed], upper, q=20)
    assert plants == [1000] and withdrawn == []


def test_adaptive_two_lower_runs_as_near_in_space_keep_the_previous_plant():
    """A tie (6 mm either side of the upper run, both at its depth) is no evidence against
    the plant already decided: it stays, the newcomer is not a plant."""
    f, plants, withdrawn = _borrowed([_stem(1000), (1100, 1140, 200.0)], [(1040, 1080, 200.0)])
    assert plants == [1000] and withdrawn == []
    assert f.c.dec_why[2] & WHY_BORROWED and not f.c.dec_why[2] & WHY_PLANT


def test_adaptive_the_previous_plants_own_depth_counts_too():
    """The previous plant's lower run 12 mm off the upper run in depth, 3 mm along the row;
    the newcomer at the upper run's depth, 4 mm along: 4 mm is nearer in space than
    sqrt(3^2 + 12^2) mm, so the newcomer is the stem and the previous one is withdrawn."""
    f, plants, withdrawn = _borrowed([(980, 1020, 212.0), (1050, 1090, 200.0),
                                      (1110, 1150, 150.0)],      # a short weed waits behind
                                     [(1010, 1050, 200.0)])
    assert plants == [1070] and _withdrawn_in_its_call(f)


def test_adaptive_without_the_encoder_scale_the_depth_rule_waits():
    """counts_per_mm 0 (not known yet): no distance along the row in mm to weigh against
    depth, so along the row decides (and nothing divides by zero)."""
    f, plants, withdrawn = _borrowed([_stem(1000), (1060, 1100, 212.0)], [(1040, 1080, 200.0)],
                                     cpm=0.0)
    assert plants == [1080] and _withdrawn_in_its_call(f)


def test_adaptive_the_decision_word_names_every_condition_of_a_borrowed_stem():
    f, plants, withdrawn = _borrowed([_stem(1000), (1060, 1100, 200.0)], [(1040, 1080, 200.0)])
    why = f.c.dec_why[2]
    assert 0 <= why < 2 * WHY_BORROWED                  # a word of the WHY_* bits, no more
    for bit in (WHY_HEIGHT, WHY_TOO_CLOSE, WHY_BORROWED, WHY_PLANT, WHY_RETRACT):
        assert why & bit, (bit, why)


@pytest.mark.parametrize("q, gap, too_close", [(10, 700, False), (10, 699, True),
                                                (20, 700, False), (20, 699, True),
                                                (0, 700, False), (0, 699, True)])
def test_adaptive_too_close_is_strictly_closer_than_a(q, gap, too_close):
    """a = 70 mm is inside the spacing window: a plant exactly a after the previous one is in
    the window, not too close; a count less is too close, whatever the sensor period q (the
    windows reach q beyond b, not below a)."""
    f = AFeed(q=q or 10, q_cnt=q)
    lower = [_stem(1000), _stem(1000 + gap)]
    upper = [(980, 1020, 200.0), (980 + gap, 1020 + gap, 200.0)]
    f.run(lower, upper, 4000)
    assert bool(f.c.dec_why[2] & WHY_TOO_CLOSE) is too_close
    assert bool(f.c.dec_why[2] & WHY_SPACING) is (not too_close)


@pytest.mark.parametrize("gap, spacing", [(1300, True), (1310, True), (1311, False),
                                          (1710, True), (1699, False), (2310, True),
                                          (2311, False)])
def test_adaptive_the_spacing_windows_reach_one_sensor_period_beyond_b(gap, spacing):
    """Two run centres are each known to half a sensor period of travel q (here 1 mm), their
    distance to q: formula (9)'s windows [a, b + q] and [a + s, b + s + q], for a stem a
    sample thinner above than the plant before (kept only on the grid)."""
    f = AFeed()
    lower = [_stem(1000), _stem(1000 + gap)]
    upper = [(980, 1020, 200.0), (980 + gap, 1010 + gap, 200.0)]
    plants = f.run(lower, upper, 5000)
    assert bool(f.c.dec_why[2] & WHY_SPACING) is spacing
    assert plants == ([1000, 1000 + gap] if spacing else [1000])


@pytest.mark.parametrize("gap, plants", [(699, 1), (700, 2), (1300, 2), (1301, 1)])
def test_the_paper_models_spacing_window_is_a_to_b_exactly(gap, plants):
    """The paper's model keeps formula (9) as it is: no widening by the sensor period, which
    the program passes to every model (here 20 counts)."""
    runs = [(1000, 1010), (1000 + gap, 1010 + gap)]
    assert len(Feed(M_UNOPTIMIZED).run(runs, runs, 2500, step=1, q_cnt=20)) == plants


def test_a_forced_decision_says_so_beside_what_held():
    from plc.soybean import WHY_FORCED, WHY_HEIGHT
    f = AFeed(model=M_HEIGHT)
    lower = [(1000, 1000, 200.0), (1030, 1030, 200.0), (1060, 1060, 200.0),
             (1090, 1090, 200.0), (1120, 1120, 200.0)]
    f.run(lower, [(990, 1000, 200.0), (1020, 1500, 200.0)], 1140)
    why = f.c.dec_why[1]
    assert why & WHY_FORCED and why & WHY_HEIGHT and why & WHY_PLANT
    assert 0 <= why < 2 * WHY_BORROWED


def test_each_decision_records_its_own_runs_width():
    """The decision ring's width is the judged run's (last - first), not its neighbour's in
    the queue (two candidates wait together here)."""
    f = AFeed()
    f.run([(1000, 1040, 200.0), (1100, 1160, 200.0)], [(990, 1050, 200.0)], 3000)
    assert f.c.objects == 2
    assert f.c.dec_width[1] == 40 and f.c.dec_width[2] == 60


def test_adaptive_a_previous_plant_of_unknown_depth_is_weighed_along_the_row():
    """The previous plant's lower run held two samples (its distance not known; the upper run
    and the newcomer's are known): the depth rule does not apply to it, along the row it is
    nearer to the one upper run, so the newcomer (at the upper run's depth, farther along the
    row) is not the stem."""
    f, plants, withdrawn = _borrowed([(980, 1000, 212.0), (1040, 1080, 200.0)],
                                     [(990, 1050, 200.0)], q=20)
    assert plants == [990] and withdrawn == []


def test_the_run_pushed_after_a_forced_decision_keeps_its_distance():
    """A full queue forces the oldest candidate out and takes the new run in its place, with
    the run's nearest distance and whether it is known (the adaptive model matches depths)."""
    f = AFeed(model=M_HEIGHT)
    lower = [(1000, 1000, 200.0), (1030, 1030, 201.0), (1060, 1060, 202.0),
             (1090, 1090, 203.0), (1120, 1120, 204.0)]
    f.run(lower, [(990, 1000, 200.0), (1020, 1500, 200.0)], 1140)
    c = f.c
    assert c.pend_n == 4
    assert c.pend_d[:4] == [201.0, 202.0, 203.0, 204.0] and c.pend_dok[:4] == [True] * 4


def test_a_decision_without_an_upper_run_records_no_upper_width():
    """The decision ring's upper width is -1 when no upper run vouched (what --explain shows
    as none), the run's width otherwise."""
    f = AFeed()
    f.run([(1000, 1040, 200.0), (2000, 2040, 200.0)], [(1990, 2050, 200.0)], 4000)
    assert f.c.objects == 2
    assert f.c.dec_up_width[1] == -1 and f.c.dec_up_width[2] == 60


def test_adaptive_a_stem_seen_ahead_of_its_leaf_has_no_span_ahead():
    """The upper detection ahead of the leaf-wide run (within m): the comb window reaches
    back over the run behind it, and nothing ahead of the plant (the span ahead is clamped to
    0, never negative)."""
    f = AFeed()
    assert f.run([(1000, 1200, 200.0)], [(930, 970, 200.0)], 3000) == [950]
    assert f.spans == [(0, 250)]


@pytest.mark.parametrize("second, merged", [
    ((1080, 1140, 230.0), True),      # together 140 counts first to last: wider than a leaf
    ((1080, 1130, 230.0), False),     # 130 = leaf_max_cnt: not wider
    ((1080, 1140, 239.0), True),      # 9 mm deeper: dz, still one depth
    ((1080, 1140, 239.5), False),     # beyond dz: another object
])
def test_adaptive_two_runs_are_one_leaf_only_beyond_a_leaf_and_within_dz(second, merged):
    """The edges of joining two runs a record apart (SoybeanClassifier._push): their span
    must exceed leaf_max_cnt, their depths may differ by dz_mm at most."""
    f = AFeed()
    f.run([(1000, 1060, 230.0), (1070, 1070, 200.0), second], [], 3000)
    c = f.c
    assert c.objects == (1 if merged else 2)
    if merged:
        # one candidate from the first run's first to the second's last, its records summed,
        # its position half way
        assert (c.dec_width[1], c.dec_c[1], c.dec_pos[1]) == (140, 14, 1070)


def test_adaptive_a_leaf_split_by_its_stem_is_joined_after_a_forced_decision_too():
    """A full queue forces the oldest candidate out before the new run is queued; the run is
    then joined to the newest candidate like any other (the second place that queues a run)."""
    runs = [(1000, 1030, 200.0), (1060, 1090, 201.0), (1120, 1150, 202.0), (1180, 1210, 203.0),
            (1220, 1220, 250.0)]
    for d, joined in ((203.0, True), (213.0, False)):
        f = AFeed()
        f.run(runs + [(1230, 1350, d)], [(990, 1000, 200.0), (1020, 1600, 200.0)], 1500)
        c = f.c
        assert c.objects == 1                               # the one forced out
        if joined:
            assert c.pend_n == 3 and c.pend_first[2] == 1180 and c.pend_last[2] == 1350
            assert c.pend_c[2] == 17
        else:
            assert c.pend_n == 4 and c.pend_first[3] == 1230


def test_adaptive_an_upper_run_just_begun_holds_back_the_newcomers_trial():
    """The plant at 1000 is decided at 1110, where an upper run begins (its first sample,
    c = 1, 30 counts past the newcomer at 1080): that run may be the newcomer's own, so the
    newcomer is not judged early under the plant's upper run. When the run has ended
    (1110..1170, wider than the plant's) the newcomer is judged with it, a plant too close and
    wider above, and withdraws the plant in that later call."""
    f = AFeed()
    lower = [_stem(1000), (1060, 1100, 200.0)]
    upper = [(1040, 1080, 200.0), (1110, 1170, 200.0)]
    assert f.run(lower, upper, 3000) == [1000, 1080]
    assert [r[1:] for r in f.retracted] == [(1, 1000)]
    assert [p for p, n, _ in f.calls if n][0] == 1110


def test_adaptive_a_withdrawal_in_its_call_adds_to_the_rejected():
    """A short weed far ahead (rejected: no upper run), then the borrowed pair of the stem and
    the weed just ahead of it: the withdrawn plant goes over to the rejected, which counts on
    from the weed's (2, not 1), and is not counted a plant."""
    f = AFeed()
    lower = [(500, 540, 200.0), _stem(1000), (1060, 1100, 200.0)]
    upper = [(1055, 1095, 200.0)]
    assert f.run(lower, upper, 3000) == [1080]
    assert f.c.rejected == 2 and f.c.plants == 1 and f.c.objects == 3


def _decided_at(f):
    return [p for p, n, _ in f.calls if n]


@pytest.mark.parametrize("upper, at", [
    ((840, 880), 1010),    # within the leaf's run (700..1000): judged as soon as the run ended
    ((690, 710), 1010),    # exactly at its first record
    ((990, 1010), 1020),   # exactly at its last (the upper run ends a record later)
    ((1030, 1050), 1110),  # beyond its end: m past the end, as before (a stem behind the leaf's
                           # end may still show its own upper run)
    ((650, 670), 1110),    # ahead of its first record (within m): m past the end, as before
])
def test_adaptive_a_leaf_wide_run_with_its_upper_run_within_it_is_judged_at_its_end(upper, at):
    """A leaf in front of its stem (lower run 700..1000, wider than a leaf): the plant is
    placed where the upper run saw the stem and its window spans the run. With that upper run
    within the run the stem stands behind the leaf, and the plant is decided when the run has
    ended; waiting m more cost the comb its opening time at 0.8 m/s (seed 927)."""
    f = AFeed()
    centre = (upper[0] + upper[1]) // 2
    assert f.run([(700, 1000, 200.0)], [(*upper, 200.0)], 3000) == [centre]
    assert _decided_at(f) == [at]
    assert f.spans == [(max(centre - 700, 0), max(1000 - centre, 0))]


def test_adaptive_a_leaf_judged_at_its_end_leaves_a_stem_behind_it_its_own_decision():
    """The leaf's plant decided at its end under an upper run within it; a stem 20 mm behind
    the leaf's end with its own upper run is a plant of its own (too close, but the leaf's
    plant was no strong one), so the comb opens for both."""
    f = AFeed()
    lower = [(700, 1000, 200.0), (1180, 1220, 200.0)]
    upper = [(840, 880, 200.0), (1190, 1230, 200.0)]
    assert f.run(lower, upper, 3000) == [860, 1200]
    assert _decided_at(f)[0] == 1010


def test_adaptive_a_leaf_without_a_valid_upper_run_waits_m_past_its_end():
    """No upper run vouches for the leaf-wide run: the one within it (ring slot 3) was
    forgotten by a reset (the classifier disabled for a call, as on a sensor fault, while the
    leaf was passing). The run is then judged m past its end, as before, not at its end: the
    last slot of the ring (index -1 in Python, out of bounds in ST) must not stand in for no
    match."""
    from plc.soybean import M_ADAPTIVE, RecordCounter
    c = SoybeanClassifier(model=M_ADAPTIVE)
    lo, up = RecordCounter(settle=True), RecordCounter(settle=True)
    upper = [(100, 120), (200, 220), (300, 320), (840, 880)]
    objects_at = {}
    for pos in range(0, 1201, 10):
        lo(200.0 if 700 <= pos <= 1000 else 300.0, True, pos)
        up(200.0 if any(a <= pos <= b for a, b in upper) else 300.0, True, pos)
        c(pos, lo, up, pos != 900, 10)
        objects_at[pos] = c.objects
    assert c.up_centre[3] == 860 and not any(c.up_valid)
    assert objects_at[1050] == 0 and objects_at[1200] == 1 and c.plants == 0


def test_adaptive_a_call_that_decides_a_plant_and_then_waits_on_a_leaf_returns_the_plant():
    """The stem (500..540) is decided in the call that finds the leaf-wide run behind it
    (560..720) finished; the leaf's matched upper run (the stem's) lies ahead of the leaf, so
    the leaf waits m past its end. That call still reports its plant: the FB's value is n_new,
    whatever candidate the call stopped at."""
    f = AFeed()
    lower = [(500, 540, 200.0), (560, 720, 200.0)]
    upper = [(505, 545, 200.0)]
    assert f.run(lower, upper, 2000) == [520]
    (at, n, n_new), = [call for call in f.calls if call[2]]
    assert n == n_new == 1
    assert all(n == n_new for _, n, n_new in f.calls)
    g = AFeed()
    g.run(lower, upper, at)
    assert g.c.objects == 1 and g.c.pend_n == 1     # in that call the leaf waited
    assert f.c.objects == 2                         # and was judged later
