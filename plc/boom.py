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

from plc.iec import TON

__all__ = ["GuidanceFilter", "DelayCycle", "TravelWindow", "BoomLoop", "BOOM_INIT", "BOOM_TRACKING",
           "BOOM_HOLDING", "BOOM_RETURNING", "BOOM_FAULT", "t_theory_ms", "speed_boundary_mm_s"]

BOOM_INIT, BOOM_TRACKING, BOOM_HOLDING, BOOM_RETURNING, BOOM_FAULT = range(5)


def t_theory_ms(t1_ms: float = 32.0, t2_ms: float = 1.0, stroke_mm: float = 500.0,
                actuator_mm_s: float = 240.0) -> float:
    """Formula (7): t_theory = t1 + t2 + t3, t3 the full-stroke time (500 mm at 240 mm/s)."""
    return t1_ms + t2_ms + stroke_mm / actuator_mm_s * 1000.0


def speed_boundary_mm_s(l1_mm: float, t_theory: float) -> float:
    """Formula (7): the travel speed must stay below l1 / t_theory."""
    return l1_mm / t_theory * 1000.0


class GuidanceFilter:
    """VAR_INPUT new_frame, valid : BOOL; heading_deg, offset_cm : REAL; counter : INT;
    now : TIME; END_VAR
    VAR_OUTPUT heading, offset : REAL; fresh, holding, lost : BOOL; accepted, replaced,
    skipped, repeated : INT; END_VAR
    VAR last_counter : INT; have_counter : BOOL; last_ok_ms : TIME; have_ok : BOOL; END_VAR"""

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
        age = now - self.last_ok_ms if self.have_ok else self.lost_ms
        self.holding = age >= self.hold_ms
        self.lost = age >= self.lost_ms
        return self.fresh


class DelayCycle:
    """The paper's row-orientation cycle (sec. 2.3.2-2.3.3, Figure 12), one guidance at a time:
    take the next valid frame's target, wait t = l1 / v (formula (7)) with a TON, then drive
    the boom to it; when it is reached (or the move outlasts ``move_timeout_ms``), take the
    next frame. Frames arriving during the wait and the move are not used: the cycle's period
    is l1 / v plus the move, which is why formula (7) bounds the speed by l1 / t_theory.

    VAR_INPUT fresh : BOOL; target_mm, speed_mm_s : REAL; reached : BOOL; now : TIME; END_VAR
    VAR_OUTPUT target : REAL; has_target, too_fast : BOOL; state : INT; END_VAR
    VAR latched : REAL; delay : TON; move_start : TIME; END_VAR"""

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
                pt = int(self.l1_mm / speed_mm_s * 1000.0 + 0.5)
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
    a speed change between frame and nozzle does not shift them).

    VAR_INPUT push : BOOL; target_mm, travel_mm, speed_mm_s : REAL; END_VAR
    VAR_OUTPUT target : REAL; has_target : BOOL; n : INT; END_VAR
    VAR q_due, q_target : ARRAY[0..SIZE-1] OF REAL; head, count : INT; END_VAR"""

    SIZE = 512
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
        v = max(speed_mm_s, 0.0)
        if push:
            due = travel_mm + self.l1_mm - v * self.vision_lag_ms / 1000.0
            if self.count > 0 and due < self.q_due[(self.head + self.count - 1) % self.SIZE]:
                due = self.q_due[(self.head + self.count - 1) % self.SIZE]   # keep the order
            if self.count == self.SIZE:
                self.head = (self.head + 1) % self.SIZE      # full: the oldest gives way
                self.count -= 1
                self.dropped += 1
            tail = (self.head + self.count) % self.SIZE
            self.q_due[tail] = due
            self.q_target[tail] = target_mm
            self.count += 1
        c = travel_mm + v * self.lead_ms / 1000.0
        w = self.half_window_mm
        while self.count > 0 and self.q_due[self.head] < c - w:
            self.head = (self.head + 1) % self.SIZE
            self.count -= 1
        # least squares through the entries due within c +- w (they are at the queue's head)
        n = 0
        sx = sy = sxx = sxy = 0.0
        for k in range(self.count):
            i = (self.head + k) % self.SIZE
            dx = self.q_due[i] - c
            if dx > w:
                break
            y = self.q_target[i]
            n += 1
            sx += dx
            sy += y
            sxx += dx * dx
            sxy += dx * y
        self.n = n
        if n > 0:
            den = n * sxx - sx * sx
            if n >= 3 and den > (0.1 * w) ** 2 * n * n:
                slope = (n * sxy - sx * sy) / den
                self.target = (sy - slope * sx) / n
            else:
                self.target = sy / n
            self.has_target = True
        return self.target


class BoomLoop:
    """VAR_INPUT enable : BOOL; pos_mm, target_mm : REAL; limit_left, limit_right : BOOL;
    hold, return_mid : BOOL; END_VAR
    VAR_OUTPUT left, right : BOOL; pwm : INT (0..100 %); state : INT; at_target : BOOL; END_VAR
    VAR (parameters) stroke_mm, tolerance_mm, soft_margin_mm : REAL; END_VAR"""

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
        self.goal = stroke_mm / 2

    def __call__(self, enable: bool, pos_mm: float, target_mm: float, limit_left: bool = False,
                 limit_right: bool = False, hold: bool = False, return_mid: bool = False) -> None:
        mid = self.stroke_mm / 2
        lo = self.soft_margin_mm
        hi = self.stroke_mm - self.soft_margin_mm
        if not enable:
            # disabled (a fault upstream): the motor stops where it is
            if self.state != BOOM_INIT:
                self.state = BOOM_FAULT
            self.left = self.right = False
            self.pwm = 0
            self.at_target = False
            return
        if self.state == BOOM_INIT:
            goal = mid                     # at start: to mid-stroke (sec. 2.3.3)
        elif return_mid:
            self.state = BOOM_RETURNING
            goal = mid
        elif hold:
            self.state = BOOM_HOLDING
            goal = pos_mm
        else:
            self.state = BOOM_TRACKING
            goal = target_mm
        goal = min(max(goal, lo), hi)      # soft stroke limits
        self.goal = goal
        err = goal - pos_mm
        self.at_target = abs(err) <= self.tolerance_mm
        if self.state == BOOM_INIT and self.at_target:
            self.state = BOOM_TRACKING     # mid-stroke reached: track from the next scan
        # below the target: shift right; above: shift left; reached: stop. Never past an end:
        # the goal is inside [lo, hi], so a move toward it never passes lo or hi, and a closed
        # end switch stops that direction whatever the encoder says
        move_right = err > self.tolerance_mm and not limit_right
        move_left = err < -self.tolerance_mm and not limit_left
        self.right = move_right
        self.left = move_left and not move_right
        self.pwm = 100 if (self.left or self.right) else 0   # PWM at full speed (sec. 2.3.3)
