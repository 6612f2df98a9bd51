"""The row-oriented sliding boom (Zheng et al., Agriculture 2023, 13, 691; sec. 2.3).

Function blocks:

* :class:`GuidanceFilter` - guidance validation in the PLC: a frame whose heading exceeds 5 deg
  or whose offset exceeds 20 cm is distorted and replaced by the previous frame (sec. 2.4.3);
  skipped and repeated frame counters are counted; no valid frame for ``hold_ms`` -> hold the
  boom, for ``lost_ms`` -> return to mid-stroke;
* :class:`DelayCycle` - the paper's row-oriented delay compensation, formula (7), as its
  control cycle runs: one frame's target applies t = l1 / v after it was measured (the nozzle
  has travelled l1 to the ground point the camera aimed at), the boom moves, then the next frame
  is taken; t_theory = t1 + t2 + t3 and the speed safety boundary v < l1 / t_theory;
* :class:`TravelWindow` - ours: every frame queued by encoder travel and averaged over ground;
* :class:`BoomLoop` - the position loop of sec. 2.3.3: at start move to mid-stroke, then each
  scan compare the Hall-encoder position with the target and shift left / right at full PWM or
  stop when reached; never both directions, never past either end of the stroke.

Positions are millimetres across the stroke, 0 at the left end; the vehicle centre line is at
mid-stroke. A guidance offset (cm, positive to the right) becomes the target
``mid + 10 * offset``.
"""

from __future__ import annotations

from plc.decl import ARRAY, BOOL, INT, REAL, TIME, f32, function, imod
from plc.iec import TON

__all__ = ["GuidanceFilter", "DelayCycle", "TravelWindow", "BoomLoop", "BOOM_INIT", "BOOM_TRACKING",
           "BOOM_HOLDING", "BOOM_RETURNING", "BOOM_FAULT", "t_theory_ms", "speed_boundary_mm_s"]

BOOM_INIT, BOOM_TRACKING, BOOM_HOLDING, BOOM_RETURNING, BOOM_FAULT = range(5)


@function
def t_theory_ms(t1_ms: REAL = 32.0, t2_ms: REAL = 1.0, stroke_mm: REAL = 500.0,
                actuator_mm_s: REAL = 240.0) -> REAL:
    """Formula (7): t_theory = t1 + t2 + t3, t3 the full-stroke time (500 mm at 240 mm/s)."""
    return f32(f32(t1_ms + t2_ms) + f32(f32(stroke_mm / actuator_mm_s) * 1000.0))


@function
def speed_boundary_mm_s(l1_mm: REAL, t_theory: REAL) -> REAL:
    """Formula (7): the travel speed must stay below l1 / t_theory."""
    return f32(f32(l1_mm / t_theory) * 1000.0)


class GuidanceFilter:
    """Guidance validation (sec. 2.4.3): a distorted frame keeps the previous guidance; frame
    counters count skipped and repeated frames; no valid frame for hold_ms / lost_ms holds /
    loses the guidance."""

    VAR_INPUT = {"new_frame": BOOL, "valid": BOOL, "heading_deg": REAL, "offset_cm": REAL,
                 "counter": INT, "now": TIME,
                 "max_heading_deg": REAL, "max_offset_cm": REAL, "hold_ms": TIME,
                 "lost_ms": TIME}
    VAR_OUTPUT = {"heading": REAL, "offset": REAL, "fresh": BOOL, "holding": BOOL, "lost": BOOL,
                  "accepted": INT, "replaced": INT, "skipped": INT, "repeated": INT}
    VAR = {"last_counter": INT, "have_counter": BOOL, "last_ok_ms": TIME, "have_ok": BOOL}

    __slots__ = ("max_heading_deg", "max_offset_cm", "hold_ms", "lost_ms", "heading", "offset",
                 "fresh", "holding", "lost", "accepted", "replaced", "skipped", "repeated",
                 "last_counter", "have_counter", "last_ok_ms", "have_ok")

    def __init__(self, max_heading_deg: float = 5.0, max_offset_cm: float = 20.0,
                 hold_ms: int = 300, lost_ms: int = 2000) -> None:
        if not 0 < hold_ms <= lost_ms:
            raise ValueError(f"hold_ms ({hold_ms}) must be positive and not above lost_ms "
                             f"({lost_ms})")
        self.max_heading_deg, self.max_offset_cm = max_heading_deg, max_offset_cm
        self.hold_ms, self.lost_ms = hold_ms, lost_ms
        self.heading = 0.0
        self.offset = 0.0
        self.fresh = False
        self.holding = False
        self.lost = True
        self.accepted = self.replaced = self.skipped = self.repeated = 0
        self.last_counter = 0
        self.have_counter = False
        self.last_ok_ms = 0
        self.have_ok = False

    def __call__(self, new_frame: bool, valid: bool, heading_deg: float, offset_cm: float,
                 counter: int, now: int) -> bool:
        self.fresh = False
        step: INT
        if new_frame:
            if self.have_counter:
                step = (counter - self.last_counter) & 0xFF
                if step == 0:
                    self.repeated += 1
                elif step > 1:
                    self.skipped += step - 1
            self.last_counter = counter
            self.have_counter = True
            if not valid:
                pass  # no line in this frame: keep the previous one, the timeout runs on
            elif abs(heading_deg) > self.max_heading_deg or abs(offset_cm) > self.max_offset_cm:
                self.replaced += 1  # distorted frame: the previous frame stands (sec. 2.4.3)
            else:
                self.heading = heading_deg
                self.offset = offset_cm
                self.accepted += 1
                self.fresh = True
                self.last_ok_ms = now
                self.have_ok = True
        age: TIME = now - self.last_ok_ms if self.have_ok else self.lost_ms
        self.holding = age >= self.hold_ms
        self.lost = age >= self.lost_ms
        return self.fresh


class DelayCycle:
    """The paper's row-orientation cycle (sec. 2.3.2-2.3.3, Figure 12), one guidance at a time:
    take the next valid frame's target, wait t = l1 / v (formula (7)) with a TON, then drive
    the boom to it; when it is reached (or the move outlasts ``move_timeout_ms``), take the
    next frame. Frames arriving during the wait and the move are not used: the cycle's period
    is l1 / v plus the move, which is why formula (7) bounds the speed by l1 / t_theory."""

    VAR_INPUT = {"fresh": BOOL, "target_mm": REAL, "speed_mm_s": REAL, "reached": BOOL,
                 "now": TIME, "l1_mm": REAL, "t_theory": REAL, "move_timeout_ms": TIME}
    VAR_OUTPUT = {"target": REAL, "has_target": BOOL, "too_fast": BOOL, "state": INT,
                  "cycles": INT, "move_timeouts": INT}
    VAR = {"latched": REAL, "delay": TON, "move_start": TIME}

    WAIT, DELAY, MOVE = 0, 1, 2
    MIN_SPEED_MM_S = 20.0
    __slots__ = ("l1_mm", "t_theory", "move_timeout_ms", "state", "latched", "delay",
                 "move_start", "target", "has_target", "too_fast", "cycles", "move_timeouts")

    def __init__(self, l1_mm: float = 2000.0, t_theory: float = t_theory_ms(),
                 move_timeout_ms: int = 3000) -> None:
        if l1_mm <= 0:
            raise ValueError(f"l1_mm must be positive, got {l1_mm}")
        self.l1_mm = l1_mm
        self.t_theory = t_theory
        self.move_timeout_ms = move_timeout_ms
        self.state = self.WAIT
        self.latched = 0.0
        self.delay = TON()
        self.move_start = 0
        self.target = 0.0
        self.has_target = False
        self.too_fast = False
        self.cycles = 0
        self.move_timeouts = 0

    def __call__(self, fresh: bool, target_mm: float, speed_mm_s: float, reached: bool,
                 now: int) -> float:
        self.too_fast = speed_mm_s >= speed_boundary_mm_s(self.l1_mm, self.t_theory)
        if self.state == self.MOVE:
            if reached:
                self.state = self.WAIT
                self.cycles += 1
            elif now - self.move_start >= self.move_timeout_ms:
                self.state = self.WAIT          # the actuator did not get there: next frame
                self.move_timeouts += 1
        if self.state == self.WAIT:
            # (standing still, t = l1 / v is undefined: no cycle starts)
            if fresh and speed_mm_s >= self.MIN_SPEED_MM_S:
                self.latched = target_mm
                pt: TIME = int(f32(f32(f32(self.l1_mm / speed_mm_s) * 1000.0) + 0.5))
                self.delay(now=now, IN=False, PT=min(pt, 0x7FFFFFFF))
                self.state = self.DELAY
        if self.state == self.DELAY:
            if self.delay(now=now, IN=True):
                # (the TON is reset where the next cycle starts, above)
                self.target = self.latched
                self.has_target = True
                self.state = self.MOVE
                self.move_start = now
        return self.target


class TravelWindow:
    """Our targets by travel: every valid frame's target is queued at the travel where the
    nozzle reaches the ground point it measured (l1 ahead when the image was taken, less the
    travel during the vision's latency and its Kalman filter's lag); each scan the target is a
    least-squares line through the queued targets within ``half_window_mm`` of the nozzle's
    travel plus ``lead_mm``, evaluated there (frames averaged over ground, not over time, and
    a speed change between frame and nozzle does not shift them)."""

    SIZE = 512
    TENTH = f32(0.1)
    VAR_INPUT = {"push": BOOL, "target_mm": REAL, "travel_mm": REAL, "speed_mm_s": REAL,
                 "l1_mm": REAL, "half_window_mm": REAL, "vision_lag_ms": REAL, "lead_ms": REAL}
    VAR_OUTPUT = {"target": REAL, "has_target": BOOL, "n": INT, "dropped": INT}
    VAR = {"q_due": ARRAY(512, REAL), "q_target": ARRAY(512, REAL), "head": INT, "count": INT}
    __slots__ = ("l1_mm", "half_window_mm", "vision_lag_ms", "lead_ms", "q_due", "q_target",
                 "head", "count", "target", "has_target", "n", "dropped")

    def __init__(self, l1_mm: float = 2000.0, half_window_mm: float = 450.0,
                 vision_lag_ms: float = 358.0, lead_ms: float = 30.0) -> None:
        if l1_mm <= 0 or half_window_mm <= 0:
            raise ValueError(f"l1_mm ({l1_mm}) and half_window_mm ({half_window_mm}) must be "
                             f"positive")
        self.l1_mm, self.half_window_mm = l1_mm, half_window_mm
        self.vision_lag_ms, self.lead_ms = vision_lag_ms, lead_ms
        self.q_due = [0.0] * self.SIZE
        self.q_target = [0.0] * self.SIZE
        self.head = 0
        self.count = 0
        self.target = 0.0
        self.has_target = False
        self.n = 0
        self.dropped = 0

    def __call__(self, push: bool, target_mm: float, travel_mm: float,
                 speed_mm_s: float) -> float:
        v: REAL = max(speed_mm_s, 0.0)
        if push:
            due: REAL = f32(f32(travel_mm + self.l1_mm) -
                            f32(f32(v * self.vision_lag_ms) / 1000.0))
            last: INT = imod(self.head + self.count - 1, self.SIZE)
            if self.count > 0 and due < self.q_due[last]:
                due = self.q_due[last]   # keep the order
            if self.count == self.SIZE:
                self.head = imod(self.head + 1, self.SIZE)      # full: the oldest gives way
                self.count -= 1
                self.dropped += 1
            tail: INT = imod(self.head + self.count, self.SIZE)
            self.q_due[tail] = due
            self.q_target[tail] = target_mm
            self.count += 1
        c: REAL = f32(travel_mm + f32(f32(v * self.lead_ms) / 1000.0))
        w: REAL = self.half_window_mm
        while self.count > 0 and self.q_due[self.head] < f32(c - w):
            self.head = imod(self.head + 1, self.SIZE)
            self.count -= 1
        # least squares through the entries due within c +- w (they are at the queue's head)
        cnt: INT = 0
        sx: REAL = 0.0
        sy: REAL = 0.0
        sxx: REAL = 0.0
        sxy: REAL = 0.0
        i: INT
        dx: REAL
        y: REAL
        k: INT
        for k in range(self.count):
            i = self.head + k                  # (head < SIZE and k < count <= SIZE)
            if i >= self.SIZE:
                i -= self.SIZE
            dx = f32(self.q_due[i] - c)
            if dx > w:
                break
            y = self.q_target[i]
            cnt += 1
            sx = f32(sx + dx)
            sy = f32(sy + y)
            sxx = f32(sxx + f32(dx * dx))
            sxy = f32(sxy + f32(dx * y))
        self.n = cnt
        if cnt > 0:
            den: REAL = f32(f32(cnt * sxx) - f32(sx * sx))
            tw: REAL = f32(self.TENTH * w)
            if cnt >= 3 and den > f32(f32(f32(tw * tw) * cnt) * cnt):
                slope: REAL = f32(f32(f32(cnt * sxy) - f32(sx * sy)) / den)
                self.target = f32(f32(sy - f32(slope * sx)) / cnt)
            else:
                self.target = f32(sy / cnt)
            self.has_target = True
        return self.target


class BoomLoop:
    """The position loop (sec. 2.3.3): to mid-stroke at start, then shift left / right at full
    PWM toward the goal, stop inside the tolerance; never both directions, never past either
    end. ``pwm`` is 0..100 %; ``goal`` is the target clamped inside the soft stroke limits."""

    VAR_INPUT = {"enable": BOOL, "pos_mm": REAL, "target_mm": REAL, "limit_left": BOOL,
                 "limit_right": BOOL, "hold": BOOL, "return_mid": BOOL,
                 "stroke_mm": REAL, "tolerance_mm": REAL, "soft_margin_mm": REAL}
    VAR_OUTPUT = {"left": BOOL, "right": BOOL, "pwm": INT, "state": INT, "at_target": BOOL,
                  "goal": REAL}
    VAR = {}

    __slots__ = ("stroke_mm", "tolerance_mm", "soft_margin_mm", "left", "right", "pwm", "state",
                 "at_target", "goal")

    def __init__(self, stroke_mm: float = 500.0, tolerance_mm: float = 2.0,
                 soft_margin_mm: float = 2.0) -> None:
        if stroke_mm <= 2 * soft_margin_mm:
            raise ValueError(f"stroke_mm ({stroke_mm}) must exceed twice soft_margin_mm")
        self.stroke_mm, self.tolerance_mm = stroke_mm, tolerance_mm
        self.soft_margin_mm = soft_margin_mm
        self.left = self.right = False
        self.pwm = 0
        self.state = BOOM_INIT
        self.at_target = False
        self.goal = f32(stroke_mm / 2)

    def __call__(self, enable: bool, pos_mm: float, target_mm: float, limit_left: bool = False,
                 limit_right: bool = False, hold: bool = False, return_mid: bool = False) -> None:
        mid: REAL = f32(self.stroke_mm / 2)
        lo: REAL = self.soft_margin_mm
        hi: REAL = f32(self.stroke_mm - self.soft_margin_mm)
        if not enable:
            # disabled (a fault upstream): the motor stops where it is
            if self.state != BOOM_INIT:
                self.state = BOOM_FAULT
            self.left = self.right = False
            self.pwm = 0
            self.at_target = False
            return
        g: REAL
        if self.state == BOOM_INIT:
            g = mid                        # at start: to mid-stroke (sec. 2.3.3)
        elif return_mid:
            self.state = BOOM_RETURNING
            g = mid
        elif hold:
            self.state = BOOM_HOLDING
            g = pos_mm
        else:
            self.state = BOOM_TRACKING
            g = target_mm
        self.goal = min(max(g, lo), hi)    # soft stroke limits
        err: REAL = f32(self.goal - pos_mm)
        self.at_target = abs(err) <= self.tolerance_mm
        if self.state == BOOM_INIT and self.at_target:
            self.state = BOOM_TRACKING     # mid-stroke reached: track from the next scan
        # below the target: shift right; above: shift left; reached: stop. Never past an end:
        # the goal is inside [lo, hi], so a move toward it never passes lo or hi, and a closed
        # end switch stops that direction whatever the encoder says
        move_right: BOOL = err > self.tolerance_mm and not limit_right
        move_left: BOOL = err < -self.tolerance_mm and not limit_left
        self.right = move_right
        self.left = move_left and not move_right
        self.pwm = 100 if (self.left or self.right) else 0   # PWM at full speed (sec. 2.3.3)
