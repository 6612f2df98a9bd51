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
The ``adaptive`` model also uses timed interrupt 0 (every ``interrupt_ms``, 2 ms by default):
INT0 copies HC0, AIW16 and AIW18 into a ring buffer, and OB1 runs the record counters over
every buffered sample, so the 4 ms sensor is seen in full while the main scan keeps 10 ms.

Faults fail safe: a raw 32767 (overflow / wire break) or a raw below ``wire_break_raw`` (a
4-20 mA sensor read at under 3.6 mA: a broken loop) or an in-range run longer than
``stuck_mm`` (a stuck or blocked sensor) sets a fault bit, disables the classifier (no plant is
made from a faulty channel) and holds the comb open until the belt has moved ``fault_hold_mm``
past the end of the fault (not weeding beats cutting a seedling).
"""

from __future__ import annotations

from plc.image import ProcessImage
from plc.soybean import (M_ADAPTIVE, AvoidanceScheduler, EncoderSpeed, RecordCounter,
                         SoybeanClassifier, dint_diff)
from plc.soybean_params import (PARAM_BASE, PARAMS, STATUS_BASE, ParameterError,
                                SoybeanParams)

__all__ = ["SoybeanProgram", "FAULT_LOWER_BROKEN", "FAULT_UPPER_BROKEN", "FAULT_LOWER_STUCK",
           "FAULT_UPPER_STUCK", "FAULT_QUEUE", "RAW_OVERFLOW"]

FAULT_LOWER_BROKEN = 1
FAULT_UPPER_BROKEN = 2
FAULT_LOWER_STUCK = 4
FAULT_UPPER_STUCK = 8
FAULT_QUEUE = 16
RAW_OVERFLOW = 32767
_ISR_SIZE = 64
_PBLOCK_BYTES = 2 * len(PARAMS)


class SoybeanProgram:
    """VAR lower, upper : RecordCounter; classifier : SoybeanClassifier; speed : EncoderSpeed;
    scheduler : AvoidanceScheduler; isr_hc, isr_lo, isr_up : ARRAY[0..63]; isr_n : INT;
    faults, fault_events : INT; hold_active : BOOL; hold_from : DINT; END_VAR"""

    def __init__(self, params: SoybeanParams | None = None) -> None:
        self.params = params if params is not None else SoybeanParams()
        self.lower = RecordCounter()
        self.upper = RecordCounter()
        self.classifier = SoybeanClassifier()
        self.speed = EncoderSpeed()
        self.scheduler = AvoidanceScheduler()
        self.isr_hc = [0] * _ISR_SIZE
        self.isr_lo = [0] * _ISR_SIZE
        self.isr_up = [0] * _ISR_SIZE
        self.isr_n = 0
        self.isr_lost = 0
        self.faults = 0
        self.fault_events = 0
        self.hold_active = False
        self.hold_from = 0
        self.param_errors = 0
        self.comb_open = False
        self.lower_stuck = False
        self.upper_stuck = False
        self._pblock = b""
        self._apply(self.params)

    # -- parameters ---------------------------------------------------------------------------
    def _apply(self, p: SoybeanParams) -> None:
        self.params = p
        cpm = p.counts_per_m / 1000.0
        self.counts_per_mm = cpm
        self.slope = p.cal_slope_x1e7 * 1e-7 * 10.0     # mm per count
        self.intercept = p.cal_intercept_x1000 * 1e-3 * 10.0  # mm
        for rc in (self.lower, self.upper):
            rc.d_min, rc.d_max, rc.n = float(p.d_min_mm), float(p.d_max_mm), float(p.n_mm)
            rc.settle = p.model == M_ADAPTIVE   # settling points extend a run (ours)
        c = self.classifier
        c.model = p.model
        c.m_cnt = int(p.m_mm * cpm)
        c.a_cnt = int(p.spacing_a_mm * cpm)
        c.b_cnt = int(p.spacing_b_mm * cpm)
        c.s_cnt = (c.a_cnt + c.b_cnt) // 2
        c.skips = p.spacing_skips
        c.c_min, c.c_leaf = p.c_min, p.c_leaf
        c.stem_min_cnt = int(p.stem_min_x10_mm * cpm / 10.0)
        c.leaf_max_cnt = int(p.leaf_max_x10_mm * cpm / 10.0)
        c.dz_mm = float(p.n_mm)
        c.upper_min_cnt = int(p.upper_min_x10_mm * cpm / 10.0)
        self.speed.counts_per_mm = cpm
        s = self.scheduler
        s.L_cnt = int(p.sensor_to_comb_mm * cpm)
        s.zone_cnt = int(p.comb_zone_mm * cpm)
        s.margin_cnt = int(p.comb_margin_mm * cpm)
        s.open_ms = p.servo_open_ms
        s.lag_ms = p.sensor_lag_ms
        s.counts_per_mm = cpm
        self.stuck_cnt = int(p.stuck_mm * cpm)
        self.hold_cnt = int(p.fault_hold_mm * cpm)
        self.wire_break_raw = p.wire_break_raw
        self.sensor_ms = p.sensor_sample_ms
        self.adaptive = p.model == M_ADAPTIVE

    @property
    def interrupt_period_ms(self) -> int:
        """Timed interrupt 0 runs only for the adaptive model (0 = disabled)."""
        return self.params.interrupt_ms if self.adaptive else 0

    def _write_params(self, image: ProcessImage) -> None:
        for i, w in enumerate(self.params.to_words()):
            image.set_word("V", PARAM_BASE + 2 * i, w)
        self._pblock = bytes(image.V[PARAM_BASE:PARAM_BASE + _PBLOCK_BYTES])

    def _check_params(self, image: ProcessImage) -> None:
        block = image.V[PARAM_BASE:PARAM_BASE + _PBLOCK_BYTES]
        if block == self._pblock:
            return
        words = [image.get_word("V", PARAM_BASE + 2 * i, signed=True) for i in range(len(PARAMS))]
        try:
            p = SoybeanParams.from_words(words)
        except ParameterError:
            self.param_errors += 1
            self._write_params(image)  # refuse: the block goes back to the values in force
            return
        self._apply(p)
        self._pblock = bytes(block)

    # -- INT0: timed interrupt ------------------------------------------------------------------
    def interrupt(self, image: ProcessImage, t_ms: int) -> None:
        n = self.isr_n
        if n >= _ISR_SIZE:
            self.isr_lost += 1
            return
        self.isr_hc[n] = image.HC[0]
        self.isr_lo[n] = image.AIW[8]
        self.isr_up[n] = image.AIW[9]
        self.isr_n = n + 1

    # -- OB1 --------------------------------------------------------------------------------------
    def _broken(self, raw: int) -> bool:
        return raw >= RAW_OVERFLOW or raw < self.wire_break_raw

    def _record(self, hc: int, raw_lo: int, raw_up: int, q_cnt: int, enable: bool) -> None:
        wb = self.wire_break_raw
        lo_ok = wb <= raw_lo < RAW_OVERFLOW
        up_ok = wb <= raw_up < RAW_OVERFLOW
        lower, upper = self.lower, self.upper
        slope, intercept = self.slope, self.intercept
        lower(slope * raw_lo + intercept, lo_ok, hc)
        upper(slope * raw_up + intercept, up_ok, hc)
        stuck = self.stuck_cnt
        self.lower_stuck = lower.c > 0 and dint_diff(hc, lower.first) > stuck
        self.upper_stuck = upper.c > 0 and dint_diff(hc, upper.first) > stuck
        ok = enable and lo_ok and up_ok and not self.lower_stuck and not self.upper_stuck
        c = self.classifier
        n = c(hc, lower, upper, ok, q_cnt)
        if c.n_retract:
            self.scheduler.cancel(c.retract_pos[c.retracted & 3], hc)
        if n:
            self.scheduler(n, c.new_pos, hc, self.speed.mm_per_s)

    def scan(self, image: ProcessImage, now_ms: int) -> None:
        if image.SM[0] & 0x02:          # SM0.1 first scan: publish the parameter block
            self._write_params(image)
        else:
            self._check_params(image)
        hc = image.HC[0]
        raw_lo = image.AIW[8]
        raw_up = image.AIW[9]
        speed = self.speed(hc, now_ms)
        q_cnt = int(speed * self.sensor_ms / 1000.0 * self.counts_per_mm)
        healthy = self.faults == 0
        if self.adaptive and self.isr_n:
            i = 0
            while i < self.isr_n:
                self._record(self.isr_hc[i], self.isr_lo[i], self.isr_up[i], q_cnt, healthy)
                i += 1
            self.isr_n = 0
        else:
            self.isr_n = 0
            self._record(hc, raw_lo, raw_up, q_cnt, healthy)
        # faults from this scan's values
        faults = 0
        if self._broken(raw_lo):
            faults |= FAULT_LOWER_BROKEN
        if self._broken(raw_up):
            faults |= FAULT_UPPER_BROKEN
        if self.lower_stuck:
            faults |= FAULT_LOWER_STUCK
        if self.upper_stuck:
            faults |= FAULT_UPPER_STUCK
        if self.scheduler.overflow:
            faults |= FAULT_QUEUE
            self.scheduler.overflow = False
        if faults and not self.faults:
            self.fault_events += 1
            self.classifier.reset()
        if self.faults and not faults:
            self.hold_active = True      # keep the comb open for plants not classified
            self.hold_from = hc
        self.faults = faults
        if self.hold_active and dint_diff(hc, self.hold_from) >= self.hold_cnt:
            self.hold_active = False
        sched = self.scheduler(0, self.classifier.new_pos, hc, speed)
        comb = sched or faults != 0 or self.hold_active
        self.comb_open = comb
        q0 = image.Q[0] & 0xFC
        if comb:
            q0 |= 0x01
        if faults:
            q0 |= 0x02
        image.Q[0] = q0
        self._write_status(image, speed, raw_lo, raw_up)

    def _write_status(self, image: ProcessImage, speed: float, raw_lo: int, raw_up: int) -> None:
        c = self.classifier
        base = STATUS_BASE
        V = image.V
        values = (c.plants, c.objects, c.rejected, self.faults, self.fault_events,
                  int(speed), self.lower.c, self.upper.c,
                  int((self.slope * raw_lo + self.intercept) * 10.0),
                  int((self.slope * raw_up + self.intercept) * 10.0),
                  self.scheduler.count, 1 if self.comb_open else 0)
        for k, v in enumerate(values):
            v &= 0xFFFF
            a = base + 2 * k
            V[a] = v >> 8
            V[a + 1] = v & 0xFF
