"""``--engine st``: the soft-PLC runs the generated ST of a program instead of its Python.

:class:`STEngine` wraps a Python program of plc/ (which gives the parameter block to start
from) and runs the PROGRAM of the committed export (plc/st/) in the interpreter: the same process
image copy (plc/program_io.py) before and after each scan, the same timed interrupt. Everything
else the host reads of a program (its FB instances, counters, ``params``) comes from the ST
instance, which has the same variables.
"""

from __future__ import annotations

from functools import lru_cache

from host.st.command import ST_DIR
from host.st.interp import STProgram, load
from host.st.translate import st_name
from plc.program_io import ImageIO

__all__ = ["ENGINES", "STEngine", "make_program", "st_program"]

ENGINES = ("python", "st")


@lru_cache(maxsize=1)
def st_program() -> STProgram:
    """The committed export (plc/st/*.st), parsed and compiled once per process."""
    return load({p.name: p.read_text(encoding="utf-8") for p in sorted(ST_DIR.glob("*.st"))})


class STEngine:
    """A program of plc/ executed as its generated ST."""

    def __init__(self, python_program) -> None:
        cls = type(python_program)
        object.__setattr__(self, "_cls", cls)
        st = st_program().instance(st_name(cls))
        # the Python program's state before its first scan (its parameter block, what its
        # constructor configured); the first scan (SM0.1) then runs as the Python's does
        from plc import decl
        from host.st.translate import is_fb_type, is_struct
        for name, (_sec, t) in decl.declared(cls).items():
            if is_fb_type(t) or not hasattr(python_program, name):
                continue
            v = getattr(python_program, name)
            if is_struct(t):
                for p in t.TABLE:
                    setattr(getattr(st, name), p.name, getattr(v, p.name))
            elif isinstance(v, list):
                setattr(st, name, list(v))
            elif isinstance(t, decl.IecType) and t.kind in ("int", "time"):
                setattr(st, name, t.wrap(int(v)))
            elif t is decl.REAL:
                setattr(st, name, decl.f32(v))
            else:
                setattr(st, name, v)
        object.__setattr__(self, "st", st)
        object.__setattr__(self, "_io", ImageIO(cls))
        object.__setattr__(self, "engine", "st")

    def scan(self, image, now_ms: int) -> None:
        self._io.read(self.st, image, now_ms)
        self.st._body()
        self._io.write(self.st, image)

    def interrupt(self, image, t_ms: int) -> None:
        self._io.read(self.st, image, t_ms, int0=True)
        self.st._body()
        self._io.write(self.st, image, int0=True)

    @property
    def params(self):
        if getattr(self._cls, "PARAMS_BLOCK", None) is None:
            raise AttributeError(f"{self._cls.__name__} has no parameter block")
        return self._cls.PARAMS_BLOCK.from_words(
            [getattr(self.st.pb, p.name) for p in self._cls.PARAMS_BLOCK.TABLE])

    @property
    def interrupt_period_ms(self) -> int:
        prop = getattr(self._cls, "interrupt_period_ms", None)
        return prop.fget(self) if prop is not None else 0

    def __getattr__(self, name):
        return getattr(self.st, name)

    def __setattr__(self, name, value) -> None:
        setattr(self.st, name, value)


def make_program(python_program, engine: str = "python"):
    """The program to run: the Python one, or its ST (``engine="st"``)."""
    if engine == "python":
        return python_program
    if engine == "st":
        return STEngine(python_program)
    raise ValueError(f"unknown engine {engine!r}: use python or st")
