"""The row-oriented sliding boom (Zheng et al., Agriculture 2023, 13, 691; sec. 2.3).

Function blocks:

* :class:`GuidanceFilter` - guidance validation in the PLC: a frame whose heading exceeds 5 deg
  or whose offset exceeds 20 cm is distorted and replaced by the previous frame (sec. 2.4.3);
  skipped and repeated frame counters are counted; no valid frame for ``hold_ms`` -> hold the
  boom, for ``lost_ms`` -> return to mid-stroke;
* :class:`DelayLine` - the row-oriented delay compensation, formula (7): a target measured at
  the camera's aiming point applies when the nozzle has travelled l1 to it, t = l1 / v later;
  t_theory = t1 + t2 + t3 and the speed safety boundary v < l1 / t_theory;
* :class:`BoomLoop` - the position loop of sec. 2.3.3: at start move to mid-stroke, then each
  scan compare the Hall-encoder position with the target and shift left / right at full PWM or
  stop when reached; never both directions, never past either end of the stroke.

Positions are millimetres across the stroke, 0 at the left end; the vehicle centre line is at
mid-stroke. A guidance offset (cm, positive to the right) becomes the target
``mid + 10 * offset``.
"""

from __future__ import annotations

__all__ = ["GuidanceFilter", "DelayLine", "BoomLoop", "BOOM_INIT", "BOOM_TRACKING",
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


class DelayLine:
    """Targets wait until the nozzle has travelled l1 (formula (7): t = l1 / v).

    Entries are queued by travel (the vehicle encoder's distance) rather than by time when
    ``by_travel``; the paper's model converts with the speed at the moment of measurement.

    VAR_INPUT push : BOOL; target_mm : REAL; travel_mm : REAL; speed_mm_s : REAL; now : TIME;
    VAR_OUTPUT target : REAL; released : BOOL; too_fast : BOOL; END_VAR
    VAR q_due, q_target : ARRAY[0..127]; head, count : INT; END_VAR"""

    SIZE = 128
    MIN_SPEED_MM_S = 20.0
    __slots__ = ("l1_mm", "by_travel", "t_theory", "q_due", "q_target", "head", "count",
                 "target", "released", "too_fast", "dropped", "has_target")

    def __init__(self, l1_mm: float = 1000.0, by_travel: bool = False,
                 t_theory: float = t_theory_ms()) -> None:
        if l1_mm <= 0:
            raise ValueError(f"l1_mm must be positive, got {l1_mm}")
        self.l1_mm = l1_mm
        self.by_travel = by_travel
        self.t_theory = t_theory
        self.q_due = [0.0] * self.SIZE
        self.q_target = [0.0] * self.SIZE
        self.head = 0
        self.count = 0
        self.target = 0.0
        self.has_target = False     # a target has been released at least once
        self.released = False
        self.too_fast = False
        self.dropped = 0

    def __call__(self, push: bool, target_mm: float, travel_mm: float, speed_mm_s: float,
                 now: int) -> float:
        self.too_fast = speed_mm_s >= speed_boundary_mm_s(self.l1_mm, self.t_theory)
        if push and (self.by_travel or speed_mm_s >= self.MIN_SPEED_MM_S):
            # (standing still, t = l1 / v is undefined: a time-based target is not queued)
            if self.by_travel:
                due = travel_mm + self.l1_mm
            else:
                due = now + self.l1_mm / speed_mm_s * 1000.0
            if self.count == self.SIZE:
                # full: the newest entry gives way (the ones near the front are due soonest)
                tail = (self.head + self.count - 1) % self.SIZE
                self.dropped += 1
            else:
                tail = (self.head + self.count) % self.SIZE
                self.count += 1
            self.q_due[tail] = due
            self.q_target[tail] = target_mm
        clock = travel_mm if self.by_travel else float(now)
        self.released = False
        while self.count > 0 and self.q_due[self.head] <= clock:
            self.target = self.q_target[self.head]
            self.head = (self.head + 1) % self.SIZE
            self.count -= 1
            self.released = True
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
        # below the target: shift right; above: shift left; reached: stop. Never past an end.
        move_right = err > self.tolerance_mm and pos_mm < hi and not limit_right
        move_left = err < -self.tolerance_mm and pos_mm > lo and not limit_left
        self.right = move_right
        self.left = move_left and not move_right
        self.pwm = 100 if (self.left or self.right) else 0   # PWM at full speed (sec. 2.3.3)
