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
from plc.boom_params import BOOM_STATUS_BASE, BOOM_STATUS_WORDS, BoomParamBlock, BoomParams
from plc.decl import ARRAY, BOOL, DINT, INT, REAL, TIME, f32
from plc.image import ProcessImage
from plc.program_io import ScanProgram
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


class BoomProgram(ScanProgram):
    """OB1 of the boom program (PROGRAM Boom in ST). ``now`` is CURRENT_TIME, ``first_scan``
    SM0.1; the guidance block (VW1200..) comes in as ``g_*``, the parameter block as ``vw``
    (V memory, clients write it) and ``pb`` (in force)."""

    ST_NAME = "Boom"
    VAR_INPUT = {"now": TIME, "first_scan": BOOL, "int0": BOOL}
    VAR_OUTPUT = {}
    #: I/O and the guidance words: variable -> (IEC address or None, type, S7 address, dir.)
    LOCATED = {"hc1": ("%ID1004", DINT, "HC1", "in"),
               "hc2": ("%ID1008", DINT, "HC2", "in"),
               "limit_left": ("%IX0.4", BOOL, "I0.4", "in"),
               "limit_right": ("%IX0.5", BOOL, "I0.5", "in"),
               "g_heading": (None, INT, "VW1200", "in"),
               "g_offset": (None, INT, "VW1202", "in"),
               "g_counter": (None, INT, "VB1206", "in"),
               "g_valid": (None, BOOL, "V1207.0", "in"),
               "g_new": (None, BOOL, "V1207.1", "in"),
               "q_pwm": ("%QX0.0", BOOL, "Q0.0", "out"),
               "q_left": ("%QX0.2", BOOL, "Q0.2", "out"),
               "q_right": ("%QX0.3", BOOL, "Q0.3", "out")}
    PARAMS_BLOCK = BoomParams
    PARAMS_VAR = "vw"
    STATUS_VAR = "status"
    STATUS_BASE = BOOM_STATUS_BASE
    # a warm restart keeps the parameter block (V memory: a retentive range, VB1300-...) and
    # the count of refused blocks
    RETAIN = ("vw", "pb", "param_errors")
    VAR = {
        "hc1": DINT, "hc2": DINT, "limit_left": BOOL, "limit_right": BOOL, "g_heading": INT,
        "g_offset": INT, "g_counter": INT, "g_valid": BOOL, "g_new": BOOL, "q_pwm": BOOL,
        "q_left": BOOL, "q_right": BOOL,
        "vw": BoomParamBlock, "pb": BoomParamBlock,
        "status": ARRAY(len(BOOM_STATUS_WORDS), INT),
        "filter": GuidanceFilter, "cycle": DelayCycle, "window": TravelWindow,
        "loop": BoomLoop, "speed": EncoderSpeed,
        "travel0": DINT, "have_travel0": BOOL, "faults": INT, "moving": BOOL,
        "param_errors": INT, "target_mm": REAL,
        # from the parameter block (_apply)
        "improved": BOOL, "boom_cpm": REAL, "wheel_cpm": REAL, "mid_mm": REAL, "lo_mm": REAL,
        "hi_mm": REAL, "tol_mm": REAL,
    }

    def __init__(self, params: BoomParams | None = None) -> None:
        p = params if params is not None else BoomParams()
        self.now = 0
        self.first_scan = False
        self.int0 = False
        self.hc1 = 0
        self.hc2 = 0
        self.limit_left = False
        self.limit_right = False
        self.g_heading = 0
        self.g_offset = 0
        self.g_counter = 0
        self.g_valid = False
        self.g_new = False
        self.q_pwm = False
        self.q_left = False
        self.q_right = False
        self.pb = BoomParamBlock()
        self.pb.set_words(p.to_words())
        self.vw = self.pb.copy()
        self.status = [0] * len(BOOM_STATUS_WORDS)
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
        self.improved = False
        self.boom_cpm = 0.0
        self.wheel_cpm = 0.0
        self.mid_mm = 0.0
        self.lo_mm = 0.0
        self.hi_mm = 0.0
        self.tol_mm = 0.0
        self._apply()
        self.target_mm = self.mid_mm

    # -- host side (the image: ScanProgram) -----------------------------------------------------
    @property
    def params(self) -> BoomParams:
        """The block in force, as a validated :class:`BoomParams`."""
        return BoomParams.from_words(self.pb.words())

    # -- parameters -----------------------------------------------------------------------------
    def _apply(self) -> None:
        """Take the block in force into the FBs (their state, queues and counters stay)."""
        stroke: REAL = float(self.pb.stroke_mm)
        self.filter.max_heading_deg = f32(float(self.pb.max_heading_x10_deg) / 10.0)
        self.filter.max_offset_cm = float(self.pb.max_offset_cm)
        self.filter.hold_ms = self.pb.hold_ms
        self.filter.lost_ms = self.pb.lost_ms
        self.improved = self.pb.controller == 1
        self.cycle.l1_mm = float(self.pb.l1_mm)
        self.cycle.t_theory = t_theory_ms(float(self.pb.t1_ms), float(self.pb.t2_ms), stroke,
                                          float(self.pb.actuator_mm_s))
        self.cycle.move_timeout_ms = int(f32(f32(stroke / float(self.pb.actuator_mm_s)) *
                                             1000.0)) + 500
        self.window.l1_mm = float(self.pb.l1_mm)
        self.window.half_window_mm = float(self.pb.half_window_mm)
        self.window.vision_lag_ms = float(self.pb.vision_lag_ms)
        self.window.lead_ms = float(self.pb.lead_ms)
        self.tol_mm = f32(float(self.pb.tolerance_x10_mm) / 10.0)
        self.loop.stroke_mm = stroke
        self.loop.tolerance_mm = self.tol_mm
        self.loop.soft_margin_mm = float(self.pb.soft_margin_mm)
        self.mid_mm = f32(stroke / 2.0)
        self.lo_mm = float(self.pb.soft_margin_mm)
        self.hi_mm = f32(stroke - self.lo_mm)
        self.boom_cpm = f32(float(self.pb.boom_counts_per_mm_x10) / 10.0)
        self.wheel_cpm = f32(float(self.pb.wheel_counts_per_m) / 1000.0)
        self.speed.counts_per_mm = self.wheel_cpm

    # -- OB1 --------------------------------------------------------------------------------------
    def body(self) -> None:
        self._check_block()
        if not self.have_travel0:
            self.travel0 = self.hc2
            self.have_travel0 = True
        travel_mm: REAL = f32(f32(float(dint_diff(self.hc2, self.travel0))) / self.wheel_cpm)
        v: REAL = self.speed(self.hc2, self.now)
        pos_mm: REAL = f32(f32(float(self.hc1)) / self.boom_cpm)
        # guidance from the CAN receiver
        fresh: BOOL = self.filter(self.g_new, self.g_valid,
                                  f32(float(self.g_heading) / 100.0),
                                  f32(float(self.g_offset) / 100.0), self.g_counter, self.now)
        push_target: REAL = f32(self.mid_mm + f32(10.0 * self.filter.offset))
        if self.improved:
            self.window(fresh, push_target, travel_mm, v)
            self.target_mm = self.window.target if self.window.has_target else self.mid_mm
        else:
            reached: BOOL = abs(f32(min(max(self.cycle.target, self.lo_mm), self.hi_mm) -
                                    pos_mm)) <= self.tol_mm
            self.cycle(fresh, push_target, v, reached, self.now)
            self.target_mm = self.cycle.target if self.cycle.has_target else self.mid_mm
        # formula (7)'s boundary binds the paper's cycle; ours queues by travel
        too_fast: BOOL = not self.improved and self.cycle.too_fast
        self.loop.tolerance_mm = self.tol_mm
        if self.improved:
            # hysteresis: start only beyond twice the tolerance, then run to the tolerance
            if (not self.moving and abs(f32(self.target_mm - pos_mm)) <= f32(2.0 * self.tol_mm)
                    and self.loop.state == BOOM_TRACKING):
                self.loop.tolerance_mm = f32(2.0 * self.tol_mm)
        self.loop(True, pos_mm, self.target_mm, self.limit_left, self.limit_right,
                  self.filter.holding and not self.filter.lost, self.filter.lost)
        self.loop.tolerance_mm = self.tol_mm
        self.moving = self.loop.left or self.loop.right
        now_faults: INT = 0
        if self.limit_left or self.limit_right:
            now_faults += FAULT_LIMIT
        if self.filter.lost:
            now_faults += FAULT_LOST
        if too_fast:
            now_faults += FAULT_TOO_FAST
        self.faults = now_faults
        self.q_pwm = self.loop.pwm != 0
        self.q_left = self.loop.left
        self.q_right = self.loop.right
        # status words (BOOM_STATUS_WORDS order)
        self.status[0] = int(f32(pos_mm * 10.0))
        self.status[1] = int(f32(self.loop.goal * 10.0))
        self.status[2] = self.loop.state
        self.status[3] = self.faults
        self.status[4] = int(v)
        self.status[5] = self.filter.accepted
        self.status[6] = self.filter.replaced
        self.status[7] = self.filter.skipped
        self.status[8] = self.filter.repeated
