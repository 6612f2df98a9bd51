"""IEC 61131-3 standard function blocks with MATIEC semantics.

Each class is one FB. Inputs, outputs and internal state are attributes named as in the
standard (``IN``, ``PT``, ``Q``, ``ET``, ``CV`` ...). An instance is called once per scan with
keyword inputs; an input that is not given keeps the value of the previous call, as an FB
instance's VAR_INPUT does in ST. Timers take ``now``, the scan's CURRENT_TIME in integer
milliseconds, which the runtime hands in: there is no hidden clock.

The bodies follow MATIEC ``lib/timer.txt``, ``counter.txt`` and ``edge_detection.txt`` line by
line (DESIGN.md section 3). The only deliberate difference from upstream MATIEC is F_TRIG, whose
memory starts FALSE so that it does not pulse on the first scan (the OpenPLC fix).
"""

from __future__ import annotations

from plc.decl import BOOL, INT, SINT, TIME, host

__all__ = ["TON", "TOF", "TP", "R_TRIG", "F_TRIG", "CTU", "CTD", "CTUD", "SR", "RS"]


def _check_pt(pt: int) -> int:
    if not isinstance(pt, int) or isinstance(pt, bool) or pt < 0:
        raise ValueError(f"PT must be a non-negative integer number of ms, got {pt!r}")
    return pt


class TP:
    """Pulse timer. ``now`` is CURRENT_TIME (ms), an input here: there is no hidden clock."""

    ST_NAME = "FP_TP"
    VAR_INPUT = {"IN": BOOL, "PT": TIME, "now": TIME}
    VAR_OUTPUT = {"Q": BOOL, "ET": TIME}
    VAR = {"STATE": SINT, "PREV_IN": BOOL, "START_TIME": TIME}
    __slots__ = ("IN", "PT", "now", "Q", "ET", "STATE", "PREV_IN", "START_TIME")

    def __init__(self, PT: int = 0) -> None:
        self.IN = False
        self.PT = _check_pt(PT)
        self.now = 0
        self.Q = False
        self.ET = 0
        self.STATE = 0
        self.PREV_IN = False
        self.START_TIME = 0

    @host
    def __call__(self, *, now: int, IN: bool | None = None, PT: int | None = None) -> bool:
        if IN is not None:
            self.IN = IN
        if PT is not None:
            self.PT = _check_pt(PT)
        self.now = now
        return self.body()

    def body(self) -> bool:
        if self.STATE == 0 and not self.PREV_IN and self.IN:
            self.STATE = 1
            self.Q = True
            self.START_TIME = self.now
        elif self.STATE == 1:
            if self.START_TIME + self.PT <= self.now:
                self.STATE = 2
                self.Q = False
                self.ET = self.PT
            else:
                self.ET = self.now - self.START_TIME
        if self.STATE == 2 and not self.IN:
            self.ET = 0
            self.STATE = 0
        self.PREV_IN = self.IN
        return self.Q


class TON:
    """On-delay timer. ``now`` is CURRENT_TIME (ms), an input here: there is no hidden clock."""

    ST_NAME = "FP_TON"
    VAR_INPUT = {"IN": BOOL, "PT": TIME, "now": TIME}
    VAR_OUTPUT = {"Q": BOOL, "ET": TIME}
    VAR = {"STATE": SINT, "PREV_IN": BOOL, "START_TIME": TIME}
    __slots__ = ("IN", "PT", "now", "Q", "ET", "STATE", "PREV_IN", "START_TIME")

    def __init__(self, PT: int = 0) -> None:
        self.IN = False
        self.PT = _check_pt(PT)
        self.now = 0
        self.Q = False
        self.ET = 0
        self.STATE = 0
        self.PREV_IN = False
        self.START_TIME = 0

    @host
    def __call__(self, *, now: int, IN: bool | None = None, PT: int | None = None) -> bool:
        if IN is not None:
            self.IN = IN
        if PT is not None:
            self.PT = _check_pt(PT)
        self.now = now
        return self.body()

    def body(self) -> bool:
        if self.STATE == 0 and not self.PREV_IN and self.IN:
            self.STATE = 1
            self.Q = False
            self.START_TIME = self.now
        else:
            if not self.IN:
                self.ET = 0
                self.Q = False
                self.STATE = 0
            elif self.STATE == 1:
                if self.START_TIME + self.PT <= self.now:
                    self.STATE = 2
                    self.Q = True
                    self.ET = self.PT
                else:
                    self.ET = self.now - self.START_TIME
        self.PREV_IN = self.IN
        return self.Q


class TOF:
    """Off-delay timer. ``now`` is CURRENT_TIME (ms), an input here: there is no hidden clock."""

    ST_NAME = "FP_TOF"
    VAR_INPUT = {"IN": BOOL, "PT": TIME, "now": TIME}
    VAR_OUTPUT = {"Q": BOOL, "ET": TIME}
    VAR = {"STATE": SINT, "PREV_IN": BOOL, "START_TIME": TIME}
    __slots__ = ("IN", "PT", "now", "Q", "ET", "STATE", "PREV_IN", "START_TIME")

    def __init__(self, PT: int = 0) -> None:
        self.IN = False
        self.PT = _check_pt(PT)
        self.now = 0
        self.Q = False
        self.ET = 0
        self.STATE = 0
        self.PREV_IN = False
        self.START_TIME = 0

    @host
    def __call__(self, *, now: int, IN: bool | None = None, PT: int | None = None) -> bool:
        if IN is not None:
            self.IN = IN
        if PT is not None:
            self.PT = _check_pt(PT)
        self.now = now
        return self.body()

    def body(self) -> bool:
        if self.STATE == 0 and self.PREV_IN and not self.IN:
            self.STATE = 1
            self.START_TIME = self.now
        else:
            if self.IN:
                self.ET = 0
                self.STATE = 0
            elif self.STATE == 1:
                if self.START_TIME + self.PT <= self.now:
                    self.STATE = 2
                    self.ET = self.PT
                else:
                    self.ET = self.now - self.START_TIME
        self.Q = self.IN or self.STATE == 1
        self.PREV_IN = self.IN
        return self.Q


class R_TRIG:
    """Rising edge: Q is TRUE for the call where CLK goes from FALSE to TRUE."""

    ST_NAME = "FP_R_TRIG"
    VAR_INPUT = {"CLK": BOOL}
    VAR_OUTPUT = {"Q": BOOL}
    VAR = {"M": BOOL}

    __slots__ = ("CLK", "Q", "M")

    def __init__(self) -> None:
        self.CLK = False
        self.Q = False
        self.M = False

    @host
    def __call__(self, *, CLK: bool | None = None) -> bool:
        if CLK is not None:
            self.CLK = CLK
        return self.body()

    def body(self) -> bool:
        self.Q = self.CLK and not self.M
        self.M = self.CLK
        return self.Q


class F_TRIG:
    """Falling edge: Q is TRUE for the call where CLK goes from TRUE to FALSE (M starts FALSE)."""

    ST_NAME = "FP_F_TRIG"
    VAR_INPUT = {"CLK": BOOL}
    VAR_OUTPUT = {"Q": BOOL}
    VAR = {"M": BOOL}

    __slots__ = ("CLK", "Q", "M")

    def __init__(self) -> None:
        self.CLK = False
        self.Q = False
        self.M = False

    @host
    def __call__(self, *, CLK: bool | None = None) -> bool:
        if CLK is not None:
            self.CLK = CLK
        return self.body()

    def body(self) -> bool:
        self.Q = not self.CLK and self.M
        self.M = self.CLK
        return self.Q


def _check_pv(pv: int) -> int:
    if not isinstance(pv, int) or isinstance(pv, bool) or not -32768 <= pv <= 32767:
        raise ValueError(f"PV must be an INT in -32768..32767, got {pv!r}")
    return pv


class CTU:
    """Up counter."""

    ST_NAME = "FP_CTU"
    VAR_INPUT = {"CU": BOOL, "R": BOOL, "PV": INT}
    VAR_OUTPUT = {"Q": BOOL, "CV": INT}
    VAR = {"CU_T": R_TRIG}

    __slots__ = ("CU", "R", "PV", "Q", "CV", "CU_T")

    def __init__(self, PV: int = 0) -> None:
        self.CU = False
        self.R = False
        self.PV = _check_pv(PV)
        self.Q = False
        self.CV = 0
        self.CU_T = R_TRIG()

    @host
    def __call__(self, *, CU: bool | None = None, R: bool | None = None,
                 PV: int | None = None) -> bool:
        if CU is not None:
            self.CU = CU
        if R is not None:
            self.R = R
        if PV is not None:
            self.PV = _check_pv(PV)
        return self.body()

    def body(self) -> bool:
        self.CU_T(CLK=self.CU)
        if self.R:
            self.CV = 0
        elif self.CU_T.Q and self.CV < self.PV:
            self.CV = self.CV + 1
        self.Q = self.CV >= self.PV
        return self.Q


class CTD:
    """Down counter."""

    ST_NAME = "FP_CTD"
    VAR_INPUT = {"CD": BOOL, "LD": BOOL, "PV": INT}
    VAR_OUTPUT = {"Q": BOOL, "CV": INT}
    VAR = {"CD_T": R_TRIG}

    __slots__ = ("CD", "LD", "PV", "Q", "CV", "CD_T")

    def __init__(self, PV: int = 0) -> None:
        self.CD = False
        self.LD = False
        self.PV = _check_pv(PV)
        self.Q = False
        self.CV = 0
        self.CD_T = R_TRIG()

    @host
    def __call__(self, *, CD: bool | None = None, LD: bool | None = None,
                 PV: int | None = None) -> bool:
        if CD is not None:
            self.CD = CD
        if LD is not None:
            self.LD = LD
        if PV is not None:
            self.PV = _check_pv(PV)
        return self.body()

    def body(self) -> bool:
        self.CD_T(CLK=self.CD)
        if self.LD:
            self.CV = self.PV
        elif self.CD_T.Q and self.CV > 0:
            self.CV = self.CV - 1
        self.Q = self.CV <= 0
        return self.Q


class CTUD:
    """Up-down counter."""

    ST_NAME = "FP_CTUD"
    VAR_INPUT = {"CU": BOOL, "CD": BOOL, "R": BOOL, "LD": BOOL, "PV": INT}
    VAR_OUTPUT = {"QU": BOOL, "QD": BOOL, "CV": INT}
    VAR = {"CD_T": R_TRIG, "CU_T": R_TRIG}

    __slots__ = ("CU", "CD", "R", "LD", "PV", "QU", "QD", "CV", "CD_T", "CU_T")

    def __init__(self, PV: int = 0) -> None:
        self.CU = False
        self.CD = False
        self.R = False
        self.LD = False
        self.PV = _check_pv(PV)
        self.QU = False
        self.QD = False
        self.CV = 0
        self.CD_T = R_TRIG()
        self.CU_T = R_TRIG()

    @host
    def __call__(self, *, CU: bool | None = None, CD: bool | None = None,
                 R: bool | None = None, LD: bool | None = None,
                 PV: int | None = None) -> None:
        if CU is not None:
            self.CU = CU
        if CD is not None:
            self.CD = CD
        if R is not None:
            self.R = R
        if LD is not None:
            self.LD = LD
        if PV is not None:
            self.PV = _check_pv(PV)
        return self.body()

    def body(self) -> None:
        self.CD_T(CLK=self.CD)
        self.CU_T(CLK=self.CU)
        if self.R:
            self.CV = 0
        elif self.LD:
            self.CV = self.PV
        else:
            if not (self.CU_T.Q and self.CD_T.Q):
                if self.CU_T.Q and self.CV < self.PV:
                    self.CV = self.CV + 1
                elif self.CD_T.Q and self.CV > 0:
                    self.CV = self.CV - 1
        self.QU = self.CV >= self.PV
        self.QD = self.CV <= 0


class SR:
    """Set-dominant bistable: Q1 := S1 OR (NOT R AND Q1)."""

    ST_NAME = "FP_SR"
    VAR_INPUT = {"S1": BOOL, "R": BOOL}
    VAR_OUTPUT = {"Q1": BOOL}
    VAR = {}

    __slots__ = ("S1", "R", "Q1")

    def __init__(self) -> None:
        self.S1 = False
        self.R = False
        self.Q1 = False

    @host
    def __call__(self, *, S1: bool | None = None, R: bool | None = None) -> bool:
        if S1 is not None:
            self.S1 = S1
        if R is not None:
            self.R = R
        return self.body()

    def body(self) -> bool:
        self.Q1 = self.S1 or (not self.R and self.Q1)
        return self.Q1


class RS:
    """Reset-dominant bistable: Q1 := NOT R1 AND (S OR Q1)."""

    ST_NAME = "FP_RS"
    VAR_INPUT = {"S": BOOL, "R1": BOOL}
    VAR_OUTPUT = {"Q1": BOOL}
    VAR = {}

    __slots__ = ("S", "R1", "Q1")

    def __init__(self) -> None:
        self.S = False
        self.R1 = False
        self.Q1 = False

    @host
    def __call__(self, *, S: bool | None = None, R1: bool | None = None) -> bool:
        if S is not None:
            self.S = S
        if R1 is not None:
            self.R1 = R1
        return self.body()

    def body(self) -> bool:
        self.Q1 = not self.R1 and (self.S or self.Q1)
        return self.Q1
