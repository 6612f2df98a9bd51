"""Soybean FBs: record counter, classifier, encoder speed, avoidance scheduler."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plc.soybean import (M_ADAPTIVE, M_DIAMETER, M_HEIGHT, M_OPTIMIZED, M_UNOPTIMIZED,
                         AvoidanceScheduler, EncoderSpeed, RecordCounter, SoybeanClassifier,
                         dint_diff)
from sim.conveyor import wrap_dint
from sim.strategies import encoder_origins
from tests.budget import examples

distances = st.one_of(st.floats(50.0, 119.9), st.floats(120.0, 280.0), st.floats(280.1, 400.0))


def counter_reference(ds, oks, d_min=120.0, d_max=280.0, n=9.0):
    """Runs of in-range records, split where the distance jumps by more than n: the list of
    (c at every record, finished runs as (length, first index, last index))."""
    cs, runs = [], []
    c, first, prev = 0, 0, None
    for i, (d, ok) in enumerate(zip(ds, oks)):
        inr = ok and d_min <= d <= d_max
        if c and (not inr or abs(prev - d) > n):
            runs.append((c, first, i - 1))
            c = 0
        if inr:
            if c == 0:
                first = i
            c += 1
        cs.append(c)
        prev = d
    return cs, runs


@given(st.lists(st.tuples(distances, st.booleans()), min_size=1, max_size=150))
@settings(max_examples=examples(300))
def test_record_counter_matches_reference(trace):
    ds = [d for d, _ in trace]
    oks = [ok or (i % 7 != 0) for i, (_, ok) in enumerate(trace)]
    rc = RecordCounter()
    got_c, got_runs = [], []
    for i, (d, ok) in enumerate(zip(ds, oks)):
        rc(d, ok, i * 10)
        got_c.append(rc.c)
        if rc.done:
            got_runs.append((rc.run_c, rc.run_first // 10, rc.run_last // 10))
    ref_c, ref_runs = counter_reference(ds, oks)
    assert got_c == ref_c
    assert got_runs == ref_runs


@given(st.lists(distances, min_size=1, max_size=150))
def test_record_counter_never_exceeds_the_in_range_run(ds):
    rc = RecordCounter()
    run = 0
    for i, d in enumerate(ds):
        rc(d, True, i)
        run = run + 1 if 120 <= d <= 280 else 0
        assert 0 <= rc.c <= run
        assert rc.x == (120 <= d <= 280)


def test_paper_example_records_1_then_2():
    """sec. 2.3: in range -> 1; in range again 10 ms later -> 2; out of range -> cleared."""
    rc = RecordCounter()
    assert rc(300.0, True, 0) is False and rc.c == 0
    rc(200.0, True, 10)
    assert rc.c == 1
    rc(203.0, True, 20)
    assert rc.c == 2
    rc(300.0, True, 30)
    assert rc.c == 0 and rc.done and rc.run_c == 2


def test_jump_larger_than_n_ends_the_run():
    rc = RecordCounter()
    for i, d in enumerate([200.0, 201.0, 230.0, 231.0]):
        rc(d, True, i)
        if i == 2:
            assert rc.done and rc.run_c == 2
    assert rc.c == 2


@pytest.mark.parametrize("settle", [False, True])
def test_a_jump_of_exactly_n_keeps_the_run(settle):
    """Formula (3): a record counts when |d_prev - d| <= n: a change of exactly n (9 mm) is
    not a jump, one just above it is."""
    rc = RecordCounter(n=9.0, settle=settle)
    for i, d in enumerate([200.0, 209.0, 200.0, 209.0]):
        rc(d, True, i)
        assert not rc.done and rc.c == i + 1
    rc(218.0 + 1e-3, True, 4)                 # 9.001 mm: a jump
    if settle:
        assert rc.held and rc.c == 4          # held one record to see what it is
    else:
        assert rc.done and rc.run_c == 4 and rc.c == 1


def _runs(rc, ds, step=1):
    """Feed ``ds`` (then two out-of-range records that flush a held one) and collect the
    finished runs as (c, first, last, d_ok)."""
    out = []
    for i, d in enumerate(list(ds) + [400.0, 400.0]):
        rc(d, True, i * step)
        if rc.done:
            out.append((rc.run_c, rc.run_first // step, rc.run_last // step, rc.run_d_ok))
    return out


@given(st.lists(st.one_of(st.floats(196.0, 204.0), st.floats(281.0, 400.0)), max_size=120))
def test_settle_changes_nothing_without_jumps(ds):
    """Without a jump larger than n (in-range neighbours within 8 mm) settling points do not
    occur, and the adaptive model's counter is the paper's."""
    plain, settled = RecordCounter(), RecordCounter(settle=True)
    for i, d in enumerate(ds):
        plain(d, True, i)
        settled(d, True, i)
        assert (plain.c, plain.done, plain.x) == (settled.c, settled.done, settled.x)
        if plain.done:
            assert (plain.run_c, plain.run_first, plain.run_last) == (
                settled.run_c, settled.run_first, settled.run_last)


@given(st.lists(distances, max_size=150))
@settings(max_examples=300)
def test_settle_runs_cover_every_in_range_record_once(ds):
    """With settling points every in-range record still lands in exactly one finished run, the
    runs are in order and do not overlap, and c never exceeds the in-range records of a run."""
    runs = _runs(RecordCounter(settle=True), ds)
    inr = [120.0 <= d <= 280.0 for d in ds]
    covered = [0] * len(ds)
    prev_last = -1
    for c, first, last, _ in runs:
        assert prev_last < first <= last
        assert all(inr[first:last + 1])
        assert 1 <= c <= last - first + 1
        for k in range(first, last + 1):
            covered[k] += 1
        prev_last = last
    assert covered == [1 if x else 0 for x in inr]


def test_settling_points_extend_the_stem_run():
    # a leading settling point (a conversion straddling the edge) joins the run: one run from
    # it, c counting the stem's records
    assert _runs(RecordCounter(settle=True), [250.0, 200.0, 201.0, 200.5]) == [
        (3, 0, 3, True)]
    # the paper's counter makes the straddling record a run of its own
    assert _runs(RecordCounter(), [250.0, 200.0, 201.0, 200.5]) == [
        (1, 0, 0, True), (3, 1, 3, True)]
    # a trailing one too; two records may both be conversions that straddled an edge: the
    # distance is known from three on
    assert _runs(RecordCounter(settle=True), [200.0, 201.0, 240.0]) == [(2, 0, 2, False)]
    assert _runs(RecordCounter(settle=True), [200.0, 201.0, 200.5, 240.0]) == [(3, 0, 3, True)]
    # (the paper's counter, fed every 10 ms, knows it from one record)
    assert _runs(RecordCounter(), [200.0, 240.0]) == [(1, 0, 0, True), (1, 1, 1, True)]
    # a narrow stem at speed: settling point, one clean record, settling point: one run whose
    # distance is not known
    assert _runs(RecordCounter(settle=True), [260.0, 200.0, 235.0]) == [(1, 0, 2, False)]
    # two objects at different distances stay two runs
    assert _runs(RecordCounter(settle=True), [200.0, 201.0, 202.0, 230.0, 231.0, 232.0]) == [
        (3, 0, 2, True), (3, 3, 5, True)]


def test_not_ok_sample_is_out_of_range():
    rc = RecordCounter()
    rc(200.0, True, 0)
    rc(200.0, False, 1)
    assert rc.c == 0 and rc.done


# -- classifier ---------------------------------------------------------------------------------

class Feed:
    """Drives the classifier with lower/upper runs as the record counters would report them."""

    def __init__(self, model, **kw):
        self.c = SoybeanClassifier(model=model, **kw)
        self.lo = RecordCounter()
        self.up = RecordCounter()
        self.plants = []

    def run(self, lower_runs, upper_runs, end, step=10, q_cnt=0):
        """Runs given as (first, last) in counts; walks pos from 0 to end, telling each call
        the sensor period's travel ``q_cnt``."""
        pos = 0
        while pos <= end:
            d_lo = 200.0 if any(a <= pos <= b for a, b in lower_runs) else 300.0
            d_up = 200.0 if any(a <= pos <= b for a, b in upper_runs) else 300.0
            self.lo(d_lo, True, pos)
            self.up(d_up, True, pos)
            n = self.c(pos, self.lo, self.up, True, q_cnt)
            self.plants += self.c.new_pos[:n]
            pos += step
        return self.plants


def test_height_needs_both_sensors_within_m():
    f = Feed(M_HEIGHT, m_cnt=90)
    plants = f.run([(1000, 1040)], [(1010, 1030)], 3000)
    assert plants == [1020]
    f = Feed(M_HEIGHT, m_cnt=90)
    assert f.run([(1000, 1040)], [(1200, 1220)], 3000) == []


def test_diameter_needs_two_records():
    f = Feed(M_DIAMETER)
    assert f.run([(1000, 1000)], [], 2000) == []
    f = Feed(M_DIAMETER)
    assert f.run([(1000, 1010)], [], 2000) == [1005]


def test_spacing_after_first_plant():
    f = Feed(M_UNOPTIMIZED)
    lower = [(1000, 1020), (2000, 2020), (2400, 2420), (3000, 3020)]
    upper = [(1005, 1015), (2005, 2015), (2405, 2415), (3005, 3015)]
    plants = f.run(lower, upper, 5000)
    # 1010 first; 2010 at 100 mm ok; 2410 at 40 mm from 2010 refused; 3010 at 100 mm ok
    assert plants == [1010, 2010, 3010]


def test_spacing_bridges_a_missed_plant_but_not_a_gap():
    f = Feed(M_OPTIMIZED)
    lower = [(1000, 1010), (3000, 3010), (4500, 4510)]
    upper = [(1000, 1010), (3000, 3010), (4500, 4510)]
    plants = f.run(lower, upper, 6000)
    # 3005 is 200 mm after 1005 (one missed plant); 4505 is 150 mm after: between windows
    assert plants == [1005, 3005]


def test_leaf_restriction_c_below_4():
    f = Feed(M_OPTIMIZED)
    assert f.run([(1000, 1040)], [(1000, 1040)], 3000) == []   # 5 records: a leaf
    f = Feed(M_OPTIMIZED)
    assert f.run([(1000, 1020)], [(1000, 1020)], 3000) == [1010]


def test_optimized_takes_c_equal_1_with_height():
    f = Feed(M_OPTIMIZED)
    assert f.run([(1000, 1000)], [(1000, 1000)], 2000) == [1000]
    f = Feed(M_UNOPTIMIZED)
    assert f.run([(1000, 1000)], [(1000, 1000)], 2000) == []


def test_an_upper_run_vouches_for_the_nearest_candidate_only():
    f = Feed(M_HEIGHT, m_cnt=90)
    # a weed 60 counts before the plant; the upper run belongs to the plant
    plants = f.run([(940, 950), (1000, 1040)], [(1010, 1030)], 3000)
    assert plants == [1020]


@given(st.lists(st.tuples(st.integers(0, 60), st.integers(0, 8), st.booleans()),
                min_size=1, max_size=12),
       st.sampled_from([M_HEIGHT, M_DIAMETER, M_UNOPTIMIZED, M_OPTIMIZED, M_ADAPTIVE]))
@settings(max_examples=examples(150), deadline=None)
def test_every_plant_is_a_lower_run_or_an_upper_detection(objs, model):
    lower, upper = [], []
    x = 500
    for gap, width, tall in objs:
        x += 100 + gap * 10
        lower.append((x, x + width * 10))
        if tall:
            upper.append((x + 5, x + 5 + width * 5))
        x += width * 10
    f = Feed(model)
    plants = f.run(lower, upper, x + 2000)
    centres = {a + (b - a) // 2 for a, b in lower}
    ups = {a + (b - a) // 2 for a, b in upper}
    for p in plants:
        assert p in centres or (model == M_ADAPTIVE and p in ups)
    assert len(plants) <= len(lower)
    assert f.c.plants == len(plants)
    assert f.c.objects == f.c.plants + f.c.rejected
    # and the other way: what each model must take. Records fall every 10 counts, so an
    # object of width w gives w + 1 lower records (c), and a tall one with w >= 1 an upper
    # run within m of its own centre and 100 counts or more nearer to it than to any other
    tall = [a + (b - a) // 2 for (a, b), (_, w, t) in zip(lower, objs) if t and w >= 1]
    wide = [a + (b - a) // 2 for (a, b), (_, w, _) in zip(lower, objs) if w >= 1]
    if model == M_HEIGHT:
        assert plants == tall
    elif model == M_DIAMETER:
        assert plants == wide
    elif model in (M_UNOPTIMIZED, M_OPTIMIZED):
        # before the first plant there is no spacing to meet: the first object that meets the
        # other conditions is a plant
        c_ok = [a + (b - a) // 2 for (a, b), (_, w, t) in zip(lower, objs)
                if t and w >= 1 and (w + 1 >= 2 if model == M_UNOPTIMIZED else w + 1 < 4)]
        assert set(plants) <= set(c_ok)
        assert plants[:1] == c_ok[:1]
    else:
        # every upper run here is narrower than a stem at the upper beam (upper_min_cnt = 33
        # counts; the records 10 counts apart span at most 30): the adaptive model takes none
        assert all(b // 10 * 10 - -(-a // 10) * 10 < 33 for a, b in upper) and plants == []


def test_disabled_classifier_makes_no_plant():
    f = Feed(M_HEIGHT)
    pos = 0
    for pos in range(0, 3000, 10):
        on = 1000 <= pos <= 1040
        f.lo(200.0 if on else 300.0, True, pos)
        f.up(200.0 if on else 300.0, True, pos)
        assert f.c(pos, f.lo, f.up, enable=False) == 0
    assert f.c.plants == 0


# -- encoder speed ------------------------------------------------------------------------------

@given(encoder_origins(travel_counts=29 * 20), st.integers(20, 200))
@settings(max_examples=200)
def test_encoder_speed_is_origin_and_wrap_free(origin, counts_per_scan):
    s = EncoderSpeed(counts_per_mm=10.0)
    for k in range(30):
        s(wrap_dint(origin + k * counts_per_scan), k * 10)
    assert s.mm_per_s == pytest.approx(counts_per_scan / 10.0 * 100.0)


# -- scheduler ----------------------------------------------------------------------------------

@given(st.lists(st.integers(300, 3000), min_size=1, max_size=20),
       encoder_origins(travel_counts=3300), st.integers(20, 80))
@settings(max_examples=examples(200))
def test_scheduler_opens_for_every_plant_in_order(gaps, origin, step):
    """Every plant gets a window, plants leave in the order they came, and the comb is open
    over every plant's passage through the comb zone."""
    sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=100, open_ms=60, lag_ms=0)
    plants = []
    x = 0
    for g in gaps:
        x += g
        plants.append(x)
    pos = 0
    pending = list(plants)
    served = []
    speed = step / 10.0 * 100.0  # mm/s for `step` counts per 10 ms at 10 counts/mm
    while pos < plants[-1] + 3000:
        before = sch.served
        head = [sch.q_plant[(sch.head + j) % sch.SIZE] for j in range(sch.count)]
        new = []
        while pending and pending[0] <= pos - 50:   # decided 5 mm after the sensor
            new.append(pending.pop(0))
        for i in range(0, len(new), 2):
            chunk = new[i:i + 2]
            sch(len(chunk), [wrap_dint(origin + p) for p in chunk] + [0] * (2 - len(chunk)),
                wrap_dint(origin + pos), speed)
        comb = sch(0, [0, 0], wrap_dint(origin + pos), speed)
        queued = head + [wrap_dint(origin + p) for p in new]
        served += [dint_diff(q, origin) for q in queued[:sch.served - before]]
        for p in plants:
            if p + 1000 - 100 <= pos <= p + 1000 + 100 and p <= pos - 50:
                assert comb, f"comb closed at {pos} while plant {p} passes"
        assert 0 <= sch.count <= sch.SIZE
        pos += step
    assert sch.served == len(plants) and sch.count == 0
    assert served == plants


@pytest.mark.parametrize("lag_ms, speed_mm_s", [(5, 500.0), (20, 300.0), (0, 800.0)])
def test_the_comb_opens_at_the_stems_true_position(lag_ms, speed_mm_s):
    """A record is ``lag_ms`` old when the scan reads it (sensor response, sampling, AD
    conversion): the stem was at the sensor line v * lag before the belt position the record
    carries. Its window spans [true + L - lead, true + L + zone + margin) with lead = zone +
    margin + v * (t_open + one scan)."""
    L, zone, margin, open_ms = 1000, 100, 80, 60
    sch = AvoidanceScheduler(L_cnt=L, zone_cnt=zone, margin_cnt=margin, open_ms=open_ms,
                             lag_ms=lag_ms, counts_per_mm=10.0, scan_ms=10)
    recorded_at = 5000
    v_cnt_ms = speed_mm_s / 1000.0 * 10.0
    true_pos = recorded_at - int(v_cnt_ms * lag_ms)
    lead = zone + margin + int(v_cnt_ms * (open_ms + 10))
    sch(1, [recorded_at, 0], recorded_at, speed_mm_s)
    assert sch.q_plant[sch.head] == true_pos
    opened = [pos for pos in range(recorded_at, recorded_at + 2000)
              if sch(0, [0, 0], pos, speed_mm_s)]
    assert opened[0] == true_pos + L - lead
    assert opened[-1] == true_pos + L + zone + margin - 1
    assert len(opened) == opened[-1] - opened[0] + 1          # one unbroken window


@given(st.lists(st.tuples(st.integers(50, 1500), st.integers(0, 600), st.integers(0, 600),
                          st.booleans()), min_size=1, max_size=12),
       encoder_origins(travel_counts=20000))
@settings(max_examples=examples(150))
def test_the_comb_is_open_exactly_where_a_window_with_its_span_covers_the_belt(
        plants, origin):
    """Plants queued one by one (gaps, spans ahead and behind, some withdrawn while their
    window has not opened): at every position the comb is open exactly when a window that was
    not withdrawn covers it, [p + L - lead - early, p + L + zone + margin + late)."""
    L, zone, margin = 1000, 100, 50
    sch = AvoidanceScheduler(L_cnt=L, zone_cnt=zone, margin_cnt=margin, open_ms=0, lag_ms=0,
                             counts_per_mm=10.0, scan_ms=0)
    windows = []
    x = 0
    pos = 0
    for gap, early, late, withdraw in plants:
        x += gap
        while pos < x:                       # the belt runs to the plant's decision
            want = any(a <= pos < b for a, b in windows)
            assert sch(0, [0] * 5, wrap_dint(origin + pos), 0.0) == want, pos
            pos += 5
        sch(1, [wrap_dint(origin + x), 0, 0, 0, 0], wrap_dint(origin + pos), 0.0, False, 0,
            [early, 0, 0, 0, 0], [late, 0, 0, 0, 0])
        w = (x + L - zone - margin - early, x + L + zone + margin + late)
        if withdraw and pos < w[0]:
            assert sch.cancel(wrap_dint(origin + x), wrap_dint(origin + pos))
        else:
            windows.append(w)
    for pos in range(pos, x + 3000, 5):
        want = any(a <= pos < b for a, b in windows)
        assert sch(0, [0] * 5, wrap_dint(origin + pos), 0.0) == want, pos
    assert sch.count == 0


@pytest.mark.parametrize("early, late", [(0, 0), (150, 0), (0, 40), (235, 5)])
def test_a_plants_span_widens_its_window_by_as_much_ahead_and_behind(early, late):
    """new_early / new_late: the window opens ``early`` counts sooner and closes ``late``
    counts later than the stem's own, in one unbroken window."""
    L, zone, margin, open_ms = 1000, 100, 80, 60
    sch = AvoidanceScheduler(L_cnt=L, zone_cnt=zone, margin_cnt=margin, open_ms=open_ms,
                             lag_ms=0, counts_per_mm=10.0, scan_ms=10)
    lead = zone + margin + int(3.0 * (open_ms + 10))          # 300 mm/s: 3 counts a ms
    sch(1, [5000, 0, 0, 0, 0], 5000, 300.0, False, 0, [early, 0, 0, 0, 0],
        [late, 0, 0, 0, 0])
    opened = [pos for pos in range(5000, 7000) if sch(0, [0] * 5, pos, 300.0)]
    assert opened[0] == 5000 + L - lead - early
    assert opened[-1] == 5000 + L + zone + margin + late - 1
    assert len(opened) == opened[-1] - opened[0] + 1


def test_a_window_outlasted_by_a_longer_one_ahead_of_it_still_closes_at_its_own_end():
    """Windows retire from the head of the queue only: a plant with a long span behind it
    (new_late) that is withdrawn before its window opens stays queued, empty, until its end,
    and keeps the next plant's window queued after that one has ended; the comb follows each
    window's own end, not the queue's."""
    sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=0, open_ms=0, lag_ms=0,
                             counts_per_mm=10.0, scan_ms=0)
    # plant A at 0 with 700 counts of span behind it (its window 900..1800), plant B at 300
    # (1200..1400) queued behind it; A withdrawn at 500
    sch(2, [0, 300, 0, 0, 0], 0, 0.0, False, 0, [0] * 5, [700, 0, 0, 0, 0])
    assert sch.cancel(0, 500)
    assert [p for p in range(500, 2000) if sch(0, [0] * 5, p, 0.0)] == list(range(1200, 1400))
    assert sch.count == 0 and sch.served == 2


def test_a_window_in_the_rings_wrapped_slot_opens_the_comb_before_the_one_ahead_of_it():
    """The queue is a ring of 16: with its head in the last slot, the next plant's window sits
    in slot 0. A long span ahead (new_early) opens that one first, while the head's window
    has not opened yet: the comb is open on the wrapped slot's window alone."""
    sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=0, open_ms=0, lag_ms=0,
                             counts_per_mm=10.0, scan_ms=0)
    for k in range(15):                         # 15 plants through: the head is at slot 15
        sch(1, [k * 300, 0, 0, 0, 0], k * 300, 0.0)
    sch(0, [0] * 5, 15000, 0.0)
    assert sch.count == 0 and sch.head == 15
    # A at 20000 (its window 20900..21100) in slot 15, B at 20100 with 600 counts ahead
    # (20400..21200) in slot 0
    sch(2, [20000, 20100, 0, 0, 0], 19000, 0.0, False, 0, [0, 600, 0, 0, 0], [0] * 5)
    assert [p for p in range(19000, 21300, 100) if sch(0, [0] * 5, p, 0.0)] == \
        list(range(20400, 21200, 100))


def test_scheduler_full_queue_sets_overflow():
    sch = AvoidanceScheduler()
    for k in range(9):
        sch(2, [k * 10, k * 10 + 5], 0, 300.0)
    assert sch.overflow and sch.count == sch.SIZE


@given(st.integers(-2**31, 2**31 - 1), st.integers(-2**31, 2**31 - 1))
def test_dint_diff_is_the_wrapped_difference(a, b):
    d = dint_diff(a, b)
    assert -2**31 <= d < 2**31
    assert wrap_dint(b + d) == a


def test_cancel_withdraws_a_window_that_has_not_opened():
    sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=100, open_ms=60, lag_ms=0)
    sch(2, [500, 700], 520, 300.0)
    assert sch.cancel(700, 530)                 # 700's window opens at about 1000
    for pos in range(530, 2500, 10):
        open_ = sch(0, [0, 0], pos, 300.0)
        if 1300 <= pos < 1700:                  # 500 passes the comb: open
            assert open_
        if 1750 <= pos <= 1950:                 # 700 would have passed here: withdrawn
            assert not open_
    assert sch.cancelled == 1 and sch.count == 0


def test_cancel_never_closes_an_open_window():
    sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=100, open_ms=60, lag_ms=0)
    sch(1, [500, 0], 520, 300.0)
    assert sch(0, [0, 0], 1400, 300.0)
    assert not sch.cancel(500, 1400)
    assert sch(0, [0, 0], 1410, 300.0)


def test_a_fault_reset_forgets_what_was_half_seen():
    """A candidate waiting for its height decision and an upper detection waiting for its
    candidate are dropped by a fault: neither makes a plant afterwards."""
    f = Feed(M_HEIGHT, m_cnt=90)
    for pos in range(0, 1060, 10):          # a plant's runs end; its decision is 90 counts on
        on = 1000 <= pos <= 1030
        f.lo(200.0 if on else 300.0, True, pos)
        f.up(200.0 if 1010 <= pos <= 1040 else 300.0, True, pos)
        f.c(pos, f.lo, f.up)
    assert f.c.pend_n == 1 and f.c.up_valid.count(True) == 1 and f.c.plants == 0
    f.c.reset()
    assert f.c.pend_n == 0 and f.c.up_valid == [False, False, False, False]
    for pos in range(1060, 3000, 10):
        f.lo(300.0, True, pos)
        f.up(300.0, True, pos)
        assert f.c(pos, f.lo, f.up) == 0
    assert f.c.plants == 0 and f.c.objects == 0


def test_cancel_finds_any_queued_plant_and_only_queued_ones():
    sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=100, open_ms=60, lag_ms=0)
    sch(2, [500, 600], 610, 300.0)
    sch(1, [700, 0], 710, 300.0)
    assert sch.cancel(500, 720) and sch.cancel(700, 720)       # the first and the last
    assert sch.cancelled == 2
    assert not sch.cancel(650, 720)                            # never queued
    opened = [pos for pos in range(720, 2400, 10) if sch(0, [0, 0], pos, 300.0)]
    assert opened and min(opened) == 600 + 1000 - 410 and max(opened) < 600 + 1200  # 600 only
    assert sch.count == 0
    assert not sch.cancel(600, 2400)       # retired: its slot is stale, not queued


def test_a_window_that_opens_this_scan_is_not_cancelled():
    sch = AvoidanceScheduler(L_cnt=1000, zone_cnt=100, margin_cnt=100, open_ms=60, lag_ms=0)
    sch(1, [500, 0], 510, 300.0)
    open_at = sch.q_open[sch.head]
    assert not sch.cancel(500, open_at)    # at its opening position: open, it stays
    assert sch.cancelled == 0 and sch.cancel_id == [0] * 4
    assert sch.cancel(500, open_at - 1)    # one count before: withdrawn
    assert sch.cancelled == 1 and sch.cancel_id[1] == 500


def test_cancel_ids_name_each_cancelled_window_in_a_ring_of_four():
    sch = AvoidanceScheduler(L_cnt=5000, zone_cnt=100, margin_cnt=100, open_ms=60, lag_ms=0)
    for k in range(6):
        sch(1, [100 + k, 0], 100 + k, 300.0)
    for k in (0, 2, 3, 4, 5):
        assert sch.cancel(100 + k, 110)
    assert not sch.cancel(102, 110)        # already an empty window: nothing left to cancel
    assert sch.cancelled == 5
    assert [sch.cancel_id[k & 3] for k in range(2, 6)] == [102, 103, 104, 105]


def test_a_two_record_run_before_another_object_stays_a_run_of_its_own():
    """Settling: a lone record before a jump is the next object's leading settling point,
    but two records make a run of their own (session 17's mutation run: c > 1, not c > 2)."""
    assert _runs(RecordCounter(settle=True), [200.0, 201.0, 230.0, 231.0, 232.0]) == [
        (2, 0, 1, False), (3, 2, 4, True)]
    assert _runs(RecordCounter(settle=True), [200.0, 230.0, 231.0, 232.0]) == [
        (3, 0, 3, True)]
