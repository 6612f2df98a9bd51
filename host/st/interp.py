"""An interpreter for exactly the ST that host/st/translate.py emits, over blark's parse tree.

The sources are parsed with blark; each POU's tree is compiled once into Python functions that
carry the target's arithmetic, and those run the scans:

* REAL is IEEE-754 single precision: every REAL operation and assignment is rounded to single
  (the S7-200 SMART has no LREAL); division by 0.0 gives infinity or NaN as on the CPU;
* SINT / INT / DINT / UINT / WORD wrap at 8 / 16 / 32 / 16 bits after every operation and
  assignment (two's complement); integer ``/`` truncates toward zero and MOD takes the sign of
  the dividend; an integer division by zero is an error;
* TIME is milliseconds in 32 bits;
* an ARRAY index outside its bounds is an error (a PLC stops on it), never a wrap;
* VAR_TEMP starts at 0 / FALSE on every call, VAR and outputs keep their values.

Anything outside the emitted subset is refused with :class:`STRuntimeError` naming it.
"""

from __future__ import annotations

import fcntl
import hashlib
import math
import os
import pickle
import struct
from contextlib import contextmanager
from pathlib import Path

import blark
from blark import transform as tf

__all__ = ["STRuntimeError", "STProgram", "load"]

_F32 = struct.Struct("<f")
_INT_BITS = {"SINT": (8, True), "INT": (16, True), "DINT": (32, True), "UINT": (16, False),
             "WORD": (16, False), "TIME": (32, True), "USINT": (8, False), "UDINT": (32, False),
             "BYTE": (8, False), "DWORD": (32, False)}
_RANK = {"SINT": 1, "USINT": 1, "BYTE": 1, "INT": 2, "UINT": 2, "WORD": 2, "DINT": 3, "UDINT": 3,
         "DWORD": 3, "TIME": 3}


class STRuntimeError(Exception):
    """A construct the interpreter does not know, or a run-time fault of the ST."""


def f32(x: float) -> float:
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except OverflowError:
        return x * math.inf


def _wrapper(name):
    bits, signed = _INT_BITS[name]
    mask = (1 << bits) - 1
    half = 1 << (bits - 1)
    if signed:
        def w(v, mask=mask, half=half, full=1 << bits):
            v &= mask
            return v - full if v >= half else v
    else:
        def w(v, mask=mask):
            return v & mask
    return w


_WRAP = {n: _wrapper(n) for n in _INT_BITS}


def _wrap(t: str, code: str) -> str:
    """Python code for ``code`` wrapped to integer type t, inline (no call per operation)."""
    bits, signed = _INT_BITS[t]
    if signed:
        half = 1 << (bits - 1)
        return f"(((({code}) + {half}) & {(1 << bits) - 1}) - {half})"
    return f"(({code}) & {(1 << bits) - 1})"


def _idiv(a, b):
    if b == 0:
        raise STRuntimeError("integer division by zero")
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def _imod(a, b):
    if b == 0:
        raise STRuntimeError("MOD by zero")
    return a - b * _idiv(a, b)


def _rdiv(a, b):
    try:
        return f32(a / b)
    except ZeroDivisionError:
        if a == 0 or a != a:
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _trunc(x):
    if x != x or x in (math.inf, -math.inf):
        raise STRuntimeError(f"TRUNC of {x}")
    return _WRAP["DINT"](int(x))


def _ix(i, lo, hi, name):
    if not lo <= i <= hi:
        raise STRuntimeError(f"index {i} outside {name}[{lo}..{hi}]")
    return i - lo


_HELPERS = {"_f32": f32, "_idiv": _idiv, "_imod": _imod, "_rdiv": _rdiv, "_trunc": _trunc,
            "_ix": _ix, "_math": math}


# -- types -----------------------------------------------------------------------------------------

class _Arr:
    __slots__ = ("lo", "hi", "elem")

    def __init__(self, lo, hi, elem):
        self.lo, self.hi, self.elem = lo, hi, elem

    def __repr__(self):
        return f"ARRAY[{self.lo}..{self.hi}] OF {self.elem}"


def _is_int(t):
    return isinstance(t, str) and t in _INT_BITS


class _LitT:
    """The type of a literal: 'int' or 'real', adopting its partner's."""

    __slots__ = ("k",)

    def __init__(self, k):
        self.k = k


_LINT, _LREAL = _LitT("int"), _LitT("real")


# -- the compiler ------------------------------------------------------------------------------------

class _Pou:
    def __init__(self, kind, name, node):
        self.kind, self.name, self.node = kind, name, node
        self.sections: dict[str, str] = {}    # var name -> section
        self.types: dict[str, object] = {}    # var name -> type
        self.inits: dict[str, object] = {}    # var name -> initial value (python)
        self.consts: dict[str, tuple] = {}    # name -> (type, value)
        self.ret = None
        self.inputs: list[str] = []
        self.located: dict[str, str] = {}


def _tok(x) -> str:
    return str(x)


class _Compiler:
    def __init__(self, prog: "STProgram") -> None:
        self.prog = prog

    # -- declarations ------------------------------------------------------------------------
    def type_of_spec(self, spec):
        if isinstance(spec, tf.SimpleSpecification):
            return _tok(spec.type)
        if isinstance(spec, tf.ArraySpecification):
            if len(spec.subranges) != 1:
                raise STRuntimeError("multi-dimensional ARRAY")
            sr = spec.subranges[0]
            lo, hi = int(self.const_value(sr.start)), int(self.const_value(sr.stop))
            et = spec.type.type_name if isinstance(spec.type, tf.DataType) else spec.type
            return _Arr(lo, hi, _tok(et))
        if isinstance(spec, tf.IndirectSimpleSpecification):
            return self.type_of_spec(spec.type)
        raise STRuntimeError(f"type specification {type(spec).__name__}")

    def const_value(self, node):
        if isinstance(node, tf.Integer):
            text = _tok(node.value).replace("_", "")
            if "#" in text:
                base, digits = text.split("#", 1)
                return int(digits, int(base))
            return int(text)
        if isinstance(node, tf.Real):
            return f32(float(_tok(node.value)))
        if isinstance(node, tf.Boolean):
            return _tok(node.value).upper() == "TRUE"
        if isinstance(node, tf.Duration):
            return self.duration_ms(node)
        if isinstance(node, tf.UnaryOperation) and _tok(node.op) == "-":
            return -self.const_value(node.expr)
        raise STRuntimeError(f"initial value {type(node).__name__}")

    @staticmethod
    def duration_ms(node) -> int:
        ms = 0.0
        for field, k in (("days", 86400000), ("hours", 3600000), ("minutes", 60000),
                         ("seconds", 1000), ("milliseconds", 1)):
            v = getattr(node, field)
            if v is not None:
                ms += float(_tok(v)) * k
        return -int(ms) if node.negative else int(ms)

    def init_value(self, t, value):
        if isinstance(t, _Arr):
            n = t.hi - t.lo + 1
            if value is None:
                return [self.default(t.elem)] * n
            out = []
            for el in value.elements:
                v = self.const_value(el.element)
                cnt = int(self.const_value(el.count)) if el.count is not None else 1
                out += [self.coerce(t.elem, v)] * cnt
            if len(out) != n:
                raise STRuntimeError(f"{t} initialised with {len(out)} values")
            return out
        if value is None:
            return self.default(t)
        return self.coerce(t, self.const_value(value))

    def default(self, t):
        if t == "BOOL":
            return False
        if t == "REAL":
            return 0.0
        if _is_int(t):
            return 0
        return None    # an FB instance: built by the instance

    @staticmethod
    def coerce(t, v):
        if hasattr(v, "_copy"):
            return v._copy()
        if isinstance(t, _Arr):
            return list(v)
        if t == "BOOL":
            return bool(v)
        if t == "REAL":
            return f32(float(v))
        return _WRAP[t](int(v))

    def declare(self, pou: _Pou) -> None:
        for block in pou.node.declarations:
            if isinstance(block, tf.LocatedVariableDeclarations):
                for item in block.items:
                    name = _tok(item.name.name)
                    t = self.type_of_spec(item.init.spec)
                    pou.sections[name] = "VAR"
                    pou.types[name] = t
                    pou.inits[name] = self.init_value(t, item.init.value)
                    pou.located[name] = str(item.location)
                continue
            sec = {tf.InputDeclarations: "VAR_INPUT", tf.OutputDeclarations: "VAR_OUTPUT",
                   tf.VariableDeclarations: "VAR", tf.TemporaryVariableDeclarations: "VAR_TEMP",
                   tf.FunctionVariableDeclarations: "VAR"}.get(type(block))
            if sec is None:
                raise STRuntimeError(f"{pou.name}: declaration block {type(block).__name__}")
            constant = getattr(block, "attrs", None) is not None and "constant" in str(
                block.attrs).lower()
            for item in block.items:
                init = item.init
                if isinstance(init, tf.ArrayTypeInitialization):
                    t = self.type_of_spec(init.spec)
                    val = init.value
                elif isinstance(init, tf.TypeInitialization):
                    t = self.type_of_spec(init.spec)
                    val = init.value
                else:
                    raise STRuntimeError(f"{pou.name}: declaration {type(init).__name__}")
                for dv in item.variables:
                    name = _tok(dv.variable.name)
                    if dv.location is not None:
                        pou.located[name] = str(dv.location)
                    if constant:
                        pou.consts[name] = (t, self.init_value(t, val))
                        continue
                    pou.sections[name] = sec
                    pou.types[name] = t
                    pou.inits[name] = self.init_value(t, val) if isinstance(t, _Arr) or \
                        t in ("BOOL", "REAL") or _is_int(t) else None
                    if pou.inits[name] is None and t not in self.prog.pous \
                            and t not in self.prog.structs:
                        raise STRuntimeError(f"{pou.name}: {name} of unknown type {t}")
                    if sec == "VAR_INPUT":
                        pou.inputs.append(name)

    # -- code generation ----------------------------------------------------------------------
    def compile(self, pou: _Pou) -> str:
        self.pou = pou
        self.tmp = 0
        lines = []
        args = ", ".join(self.local(n) for n in pou.inputs) if pou.kind == "FUNCTION" else ""
        lines.append(f"def _body(self{', ' + args if args else ''}):")
        for n, sec in pou.sections.items():
            if sec == "VAR_TEMP" or (pou.kind == "FUNCTION" and sec != "VAR_INPUT"):
                t = pou.types[n]
                lines.append(f"    {self.local(n)} = {self.default(t)!r}"
                             if not isinstance(t, _Arr) else
                             f"    {self.local(n)} = {self.init_value(t, None)!r}")
        if pou.kind == "FUNCTION":
            lines.append(f"    {self.local(pou.name)} = {self.default(pou.ret)!r}")
        body = self.stmts(pou.node.body.statements if pou.node.body else [], 1)
        lines += body or ["    pass"]
        if pou.kind == "FUNCTION":
            lines.append(f"    return {self.local(pou.name)}")
        return "\n".join(lines)

    def local(self, n):
        return "v_" + n

    def stmts(self, stmts, ind):
        out = []
        for s in stmts:
            out += self.stmt(s, ind)
        return out

    def stmt(self, s, ind):
        pad = "    " * ind
        if isinstance(s, tf.AssignmentStatement):
            if len(s.variables) != 1:
                raise STRuntimeError("multiple assignment")
            ref, t = self.lvalue(s.variables[0])
            code, et = self.expr(s.expression)
            return [f"{pad}{ref} = {self.assign_conv(code, et, t)}"]
        if isinstance(s, tf.IfStatement):
            out = [f"{pad}if {self.cond(s.if_expression)}:"]
            out += self.stmts(s.statements.statements, ind + 1) or [pad + "    pass"]
            for ei in s.else_ifs:
                out.append(f"{pad}elif {self.cond(ei.if_expression)}:")
                out += self.stmts(ei.statements.statements, ind + 1) or [pad + "    pass"]
            if s.else_clause is not None:
                out.append(f"{pad}else:")
                out += self.stmts(s.else_clause.statements.statements, ind + 1) or \
                    [pad + "    pass"]
            return out
        if isinstance(s, tf.WhileStatement):
            out = [f"{pad}while {self.cond(s.expression)}:"]
            return out + (self.stmts(s.statements.statements, ind + 1) or [pad + "    pass"])
        if isinstance(s, tf.ForStatement):
            ref, t = self.lvalue(s.control)
            lo, tl = self.expr(s.from_)
            hi, th = self.expr(s.to)
            if s.step is not None:
                raise STRuntimeError("FOR ... BY")
            self.tmp += 1
            k = f"_k{self.tmp}"
            out = [f"{pad}for {k} in range({lo}, ({hi}) + 1):",
                   f"{pad}    {ref} = {k}"]
            return out + self.stmts(s.statements.statements, ind + 1)
        if isinstance(s, tf.ExitStatement):
            return [f"{pad}break"]
        if isinstance(s, tf.ReturnStatement):
            if self.pou.kind == "FUNCTION":
                return [f"{pad}return {self.local(self.pou.name)}"]
            return [f"{pad}return"]
        if isinstance(s, tf.FunctionCallStatement):
            return self.fb_call(s, pad)
        if type(s).__name__ in ("NoOpStatement", "EmptyStatement"):
            return [f"{pad}pass"]
        raise STRuntimeError(f"{self.pou.name}: statement {type(s).__name__}")

    def fb_call(self, s, pad):
        name = _tok(s.name.name)
        t = self.pou.types.get(name)
        fb = self.prog.pous.get(t) if isinstance(t, str) else None
        if fb is None or fb.kind != "FUNCTION_BLOCK":
            raise STRuntimeError(f"{self.pou.name}: call of {name}, not an FB instance")
        self.tmp += 1
        v = f"_i{self.tmp}"
        out = [f"{pad}{v} = self.{name}"]
        for p in s.parameters:
            if not isinstance(p, tf.InputParameterAssignment) or p.name is None:
                raise STRuntimeError(f"{self.pou.name}: {name}() takes named inputs only")
            pn = _tok(p.name.name)
            if fb.sections.get(pn) != "VAR_INPUT":
                raise STRuntimeError(f"{self.pou.name}: {pn} is not an input of {fb.name}")
            code, et = self.expr(p.value)
            out.append(f"{pad}{v}.{pn} = {self.assign_conv(code, et, fb.types[pn])}")
        out.append(f"{pad}{v}._body()")
        return out

    # -- variables -------------------------------------------------------------------------------
    def resolve(self, name):
        """(python expression, type, kind) of a simple name."""
        pou = self.pou
        if name in pou.consts:
            t, v = pou.consts[name]
            return repr(v), t, "const"
        if name in pou.sections:
            sec = pou.sections[name]
            if sec == "VAR_TEMP" or pou.kind == "FUNCTION":
                return self.local(name), pou.types[name], "local"
            return f"self.{name}", pou.types[name], "var"
        if pou.kind == "FUNCTION" and name == pou.name:
            return self.local(name), pou.ret, "local"
        raise STRuntimeError(f"{pou.name}: unknown variable {name}")

    def lvalue(self, v):
        code, t = self.variable(v)
        return code, t

    def variable(self, v):
        if isinstance(v, tf.SimpleVariable):
            code, t, kind = self.resolve(_tok(v.name))
            return code, t
        if isinstance(v, tf.MultiElementVariable):
            code, t = self.variable(v.name)
            for el in v.elements:
                if isinstance(el, tf.SubscriptList):
                    if not isinstance(t, _Arr) or len(el.subscripts) != 1:
                        raise STRuntimeError(f"{self.pou.name}: subscript of a non-ARRAY")
                    ic, it = self.expr(el.subscripts[0])
                    code = f"{code}[_ix({ic}, {t.lo}, {t.hi}, {code!r})]"
                    t = t.elem
                elif isinstance(el, tf.FieldSelector):
                    field = _tok(el.field.name)
                    fb = self.prog.pous.get(t) if isinstance(t, str) else None
                    st = self.prog.structs.get(t) if isinstance(t, str) else None
                    if fb is not None and field in fb.types and fb.sections[field] in (
                            "VAR_OUTPUT", "VAR_INPUT"):
                        code, t = f"{code}.{field}", fb.types[field]
                    elif st is not None and field in st:
                        code, t = f"{code}.{field}", st[field]
                    else:
                        raise STRuntimeError(f"{self.pou.name}: {field} of {t}")
                else:
                    raise STRuntimeError(f"{self.pou.name}: {type(el).__name__}")
            return code, t
        raise STRuntimeError(f"{self.pou.name}: variable {type(v).__name__}")

    # -- expressions -------------------------------------------------------------------------------
    def cond(self, e):
        code, t = self.expr(e)
        if t != "BOOL":
            raise STRuntimeError(f"{self.pou.name}: condition of type {t}")
        return code

    def assign_conv(self, code, et, t):
        """Python code for value ``code`` of type ``et`` stored in a variable of type t."""
        if isinstance(t, _Arr):
            if not isinstance(et, _Arr) or (et.lo, et.hi, et.elem) != (t.lo, t.hi, t.elem):
                raise STRuntimeError(f"{self.pou.name}: {et} assigned to {t}")
            return f"list({code})"
        if isinstance(t, str) and t in self.prog.structs:
            if et != t:
                raise STRuntimeError(f"{self.pou.name}: {et} assigned to {t}")
            return f"{code}._copy()"
        if t == "BOOL":
            if et != "BOOL":
                raise STRuntimeError(f"{self.pou.name}: {et} assigned to BOOL")
            return code
        if t == "REAL":
            if et is _LINT:
                return f"_f32(float({code}))"
            if et is _LREAL:
                return code
            if et != "REAL":
                raise STRuntimeError(f"{self.pou.name}: {et} assigned to REAL without a "
                                     f"conversion")
            return code
        if _is_int(t):
            if et is _LINT:
                return _wrap(t, f"{code}")
            if not _is_int(et):
                raise STRuntimeError(f"{self.pou.name}: {et} assigned to {t}")
            if et == t or (et != "TIME" and t != "TIME" and _RANK[et] <= _RANK[t]
                           and _INT_BITS[et][1] == _INT_BITS[t][1]):
                return code
            if (et == "TIME") != (t == "TIME"):
                raise STRuntimeError(f"{self.pou.name}: {et} assigned to {t} without a "
                                     f"conversion")
            return _wrap(t, f"{code}")
        raise STRuntimeError(f"{self.pou.name}: assignment to {t}")

    def expr(self, e):
        """(python code, type) of an ST expression."""
        if isinstance(e, tf.Integer):
            return repr(self.const_value(e)), _LINT
        if isinstance(e, tf.Real):
            return repr(self.const_value(e)), _LREAL
        if isinstance(e, tf.Boolean):
            return repr(self.const_value(e)), "BOOL"
        if isinstance(e, tf.Duration):
            return repr(self.duration_ms(e)), "TIME"
        if isinstance(e, (tf.SimpleVariable, tf.MultiElementVariable)):
            return self.variable(e)
        if isinstance(e, tf.ParenthesizedExpression):
            code, t = self.expr(e.expr)
            return f"({code})", t
        if isinstance(e, tf.UnaryOperation):
            op = _tok(e.op).upper()
            code, t = self.expr(e.expr)
            if op == "NOT":
                if t != "BOOL":
                    raise STRuntimeError(f"{self.pou.name}: NOT of {t}")
                return f"(not {code})", "BOOL"
            if op == "-":
                if isinstance(t, _LitT):
                    return f"(-{code})", t
                if t == "REAL":
                    return f"(-{code})", t
                if _is_int(t):
                    return _wrap(t, f"-{code}"), t
            raise STRuntimeError(f"{self.pou.name}: unary {op} of {t}")
        if isinstance(e, tf.BinaryOperation):
            return self.binop(e)
        if isinstance(e, tf.FunctionCall):
            return self.call(e)
        raise STRuntimeError(f"{self.pou.name}: expression {type(e).__name__}")

    def unify(self, ta, tb):
        if isinstance(ta, _LitT) and isinstance(tb, _LitT):
            return _LREAL if _LREAL in (ta, tb) else _LINT
        if isinstance(ta, _LitT):
            ta, tb = tb, ta
        if isinstance(tb, _LitT):
            if tb is _LREAL and ta != "REAL":
                raise STRuntimeError(f"{self.pou.name}: a REAL literal with {ta}")
            return ta
        if ta == tb:
            return ta
        raise STRuntimeError(f"{self.pou.name}: {ta} mixed with {tb} without a conversion")

    def binop(self, e):
        op = _tok(e.op).upper()
        a, ta = self.expr(e.left)
        b, tb = self.expr(e.right)
        if op in ("AND", "OR", "XOR") and ta != "BOOL":
            t = self.unify(ta, tb)
            if not _is_int(t) or t in ("SINT", "INT", "DINT", "TIME"):
                raise STRuntimeError(f"{self.pou.name}: {op} of {ta} and {tb} (bit strings "
                                     f"only)")
            py = {"AND": "&", "OR": "|", "XOR": "^"}[op]
            return f"({a} {py} {b})", t
        if op in ("AND", "OR", "XOR"):
            if ta != "BOOL" or tb != "BOOL":
                raise STRuntimeError(f"{self.pou.name}: {op} of {ta} and {tb}")
            py = {"AND": "and", "OR": "or", "XOR": "!="}[op]
            # ST evaluates both operands; they have no side effects, so Python's short
            # circuit gives the same value
            return f"({a} {py} {b})", "BOOL"
        t = self.unify(ta, tb)
        if op in ("=", "<>", "<", "<=", ">", ">="):
            py = {"=": "==", "<>": "!="}.get(op, op)
            return f"({a} {py} {b})", "BOOL"
        if t == "BOOL":
            raise STRuntimeError(f"{self.pou.name}: arithmetic on BOOL")
        if isinstance(t, _LitT):
            py = {"/": "//", "MOD": "%"}.get(op, op)
            if op in ("/", "MOD"):
                return (f"_idiv({a}, {b})" if op == "/" else f"_imod({a}, {b})"), t
            return f"({a} {py} {b})", t
        if t == "REAL":
            if op == "/":
                return f"_rdiv({a}, {b})", "REAL"
            if op in ("+", "-", "*"):
                return f"_f32({a} {op} {b})", "REAL"
            raise STRuntimeError(f"{self.pou.name}: {op} on REAL")
        if op in ("+", "-", "*"):
            return _wrap(t, f"{a} {op} {b}"), t
        if op == "/":
            return _wrap(t, f"_idiv({a}, {b})"), t
        if op == "MOD":
            return f"_imod({a}, {b})", t
        raise STRuntimeError(f"{self.pou.name}: operator {op}")

    def call(self, e):
        name = _tok(e.name.name) if isinstance(e.name, tf.SimpleVariable) else str(e.name)
        params = e.parameters
        if any(getattr(p, "name", None) is not None for p in params):
            raise STRuntimeError(f"{self.pou.name}: {name}() with named arguments")
        args = [self.expr(p.value) for p in params]
        up = name.upper()
        if up == "ABS" and len(args) == 1:
            code, t = args[0]
            if _is_int(t):
                return _wrap(t, f"abs({code})"), t
            return f"abs({code})", t
        if up in ("MIN", "MAX") and len(args) >= 2:
            t = args[0][1]
            for _, t2 in args[1:]:
                t = self.unify(t, t2)
            return f"{up.lower()}({', '.join(c for c, _ in args)})", t
        if up == "SEL" and len(args) == 3:
            (g, tg), (a, ta), (b, tb) = args
            if tg != "BOOL":
                raise STRuntimeError(f"{self.pou.name}: SEL's selector is {tg}")
            return f"({b} if {g} else {a})", self.unify(ta, tb)
        if up == "TRUNC" and len(args) == 1:
            code, t = args[0]
            if t not in ("REAL", _LREAL):
                raise STRuntimeError(f"{self.pou.name}: TRUNC of {t}")
            return f"_trunc({code})", "DINT"
        if "_TO_" in up and len(args) == 1:
            src, dst = up.split("_TO_")
            code, t = args[0]
            if t != src and not (isinstance(t, _LitT)):
                raise STRuntimeError(f"{self.pou.name}: {name} of {t}")
            if dst == "REAL":
                return f"_f32(float({code}))", "REAL"
            if dst in _INT_BITS and src in _INT_BITS:
                return _wrap(dst, f"{code}"), dst
            raise STRuntimeError(f"{self.pou.name}: conversion {name}")
        fn = self.prog.pous.get(name)
        if fn is not None and fn.kind == "FUNCTION":
            if len(args) != len(fn.inputs):
                raise STRuntimeError(f"{self.pou.name}: {name}() takes {len(fn.inputs)} "
                                     f"arguments")
            conv = [self.assign_conv(c, t, fn.types[n]) for (c, t), n in zip(args, fn.inputs)]
            return f"_fn_{name}(None, {', '.join(conv)})", fn.ret
        raise STRuntimeError(f"{self.pou.name}: function {name}")


def _struct_class(name, inits):
    names = tuple(inits)

    def __init__(self):
        for k, v in inits.items():
            setattr(self, k, list(v) if isinstance(v, list) else v)

    def _copy(self):
        new = object.__new__(type(self))
        for k in names:
            v = getattr(self, k)
            setattr(new, k, list(v) if isinstance(v, list) else v)
        return new

    return type(name, (), {"__slots__": names, "__init__": __init__, "_copy": _copy,
                           "_fields": names})


def _cache_path(sources: dict[str, str]):
    """Where the compiled form of these sources is kept: blark's Earley parser takes about
    half a millisecond per character, so a parsed and compiled export is kept, keyed by the
    sources and this interpreter's own code (any change to either parses again)."""
    h = hashlib.sha256(Path(__file__).read_bytes())
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + sources[name].encode() + b"\0")
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fieldplc" / "st" / f"{h.hexdigest()[:32]}.pickle"


@contextmanager
def _locked(path):
    """An exclusive lock beside the cache file (nothing when the folder cannot be made)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(str(path) + ".lock", os.O_CREAT | os.O_RDWR, 0o644)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _store(path, obj) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            pickle.dump(obj, f)
        os.replace(tmp, path)
    except OSError:
        pass     # no cache where the home is read-only: the next load parses again


class STProgram:
    """Parsed and compiled ST: build FB instances with :meth:`instance`, call FUNCTIONs with
    :meth:`function`."""

    def __init__(self, sources: dict[str, str], cache: bool = True,
                 reparse: bool = False) -> None:
        self.pous: dict[str, _Pou] = {}
        self.structs: dict[str, dict] = {}
        self._raw_structs: dict[str, dict] = {}
        self._struct_defs: dict[str, tuple] = {}
        path = _cache_path(sources) if cache else None
        if path is None:
            self._parse(sources)
        elif reparse or not self._load_cache(path):
            # one process parses, the others wait for its cache (blark's parse is slow)
            with _locked(path):
                if reparse or not self._load_cache(path):
                    self._parse(sources)
                    _store(path, (self.pous, self._struct_defs))
        self._link()

    def _load_cache(self, path) -> bool:
        """The kept compiled form, if there is a sound one (written whole by os.replace)."""
        try:
            with open(path, "rb") as f:
                self.pous, self._struct_defs = pickle.load(f)
            return bool(self.pous)
        except Exception:  # missing, damaged or foreign: compile again
            self.pous, self._struct_defs = {}, {}
            return False

    def _parse(self, sources) -> None:
        for fname, text in sources.items():
            try:
                tree = blark.parse_source_code(text, fn=fname).transform()
            except Exception as e:
                raise STRuntimeError(f"{fname}: blark cannot parse it: {e}") from e
            for item in tree.items:
                if isinstance(item, tf.Function):
                    p = _Pou("FUNCTION", _tok(item.name), item)
                    p.ret = _tok(item.return_type.type.type) if isinstance(
                        item.return_type, tf.IndirectSimpleSpecification) else \
                        _tok(item.return_type)
                elif isinstance(item, tf.FunctionBlock):
                    p = _Pou("FUNCTION_BLOCK", _tok(item.name), item)
                elif isinstance(item, tf.Program):
                    p = _Pou("PROGRAM", _tok(item.name), item)
                elif isinstance(item, tf.DataTypeDeclaration) and isinstance(
                        item.declaration, tf.StructureTypeDeclaration):
                    self._struct(item.declaration)
                    continue
                else:
                    raise STRuntimeError(f"{fname}: {type(item).__name__} is not interpreted")
                if p.name in self.pous:
                    raise STRuntimeError(f"{fname}: {p.name} declared twice")
                self.pous[p.name] = p
        comp = _Compiler(self)
        for name, fields in self._raw_structs.items():
            types, inits = {}, {}
            for f, init in fields.items():
                t = comp.type_of_spec(init.spec)
                types[f] = t
                inits[f] = comp.init_value(t, init.value)
            self._struct_defs[name] = (types, inits)
            self.structs[name] = types
        for p in self.pous.values():
            comp.declare(p)
        for p in self.pous.values():
            p.code = comp.compile(p)
            p.node = None          # the tree is not needed once compiled (nor cached)

    def _link(self) -> None:
        """Build the struct classes, execute every POU's compiled code, build the FB classes."""
        self.struct_classes = {}
        for name, (types, inits) in self._struct_defs.items():
            self.structs[name] = types
            self.struct_classes[name] = _struct_class(name, inits)
        env = dict(_HELPERS)
        self._env = env
        self.classes = {}
        for p in self.pous.values():
            ns: dict = {}
            try:
                exec(compile(p.code, f"<st {p.name}>", "exec"), env, ns)  # noqa: S102
            except SyntaxError as e:  # pragma: no cover - a compiler bug
                raise STRuntimeError(f"{p.name}: {e}\n{p.code}") from e
            if p.kind == "FUNCTION":
                env[f"_fn_{p.name}"] = ns["_body"]
            else:
                self.classes[p.name] = self._fb_class(p, ns["_body"])

    def _struct(self, d) -> None:
        name = _tok(d.name)
        fields = {}
        for el in d.declarations:
            for dv in el.variables:
                fields[_tok(dv.variable.name)] = el.init
        self._raw_structs[name] = fields
        self.structs[name] = {}

    def _fb_class(self, p: _Pou, body):
        names = [n for n, s in p.sections.items() if s != "VAR_TEMP"]
        prog = self

        def __init__(self):
            for n in names:
                t = p.types[n]
                if isinstance(t, str) and t in prog.pous:
                    setattr(self, n, prog.instance(t))
                elif isinstance(t, str) and t in prog.struct_classes:
                    setattr(self, n, prog.struct_classes[t]())
                else:
                    v = p.inits[n]
                    setattr(self, n, list(v) if isinstance(v, list) else v)

        cls = type(p.name, (), {"__slots__": tuple(names), "__init__": __init__,
                                "_body": body, "_pou": p})
        return cls

    def instance(self, name: str):
        """A new instance of FB ``name`` in its declared initial state."""
        try:
            return self.classes[name]()
        except KeyError:
            raise STRuntimeError(f"no FUNCTION_BLOCK {name}") from None

    def call(self, inst, **inputs):
        """Set the given inputs (converted to their declared types) and run one call."""
        p = inst._pou
        for k, v in inputs.items():
            if p.sections.get(k) != "VAR_INPUT":
                raise STRuntimeError(f"{k} is not an input of {p.name}")
            setattr(inst, k, _Compiler.coerce(p.types[k], v))
        inst._body()
        return inst

    def function(self, name: str, *args):
        p = self.pous.get(name)
        if p is None or p.kind != "FUNCTION":
            raise STRuntimeError(f"no FUNCTION {name}")
        conv = [_Compiler.coerce(p.types[n], a) for n, a in zip(p.inputs, args)]
        return self._env[f"_fn_{name}"](None, *conv)

    def state(self, inst) -> dict:
        """Every declared variable of an instance (FB instances as nested dicts)."""
        out = {}
        for n, s in inst._pou.sections.items():
            if s == "VAR_TEMP":
                continue
            v = getattr(inst, n)
            if hasattr(v, "_fields"):
                out[n] = {k: getattr(v, k) for k in v._fields}
            else:
                out[n] = self.state(v) if hasattr(v, "_pou") else (
                    list(v) if isinstance(v, list) else v)
        return out


def load(sources: dict[str, str], cache: bool = True, reparse: bool = False) -> STProgram:
    """Parse (with blark) and compile ST sources {file name: text}; the compiled form is kept
    (``cache``), and ``reparse`` parses even when it is there (and renews it)."""
    return STProgram(sources, cache=cache, reparse=reparse)
