"""The soybean program (OB1/INT0) on the simulated bench: faults fail safe, parameters are
validated, results do not depend on the encoder origin, runs repeat bit for bit."""

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from host.experiments.soybean import run_pass
from host.runtime import Runtime
from plc.image import ProcessImage
from plc.soybean_params import (PARAM_BASE, PARAMS, STATUS_BASE, STATUS_WORDS, ParameterError,
                                SoybeanParams)
from plc.soybean_program import (FAULT_LOWER_BROKEN, FAULT_LOWER_STUCK, FAULT_UPPER_BROKEN,
                                 SoybeanProgram)
from sim.conveyor import wrap_dint
from sim.plants import Leaf, Stem, draw_plant_population, draw_plants, lay_out_row
from sim.strategies import (RAW_OUT_OF_RANGE, ConveyorScenario, conveyor_scenarios,
                            encoder_origins, raw_traces)
from tests.budget import examples
from tests.feeds import raw_for_mm

STATUS = {name: STATUS_BASE + 2 * i for i, (name, _, _) in enumerate(STATUS_WORDS)}


def _row(seed=3, n=8, weeds=False):
    rng = np.random.default_rng(seed)
    plants = draw_plants(rng, draw_plant_population(rng, 30), n)
    from sim.plants import WeedStats
    return lay_out_row(rng, plants, weed_stats=WeedStats() if weeds else None)


# -- parameters ---------------------------------------------------------------------------------

def test_parameter_out_of_range_names_parameter_and_range():
    with pytest.raises(ParameterError, match=r"n_mm = 500 is out of range 0\.\.100 mm"):
        SoybeanParams(n_mm=500)
    with pytest.raises(ParameterError, match="unknown soybean parameter 'nope'"):
        SoybeanParams(nope=1)
    with pytest.raises(ParameterError, match="unknown soybean parameter 'nope'"):
        SoybeanParams.address_of("nope")
    with pytest.raises(ParameterError, match="d_min_mm = 300 must be below d_max_mm = 280"):
        SoybeanParams(d_min_mm=300)
    with pytest.raises(ParameterError, match="model 'fast' is not one of"):
        SoybeanParams(model="fast")
    with pytest.raises(ParameterError, match="must be an integer"):
        SoybeanParams(m_mm=9.5)


def test_parameter_block_round_trips_through_v_memory():
    p = SoybeanParams(model="adaptive", m_mm=12)
    assert SoybeanParams.from_words(p.to_words()).as_dict() == p.as_dict()
    assert SoybeanParams.address_of("model") == PARAM_BASE
    assert SoybeanParams.address_of(PARAMS[-1].name) == PARAM_BASE + 2 * (len(PARAMS) - 1)
    assert PARAM_BASE + 2 * len(PARAMS) <= STATUS_BASE


def test_program_applies_a_valid_v_write_and_refuses_an_invalid_one():
    prog = SoybeanProgram()
    img = ProcessImage()
    rt = Runtime(prog, image=img)
    rt.run(scans=2)
    a = SoybeanParams.address_of("m_mm")
    assert img.read(f"VW{a}") == 9
    img.write(f"VW{a}", 12)
    rt.run(scans=1)
    assert prog.params.m_mm == 12 and prog.classifier.m_cnt == 120
    img.write(f"VW{a}", 5000)         # out of range: refused, the block goes back
    rt.run(scans=1)
    assert prog.params.m_mm == 12 and img.read(f"VW{a}") == 12
    assert prog.param_errors == 1


# -- faults -------------------------------------------------------------------------------------

def _fault_run(kind, sensor="lower", t_on=900, t_off=1500, model="paper-optimized", speed=0.3):
    objs = _row()
    log = []

    def fault(bench, now):
        s = bench.lower if sensor == "lower" else bench.upper
        if kind == "stuck_target":
            s.target_mm = 200.0 if t_on <= now < t_off else None
        else:
            s.fault = kind if t_on <= now < t_off else None

    def attach(program, drivers):
        class Watch:
            name = "watch"

            def open(self, image):
                pass

            def read_inputs(self, image, now):
                pass

            def write_outputs(self, image, now):
                log.append((now, image.Q[0] & 1, image.Q[0] & 2, image.read(f"VW{STATUS['faults']}"),
                            program.classifier.plants, program.hold_active))

            def close(self):
                pass
        drivers.append(Watch())

    outs, bench, prog, tap = run_pass(objs, speed, model, 7, fault=fault, attach=attach)
    return outs, bench, prog, log


@pytest.mark.parametrize("kind, bit", [("wire_break", FAULT_LOWER_BROKEN),
                                       ("overflow", FAULT_LOWER_BROKEN)])
def test_broken_lower_sensor_sets_fault_opens_comb_and_makes_no_plant(kind, bit):
    outs, bench, prog, log = _fault_run(kind)
    during = [r for r in log if 920 <= r[0] < 1500]
    assert during and all(r[3] & bit for r in during)
    assert all(r[1] and r[2] for r in during)            # comb open, fault lamp on
    plants_at_start = during[0][4]
    assert all(r[4] == plants_at_start for r in during)  # no plant from a broken channel
    assert prog.fault_events == 1
    # after the fault, the comb stays open for fault_hold_mm of travel
    after = [r for r in log if r[0] >= 1510]
    hold_ms = prog.params.fault_hold_mm / 0.3
    assert all(r[1] for r in after if r[0] < 1510 + hold_ms - 20)
    assert any(not r[5] for r in after)                  # the hold ends
    # every plant passed safely: nothing is cut because a sensor broke
    assert all(o.safe for o in outs if o.kind == "plant")


def test_wire_break_on_upper_sensor():
    outs, bench, prog, log = _fault_run("wire_break", sensor="upper")
    during = [r for r in log if 920 <= r[0] < 1500]
    assert all(r[3] & FAULT_UPPER_BROKEN and r[1] for r in during)
    assert all(o.safe for o in outs if o.kind == "plant")


def test_blocked_sensor_is_a_stuck_fault():
    outs, bench, prog, log = _fault_run("stuck_target", t_on=900, t_off=2000)
    stuck = [r for r in log if r[3] & FAULT_LOWER_STUCK]
    assert stuck, "an in-range run of more than stuck_mm must set the stuck fault"
    first = stuck[0][0]
    assert 900 + prog.params.stuck_mm / 0.3 - 30 <= first <= 900 + prog.params.stuck_mm / 0.3 + 30
    assert all(r[1] for r in stuck)
    assert all(o.safe for o in outs if o.kind == "plant")


def test_a_frozen_output_while_on_a_stem_is_caught_as_stuck():
    objs = _row()
    x0 = objs[0].centre_at(70.0)
    t_freeze = x0 / 0.3 + 2.0    # ms: the stem is in the lower beam then
    outs, bench, prog, log = _fault_run("stuck", t_on=t_freeze, t_off=t_freeze + 1200)
    stuck = [r for r in log if r[3] & FAULT_LOWER_STUCK]
    assert stuck and all(r[1] for r in stuck)
    assert all(o.safe for o in outs if o.kind == "plant")


def test_fault_bits_show_in_the_process_image():
    outs, bench, prog, log = _fault_run("wire_break")
    assert any(r[3] == FAULT_LOWER_BROKEN for r in log)
    assert log[-1][3] == 0


# -- determinism and encoder origin -------------------------------------------------------------

def test_same_seed_same_run_bit_for_bit():
    objs = _row(weeds=True)
    a = run_pass(objs, 0.4, "adaptive", 11)
    b = run_pass(objs, 0.4, "adaptive", 11)
    assert a[0] == b[0]
    assert a[1].detections_mm == b[1].detections_mm
    assert a[1].comb._t == b[1].comb._t
    # and what the run produced: the adaptive model passes all eight plants at 0.4 m/s, one
    # comb opening each at the least, every decision a detection the bench recorded
    plants = [o for o in a[0] if o.kind == "plant"]
    assert len(plants) == 8 and all(o.recognised and o.safe for o in plants)
    assert a[2].classifier.plants == len(a[1].detections_mm) >= 8
    assert 8 <= a[1].comb.commands <= a[2].classifier.plants


@given(encoder_origins(travel_counts=5000), st.sampled_from(["paper-optimized", "adaptive"]),
       st.sampled_from(["instant", "integrating"]))
@settings(max_examples=examples(30), deadline=None)
def test_results_do_not_depend_on_the_encoder_origin(origin, model, ai):
    """The same row from any HSC0 origin, the wrap from 2**31 - 1 to -2**31 included (the row
    is longer than 500 mm: an origin within 5000 counts of the top crosses it)."""
    objs = _row(n=4)
    ref = run_pass(objs, 0.3, model, 5, origin=0, ai_model=ai)
    got = run_pass(objs, 0.3, model, 5, origin=origin, ai_model=ai)
    assert got[0] == ref[0]
    assert got[1].comb._t == ref[1].comb._t


def test_origin_just_below_the_wrap():
    objs = _row(n=4)
    ref = run_pass(objs, 0.3, "paper-optimized", 5, origin=0)
    got = run_pass(objs, 0.3, "paper-optimized", 5, origin=2**31 - 3000)
    assert got[0] == ref[0]


def _longest_run_mm(sensor, gap_mm: float = 0.0) -> float:
    """The longest stretch of travel over which ``sensor`` sees something: its footprints
    widened by the beam and its cone at their distance, overlapping ones merged, and those
    less than ``gap_mm`` apart (a gap that no record falls in does not end a run)."""
    import math
    spec = sensor.spec
    half = spec.beam_mm / 2 + spec.fringe_mm
    cone = math.tan(math.radians(spec.cone_half_angle_deg))
    spans = sorted((lo - half - cone * d, hi + half + cone * d)
                   for lo, hi, d, _, _ in sensor._fps)
    best, cur = 0.0, None
    for lo, hi in spans:
        if cur is None or lo > cur[1] + gap_mm:
            cur = [lo, hi]
        else:
            cur[1] = max(cur[1], hi)
        best = max(best, cur[1] - cur[0])
    return best


@given(conveyor_scenarios(lo=0.1, hi=0.6), st.sampled_from(["paper-optimized", "adaptive",
                                                            "height"]),
       st.sampled_from(["instant", "integrating"]))
# 200 examples (about 3 s): at 25 it found the case below once in many sessions' runs, at 250
# (make soak) on each of three runs of the code before its fix
@settings(max_examples=examples(200), deadline=None)
# a leaf either side of the stem, nearer the sensor: its front half decided a plant and
# withdrawn by the stem in the same call was counted a plant that was never queued
@example(sc=ConveyorScenario(objects=[Stem(
    kind="plant", x_mm=150.0, lateral_mm=185.0, height_mm=190.0, d_lower_mm=4.0, d_upper_mm=3.0,
    lean=0.0, leaves=(Leaf(x_lo_mm=-9.5, x_hi_mm=9.5, h_lo_mm=60.0, h_hi_mm=80.0, lateral_mm=9.0),),
    ident=0, lean_lateral=0.0)], speed_m_s=0.1, origin=0, seed=0), model="adaptive", ai="instant")
# two stems 70 mm apart (found by a CI run, session 24): the second, closer than a and wider at
# the upper beam, withdraws the first after its window has opened, so the comb opens for both;
# the bench keeps the first among the withdrawn-late decisions (late_mm, since session 23)
@example(sc=ConveyorScenario(objects=[
    Stem(kind="plant", x_mm=164.0, lateral_mm=185.0, height_mm=190.0, d_lower_mm=4.0,
         d_upper_mm=3.0, lean=0.0, leaves=(), ident=0, lean_lateral=0.0),
    Stem(kind="plant", x_mm=234.0, lateral_mm=185.0, height_mm=190.0, d_lower_mm=5.0,
         d_upper_mm=3.75, lean=0.0, leaves=(), ident=1, lean_lateral=0.0)],
    speed_m_s=0.1, origin=0, seed=0), model="adaptive", ai="instant")
def test_every_comb_opening_follows_a_recognised_plant(sc, model, ai):
    outs, bench, prog, tap = run_pass(sc.objects, sc.speed_m_s, model, sc.seed, origin=sc.origin,
                                      ai_model=ai)
    # a row whose leaves merge on the lower beam into one run longer than stuck_mm is a
    # blocked sensor to the program (a fault, the comb held open: tested on its own); this
    # property is about rows without one (hypothesis found a plant's 31 mm leaf and a weed's
    # 15 mm behind it: a 46 mm run). Two footprints closer than a record's travel plus a
    # sensor sample's are one run to the program (hypothesis: a plant's leaf and a weed's
    # 0.6 mm apart at 0.15 m/s, where the paper's model records every 1.5 mm: 57 mm)
    gap = sc.speed_m_s * (prog.pb.sensor_sample_ms + 10)
    assume(_longest_run_mm(bench.lower, gap) < prog.pb.stuck_mm)
    assert prog.faults == 0 and prog.fault_events == 0
    # every open command comes after (and because of) a plant decision: one that stands, or
    # one withdrawn after its window had opened (the comb never closes on an opened window)
    decisions = len(bench.detections_mm) + len(bench.late_mm)
    assert bench.comb.commands <= decisions
    if not decisions:
        assert bench.comb.commands == 0
    # the scheduler served every plant it was given, in order
    assert prog.scheduler.served + prog.scheduler.count == prog.classifier.plants


# -- stateful: the program under random raw inputs ---------------------------------------------

class ProgramMachine(RuleBasedStateMachine):
    """Random AIW traces and encoder steps; a tiny model of the fault logic beside it."""

    @initialize(model=st.sampled_from(["paper-optimized", "adaptive", "diameter"]),
                origin=encoder_origins(travel_counts=2000))
    def setup(self, model, origin):
        self.prog = SoybeanProgram(SoybeanParams(model=model))
        self.img = ProcessImage()
        self.now = 0
        self.hc = origin
        self.first = True
        self.plants_seen = 0

    def _scan(self, lo, up, step):
        self.hc = wrap_dint(self.hc + step)
        self.img.HC[0] = self.hc
        self.img.AIW[8] = lo
        self.img.AIW[9] = up
        self.img.update_system_bits(self.first, self.now)
        self.first = False
        if self.prog.interrupt_period_ms:
            for t in range(self.now - 8, self.now + 1, 2):
                self.prog.interrupt(self.img, t)
        before = self.prog.classifier.plants
        self.prog.scan(self.img, self.now)
        self.now += 10
        self.broken = lo >= 32767 or lo < 4976 or up >= 32767 or up < 4976
        self.new_plants = self.prog.classifier.plants - before

    @rule(trace=raw_traces(max_size=40), step=st.integers(0, 60))
    def feed(self, trace, step):
        for raw in trace:
            self._scan(raw, RAW_OUT_OF_RANGE if raw != 32767 else raw, step)
            self.check_scan()

    @rule(lo=raw_traces(max_size=30, faults=False), up=raw_traces(max_size=30, faults=False),
          step=st.integers(10, 40))
    def objects(self, lo, up, step):
        for a, b in zip(lo, up):
            self._scan(a, b, step)
            self.check_scan()

    def check_scan(self):
        q0 = self.img.Q[0]
        faults = self.img.read(f"VW{STATUS['faults']}")
        if self.broken:
            assert faults & (FAULT_LOWER_BROKEN | FAULT_UPPER_BROKEN)
            assert q0 & 1, "a broken sensor must hold the comb open"
            assert self.new_plants == 0, "a broken sensor must never make a plant"
        assert bool(q0 & 2) == (faults != 0)
        assert bool(q0 & 1) == self.prog.comb_open
        assert self.img.read(f"VW{STATUS['comb_cmd']}") == (1 if q0 & 1 else 0)

    @invariant()
    def queue_bounded(self):
        if hasattr(self, "prog"):
            assert 0 <= self.prog.scheduler.count <= self.prog.scheduler.SIZE


ProgramMachine.TestCase.settings = settings(max_examples=examples(40), stateful_step_count=12,
                                            deadline=None)
TestProgramMachine = ProgramMachine.TestCase


# -- the program fed raw AIW values and HC0 directly ----------------------------------------------

from plc.soybean_program import FAULT_QUEUE, FAULT_UPPER_STUCK  # noqa: E402


class RawFeed:
    """SoybeanProgram on a bare process image: each scan the belt moves ``step`` counts and
    the two channels read the given raw values (INT0 samples them too for the adaptive model)."""

    def __init__(self, origin: int = 0, **params):
        self.prog = SoybeanProgram(SoybeanParams(**params))
        self.img = ProcessImage()
        self.now = 0
        self.hc = origin
        self.first = True
        self.log = []      # per scan: (hc, faults word, Q0.0, Q0.1, plants, hold_active)

    def scan(self, raw_lo: int, raw_up: int, step: int) -> None:
        self.hc = wrap_dint(self.hc + step)
        img = self.img
        img.HC[0] = self.hc
        img.AIW[8], img.AIW[9] = raw_lo, raw_up
        img.update_system_bits(self.first, self.now)
        self.first = False
        period = self.prog.interrupt_period_ms
        if period:
            for t in range(self.now - 10 + period, self.now + 1, period):
                self.prog.interrupt(img, t)
        self.prog.scan(img, self.now)
        self.now += 10
        self.log.append((self.hc, img.read(f"VW{STATUS['faults']}"), img.Q[0] & 1,
                         (img.Q[0] >> 1) & 1, self.prog.classifier.plants,
                         self.prog.hold_active))


NEAR, FAR = raw_for_mm(200.0), RAW_OUT_OF_RANGE


def feed_plants(f: RawFeed, n: int, step: int = 30, every: int = 34, on=(0, 1), watch=None):
    """``n`` plants ``every`` scans apart, each seen by both sensors on the records ``on``;
    ``watch(plant)`` after every scan."""
    for plant in range(n):
        for k in range(every):
            raw = NEAR if k in on else FAR
            f.scan(raw, raw, step)
            if watch is not None:
                watch(plant)


def test_an_upper_stuck_sensor_sets_bit_8_holds_the_comb_open_and_makes_no_plant():
    f = RawFeed(model="height")
    step = 30                                   # 3 mm a scan: 0.3 m/s
    for _ in range(20):
        f.scan(FAR, FAR, step)
    assert all(r[1] == 0 and not r[2] for r in f.log)
    start = len(f.log)
    for k in range(60):                         # the upper beam blocked for 180 mm of travel
        f.scan(NEAR if k % 10 < 2 else FAR, NEAR, step)
    stuck = [r for r in f.log[start:] if r[1] & FAULT_UPPER_STUCK]
    # stuck_mm = 45 mm: the bit comes once the in-range run is longer than that
    first = f.log.index(stuck[0])
    # stuck_mm = 45 mm = 450 counts: a run of exactly that is not stuck, one scan more is
    assert f.log[first][0] - f.log[start][0] == 450 + step
    assert all(r[1] == FAULT_UPPER_STUCK for r in f.log[first:])
    assert all(r[2] and r[3] for r in f.log[first:])          # comb open, fault lamp on
    assert f.log[-1][4] == f.log[first][4]                     # no plant while it is stuck
    assert f.img.read(f"VW{STATUS['faults']}") == FAULT_UPPER_STUCK
    assert f.prog.fault_events == 1


def test_after_an_upper_fault_the_comb_stays_open_for_fault_hold_mm():
    f = RawFeed(model="paper-optimized")
    step = 30
    for _ in range(10):
        f.scan(FAR, FAR, step)
    for _ in range(10):
        f.scan(FAR, 0, step)                    # upper wire broken (0 mA) for 10 scans
    cleared = len(f.log)
    for _ in range(80):
        f.scan(FAR, FAR, step)
    assert all(r[1] == FAULT_UPPER_BROKEN and r[2] and r[3] for r in f.log[10:cleared])
    hold_cnt = f.prog.params.fault_hold_mm * 10          # 150 mm = 1500 counts
    after = f.log[cleared:]
    t0 = after[0][0]                                     # the first scan without the fault
    for hc, faults, comb, lamp, _, hold in after:
        assert faults == 0 and not lamp                  # the fault itself is over
        assert comb == (hc - t0 < hold_cnt) == hold      # the hold runs out after 150 mm
    assert not after[-1][2]


def test_a_full_avoidance_queue_sets_bit_16_and_opens_the_comb():
    """With the comb 2 m behind the sensors, plants every 100 mm keep 20 in flight: more than
    the queue's 16. The 17th sets the queue fault (bit 16): the comb opens for it."""
    f = RawFeed(model="height", sensor_to_comb_mm=2000)
    step = 30
    for _ in range(5):
        f.scan(FAR, FAR, step)
    overflow_at = []

    def watch(plant):
        if not overflow_at and f.log[-1][1] & FAULT_QUEUE:
            overflow_at[:] = [plant, len(f.log) - 1]

    feed_plants(f, 20, step, watch=watch)       # 102 mm a plant: 2 records on its stem
    assert f.prog.scheduler.SIZE == 16
    assert overflow_at and overflow_at[0] == 16   # the 17th plant
    row = f.log[overflow_at[1]]
    assert row[1] == FAULT_QUEUE and row[2] and row[3]
    assert f.prog.fault_events >= 1
    assert f.prog.scheduler.count <= 16


def test_int0_records_every_sample_while_the_main_scan_stalls():
    """Adaptive: INT0 runs the record counters on each sample itself; a main scan that is late
    loses none of them (no buffer to overflow)."""
    f = RawFeed(model="adaptive")
    f.scan(FAR, FAR, 0)
    prog, img = f.prog, f.img
    assert prog.interrupt_period_ms == 2
    img.AIW[8], img.AIW[9] = NEAR, FAR
    for k in range(70):                        # the main scan stalled: INT0 ran 70 times
        img.HC[0] = 1000 + k
        prog.interrupt(img, 10 + 2 * k)
    assert (prog.lower.c, prog.lower.first, prog.lower.last) == (70, 1000, 1069)
    assert prog.upper.c == 0


def test_int0_writes_the_comb_command_at_once():
    """Adaptive: a plant's window opens at the first INT0 past its time; the interrupt writes
    Q0.0 into the image itself (an immediate output), before any main scan."""
    f = RawFeed(model="adaptive")
    f.scan(FAR, FAR, 0)
    prog, img = f.prog, f.img
    prog.scheduler(1, [5000] + [0] * 4, 4000, 0.0)   # a plant queued at 5000 counts, at rest
    open_at = prog.scheduler.q_open[prog.scheduler.head]
    img.AIW[8], img.AIW[9] = FAR, FAR
    t = 10
    for hc in (open_at - 2, open_at - 1):
        img.HC[0] = hc
        prog.interrupt(img, t)
        t += 2
        assert img.Q[0] & 1 == 0 and not prog.comb_open
    img.HC[0] = open_at
    prog.interrupt(img, t)
    assert img.Q[0] & 1 == 1 and prog.comb_open
    assert img.Q[0] & 2 == 0                   # no fault, and Q0.1 is the scan's


def test_the_scan_leaves_the_adaptive_models_fbs_to_int0():
    """Once INT0 ran, the main scan calls neither the classifier nor the scheduler (on a PLC
    INT0 may interrupt it anywhere): Q0.0 stays as the last INT0 left it, even where the
    scan's own position is past a window's opening, until the next INT0."""
    f = RawFeed(model="adaptive")
    f.scan(FAR, FAR, 0)
    prog, img = f.prog, f.img
    prog.scheduler(1, [5000] + [0] * 4, 4000, 0.0)
    open_at = prog.scheduler.q_open[prog.scheduler.head]
    img.AIW[8], img.AIW[9] = FAR, FAR
    img.HC[0] = open_at - 1
    prog.interrupt(img, 12)
    objects = prog.classifier.objects
    img.HC[0] = open_at + 5
    img.update_system_bits(False, 20)
    prog.scan(img, 20)
    assert img.Q[0] & 1 == 0 and not prog.comb_open and prog.lower.c == 0
    assert prog.classifier.objects == objects
    prog.interrupt(img, 22)
    assert img.Q[0] & 1 == 1


def test_the_comb_lead_counts_the_period_of_whatever_records_the_samples():
    """A window is commanded at the first call past its time of the task that queued it: the
    adaptive model's lead counts one interrupt period while INT0 runs, a 10 ms scan where no
    timed interrupt runs (a host without INT0: the scan records and sets Q0.0), and the
    interrupt period again once INT0 runs. The paper's models always count the scan."""
    with_int0 = RawFeed(model="adaptive", interrupt_ms=3)
    without = RawFeed(model="adaptive", interrupt_ms=3)
    paper = RawFeed(model="paper-optimized")
    for k in range(6):
        with_int0.scan(FAR, FAR, 60)
        assert with_int0.prog.scheduler.scan_ms == 3 and with_int0.prog.int0_ran is False
        img = without.img
        img.HC[0] = without.hc = without.hc + 60
        img.update_system_bits(k == 0, without.now)
        without.prog.scan(img, without.now)
        without.now += 10
        assert without.prog.scheduler.scan_ms == 10
        paper.scan(FAR, FAR, 60)
        assert paper.prog.scheduler.scan_ms == 10
    without.prog.interrupt(without.img, without.now + 3)
    assert without.prog.scheduler.scan_ms == 3
    # what the period means: the same plant at the same speed, queued with a scan's lead,
    # opens its window 7 ms of travel (6 counts a ms) earlier than with a 3 ms INT0's
    opens = []
    for scan_ms in (10, 3):
        s = without.prog.scheduler
        s.scan_ms = scan_ms
        s(1, [90000] + [0] * 4, 80000, 600.0)
        opens.append(s.q_open[s.head + s.count - 1])
    assert opens[1] - opens[0] == 7 * 6


def test_every_parameter_reaches_its_function_block():
    """The V-memory block in the FBs' units: lengths in encoder counts (counts_per_m / 1000
    per mm), the calibration of formula (1) in mm per raw count, times in ms."""
    p = SoybeanParams(model="adaptive", d_min_mm=130, d_max_mm=270, n_mm=7, m_mm=11,
                      spacing_a_mm=60, spacing_b_mm=140, spacing_skips=3, c_min=3, c_leaf=6,
                      sensor_to_comb_mm=120, comb_zone_mm=12, comb_margin_mm=8,
                      sensor_lag_ms=6, servo_open_ms=70, sensor_sample_ms=5, interrupt_ms=3,
                      counts_per_m=20000, stuck_mm=50, wire_break_raw=5000, fault_hold_mm=160,
                      cal_slope_x1e7=7000, cal_intercept_x1000=8100, stem_min_x10_mm=45,
                      upper_min_x10_mm=35, leaf_max_x10_mm=140, dz_mm=12)
    for prog in (SoybeanProgram(p), _applied_through_v_memory(p)):
        for rc in (prog.lower, prog.upper):
            assert (rc.d_min, rc.d_max, rc.n, rc.settle) == (130.0, 270.0, 7.0, True)
            assert type(rc.d_min) is float
        c = prog.classifier
        assert (c.model, c.m_cnt, c.a_cnt, c.b_cnt, c.s_cnt, c.skips) == (5, 220, 1200, 2800,
                                                                          2000, 3)
        assert (c.c_min, c.c_leaf, c.stem_min_cnt, c.leaf_max_cnt, c.upper_min_cnt) == (
            3, 6, 90, 280, 70)
        assert c.dz_mm == 12.0 and type(c.dz_mm) is float
        s = prog.scheduler
        assert (s.L_cnt, s.zone_cnt, s.margin_cnt, s.open_ms, s.lag_ms) == (2400, 240, 160,
                                                                           70, 6)
        assert s.counts_per_mm == prog.speed.counts_per_mm == prog.counts_per_mm == 20.0
        assert c.counts_per_mm == 20.0          # the depth rule weighs mm along the row
        assert (prog.stuck_cnt, prog.hold_cnt, prog.wire_break_raw, prog.sensor_ms) == (
            1000, 3200, 5000, 5)
        assert prog.slope == pytest.approx(0.0007 * 10) and prog.intercept == pytest.approx(81.0)
        assert prog.adaptive and prog.interrupt_period_ms == 3
    paper = SoybeanProgram(SoybeanParams(model="paper-optimized"))
    assert not paper.adaptive and paper.interrupt_period_ms == 0
    assert not paper.lower.settle and not paper.upper.settle


def _applied_through_v_memory(p):
    """A program started on the defaults that gets ``p`` written into VW1000... by a client."""
    prog = SoybeanProgram()
    img = ProcessImage()
    img.update_system_bits(True, 0)
    prog.scan(img, 0)
    for i, w in enumerate(p.to_words()):
        img.set_word("V", PARAM_BASE + 2 * i, w)
    img.update_system_bits(False, 10)
    prog.scan(img, 10)
    assert prog.params.as_dict() == p.as_dict() and prog.param_errors == 0
    return prog


def test_status_words_show_what_the_program_sees():
    f = RawFeed(model="height")
    step = 30
    for _ in range(5):
        f.scan(FAR, FAR, step)
    feed_plants(f, 3, step)
    f.scan(NEAR, raw_for_mm(150.0), step)          # both in range now
    prog, img = f.prog, f.img

    def word(name):
        return img.read(f"VW{STATUS[name]}", signed=True)

    assert word("plants") == prog.classifier.plants == 3
    assert word("objects") == prog.classifier.objects == 3 and word("rejected") == 0
    assert word("faults") == 0 and word("fault_events") == 0
    assert word("speed_mm_s") == 300
    assert word("lower_c") == 1 and word("upper_c") == 1
    assert word("lower_d_x10_mm") == int(prog.slope * NEAR * 10 + prog.intercept * 10)
    assert abs(word("lower_d_x10_mm") - 2000) <= 1 and abs(word("upper_d_x10_mm") - 1500) <= 1
    assert word("queue") == prog.scheduler.count
    assert word("comb_cmd") == (1 if prog.comb_open else 0) == img.Q[0] & 1


def test_int0_samples_aiw16_as_the_lower_and_aiw18_as_the_upper_sensor():
    prog = SoybeanProgram(SoybeanParams(model="adaptive"))
    img = ProcessImage()
    img.HC[0], img.AIW[8], img.AIW[9], img.AIW[10] = 1234, NEAR, FAR, NEAR
    prog.interrupt(img, 2)
    assert (prog.lower.c, prog.lower.first, prog.upper.c) == (1, 1234, 0)
    img.HC[0], img.AIW[8], img.AIW[9] = 1240, FAR, NEAR
    prog.interrupt(img, 4)
    assert (prog.lower.c, prog.upper.c, prog.upper.first) == (0, 1, 1240)


def test_the_wire_break_threshold_itself_is_a_reading():
    """raw = wire_break_raw (3.6 mA) is still a (low) reading; one count less is a broken
    loop."""
    f = RawFeed(model="height")
    wb = f.prog.wire_break_raw
    f.scan(wb, wb, 30)
    assert f.log[-1][1] == 0
    f.scan(wb - 1, wb, 30)
    assert f.log[-1][1] == FAULT_LOWER_BROKEN
    f.scan(wb, wb - 1, 30)
    assert f.log[-1][1] == FAULT_UPPER_BROKEN


def test_a_negative_parameter_arrives_signed_and_every_refusal_is_counted():
    prog = SoybeanProgram()
    img = ProcessImage()
    img.update_system_bits(True, 0)
    prog.scan(img, 0)
    a = SoybeanParams.address_of("cal_intercept_x1000")
    img.write(f"VW{a}", -250)                 # d_cm = 0.0007239 raw - 0.25
    img.update_system_bits(False, 10)
    prog.scan(img, 10)
    assert prog.params.cal_intercept_x1000 == -250
    assert prog.intercept == pytest.approx(-2.5)
    m = SoybeanParams.address_of("m_mm")
    for k, bad in enumerate((500, -1)):
        img.write(f"VW{m}", bad)
        prog.scan(img, 20 + 10 * k)
        assert img.read(f"VW{m}") == 9
    assert prog.param_errors == 2


def test_a_scan_with_one_int0_sample_records_that_sample():
    """The adaptive model records what INT0 sampled, however few samples there are: with one
    (a scan that came 2 ms after the last), it is that one, not the scan's own reading."""
    f = RawFeed(model="adaptive")
    f.scan(FAR, FAR, 0)
    prog, img = f.prog, f.img
    img.HC[0], img.AIW[8], img.AIW[9] = 100, NEAR, FAR
    prog.interrupt(img, 12)                       # INT0 saw the stem at 200 mm
    img.AIW[8] = raw_for_mm(250.0)                # the scan's own reading differs
    img.update_system_bits(False, 20)
    prog.scan(img, 20)
    assert prog.lower.x and abs(prog.lower.d_prev - 200.0) < 1.0
