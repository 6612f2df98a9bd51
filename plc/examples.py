"""A small example program: a blinker and a counter, the shape of every OB1 in fieldplc.

    Q0.0 := blink (TON-based, 500 ms on / 500 ms off)
    VW0  := number of blinks since the last reset (CTU, PV = 32767)
    I0.0 rising edge resets the counter; SM0.1 (first scan) resets it too.
"""

from __future__ import annotations

from plc.iec import CTU, R_TRIG, TON
from plc.image import ProcessImage


class BlinkCounter:
    """VAR t_on, t_off : TON; blinks : CTU; reset_edge : R_TRIG; END_VAR"""

    def __init__(self, half_period_ms: int = 500) -> None:
        self.t_on = TON(PT=half_period_ms)
        self.t_off = TON(PT=half_period_ms)
        self.blinks = CTU(PV=32767)
        self.reset_edge = R_TRIG()

    def scan(self, image: ProcessImage, now_ms: int) -> None:
        first_scan = image.SM[0] & 0x02 != 0               # SM0.1
        reset = self.reset_edge(CLK=image.I[0] & 0x01 != 0)  # I0.0
        # two timers chasing each other make the classic ladder blinker
        self.t_on(IN=not self.t_off.Q, now=now_ms)
        self.t_off(IN=self.t_on.Q, now=now_ms)
        lamp = self.t_on.Q
        image.set_bit("Q", 0, 0, lamp)                      # Q0.0
        self.blinks(CU=lamp, R=reset or first_scan)
        image.set_word("V", 0, self.blinks.CV)              # VW0
