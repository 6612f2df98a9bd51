"""A small example program: a blinker and a counter, the shape of every OB1 in fieldplc.

    Q0.0 := blink (TON-based, 500 ms on / 500 ms off)
    VW0  := number of blinks since the last reset (CTU, PV = 32767)
    I0.0 rising edge resets the counter; SM0.1 (first scan) resets it too.
"""

from __future__ import annotations

from plc.decl import BOOL, INT, TIME
from plc.iec import CTU, R_TRIG, TON
from plc.image import ProcessImage
from plc.program_io import ScanProgram


class BlinkCounter(ScanProgram):
    """The blinker and counter of the module docstring (PROGRAM BlinkCounter in ST)."""

    ST_NAME = "BlinkCounter"
    VAR_INPUT = {"now": TIME, "first_scan": BOOL, "int0": BOOL}
    VAR_OUTPUT = {}
    LOCATED = {"reset_in": ("%IX0.0", BOOL, "I0.0", "in"),
               "lamp": ("%QX0.0", BOOL, "Q0.0", "out"),
               "blinks_out": (None, INT, "VW0", "out")}
    VAR = {"reset_in": BOOL, "lamp": BOOL, "blinks_out": INT, "half_ms": TIME,
           "t_on": TON, "t_off": TON, "blinks": CTU, "reset_edge": R_TRIG}

    def __init__(self, half_period_ms: int = 500) -> None:
        self.now = 0
        self.first_scan = False
        self.int0 = False
        self.reset_in = False
        self.lamp = False
        self.blinks_out = 0
        self.half_ms = half_period_ms
        self.t_on = TON(PT=half_period_ms)
        self.t_off = TON(PT=half_period_ms)
        self.blinks = CTU(PV=32767)
        self.reset_edge = R_TRIG()

    def body(self) -> None:
        reset: BOOL = self.reset_edge(CLK=self.reset_in)          # I0.0 rising edge
        # two timers chasing each other make the classic ladder blinker
        self.t_on(IN=not self.t_off.Q, PT=self.half_ms, now=self.now)
        self.t_off(IN=self.t_on.Q, PT=self.half_ms, now=self.now)
        self.lamp = self.t_on.Q                                   # Q0.0
        self.blinks(CU=self.lamp, R=reset or self.first_scan, PV=32767)
        self.blinks_out = self.blinks.CV                          # VW0
