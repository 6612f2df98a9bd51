"""Python -> IEC 61131-3 structured text, over Python's ``ast``, for exactly the subset plc/ uses.

The declarations come from plc/decl.py data (``VAR_INPUT``, ``VAR_OUTPUT``, ``VAR`` on each FB
class, annotations on FUNCTIONs and on local variables), the initial values from a default
instance, the bodies from the source. The output is 2nd-edition ST: FUNCTION, FUNCTION_BLOCK,
TYPE/STRUCT, ARRAY, no METHOD, INTERFACE, REFERENCE or POINTER. Helper methods are inlined where
they are called (their arguments and locals become VAR_TEMP named after the helper); an FB
instance is called as ``inst(IN := x)`` and its result read as ``inst.Q``.

Anything outside the subset stops the translation with :class:`STError`, which names the file,
the line and the construct.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import sys
import textwrap

from plc import decl
from plc.decl import BOOL, DINT, INT, REAL, SINT, TIME, Array, IecType

__all__ = ["STError", "translate_module", "MODULES", "export"]

#: the modules whose POUs are exported, in dependency order (file name = last part)
MODULES = ("plc.iec", "plc.soybean", "plc.boom", "plc.soybean_program", "plc.boom_program",
           "plc.examples")

_BITS_OF = {"SINT": "BYTE", "INT": "WORD", "DINT": "DWORD", "UINT": "WORD", "WORD": "WORD"}
_INT_RANK = {"SINT": 1, "INT": 2, "UINT": 2, "WORD": 2, "DINT": 3, "TIME": 3}


class STError(Exception):
    """A construct outside the translatable subset (file, line and construct named)."""


class _Lit:
    """An untyped numeric literal (adopts the type of what it meets)."""

    __slots__ = ("value",)

    def __init__(self, value) -> None:
        self.value = value


def _real_literal(v: float) -> str:
    if v != v or v in (float("inf"), float("-inf")):
        raise ValueError("no REAL literal for NaN or infinity")
    r = repr(float(v))
    if "e" in r:
        mant, exp = r.split("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}E{int(exp)}"
    return r


def _time_literal(v: int) -> str:
    return f"T#{v}ms" if v >= 0 else f"-T#{-v}ms"


def type_name(t) -> str:
    if isinstance(t, (IecType, Array)):
        return t.name
    if isinstance(t, type):
        return st_name(t)
    raise TypeError(f"not an IEC type: {t!r}")


def st_name(cls) -> str:
    return cls.__dict__.get("ST_NAME", cls.__name__)


def is_struct(t) -> bool:
    return isinstance(t, type) and getattr(t, "__iec_struct__", False)


def is_fb_type(t) -> bool:
    return isinstance(t, type) and decl.is_fb(t)


def _fmt_value(t, v) -> str:
    """An initial value as an ST literal of type t."""
    if t is BOOL:
        return "TRUE" if v else "FALSE"
    if t is REAL:
        return _real_literal(v)
    if t is TIME:
        return _time_literal(int(v))
    return str(int(v))


def _init(t, v) -> str:
    """`` := value`` for a declaration, or '' where the type's default (0, FALSE) is the value."""
    if isinstance(t, type):
        return ""
    if isinstance(t, Array):
        if len(v) != t.size:
            raise ValueError(f"{t.name} initialised with {len(v)} values")
        if all(not x for x in v):
            return ""
        parts, i = [], 0
        while i < len(v):
            j = i
            while j < len(v) and v[j] == v[i]:
                j += 1
            n = j - i
            lit = _fmt_value(t.elem, v[i])
            parts.append(lit if n == 1 else f"{n}({lit})")
            i = j
        return " := [" + ", ".join(parts) + "]"
    if not v:
        return ""
    return " := " + _fmt_value(t, v)


def _kind(t):
    if isinstance(t, _Lit):
        return "lit_real" if isinstance(t.value, float) else "lit_int"
    if isinstance(t, IecType):
        return t.kind
    return "other"


class _Pou:
    """What the translator knows of one POU while it translates its body."""

    def __init__(self, tr: "_Translator", name: str, kind: str) -> None:
        self.tr = tr
        self.name = name
        self.kind = kind                # "FUNCTION_BLOCK" | "FUNCTION"
        self.vars: dict[str, object] = {}   # name -> type (inputs, outputs, VAR)
        self.temps: dict[str, object] = {}  # VAR_TEMP
        self.consts: dict[str, tuple] = {}  # VAR CONSTANT name -> (type, value)


class _Translator:
    def __init__(self, module) -> None:
        self.module = module
        self.file = module.__file__
        self.relfile = "plc/" + self.file.replace("\\", "/").rsplit("/plc/", 1)[-1]
        src = inspect.getsource(module)
        self.tree = ast.parse(src)
        self.globals = vars(module)

    # -- errors ---------------------------------------------------------------------------------
    def err(self, node, what: str):
        line = getattr(node, "lineno", "?")
        raise STError(f"{self.relfile}:{line}: {what}")

    # -- types of annotations -------------------------------------------------------------------
    def ann_type(self, node, ann):
        if ann is None:
            self.err(node, "a FUNCTION argument or local without an IEC type annotation")
        expr = ann if isinstance(ann, str) else ast.unparse(ann)
        try:
            t = eval(expr, dict(self.globals), {})  # noqa: S307 - our own source's annotations
        except Exception:
            self.err(node, f"annotation {expr!r} is not an IEC type of plc.decl")
        if not isinstance(t, (IecType, Array)):
            self.err(node, f"annotation {expr!r} is not an IEC type of plc.decl")
        return t


class _Body:
    """Translates one body (an FB's scan, a FUNCTION) into ST statements."""

    def __init__(self, tr: _Translator, pou: _Pou, cls=None) -> None:
        self.tr = tr
        self.pou = pou
        self.cls = cls
        self.locals: dict[str, str] = {}   # Python local name -> ST name (current scope)
        self.inline_stack: list[str] = []
        self.exprargs: dict[str, tuple] = {}   # an inlined expression helper's arguments
        self.lines: list[str] = []
        self.indent = 1

    err = property(lambda self: self.tr.err)

    def emit(self, s: str) -> None:
        self.lines.append("    " * self.indent + s)

    # -- names ----------------------------------------------------------------------------------
    def declare_temp(self, node, name: str, t) -> str:
        st = name if not self.inline_stack else f"{self.inline_stack[-1]}_{name}"
        old = self.pou.temps.get(st)
        if old is not None and type_name(old) != type_name(t):
            self.err(node, f"local {name!r} declared as {type_name(old)} and {type_name(t)}")
        if st in self.pou.vars:
            self.err(node, f"local {name!r} has the name of a declared variable")
        self.pou.temps[st] = t
        self.locals[name] = st
        return st

    def const(self, node, name: str, value):
        if isinstance(value, bool):
            t = BOOL
        elif isinstance(value, int):
            t = INT if -32768 <= value <= 32767 else DINT
        elif isinstance(value, float):
            if decl.f32(value) != value:
                self.err(node, f"constant {name} = {value!r} is not a single-precision REAL: "
                               f"define it as f32({value!r})")
            t = REAL
        else:
            self.err(node, f"constant {name} of type {type(value).__name__}")
        old = self.pou.consts.get(name)
        if old is not None and old[1] != value:
            self.err(node, f"two constants named {name}")
        self.pou.consts[name] = (t, value)
        return name, t

    # -- expressions ----------------------------------------------------------------------------
    def lit(self, v, t) -> str:
        """A literal adopted by type t."""
        if t is REAL:
            if decl.f32(float(v)) != float(v):
                self.err(self._node, f"literal {v!r} is not a single-precision REAL: write "
                                     f"f32({v!r}) in a constant")
            return _real_literal(float(v))
        if t is TIME:
            return _time_literal(int(v))
        if t is BOOL:
            return "TRUE" if v else "FALSE"
        if isinstance(v, float):
            self.err(self._node, f"REAL literal {v!r} where an integer is needed")
        return str(v) if v >= 0 else f"({v})"

    def conv(self, s: str, t, to) -> str:
        """s of type t as type ``to`` (explicit IEC conversions)."""
        if isinstance(t, _Lit):
            return self.lit(t.value, to)
        if t is to or (not isinstance(t, tuple) and type_name(t) == type_name(to)):
            return s
        if to is REAL and t.kind in ("int", "time"):
            return f"{t.name}_TO_REAL({s})"
        if t.kind in ("int", "time") and to.kind in ("int", "time"):
            return f"{t.name}_TO_{to.name}({s})"
        self.err(self._node, f"{type_name(t)} used where {type_name(to)} is needed")

    def unify(self, a, ta, b, tb):
        """The common type of two operands and both converted to it."""
        ka, kb = _kind(ta), _kind(tb)
        if ka.startswith("lit") and kb.startswith("lit"):
            if ka == "lit_real" or kb == "lit_real":
                return self.lit(ta.value, REAL), self.lit(tb.value, REAL), REAL
            return str(ta.value), str(tb.value), _Lit(0)
        if ka.startswith("lit"):
            t = tb
            if ka == "lit_real" and kb != "real":
                b, tb, t = self.conv(b, tb, REAL), REAL, REAL
            return self.lit(ta.value, t), b, t
        if kb.startswith("lit"):
            a2, b2, t = self.unify(b, tb, a, ta)
            return b2, a2, t
        if ka == "bool" or kb == "bool":
            if ka == kb:
                return a, b, BOOL
            self.err(self._node, f"BOOL mixed with {type_name(tb if ka == 'bool' else ta)}")
        if ka == "real" or kb == "real":
            return self.conv(a, ta, REAL), self.conv(b, tb, REAL), REAL
        if ta is tb:
            return a, b, ta
        if ka == "time" or kb == "time":
            return self.conv(a, ta, TIME), self.conv(b, tb, TIME), TIME
        wide = ta if _INT_RANK[ta.name] >= _INT_RANK[tb.name] else tb
        return self.conv(a, ta, wide), self.conv(b, tb, wide), wide

    def expr(self, node):
        """(ST text, type) of a Python expression."""
        self._node = node
        m = getattr(self, "x_" + type(node).__name__, None)
        if m is None:
            self.err(node, f"expression {type(node).__name__} ({ast.unparse(node)!r}) is not "
                           f"in the translatable subset")
        return m(node)

    def x_Constant(self, node):
        v = node.value
        if isinstance(v, bool):
            return ("TRUE" if v else "FALSE"), BOOL
        if isinstance(v, (int, float)):
            return str(v), _Lit(v)
        self.err(node, f"constant {v!r}")

    def x_Name(self, node):
        n = node.id
        if n in self.exprargs:
            return self.exprargs[n]
        if n in self.locals:
            st = self.locals[n]
            t = self.pou.temps.get(st) or self.pou.vars.get(st)
            return st, t
        if n in self.pou.vars:
            return n, self.pou.vars[n]
        v = self.tr.globals.get(n)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return self.const(node, n, v)
        self.err(node, f"name {n!r} is neither declared nor a module constant")

    def attr_type(self, node, cls, name):
        d = decl.declared(cls)
        if name in d:
            return d[name][1]
        self.err(node, f"{cls.__name__}.{name} is not declared")

    def x_Attribute(self, node):
        base = node.value
        if isinstance(base, ast.Name) and base.id == "self":
            name = node.attr
            if name in self.pou.vars:
                return name, self.pou.vars[name]
            v = getattr(self.cls, name, None)
            if isinstance(v, (int, float)) and not isinstance(v, bool) and name.isupper():
                return self.const(node, name, v)
            self.err(node, f"self.{name} is not declared in {self.cls.__name__}")
        if (isinstance(base, ast.Attribute) and isinstance(base.value, ast.Name)
                and base.value.id == "self"):
            inst_t = self.pou.vars.get(base.attr)
            if is_struct(inst_t):
                if node.attr not in inst_t.__slots__:
                    self.err(node, f"{inst_t.__name__} has no field {node.attr}")
                return f"{base.attr}.{node.attr}", INT
            if is_fb_type(inst_t):
                return f"{base.attr}.{node.attr}", self.attr_type(node, inst_t, node.attr)
        self.err(node, f"attribute {ast.unparse(node)!r}")

    def x_Subscript(self, node):
        s, t = self.expr(node.value)
        if not isinstance(t, Array):
            self.err(node, f"{ast.unparse(node.value)} is not an ARRAY")
        i, ti = self.expr(node.slice)
        if _kind(ti) not in ("int", "lit_int"):
            self.err(node, "an ARRAY index that is not an integer")
        if isinstance(ti, _Lit):
            i = str(ti.value)
        return f"{s}[{i}]", t.elem

    def x_BinOp(self, node):
        op = type(node.op).__name__
        a, ta = self.expr(node.left)
        b, tb = self.expr(node.right)
        self._node = node
        if op == "Div":
            a, b = self.conv(a, ta, REAL) if not isinstance(ta, _Lit) else self.lit(ta.value, REAL), \
                self.conv(b, tb, REAL) if not isinstance(tb, _Lit) else self.lit(tb.value, REAL)
            return f"({a} / {b})", REAL
        if op == "BitAnd" and isinstance(tb, _Lit) and isinstance(tb.value, int) \
                and tb.value > 0 and tb.value & (tb.value + 1) == 0 \
                and isinstance(ta, IecType) and ta.kind == "int":
            # x & (2^k - 1): the low bits of x's bit pattern, as on the PLC's word
            w = _BITS_OF[ta.name]
            return f"{w}_TO_{ta.name}({ta.name}_TO_{w}({a}) AND {tb.value})", ta
        sym = {"Add": "+", "Sub": "-", "Mult": "*"}.get(op)
        if sym is None:
            hint = {"FloorDiv": ": use idiv() (IEC division truncates, Python's // floors)",
                    "Mod": ": use imod() (IEC MOD truncates, Python's % floors)",
                    "BitAnd": ": only x & (2^k - 1) on an integer is translated"}.get(op, "")
            self.err(node, f"operator {op}{hint}")
        a, b, t = self.unify(a, ta, b, tb)
        if _kind(t) == "bool":
            self.err(node, "arithmetic on BOOL")
        if isinstance(t, _Lit):
            v = eval(f"{ta.value}{sym}{tb.value}")  # noqa: S307 - two integer literals
            return str(v), _Lit(v)
        return f"({a} {sym} {b})", t

    def x_UnaryOp(self, node):
        s, t = self.expr(node.operand)
        if isinstance(node.op, ast.Not):
            if t is not BOOL:
                self.err(node, "NOT on a non-BOOL")
            return f"NOT {s}" if s.isidentifier() or s.endswith(")") and s.startswith("(") \
                else f"NOT ({s})", BOOL
        if isinstance(node.op, ast.USub):
            if isinstance(t, _Lit):
                return str(-t.value), _Lit(-t.value)
            return f"(-{s})", t
        self.err(node, f"unary {type(node.op).__name__}")

    def x_BoolOp(self, node):
        op = " AND " if isinstance(node.op, ast.And) else " OR "
        parts = []
        for v in node.values:
            s, t = self.expr(v)
            if t is not BOOL:
                self.err(v, f"{ast.unparse(v)!r} in a BOOL expression is not BOOL")
            parts.append(s)
        return "(" + op.join(parts) + ")", BOOL

    _CMP = {"Eq": "=", "NotEq": "<>", "Lt": "<", "LtE": "<=", "Gt": ">", "GtE": ">="}

    def x_Compare(self, node):
        parts = []
        left = node.left
        for op, right in zip(node.ops, node.comparators):
            sym = self._CMP.get(type(op).__name__)
            if sym is None:
                self.err(node, f"comparison {type(op).__name__}")
            a, ta = self.expr(left)
            b, tb = self.expr(right)
            self._node = node
            a, b, _ = self.unify(a, ta, b, tb)
            parts.append(f"({a} {sym} {b})")
            left = right
        return (parts[0] if len(parts) == 1 else "(" + " AND ".join(parts) + ")"), BOOL

    def x_IfExp(self, node):
        c, tc = self.expr(node.test)
        if tc is not BOOL:
            self.err(node, "a conditional expression whose test is not BOOL")
        a, ta = self.expr(node.body)
        b, tb = self.expr(node.orelse)
        self._node = node
        a, b, t = self.unify(a, ta, b, tb)
        if isinstance(t, _Lit):
            t = INT
            a, b = self.lit(ta.value, t), self.lit(tb.value, t)
        return f"SEL({c}, {b}, {a})", t

    def x_Call(self, node):
        f = node.func
        if (isinstance(f, ast.Name) and f.id == "f32" and len(node.args) == 1
                and isinstance(node.args[0], ast.Call)
                and isinstance(node.args[0].func, ast.Name) and node.args[0].func.id == "float"):
            self._in_f32 = True
            try:
                return self.x_Call(node.args[0])
            finally:
                self._in_f32 = False
        in_f32 = getattr(self, "_in_f32", False)
        self._in_f32 = False
        if node.keywords and not (isinstance(f, ast.Attribute)):
            self.err(node, "keyword arguments to a function")
        if isinstance(f, ast.Name):
            name = f.id
            args = [self.expr(a) for a in node.args]
            self._node = node
            if name == "abs" and len(args) == 1:
                s, t = args[0]
                return f"ABS({s})", t
            if name in ("min", "max") and len(args) >= 2:
                s, t = args[0]
                for s2, t2 in args[1:]:
                    a, b, t = self.unify(s, t, s2, t2)
                    s = f"{name.upper()}({a}, {b})"
                return s, t
            if name == "int" and len(args) == 1:
                s, t = args[0]
                if t is REAL:
                    return f"TRUNC({s})", DINT
                if _kind(t) in ("int", "time", "lit_int"):
                    return s, t
                self.err(node, f"int() of {type_name(t)}")
            if name == "float" and len(args) == 1:
                s, t = args[0]
                if isinstance(t, IecType) and t.bits > 24 and t.kind in ("int", "time") \
                        and not in_f32:
                    self.err(node, f"float() of a {t.name} is exact in Python but rounded on "
                                   f"the PLC: write f32(float(...))")
                return self.conv(s, t, REAL), REAL
            if name in ("f32", "wrap_dint") and len(args) == 1:
                s, t = args[0]
                want = REAL if name == "f32" else DINT
                if t is not want and not isinstance(t, _Lit):
                    self.err(node, f"{name}() of {type_name(t)}")
                return s, want
            if name in ("idiv", "imod") and len(args) == 2:
                (a, ta), (b, tb) = args
                a, b, t = self.unify(a, ta, b, tb)
                if _kind(t) not in ("int", "time", "lit_int"):
                    self.err(node, f"{name}() of {type_name(t)}")
                return f"({a} {'/' if name == 'idiv' else 'MOD'} {b})", t
            if name in ("block_equal", "block_valid"):
                want = 2 if name == "block_equal" else 1
                if len(args) != want or not all(is_struct(t) for _, t in args) or \
                        len({type_name(t) for _, t in args}) != 1:
                    self.err(node, f"{name}() of {want} parameter blocks of one STRUCT type")
                sname = type_name(args[0][1])
                self.tr.structs[sname] = args[0][1]
                fname = f"{sname}_{'equal' if want == 2 else 'valid'}"
                return f"{fname}({', '.join(a for a, _ in args)})", BOOL
            fn = self.tr.globals.get(name)
            if callable(fn) and getattr(fn, "__iec_function__", False):
                sig = self.tr.function_sig(fn)
                if len(args) != len(sig["args"]):
                    self.err(node, f"{name}() takes {len(sig['args'])} arguments")
                conv = [self.conv(s, t, at) for (s, t), (_, at) in zip(args, sig["args"])]
                return f"{name}({', '.join(conv)})", sig["ret"]
            self.err(node, f"call of {name}()")
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "self":
            meth = getattr(self.cls, f.attr, None)
            if inspect.isfunction(meth) and not getattr(meth, "__iec_host__", False):
                return self.inline_expr(node, meth)
        self.err(node, f"call {ast.unparse(node.func)}() in an expression (call FBs and "
                       f"multi-statement helpers as statements)")

    # -- helper methods inlined as expressions --------------------------------------------------
    def method_node(self, meth):
        src = textwrap.dedent(inspect.getsource(meth))
        fnode = ast.parse(src).body[0]
        ast.increment_lineno(fnode, meth.__code__.co_firstlineno - 1)
        fnode.module = sys.modules[meth.__module__]     # a base class's helper: its module
        return fnode

    def _strip_doc(self, body):
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            return body[1:]
        return body

    def bind_args(self, node, fnode, call):
        params = fnode.args.args[1:]
        defaults = fnode.args.defaults
        dmap = {p.arg: d for p, d in zip(params[len(params) - len(defaults):], defaults)}
        if len(call.args) > len(params):
            self.err(node, f"too many arguments to {fnode.name}()")
        bound = {}
        for p, a in zip(params, call.args):
            bound[p.arg] = a
        for kw in call.keywords:
            bound[kw.arg] = kw.value
        for p in params:
            if p.arg not in bound:
                if p.arg not in dmap:
                    self.err(node, f"{fnode.name}() needs argument {p.arg}")
                bound[p.arg] = dmap[p.arg]
        return params, bound

    def inline_expr(self, node, meth):
        fnode = self.method_node(meth)
        body = self._strip_doc(fnode.body)
        if len(body) != 1 or not isinstance(body[0], ast.Return) or body[0].value is None:
            self.err(node, f"{fnode.name}() has statements: call it as a statement "
                           f"(x = self.{fnode.name}(...)), not inside an expression")
        params, bound = self.bind_args(node, fnode, node)
        vals = {}
        for p in params:
            s, t = self.expr(bound[p.arg])
            if isinstance(t, _Lit):
                t2 = self.tr.ann_type(fnode, p.annotation)
                s, t = self.lit(t.value, t2), t2
            vals[p.arg] = (s if s.isidentifier() or s.startswith("(") else f"({s})", t)
        saved = self.locals, self.exprargs
        self.locals, self.exprargs = {}, vals
        try:
            return self.expr(body[0].value)
        finally:
            self.locals, self.exprargs = saved

    # -- statements -----------------------------------------------------------------------------
    def body(self, stmts, top=False) -> None:
        stmts = self._strip_doc(stmts)
        for i, s in enumerate(stmts):
            last = top and i == len(stmts) - 1
            self.stmt(s, last)

    def stmt(self, node, last=False) -> None:
        self._node = node
        m = getattr(self, "s_" + type(node).__name__, None)
        if m is None:
            self.err(node, f"statement {type(node).__name__} is not in the translatable subset")
        if type(node).__name__ == "Return":
            m(node, last)
        else:
            m(node)

    def target(self, node):
        """(ST text, type) of an assignment target."""
        if isinstance(node, ast.Name):
            if node.id in self.locals:
                st = self.locals[node.id]
                t = self.pou.temps.get(st)
                if t is None and st in self.pou.vars:
                    t = self.pou.vars[st]
                return st, t
            if node.id in self.pou.vars:
                return node.id, self.pou.vars[node.id]
            self.err(node, f"local {node.id!r} is not declared (annotate its first assignment "
                           f"with its IEC type: {node.id}: INT = ...)")
        if isinstance(node, ast.Attribute):
            base = node.value
            if (isinstance(base, ast.Attribute) and isinstance(base.value, ast.Name)
                    and base.value.id == "self"):
                inst_t = self.pou.vars.get(base.attr)
                if is_fb_type(inst_t):
                    sec, t = decl.declared(inst_t).get(node.attr, (None, None))
                    if sec != "VAR_INPUT":
                        self.err(node, f"{base.attr}.{node.attr} is not an input of "
                                       f"{inst_t.__name__} (only inputs are written from "
                                       f"outside an FB)")
                    return f"{base.attr}.{node.attr}", t
            return self.expr(node)
        if isinstance(node, ast.Subscript):
            return self.expr(node)
        self.err(node, f"assignment target {ast.unparse(node)!r}")

    def assign(self, node, tnode, value) -> None:
        tgt, tt = self.target(tnode)
        if is_struct(tt):
            v = value
            if (isinstance(v, ast.Call) and isinstance(v.func, ast.Attribute)
                    and v.func.attr == "copy" and not v.args):
                v = v.func.value
            s, t = self.expr(v)
            if t is not tt:
                self.err(node, f"{type_name(tt)} assigned from {ast.unparse(value)!r}")
            self.emit(f"{tgt} := {s};")
            return
        if isinstance(tt, (Array, type)):
            self.err(node, "assignment of a whole ARRAY or FB instance")
        # an FB call or multi-statement helper on the right: call it, then take its result
        if isinstance(value, ast.Call):
            res = self.call_stmt(value, want_result=True)
            if res is not None:
                s, t = res
                self._node = node
                self.emit(f"{tgt} := {self.conv(s, t, tt)};")
                return
        s, t = self.expr(value)
        self._node = node
        self.emit(f"{tgt} := {self.conv(s, t, tt)};")

    def s_Assign(self, node) -> None:
        if len(node.targets) > 1:
            for tn in node.targets:
                self.assign(node, tn, node.value)
            return
        tn = node.targets[0]
        if isinstance(tn, ast.Tuple):
            if not isinstance(node.value, ast.Tuple) or len(node.value.elts) != len(tn.elts):
                self.err(node, "tuple assignment other than a, b = x, y")
            for a, b in zip(tn.elts, node.value.elts):
                self.assign(node, a, b)
            return
        self.assign(node, tn, node.value)

    def s_AnnAssign(self, node) -> None:
        if not isinstance(node.target, ast.Name):
            self.err(node, "an annotation on something other than a local")
        t = self.tr.ann_type(node, node.annotation)
        self.declare_temp(node, node.target.id, t)
        if node.value is not None:
            self.assign(node, node.target, node.value)

    def s_AugAssign(self, node) -> None:
        binop = ast.BinOp(left=self._load(node.target), op=node.op, right=node.value)
        ast.copy_location(binop, node)
        self.assign(node, node.target, binop)

    @staticmethod
    def _load(tn):
        t = ast.parse(ast.unparse(tn), mode="eval").body
        ast.copy_location(t, tn)
        for n in ast.walk(t):
            ast.copy_location(n, tn)
        return t

    def cond(self, node):
        s, t = self.expr(node)
        if t is not BOOL:
            self.err(node, f"condition {ast.unparse(node)!r} is not BOOL")
        return s

    def hoist_cond(self, test):
        """An FB call as an IF condition: call it first, then test its result."""
        if isinstance(test, ast.Call):
            res = self.call_stmt(test, want_result=True)
            if res is not None:
                if res[1] is not BOOL:
                    self.err(test, "a condition that is not BOOL")
                return res[0]
        return self.cond(test)

    def s_If(self, node) -> None:
        self.emit(f"IF {self.hoist_cond(node.test)} THEN")
        self.block(node.body)
        orelse = node.orelse
        while len(orelse) == 1 and isinstance(orelse[0], ast.If):
            e = orelse[0]
            self.emit(f"ELSIF {self.cond(e.test)} THEN")
            self.block(e.body)
            orelse = e.orelse
        if orelse:
            self.emit("ELSE")
            self.block(orelse)
        self.emit("END_IF;")

    def block(self, stmts) -> None:
        self.indent += 1
        n = len(self.lines)
        for s in stmts:
            self.stmt(s)
        if len(self.lines) == n:
            self.emit(";")
        self.indent -= 1

    def s_While(self, node) -> None:
        if node.orelse:
            self.err(node, "while ... else")
        self.emit(f"WHILE {self.cond(node.test)} DO")
        self.block(node.body)
        self.emit("END_WHILE;")

    def s_For(self, node) -> None:
        it = node.iter
        if not (isinstance(node.target, ast.Name) and isinstance(it, ast.Call)
                and isinstance(it.func, ast.Name) and it.func.id == "range"
                and 1 <= len(it.args) <= 2 and not node.orelse):
            self.err(node, "a for loop other than for i in range(a[, b])")
        var, tv = self.target(node.target)
        if _kind(tv) != "int":
            self.err(node, "a FOR variable that is not an integer")
        lo = ("0", _Lit(0)) if len(it.args) == 1 else self.expr(it.args[0])
        hi = self.expr(it.args[-1])
        self._node = node
        lo_s = self.conv(*lo, tv)
        hi_s = self.conv(*hi, tv)
        hi_s = str(int(hi_s) - 1) if hi_s.lstrip("-").isdigit() else f"{hi_s} - 1"
        self.emit(f"FOR {var} := {lo_s} TO {hi_s} DO")
        self.block(node.body)
        self.emit("END_FOR;")

    def s_Break(self, node) -> None:
        self.emit("EXIT;")

    def s_Continue(self, node) -> None:
        self.err(node, "continue (IEC 61131-3 2nd edition has no CONTINUE)")

    def s_Pass(self, node) -> None:
        self.emit(";")

    def s_Expr(self, node) -> None:
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return   # a docstring or a string used as a comment
        if not isinstance(node.value, ast.Call):
            self.err(node, f"expression statement {ast.unparse(node.value)!r}")
        self.call_stmt(node.value, want_result=False)

    def s_Return(self, node, last) -> None:
        if self.inline_stack:
            self.err(node, f"return inside {self.inline_stack[-1]}() before its end "
                           f"(an inlined helper returns once, at its end)")
        if self.pou.kind == "FUNCTION":
            if node.value is None:
                self.err(node, "a FUNCTION that returns nothing")
            s, t = self.expr(node.value)
            self.emit(f"{self.pou.name} := {self.conv(s, t, self.pou.ret)};")
            if not last:
                self.emit("RETURN;")
            return
        # an FB: ``return self.<output>`` at the end is the Python caller's convenience
        v = node.value
        if last and (v is None or isinstance(v, ast.Attribute) or isinstance(v, ast.Constant)):
            return
        if not last and (v is None or isinstance(v, (ast.Constant, ast.Attribute))):
            self.emit("RETURN;")
            return
        self.err(node, f"return {ast.unparse(v)!r} in an FB body (return an output or nothing)")

    # -- calls ------------------------------------------------------------------------------------
    def call_stmt(self, call, want_result):
        """An FB instance call or an inlined helper; returns its result (ST, type) if
        ``want_result``, or None when ``call`` is neither (an expression call)."""
        f = call.func
        self._node = call
        if (isinstance(f, ast.Attribute) and f.attr == "body"
                and isinstance(f.value, ast.Attribute) and isinstance(f.value.value, ast.Name)
                and f.value.value.id == "self" and is_fb_type(self.pou.vars.get(f.value.attr))):
            # inst.body(...): the FB's scan body called directly (the Python skips __call__)
            return self.fb_call(call, f.value.attr, self.pou.vars[f.value.attr], want_result,
                                method="body")
        if not (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name)
                and f.value.id == "self"):
            if want_result:
                return None
            self.err(call, f"call of {ast.unparse(f)}() as a statement")
        name = f.attr
        inst_t = self.pou.vars.get(name)
        if is_fb_type(inst_t):
            return self.fb_call(call, name, inst_t, want_result)
        meth = getattr(self.cls, name, None)
        if not inspect.isfunction(meth) or getattr(meth, "__iec_host__", False):
            self.err(call, f"self.{name}() is neither an FB instance nor a helper method")
        fnode = self.method_node(meth)
        body = self._strip_doc(fnode.body)
        if want_result and len(body) == 1 and isinstance(body[0], ast.Return):
            return None    # an expression helper: inlined by the expression translator
        return self.inline_stmt(call, fnode, want_result)

    def fb_call(self, call, name, cls, want_result, method="__call__"):
        ins = cls.VAR_INPUT
        body_meth = self.tr.call_params(cls, method)
        args = []
        if len(call.args) > len(body_meth):
            self.err(call, f"{name}() given {len(call.args)} positional inputs")
        pairs = list(zip(body_meth, call.args)) + [(k.arg, k.value) for k in call.keywords]
        for pname, a in pairs:
            if pname not in ins:
                self.err(call, f"{pname} is not an input of {cls.__name__}")
            s, t = self.expr(a)
            self._node = call
            args.append(f"{pname} := {self.conv(s, t, ins[pname])}")
        line = f"{name}({', '.join(args)});"
        if len(line) + 4 * self.indent <= 100:
            self.emit(line)
        else:             # one input per line
            pad = " " * (len(name) + 1)
            for i, a in enumerate(args):
                self.emit((f"{name}(" if i == 0 else pad) + a +
                          (");" if i == len(args) - 1 else ","))
        if want_result:
            out = self.tr.returned_output(cls)
            if out is None:
                self.err(call, f"{cls.__name__} returns no output to use")
            return f"{name}.{out}", cls.VAR_OUTPUT[out]
        return None

    def inline_stmt(self, call, fnode, want_result):
        hname = fnode.name.lstrip("_")
        if hname in self.inline_stack:
            self.err(call, f"{fnode.name}() calls itself")
        params, bound = self.bind_args(call, fnode, call)
        saved = dict(self.locals)
        # arguments: each becomes a VAR_TEMP named after the helper
        vals = [(p, self.expr(bound[p.arg])) for p in params]
        self.inline_stack.append(hname)
        self.locals = {}
        saved_mod = self.tr.globals, self.tr.relfile
        mod = getattr(fnode, "module", None)
        if mod is not None:
            self.tr.globals = vars(mod)
            self.tr.relfile = "plc/" + mod.__file__.replace("\\", "/").rsplit("/plc/", 1)[-1]
        try:
            for p, (s, t) in vals:
                pt = self.tr.ann_type(fnode, p.annotation)
                st = self.declare_temp(fnode, p.arg, pt)
                self._node = call
                self.emit(f"{st} := {self.conv(s, t, pt)};")
            body = self._strip_doc(fnode.body)
            ret = None
            if body and isinstance(body[-1], ast.Return):
                ret = body[-1]
                body = body[:-1]
            for s in body:
                self.stmt(s)
            result = None
            if ret is not None and ret.value is not None:
                rt = self.tr.ann_type(fnode, fnode.returns)
                s, t = self.expr(ret.value)
                st = self.declare_temp(ret, "result", rt)
                self.emit(f"{st} := {self.conv(s, t, rt)};")
                result = (st, rt)
        finally:
            self.inline_stack.pop()
            self.locals = saved
            self.tr.globals, self.tr.relfile = saved_mod
        if want_result:
            if result is None:
                self.err(call, f"{fnode.name}() returns nothing")
            return result
        return None


class _Module:
    """All POUs of one module of plc/."""

    def __init__(self, module) -> None:
        self.tr = _Translator(module)
        self.tr.function_sig = self.function_sig
        self.tr.call_params = self.call_params
        self.tr.returned_output = self.returned_output
        self.tr.structs = {}
        self._sigs = {}

    def function_sig(self, fn):
        if fn in self._sigs:
            return self._sigs[fn]
        tr = _Translator(importlib.import_module(fn.__module__)) \
            if fn.__module__ != self.tr.module.__name__ else self.tr
        src = textwrap.dedent(inspect.getsource(fn))
        fnode = ast.parse(src).body[0]
        ast.increment_lineno(fnode, fn.__code__.co_firstlineno - 1)
        args = [(a.arg, tr.ann_type(fnode, a.annotation)) for a in fnode.args.args]
        sig = {"args": args, "ret": tr.ann_type(fnode, fnode.returns), "node": fnode, "tr": tr}
        self._sigs[fn] = sig
        return sig

    @staticmethod
    def body_method(cls):
        return cls.__dict__.get("body") or cls.__dict__.get("__call__")

    def call_params(self, cls, method="__call__"):
        """The inputs a Python call passes by position, in order."""
        sig = inspect.signature(getattr(cls, method))
        return [p for p in list(sig.parameters)[1:]
                if sig.parameters[p].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD]

    def returned_output(self, cls):
        meth = self.body_method(cls)
        fnode = ast.parse(textwrap.dedent(inspect.getsource(meth))).body[0]
        last = fnode.body[-1]
        if (isinstance(last, ast.Return) and isinstance(last.value, ast.Attribute)
                and isinstance(last.value.value, ast.Name) and last.value.value.id == "self"
                and last.value.attr in cls.VAR_OUTPUT):
            return last.value.attr
        return None

    # -- POUs -----------------------------------------------------------------------------------
    def pous(self):
        mod = self.tr.module
        out = []
        for name, obj in vars(mod).items():
            if inspect.isfunction(obj) and getattr(obj, "__iec_function__", False) \
                    and obj.__module__ == mod.__name__:
                out.append(("FUNCTION", obj))
            elif decl.is_fb(obj) and obj.__module__ == mod.__name__:
                out.append(("PROGRAM" if "LOCATED" in obj.__dict__ else "FUNCTION_BLOCK", obj))
        out.sort(key=lambda p: (p[0] != "FUNCTION", p[1].__code__.co_firstlineno
                                if p[0] == "FUNCTION" else inspect.getsourcelines(p[1])[1]))
        return out

    def function(self, fn) -> "PouRecord":
        sig = self.function_sig(fn)
        pou = _Pou(self.tr, fn.__name__, "FUNCTION")
        pou.ret = sig["ret"]
        for a, t in sig["args"]:
            pou.vars[a] = t
        b = _Body(self.tr, pou)
        b.body(sig["node"].body, top=True)
        blocks = [("VAR_INPUT", [Var(a, t) for a, t in sig["args"]]),
                  ("VAR", [Var(n, t) for n, t in pou.temps.items()]),
                  ("VAR CONSTANT", [Var(n, t, v) for n, (t, v) in pou.consts.items()])]
        return PouRecord(fn.__name__, "FUNCTION", self._doc(fn), blocks, b.lines, sig["ret"])

    @staticmethod
    def _doc(obj) -> str:
        d = inspect.getdoc(obj) or ""
        first = d.strip().split("\n\n")[0].replace("\n", " ").strip()
        return first.replace("(*", "( *").replace("*)", "* )")

    @staticmethod
    def _vars(d, inst) -> list:
        return [Var(n, t, getattr(inst, n) if inst is not None and hasattr(inst, n)
                    and not isinstance(t, type) else None) for n, t in d.items()]

    def fb(self, cls, kind="FUNCTION_BLOCK") -> "PouRecord":
        pou = _Pou(self.tr, st_name(cls), kind)
        d = decl.declared(cls)
        for n, (_, t) in d.items():
            pou.vars[n] = t
        meth = self.body_method(cls)
        if meth is None:
            self.tr.err(None, f"{cls.__name__} has no body (body() or __call__)")
        src = textwrap.dedent(inspect.getsource(meth))
        fnode = ast.parse(src).body[0]
        ast.increment_lineno(fnode, meth.__code__.co_firstlineno - 1)
        b = _Body(self.tr, pou, cls)
        for a in fnode.args.args[1:]:
            if a.arg not in cls.VAR_INPUT:
                self.tr.err(fnode, f"{cls.__name__}.{fnode.name}() argument {a.arg} is not in "
                                   f"VAR_INPUT")
            b.locals[a.arg] = a.arg
        if fnode.args.kwonlyargs or fnode.args.vararg or fnode.args.kwarg:
            self.tr.err(fnode, f"{cls.__name__}'s body takes keyword-only or variable arguments")
        b.body(fnode.body, top=True)
        try:
            inst = cls()
        except Exception as e:  # pragma: no cover - every FB has defaults
            raise STError(f"{cls.__name__}() cannot be built with its defaults: {e}") from e
        for n in d:
            if n in cls.VAR_INPUT and not hasattr(inst, n):
                continue
            if not hasattr(inst, n):
                self.tr.err(fnode, f"{cls.__name__}.{n} is declared but a default instance "
                                   f"does not have it")
        located = cls.__dict__.get("LOCATED", {})
        for t in cls.VAR.values():
            if is_struct(t):
                self.tr.structs[type_name(t)] = t
        # RETAIN (plc/decl.py): what a warm restart keeps, in sections of their own
        retain = set(cls.__dict__.get("RETAIN", ()))

        def split(d):
            return ({n: t for n, t in d.items() if n not in retain},
                    {n: t for n, t in d.items() if n in retain})
        outs, outs_r = split(cls.VAR_OUTPUT)
        own, own_r = split({n: t for n, t in cls.VAR.items() if n not in located})
        blocks = [("VAR_INPUT", self._vars(cls.VAR_INPUT, inst)),
                  ("VAR_OUTPUT", self._vars(outs, inst)),
                  ("VAR_OUTPUT RETAIN", self._vars(outs_r, inst)),
                  ("VAR", [Var(n, t, None, iec, s7) for n, (iec, t, s7, _d) in located.items()]),
                  ("VAR", self._vars(own, inst)),
                  ("VAR RETAIN", self._vars(own_r, inst)),
                  ("VAR_TEMP", [Var(n, t) for n, t in pou.temps.items()]),
                  ("VAR CONSTANT", [Var(n, t, v) for n, (t, v) in pou.consts.items()])]
        return PouRecord(pou.name, kind, self._doc(cls), blocks, b.lines)

    @staticmethod
    def struct_type(t) -> "TypeRecord":
        return TypeRecord(type_name(t), [Var(p.name, INT, p.default, None, p.unit)
                                         for p in t.TABLE],
                          f"The parameter block in V memory, in table order.")

    @staticmethod
    def struct_functions(t) -> list:
        n = type_name(t)
        terms = [f"(a.{p.name} = b.{p.name})" for p in t.TABLE]
        eq = PouRecord(f"{n}_equal", "FUNCTION", "Every field of a equals b's.",
                       [("VAR_INPUT", [Var("a", t), Var("b", t)])],
                       [f"    {n}_equal := " + " AND\n        ".join(terms) + ";"], BOOL)
        terms = [f"(p.{p.name} >= {p.lo}) AND (p.{p.name} <= {p.hi})"
                 for p in t.TABLE if p.lo > -32768 or p.hi < 32767]
        terms += [f"(p.{a} {rel} p.{b})" for a, rel, b in t.RELATIONS]
        va = PouRecord(f"{n}_valid", "FUNCTION",
                       "Every field in its range and every cross check holds (the checks of "
                       "plc/params.py's table).", [("VAR_INPUT", [Var("p", t)])],
                       [f"    {n}_valid := " + " AND\n        ".join(terms) + ";"], BOOL)
        return [eq, va]

    def records(self) -> tuple[list, list]:
        """(types, POUs) of this module, in the order the ST file has them."""
        pous = []
        for kind, obj in self.pous():
            pous.append(self.function(obj) if kind == "FUNCTION" else self.fb(obj, kind))
        types, funcs = [], []
        for t in self.tr.structs.values():
            types.append(self.struct_type(t))
            funcs += self.struct_functions(t)
        return types, funcs + pous

    def text(self) -> str:
        mod = self.tr.module
        head = [f"(* {mod.__name__}: generated by `fieldplc export-st` from "
                f"{self.tr.relfile}; do not edit *)"]
        types, pous = self.records()
        return "\n\n".join(head + [t.st() for t in types] + [p.st() for p in pous]) + "\n"


class Var:
    """One declared variable: name, type, initial value (None: the type's default or an FB
    instance's own), IEC address, comment."""

    __slots__ = ("name", "type", "value", "address", "comment")

    def __init__(self, name, t, value=None, address=None, comment=None) -> None:
        self.name, self.type, self.value = name, t, value
        self.address, self.comment = address, comment

    def init_text(self) -> str:
        if self.value is None or isinstance(self.type, type):
            return ""
        return _init(self.type, self.value)

    def st(self, constant=False) -> str:
        at = f" AT {self.address}" if self.address else ""
        init = f" := {_fmt_value(self.type, self.value)}" if constant else self.init_text()
        note = f"   (* {self.comment} *)" if self.comment else ""
        return f"    {self.name}{at} : {type_name(self.type)}{init};{note}"


class PouRecord:
    """A POU as the export has it: rendered as ST (:meth:`st`) and as PLCopen XML
    (host/st/plcopen.py) from this one record."""

    def __init__(self, name, kind, doc, blocks, body, ret=None) -> None:
        self.name, self.kind, self.doc, self.ret = name, kind, doc, ret
        self.blocks = [(kw, vs) for kw, vs in blocks if vs]
        self.body = body

    def declaration_lines(self) -> list[str]:
        out = []
        for kw, vs in self.blocks:
            out.append(kw)
            out += [v.st(constant=kw == "VAR CONSTANT") for v in vs]
            out.append("END_VAR")
        return out

    def st(self) -> str:
        head = f"{self.kind} {self.name}" + (f" : {type_name(self.ret)}" if self.ret else "")
        lines = [head] + ([f"(* {self.doc} *)"] if self.doc else [])
        lines += self.declaration_lines() + self.body + [f"END_{self.kind}"]
        return "\n".join(lines)


class TypeRecord:
    """A STRUCT data type."""

    def __init__(self, name, fields, doc="") -> None:
        self.name, self.fields, self.doc = name, fields, doc

    def st(self) -> str:
        lines = [f"TYPE {self.name} :", "STRUCT"]
        for f in self.fields:
            init = f" := {f.value}" if f.value else ""
            lines.append(f"    {f.name} : INT{init};   (* {f.comment} *)")
        # the 2nd edition's form, TYPE name : STRUCT ... END_STRUCT; END_TYPE (MATIEC needs the
        # semicolon; CODESYS and TwinCAT take it)
        return "\n".join(lines + ["END_STRUCT;", "END_TYPE"])


def records() -> tuple[list, list]:
    """(types, POUs) of the whole export, every module in order."""
    types, pous = [], []
    for m in MODULES:
        t, p = _Module(importlib.import_module(m)).records()
        types += t
        pous += p
    return types, pous


def translate_module(name: str) -> str:
    """The ST of every POU of plc module ``name`` (e.g. ``plc.soybean``)."""
    return _Module(importlib.import_module(name)).text()


def export() -> dict[str, str]:
    """{file name: ST text} of every exported module."""
    return {m.rsplit(".", 1)[-1] + ".st": translate_module(m) for m in MODULES}
