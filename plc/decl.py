"""IEC 61131-3 declarations as data: the one place where every POU of plc/ states its variables.

A function block is a class with these class attributes, each an ordered ``{name: type}`` dict:

* ``VAR_INPUT``  - inputs (parameters the program sets are inputs too: only inputs may be
  written from outside an FB instance in ST);
* ``VAR_OUTPUT`` - outputs;
* ``VAR``        - internal state (FB instances included: ``delay: TON``);
* ``VAR_TEMP``   - the scan body's local variables (Python locals, one namespace per body;
  an inlined helper method's locals and arguments get the helper's name as prefix);
* ``VAR_CONSTANT`` - named constants, ``{name: (type, value)}``.

The initial value of every variable is the one a default instance holds after ``__init__``
(the translator and the tests read it there), so the declarations carry types only.

A FUNCTION is a module-level ``def`` decorated with :func:`function`, its arguments and result
annotated with these types. ``host/st/`` translates both into structured text; the docs and the
tests read the same declarations. Nothing here runs in a scan.
"""

from __future__ import annotations

from array import array

__all__ = ["IecType", "Array", "BOOL", "SINT", "INT", "DINT", "UINT", "WORD", "REAL", "TIME",
           "ARRAY", "function", "host", "f32", "idiv", "imod", "wrap_dint", "declared",
           "is_fb"]


class IecType:
    """An elementary IEC type: its name, width in bits, signedness and kind."""

    __slots__ = ("name", "bits", "signed", "kind")

    def __init__(self, name: str, bits: int, signed: bool, kind: str) -> None:
        self.name, self.bits, self.signed, self.kind = name, bits, signed, kind

    def __repr__(self) -> str:
        return self.name

    @property
    def lo(self) -> int:
        return -(1 << (self.bits - 1)) if self.signed else 0

    @property
    def hi(self) -> int:
        return (1 << (self.bits - 1)) - 1 if self.signed else (1 << self.bits) - 1

    def wrap(self, v: int) -> int:
        """v as this type holds it (two's complement wrap)."""
        m = (1 << self.bits) - 1
        v &= m
        if self.signed and v > self.hi:
            v -= 1 << self.bits
        return v


BOOL = IecType("BOOL", 1, False, "bool")
SINT = IecType("SINT", 8, True, "int")
INT = IecType("INT", 16, True, "int")
DINT = IecType("DINT", 32, True, "int")
UINT = IecType("UINT", 16, False, "int")
WORD = IecType("WORD", 16, False, "int")
REAL = IecType("REAL", 32, True, "real")
TIME = IecType("TIME", 32, True, "time")   # milliseconds, as a DINT on the S7-200 SMART


class Array:
    """``ARRAY[lo..hi] OF elem``."""

    __slots__ = ("lo", "hi", "elem")

    def __init__(self, lo: int, hi: int, elem: IecType) -> None:
        if hi < lo:
            raise ValueError(f"ARRAY[{lo}..{hi}] is empty")
        self.lo, self.hi, self.elem = lo, hi, elem

    @property
    def size(self) -> int:
        return self.hi - self.lo + 1

    @property
    def name(self) -> str:
        return f"ARRAY[{self.lo}..{self.hi}] OF {self.elem.name}"

    def __repr__(self) -> str:
        return self.name


def ARRAY(size: int, elem: IecType) -> Array:
    """A zero-based array of ``size`` elements: ``ARRAY[0..size-1] OF elem``."""
    return Array(0, size - 1, elem)


def function(fn):
    """Mark a module-level function as an IEC FUNCTION (the translator exports it)."""
    fn.__iec_function__ = True
    return fn


def host(fn):
    """Mark a method as host-side (a Python convenience the translator leaves out)."""
    fn.__iec_host__ = True
    return fn


def is_fb(cls) -> bool:
    return isinstance(cls, type) and isinstance(cls.__dict__.get("VAR_INPUT"), dict)


def declared(cls) -> dict:
    """Every declared variable of an FB class, in declaration order: ``{name: (section, type)}``."""
    out = {}
    for section in ("VAR_INPUT", "VAR_OUTPUT", "VAR"):
        for name, t in cls.__dict__.get(section, {}).items():
            out[name] = (section, t)
    return out


# -- the target's arithmetic, spelled in Python ----------------------------------------------------
# ST does these implicitly; the Python spells them so that both compute the same bits. The
# translator emits f32(x) and wrap_dint(x) as x, idiv as the integer "/" and imod as MOD.

_F32 = array("f", [0.0])   # one single-precision slot: storing a float rounds it


def f32(x: float) -> float:
    """x rounded to IEEE-754 single precision (a REAL), to nearest, ties to even, beyond the
    largest REAL to infinity. A float64 operation on two REALs rounded once to single gives the
    single-precision result (53 >= 2 * 24 + 2 bits), so writing ``f32(a * b)`` at every REAL
    operation makes the Python compute what the PLC does."""
    _F32[0] = x
    return _F32[0]


def idiv(a: int, b: int) -> int:
    """Integer division as in IEC 61131-3 (and C): truncated toward zero."""
    if a >= 0 and b > 0:
        return a // b
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def imod(a: int, b: int) -> int:
    """MOD as in IEC 61131-3: the remainder of the truncated division (sign of a)."""
    if a >= 0 and b > 0:
        return a % b
    return a - b * idiv(a, b)


def wrap_dint(v: int) -> int:
    """v as a DINT holds it (an assignment to a DINT in ST does this)."""
    return ((v + 0x80000000) & 0xFFFFFFFF) - 0x80000000
