"""Runs a Python FB of plc/ and its generated ST side by side and compares them after every call:
every output, every VAR (FB instances inside it too) and every stored input.

Integers are compared as the declared IEC type holds them (a Python int is unbounded; the PLC's
wraps, and plc/ compares positions only through wrapped differences), REALs bit for bit."""

from __future__ import annotations

import inspect
import math
import struct

from host.st.engine import st_program
from host.st.translate import st_name
from plc import decl
from plc.decl import REAL, Array, IecType


def _bits(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0] if not math.isnan(x) else -1


def _norm(t, v):
    if isinstance(t, Array) and t.elem is REAL:
        return struct.pack(f"<{len(v)}f", *v)      # bit for bit (v holds REALs)
    if isinstance(t, Array):
        return [_norm(t.elem, x) for x in v]
    if isinstance(t, IecType):
        if t is REAL:
            return _bits(float(v))
        if t.kind in ("int", "time"):
            return t.wrap(int(v))
        return bool(v)
    return v


def python_state(obj) -> dict:
    cls = type(obj)
    out = {}
    passed = set(body_args(cls))
    for name, (sec, t) in decl.declared(cls).items():
        if sec == "VAR_INPUT" and name in passed:
            continue          # an input passed by the call, not stored
        v = getattr(obj, name)
        out[name] = python_state(v) if isinstance(t, type) else _norm(t, v)
    return out


def st_state(inst, cls) -> dict:
    out = {}
    passed = set(body_args(cls))     # inputs the Python takes as call arguments
    for name, (sec, t) in decl.declared(cls).items():
        if sec == "VAR_INPUT" and name in passed:
            continue
        v = getattr(inst, name)
        out[name] = st_state(v, t) if isinstance(t, type) else _norm(t, v)
    return out


def body_args(cls) -> list[str]:
    meth = cls.__dict__.get("body") or cls.__dict__["__call__"]
    return list(inspect.signature(meth).parameters)[1:]


class Pair:
    """A Python FB instance and its ST twin."""

    def __init__(self, cls, py=None) -> None:
        self.cls = cls
        self.py = py if py is not None else cls()
        self.prog = st_program()
        self.st = self.prog.instance(st_name(cls))
        self.args = body_args(cls)
        self.meth = getattr(self.py, "body" if "body" in cls.__dict__ else "__call__")
        # start from the Python instance's configuration (parameters set after construction)
        for name, t in cls.VAR_INPUT.items():
            if hasattr(self.py, name):
                setattr(self.st, name, self._st_value(t, getattr(self.py, name)))

    @staticmethod
    def _st_value(t, v):
        if t is REAL:
            return decl.f32(float(v))
        if isinstance(t, IecType) and t.kind in ("int", "time"):
            return t.wrap(int(v))
        return v

    def step(self, **inputs):
        """One call of both with the same inputs; returns the Python call's result."""
        kw = {}
        for name, v in inputs.items():
            t = self.cls.VAR_INPUT[name]
            setattr(self.st, name, self._st_value(t, v))
            if name in self.args:
                kw[name] = v
            else:
                setattr(self.py, name, v)
        r = self.meth(**kw)
        self.st._body()
        return r

    def check(self, where="") -> None:
        a, b = python_state(self.py), st_state(self.st, self.cls)
        if a != b:
            diff = {k: (a.get(k), b.get(k)) for k in set(a) | set(b) if a.get(k) != b.get(k)}
            raise AssertionError(f"{self.cls.__name__} Python != ST {where}: "
                                 f"(python, st) = {diff}")
