"""OB1 of the row-oriented boom program, wired to S7-200 SMART I/O.

==========  ===============================================================
HC1         linear actuator's Hall encoder (boom position)
HC2         vehicle speed encoder (travel)
I0.4, I0.5  end limit switches, left / right
Q0.0        PWM enable (full speed, sec. 2.3.3)
Q0.2, Q0.3  shift left / shift right
VW1200...   guidance from the CAN receiver (GUIDANCE_BASE, put_guidance)
VW1300...   parameter block (plc/boom_params.py)
VW1400...   status words (plc/boom_params.py BOOM_STATUS_WORDS)
==========  ===============================================================

Controller ``paper``: the cycle of sec. 2.3.3 (plc.boom.DelayCycle): a valid frame's offset
becomes a target ``mid + 10 * offset_cm`` that applies t = l1 / v later (formula (7)); the
position loop shifts left / right at full PWM until the target is reached, then the next frame is
taken. Controller ``improved`` (ours, plc.boom.TravelWindow): every frame's target is queued by
encoder travel at the ground point it measured (latency and the vision's Kalman lag taken off),
the target is a least-squares line through the frames within ``half_window_mm`` of the nozzle,
taken ``lead_ms`` ahead, and the loop only starts moving for an error above twice the tolerance
(hysteresis: no chatter around the target).
"""

from __future__ import annotations

from plc.boom import (BOOM_TRACKING, BoomLoop, DelayCycle, GuidanceFilter, TravelWindow,
                       t_theory_ms)
from plc.boom_params import BOOM_PARAM_BASE, BOOM_PARAMS, BOOM_STATUS_BASE, BoomParams
from plc.params import ParameterError
from plc.image import ProcessImage
from plc.soybean import EncoderSpeed, dint_diff

__all__ = ["BoomProgram", "GUIDANCE_BASE", "FAULT_LIMIT", "FAULT_LOST", "FAULT_TOO_FAST",
           "put_guidance"]

GUIDANCE_BASE = 1200
FAULT_LIMIT, FAULT_LOST, FAULT_TOO_FAST = 1, 2, 4


def put_guidance(image: ProcessImage, heading_deg: float, offset_cm: float, counter: int,
                 valid: bool, new: bool = True, aim_distance_cm: float = 0.0,
                 quality_pct: int = 0) -> None:
    """The guidance block as the program reads it (docs/can.md): VW1200 heading 0.01 deg,
    VW1202 offset 0.01 cm, VW1204 aiming distance 0.1 cm, VB1206 frame counter, VB1207 bit 0
    valid and bit 1 a new frame before this scan, VW1208 quality %. Written by the CAN receiver
    (and by tests that feed the program directly)."""
    b = GUIDANCE_BASE
    image.set_word("V", b, int(round(heading_deg * 100)))
    image.set_word("V", b + 2, int(round(offset_cm * 100)))
    image.set_word("V", b + 4, int(round(aim_distance_cm * 10)))
    image.V[b + 6] = counter & 0xFF
    image.V[b + 7] = (1 if valid else 0) | (2 if new else 0)
    image.set_word("V", b + 8, quality_pct)


class BoomProgram:
    """VAR filter : GuidanceFilter; cycle : DelayCycle; window : TravelWindow; loop : BoomLoop;
    speed : EncoderSpeed; travel0 : DINT; END_VAR"""

    def __init__(self, params: BoomParams | None = None) -> None:
        p = params if params is not None else BoomParams()
        # the FBs are configured from the parameter block by _apply (the one place that does)
        self.filter = GuidanceFilter()
        self.cycle = DelayCycle()
        self.window = TravelWindow()
        self.loop = BoomLoop()
        self.speed = EncoderSpeed()
        self.travel0 = 0
        self.have_travel0 = False
        self.faults = 0
        self.moving = False
        self.param_errors = 0
        self._pblock = b""
        self._apply(p)
        self.target_mm = p.stroke_mm / 2

    def _apply(self, p: BoomParams) -> None:
        """Take a parameter block into the FBs (their state, queues and counters stay)."""
        self.params = p
        f = self.filter
        f.max_heading_deg, f.max_offset_cm = p.max_heading_x10_deg / 10.0, float(p.max_offset_cm)
        f.hold_ms, f.lost_ms = p.hold_ms, p.lost_ms
        self.improved = p.controller == 1
        c = self.cycle
        c.l1_mm = float(p.l1_mm)
        c.t_theory = t_theory_ms(p.t1_ms, p.t2_ms, p.stroke_mm, p.actuator_mm_s)
        c.move_timeout_ms = int(p.stroke_mm / p.actuator_mm_s * 1000.0) + 500
        w = self.window
        w.l1_mm, w.half_window_mm = float(p.l1_mm), float(p.half_window_mm)
        w.vision_lag_ms, w.lead_ms = float(p.vision_lag_ms), float(p.lead_ms)
        lp = self.loop
        lp.stroke_mm, lp.tolerance_mm = float(p.stroke_mm), p.tolerance_x10_mm / 10.0
        lp.soft_margin_mm = float(p.soft_margin_mm)
        self.boom_cpm = p.boom_counts_per_mm_x10 / 10.0
        self.wheel_cpm = p.wheel_counts_per_m / 1000.0
        self.speed.counts_per_mm = self.wheel_cpm

    def _check_params(self, image: ProcessImage) -> None:
        n = 2 * len(BOOM_PARAMS)
        block = bytes(image.V[BOOM_PARAM_BASE:BOOM_PARAM_BASE + n])
        if block == self._pblock:
            return
        words = [image.get_word("V", BOOM_PARAM_BASE + 2 * i, signed=True)
                 for i in range(len(BOOM_PARAMS))]
        try:
            p = BoomParams.from_words(words)
        except ParameterError:
            self.param_errors += 1
            self._write_params(image)   # refused: the values in force go back
            return
        self._apply(p)
        self._pblock = block

    def _write_params(self, image: ProcessImage) -> None:
        for i, w in enumerate(self.params.to_words()):
            image.set_word("V", BOOM_PARAM_BASE + 2 * i, w)
        self._pblock = bytes(image.V[BOOM_PARAM_BASE:BOOM_PARAM_BASE + 2 * len(BOOM_PARAMS)])

    def scan(self, image: ProcessImage, now_ms: int) -> None:
        if image.SM[0] & 0x02:           # SM0.1: publish the parameter block
            self._write_params(image)
        else:
            self._check_params(image)
        p = self.params
        hc_boom = image.HC[1]
        hc_wheel = image.HC[2]
        if not self.have_travel0:
            self.travel0, self.have_travel0 = hc_wheel, True
        travel_mm = dint_diff(hc_wheel, self.travel0) / self.wheel_cpm
        speed = self.speed(hc_wheel, now_ms)
        pos_mm = hc_boom / self.boom_cpm
        limit_left = image.I[0] & 0x10 != 0
        limit_right = image.I[0] & 0x20 != 0
        # guidance from the CAN receiver
        b = GUIDANCE_BASE
        flags = image.V[b + 7]
        heading = image.get_word("V", b, signed=True) / 100.0
        offset = image.get_word("V", b + 2, signed=True) / 100.0
        counter = image.V[b + 6]
        f = self.filter
        fresh = f(flags & 0x02 != 0, flags & 0x01 != 0, heading, offset, counter, now_ms)
        mid = p.stroke_mm / 2
        push_target = mid + 10.0 * f.offset
        loop = self.loop
        c = self.cycle
        if self.improved:
            w = self.window
            w(fresh, push_target, travel_mm, speed)
            self.target_mm = w.target if w.has_target else mid
        else:
            lo, hi = loop.soft_margin_mm, loop.stroke_mm - loop.soft_margin_mm
            reached = abs(min(max(c.target, lo), hi) - pos_mm) <= loop.tolerance_mm
            c(fresh, push_target, speed, reached, now_ms)
            self.target_mm = c.target if c.has_target else mid
        # formula (7)'s boundary binds the paper's cycle; ours queues by travel
        too_fast = not self.improved and c.too_fast
        tol = loop.tolerance_mm
        if self.improved:
            # hysteresis: start only beyond twice the tolerance, then run to the tolerance
            err = abs(self.target_mm - pos_mm)
            if not self.moving and err <= 2 * tol and loop.state == BOOM_TRACKING:
                loop.tolerance_mm = 2 * tol
        loop(True, pos_mm, self.target_mm, limit_left, limit_right,
             hold=f.holding and not f.lost, return_mid=f.lost)
        loop.tolerance_mm = tol
        self.moving = loop.left or loop.right
        faults = 0
        if limit_left or limit_right:
            faults |= FAULT_LIMIT
        if f.lost:
            faults |= FAULT_LOST
        if too_fast:
            faults |= FAULT_TOO_FAST
        self.faults = faults
        q0 = image.Q[0] & ~0x0D & 0xFF
        if loop.pwm:
            q0 |= 0x01
        if loop.left:
            q0 |= 0x04
        if loop.right:
            q0 |= 0x08
        image.Q[0] = q0
        base = BOOM_STATUS_BASE
        for k, v in enumerate((int(pos_mm * 10), int(loop.goal * 10), loop.state, faults,
                               int(speed), f.accepted, f.replaced, f.skipped, f.repeated)):
            image.set_word("V", base + 2 * k, v)
