"""OB1 and INT0 of the soybean seedling-avoidance program, wired to S7-200 SMART addresses.

I/O (Table 1 of the paper, plus the outputs):

==========  ==================================================================
I0.0, I0.1  tacho-wheel encoder A/B -> HSC0 (quadrature x4), value in HC0
AIW16       lower laser ranging sensor (EM AE04 channel 0, 0-20 mA range)
AIW18       upper laser ranging sensor (EM AE04 channel 1)
Q0.0        comb open command to the servo drive (the RS485 link sends it)
Q0.1        fault lamp (any sensor fault or queue overflow)
VW1000...   parameter block (plc.soybean_params.PARAMS, in table order)
VW1100...   status words (plc.soybean_params.STATUS_WORDS, in table order)
==========  ==================================================================

The paper's models work on one record per 10 ms scan: OB1 reads AIW16/AIW18 and HC0 itself.
The ``adaptive`` model runs in timed interrupt 0 (every ``interrupt_ms``, 2 ms by default):
INT0 takes HC0, AIW16 and AIW18, runs the record counters, the classifier and the avoidance
scheduler on that sample and writes Q0.0 at once (an immediate output, ``=I Q0.0`` on the
S7-200 SMART; in IEC terms a 2 ms task that writes its outputs as it ends), so the 4 ms sensor
is seen in full, a decision is taken within 2 ms of its sample and the comb command goes out
within 2 ms of its time (the scheduler's lead counts one interrupt period, not one 10 ms scan;
where no timed interrupt runs, the scan records the samples and the lead counts its 10 ms).
OB1 keeps the 10 ms scan: the belt speed, the faults, the parameter block, the status words and
Q0.0 again at the scan's position.

Faults fail safe: a raw 32767 (overflow / wire break) or a raw below ``wire_break_raw`` (a
4-20 mA sensor read at under 3.6 mA: a broken loop) or an in-range run longer than
``stuck_mm`` (a stuck or blocked sensor) sets a fault bit, disables the classifier (no plant is
made from a faulty channel) and holds the comb open until the belt has moved ``fault_hold_mm``
past the end of the fault (not weeding beats cutting a seedling).
"""

from __future__ import annotations

from plc.decl import ARRAY, BOOL, DINT, INT, REAL, TIME, f32, function, idiv
from plc.image import ProcessImage
from plc.program_io import ScanProgram
from plc.soybean import (M_ADAPTIVE, AvoidanceScheduler, EncoderSpeed, RecordCounter,
                         SoybeanClassifier, dint_diff)
from plc.soybean_params import (PARAMS, STATUS_BASE, STATUS_WORDS, SoybeanParamBlock,
                                SoybeanParams)

__all__ = ["SoybeanProgram", "record_mm", "record_ok", "FAULT_LOWER_BROKEN", "FAULT_UPPER_BROKEN", "FAULT_LOWER_STUCK",
           "FAULT_UPPER_STUCK", "FAULT_QUEUE", "RAW_OVERFLOW"]

FAULT_LOWER_BROKEN = 1
FAULT_UPPER_BROKEN = 2
FAULT_LOWER_STUCK = 4
FAULT_UPPER_STUCK = 8
FAULT_QUEUE = 16
RAW_OVERFLOW = 32767


@function
def record_mm(raw: INT, slope: REAL, intercept: REAL) -> REAL:
    """Formula (1) in REAL arithmetic: the distance in mm of a raw AIW value."""
    return f32(f32(slope * raw) + intercept)


@function
def record_ok(raw: INT, wire_break_raw: INT) -> BOOL:
    """A raw AIW value that can come from a working 4-20 mA sensor (no wire break, no
    overflow)."""
    return wire_break_raw <= raw < RAW_OVERFLOW


class SoybeanProgram(ScanProgram):
    """OB1 and INT0 of the soybean program (PROGRAM Soybean in ST).

    ``now`` is CURRENT_TIME, ``first_scan`` is SM0.1; ``int0`` TRUE makes the call the timed
    interrupt (it samples the inputs into the ring buffer and returns). ``vw`` is the parameter
    block as V memory holds it (clients write it), ``pb`` the block in force: a changed ``vw``
    is checked and taken, or refused and written back.
    """

    ST_NAME = "Soybean"
    VAR_INPUT = {"now": TIME, "first_scan": BOOL, "int0": BOOL}
    VAR_OUTPUT = {}
    #: I/O: variable -> (IEC address, type, S7-200 SMART address, direction)
    LOCATED = {"hc0": ("%ID1000", DINT, "HC0", "in"),
               "raw_lo": ("%IW16", INT, "AIW16", "in"),
               "raw_up": ("%IW18", INT, "AIW18", "in"),
               "q_comb": ("%QX0.0", BOOL, "Q0.0", "out"),
               "q_fault": ("%QX0.1", BOOL, "Q0.1", "out")}
    PARAMS_BLOCK = SoybeanParams
    PARAMS_VAR = "vw"
    STATUS_VAR = "status"
    STATUS_BASE = STATUS_BASE
    # a warm restart keeps the parameter block (V memory: on the S7-200 SMART a retentive
    # range, VB1000-VB1099) and the fault count; the classifier keeps its counters
    RETAIN = ("vw", "pb", "fault_events")
    VAR = {
        "hc0": DINT, "raw_lo": INT, "raw_up": INT, "q_comb": BOOL, "q_fault": BOOL,
        "vw": SoybeanParamBlock, "pb": SoybeanParamBlock,
        "status": ARRAY(len(STATUS_WORDS), INT),
        "lower": RecordCounter, "upper": RecordCounter, "classifier": SoybeanClassifier,
        "speed": EncoderSpeed, "scheduler": AvoidanceScheduler,
        # INT0 ran since the last scan (adaptive: it recorded the samples); the travel of one
        # sensor period at the last scan's speed, for INT0
        "int0_ran": BOOL, "q_cnt": DINT,
        "faults": INT, "fault_events": INT, "hold_active": BOOL, "hold_from": DINT,
        "param_errors": INT, "comb_open": BOOL, "lower_stuck": BOOL, "upper_stuck": BOOL,
        "overflows_seen": INT,
        # from the parameter block (_apply)
        "counts_per_mm": REAL, "slope": REAL, "intercept": REAL, "stuck_cnt": DINT,
        "hold_cnt": DINT, "wire_break_raw": INT, "sensor_ms": INT, "adaptive": BOOL,
    }

    def __init__(self, params: SoybeanParams | None = None) -> None:
        p = params if params is not None else SoybeanParams()
        self.now = 0
        self.first_scan = False
        self.int0 = False
        self.hc0 = 0
        self.raw_lo = 0
        self.raw_up = 0
        self.q_comb = False
        self.q_fault = False
        self.pb = SoybeanParamBlock()
        self.pb.set_words(p.to_words())
        self.vw = self.pb.copy()
        self.status = [0] * len(STATUS_WORDS)
        self.lower = RecordCounter()
        self.upper = RecordCounter()
        self.classifier = SoybeanClassifier()
        self.speed = EncoderSpeed()
        self.scheduler = AvoidanceScheduler()
        self.int0_ran = False
        self.q_cnt = 0
        self.faults = 0
        self.fault_events = 0
        self.hold_active = False
        self.hold_from = 0
        self.param_errors = 0
        self.comb_open = False
        self.lower_stuck = False
        self.upper_stuck = False
        self.overflows_seen = 0
        self.counts_per_mm = 0.0
        self.slope = 0.0
        self.intercept = 0.0
        self.stuck_cnt = 0
        self.hold_cnt = 0
        self.wire_break_raw = 0
        self.sensor_ms = 0
        self.adaptive = False
        self._apply()

    # -- host side: the block as a validated ParamBlock (the image: ScanProgram) -----------
    @property
    def params(self) -> SoybeanParams:
        """The block in force, as a validated :class:`SoybeanParams`."""
        return SoybeanParams.from_words(self.pb.words())

    @property
    def interrupt_period_ms(self) -> int:
        """Timed interrupt 0 runs only for the adaptive model (0 = disabled)."""
        return self.pb.interrupt_ms if self.pb.model == M_ADAPTIVE else 0

    # -- parameters ---------------------------------------------------------------------------
    def _apply(self) -> None:
        """Take the block in force into the FBs (their state, queues and counters stay)."""
        cpm: REAL = f32(float(self.pb.counts_per_m) / 1000.0)
        self.counts_per_mm = cpm
        self.slope = f32(float(self.pb.cal_slope_x1e7) / 1000000.0)        # mm per count
        self.intercept = f32(float(self.pb.cal_intercept_x1000) / 100.0)    # mm
        self.lower.d_min = float(self.pb.d_min_mm)
        self.lower.d_max = float(self.pb.d_max_mm)
        self.lower.n = float(self.pb.n_mm)
        self.upper.d_min = float(self.pb.d_min_mm)
        self.upper.d_max = float(self.pb.d_max_mm)
        self.upper.n = float(self.pb.n_mm)
        self.adaptive = self.pb.model == M_ADAPTIVE
        self.lower.settle = self.adaptive     # settling points extend a run (ours)
        self.upper.settle = self.adaptive
        self.classifier.model = self.pb.model
        self.classifier.m_cnt = int(f32(float(self.pb.m_mm) * cpm))
        self.classifier.a_cnt = int(f32(float(self.pb.spacing_a_mm) * cpm))
        self.classifier.b_cnt = int(f32(float(self.pb.spacing_b_mm) * cpm))
        self.classifier.s_cnt = idiv(self.classifier.a_cnt + self.classifier.b_cnt, 2)
        self.classifier.skips = self.pb.spacing_skips
        self.classifier.c_min = self.pb.c_min
        self.classifier.c_leaf = self.pb.c_leaf
        self.classifier.stem_min_cnt = int(f32(f32(float(self.pb.stem_min_x10_mm) * cpm) / 10.0))
        self.classifier.leaf_max_cnt = int(f32(f32(float(self.pb.leaf_max_x10_mm) * cpm) / 10.0))
        self.classifier.dz_mm = float(self.pb.dz_mm)
        self.classifier.counts_per_mm = cpm
        self.classifier.upper_min_cnt = int(f32(f32(float(self.pb.upper_min_x10_mm) * cpm) /
                                                10.0))
        self.speed.counts_per_mm = cpm
        self.scheduler.L_cnt = int(f32(float(self.pb.sensor_to_comb_mm) * cpm))
        self.scheduler.zone_cnt = int(f32(float(self.pb.comb_zone_mm) * cpm))
        self.scheduler.margin_cnt = int(f32(float(self.pb.comb_margin_mm) * cpm))
        self.scheduler.open_ms = self.pb.servo_open_ms
        self.scheduler.lag_ms = self.pb.sensor_lag_ms
        self.scheduler.latency_ms = self.pb.servo_latency_ms
        self.scheduler.counts_per_mm = cpm
        self.stuck_cnt = int(f32(float(self.pb.stuck_mm) * cpm))
        self.hold_cnt = int(f32(float(self.pb.fault_hold_mm) * cpm))
        self.wire_break_raw = self.pb.wire_break_raw
        self.sensor_ms = self.pb.sensor_sample_ms

    # -- OB1 --------------------------------------------------------------------------------------
    def _broken(self, raw: INT) -> BOOL:
        return raw >= RAW_OVERFLOW or raw < self.wire_break_raw

    def _record(self, hc: DINT, raw_lo: INT, raw_up: INT, q_cnt: DINT, enable: BOOL) -> None:
        """One record of both sensors: the record counters, the classifier, the scheduler."""
        lo_ok: BOOL = record_ok(raw_lo, self.wire_break_raw)
        up_ok: BOOL = record_ok(raw_up, self.wire_break_raw)
        self.lower(record_mm(raw_lo, self.slope, self.intercept), lo_ok, hc)
        self.upper(record_mm(raw_up, self.slope, self.intercept), up_ok, hc)
        self.lower_stuck = self.lower.c > 0 and dint_diff(hc, self.lower.first) > self.stuck_cnt
        self.upper_stuck = self.upper.c > 0 and dint_diff(hc, self.upper.first) > self.stuck_cnt
        self.classifier.body(
            hc, enable and lo_ok and up_ok and not self.lower_stuck and not self.upper_stuck,
            q_cnt, self.lower.done, self.lower.c, self.lower.first, self.lower.run_c,
            self.lower.run_first, self.lower.run_last, self.lower.run_d_mm, self.lower.run_d_ok,
            self.upper.done, self.upper.c, self.upper.first, self.upper.run_first,
            self.upper.run_last, self.upper.run_d_mm, self.upper.run_d_ok)
        if self.classifier.n_new > 0 or self.classifier.n_retract > 0:
            # a withdrawn plant's window is cancelled, then the new plants are queued
            self.scheduler(self.classifier.n_new, self.classifier.new_pos, hc,
                           self.speed.mm_per_s, self.classifier.n_retract > 0,
                           self.classifier.retract_pos[self.classifier.retracted & 3],
                           self.classifier.new_early, self.classifier.new_late)

    def _comb(self, hc: DINT, v: REAL) -> None:
        """Q0.0 from the scheduler at ``hc``, open on a fault and while the hold runs."""
        # every input named: an FB input keeps its last value in ST (cancel_now above all)
        sched: BOOL = self.scheduler(0, self.classifier.new_pos, hc, v, False, 0,
                                     self.classifier.new_early, self.classifier.new_late)
        self.comb_open = sched or self.faults != 0 or self.hold_active
        self.q_comb = self.comb_open

    def body(self) -> None:
        if self.int0:
            # INT0, the timed interrupt (adaptive; not enabled for the paper's models): this
            # sample through the counters, the classifier and the scheduler, Q0.0 at once. The
            # faults, the hold and the speed are the last scan's
            if self.adaptive:
                # a window it queues is commanded at the first INT0 past its time
                self.scheduler.scan_ms = self.pb.interrupt_ms
                self._record(self.hc0, self.raw_lo, self.raw_up, self.q_cnt, self.faults == 0)
                self._comb(self.hc0, self.speed.mm_per_s)
                self.int0_ran = True
            return
        self._check_block()
        hc: DINT = self.hc0
        v: REAL = self.speed(hc, self.now)
        self.q_cnt = int(f32(f32(f32(v * self.sensor_ms) / 1000.0) * self.counts_per_mm))
        # the adaptive model's INT0 owns the counters, the classifier and the scheduler: on a
        # PLC it may interrupt this scan anywhere, so the scan does not call them then
        in_int0: BOOL = self.adaptive and self.int0_ran
        if not in_int0:
            # the paper's models, and the adaptive one where no timed interrupt runs: one
            # record a scan, and a window it queues is commanded at the first scan past its
            # time (the lead counts a 10 ms scan, not an interrupt period)
            self.scheduler.scan_ms = 10
            self._record(hc, self.raw_lo, self.raw_up, self.q_cnt, self.faults == 0)
        self.int0_ran = False
        # faults from this scan's values
        now_faults: INT = 0
        if self._broken(self.raw_lo):
            now_faults += FAULT_LOWER_BROKEN
        if self._broken(self.raw_up):
            now_faults += FAULT_UPPER_BROKEN
        if self.lower_stuck:
            now_faults += FAULT_LOWER_STUCK
        if self.upper_stuck:
            now_faults += FAULT_UPPER_STUCK
        if self.scheduler.overflows != self.overflows_seen:
            now_faults += FAULT_QUEUE
            self.overflows_seen = self.scheduler.overflows
        if now_faults != 0 and self.faults == 0:
            # (the classifier forgets what it had half seen: it is called disabled from now)
            self.fault_events += 1
        if self.faults != 0 and now_faults == 0:
            self.hold_active = True      # keep the comb open for plants not classified
            self.hold_from = hc
        self.faults = now_faults
        if self.hold_active and dint_diff(hc, self.hold_from) >= self.hold_cnt:
            self.hold_active = False
        if in_int0:
            # the comb as the last INT0 left it (one BOOL read), with this scan's faults
            self.comb_open = self.scheduler.comb_open or self.faults != 0 or self.hold_active
            self.q_comb = self.comb_open
        else:
            self._comb(hc, v)
        self.q_fault = self.faults != 0
        # status words (STATUS_WORDS order)
        self.status[0] = self.classifier.plants
        self.status[1] = self.classifier.objects
        self.status[2] = self.classifier.rejected
        self.status[3] = self.faults
        self.status[4] = self.fault_events
        self.status[5] = int(v)
        self.status[6] = self.lower.c
        self.status[7] = self.upper.c
        self.status[8] = int(f32(record_mm(self.raw_lo, self.slope, self.intercept) * 10.0))
        self.status[9] = int(f32(record_mm(self.raw_up, self.slope, self.intercept) * 10.0))
        self.status[10] = self.scheduler.count
        self.status[11] = 1 if self.comb_open else 0
        self.status[12] = self.classifier.last_why
