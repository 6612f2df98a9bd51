"""Parameter blocks in V memory: a table of INT parameters (name, unit, default, range,
source) and a validated block of values built from it. The soybean and boom programs each
declare one table; the program, the Modbus server and the docs all read that same table."""

from __future__ import annotations

from dataclasses import dataclass
from operator import attrgetter

__all__ = ["Param", "ParameterError", "ParamBlock", "ParamStruct", "block_equal",
           "block_valid"]


class ParameterError(ValueError):
    """A parameter value outside its documented range (or an unknown parameter)."""


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    default: int
    lo: int
    hi: int
    source: str
    scale: int = 1  # stored value = physical value * scale

    def __post_init__(self) -> None:
        # a V word is a signed INT: a range it cannot hold would make a block that reads back
        # negative and is refused by its own program
        if not -32768 <= self.lo <= self.default <= self.hi <= 32767:
            raise ValueError(f"parameter {self.name}: range {self.lo}..{self.hi} with default "
                             f"{self.default} does not fit a signed INT word (-32768..32767)")

    @property
    def value(self) -> float:
        return self.default / self.scale


class ParamBlock:
    """Validated parameter values (stored INTs, as in V memory). Subclasses set ``TABLE``,
    ``BASE`` (VW address of the first word), ``KIND`` (for messages), ``CHOICES`` (parameters
    that also take a name: ``{"model": ("height", ...)}``) and may override
    :meth:`check_consistency`."""

    TABLE: tuple[Param, ...] = ()
    BASE = 0
    KIND = "block"
    CHOICES: dict[str, tuple[str, ...]] = {}
    #: cross checks, each (a, relation, b) with relation "<" or "<=": the program checks them
    #: in V memory too (its ST FUNCTION <STRUCT>_valid is generated from the same data)
    RELATIONS: tuple[tuple[str, str, str], ...] = ()
    #: the STRUCT the program holds the block in (set by :func:`ParamStruct.of`)
    STRUCT: type = None
    __slots__ = ()

    def __init__(self, **values) -> None:
        for p in self.TABLE:
            object.__setattr__(self, p.name, p.default)
        for k, v in values.items():
            self.set(k, v)
        self.check_consistency()

    @classmethod
    def _param(cls, name: str) -> Param:
        for p in cls.TABLE:
            if p.name == name:
                return p
        raise ParameterError(f"unknown {cls.KIND} parameter {name!r}")

    def set(self, name: str, value) -> None:
        p = self._param(name)
        names = self.CHOICES.get(name)
        if names is not None and isinstance(value, str):
            if value not in names:
                raise ParameterError(f"{name} {value!r} is not one of {', '.join(names)}")
            value = names.index(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"parameter {name} must be an integer ({p.unit}), got {value!r}")
        if not p.lo <= value <= p.hi:
            raise ParameterError(f"parameter {name} = {value} is out of range "
                                 f"{p.lo}..{p.hi} {p.unit}")
        object.__setattr__(self, name, value)

    def __setattr__(self, name, value) -> None:
        self.set(name, value)

    def check_consistency(self) -> None:
        """The cross checks of RELATIONS; raise ParameterError naming both parameters."""
        for a, rel, b in self.RELATIONS:
            ok = getattr(self, a) < getattr(self, b) if rel == "<" else \
                getattr(self, a) <= getattr(self, b)
            self._require(ok, a, "be below" if rel == "<" else "not exceed", b)

    def _require(self, ok: bool, a: str, relation: str, b: str) -> None:
        if not ok:
            raise ParameterError(f"parameter {a} = {getattr(self, a)} must {relation} "
                                 f"{b} = {getattr(self, b)}")

    def as_dict(self) -> dict:
        return {p.name: getattr(self, p.name) for p in self.TABLE}

    @classmethod
    def address_of(cls, name: str) -> int:
        for i, p in enumerate(cls.TABLE):
            if p.name == name:
                return cls.BASE + 2 * i
        raise ParameterError(f"unknown {cls.KIND} parameter {name!r}")

    def to_words(self) -> list[int]:
        return [getattr(self, p.name) for p in self.TABLE]

    @classmethod
    def from_words(cls, words):
        return cls(**{p.name: w for p, w in zip(cls.TABLE, words)})


class ParamStruct:
    """A parameter block as the program holds it: the STRUCT of INT fields of V memory, in table
    order. Nothing is checked on assignment (a client may write any word): the program checks a
    block with :func:`block_valid` before it takes it."""

    TABLE: tuple[Param, ...] = ()
    RELATIONS: tuple[tuple[str, str, str], ...] = ()
    __slots__ = ()
    __iec_struct__ = True

    def __init__(self) -> None:
        for p in self.TABLE:
            setattr(self, p.name, p.default)

    @classmethod
    def of(cls, block_cls: type, name: str) -> type:
        """The STRUCT type of a ParamBlock class (named ``name`` in ST)."""
        names = tuple(p.name for p in block_cls.TABLE)
        st = type(name, (cls,), {"__slots__": names, "FIELDS": attrgetter(*names),
                                 "TABLE": block_cls.TABLE, "RELATIONS": block_cls.RELATIONS,
                                 "__module__": block_cls.__module__,
                                 "__doc__": f"The {block_cls.KIND} parameter block in V memory "
                                            f"from VW{block_cls.BASE}, in table order."})
        block_cls.STRUCT = st
        return st

    def copy(self):
        """A copy (an ST assignment of a STRUCT copies it)."""
        new = object.__new__(type(self))
        for p in self.TABLE:
            setattr(new, p.name, getattr(self, p.name))
        return new

    def words(self) -> list[int]:
        return list(self.FIELDS(self))

    def set_words(self, words) -> None:
        for p, w in zip(self.TABLE, words):
            setattr(self, p.name, w)


def block_equal(a: ParamStruct, b: ParamStruct) -> bool:
    """Every field of a equals b's (ST: the generated FUNCTION <STRUCT>_equal)."""
    return a.FIELDS(a) == a.FIELDS(b)


def block_valid(s: ParamStruct) -> bool:
    """Every field in its range and every relation holds (ST: the generated FUNCTION
    <STRUCT>_valid, the same checks as :class:`ParamBlock`)."""
    for p in s.TABLE:
        if not p.lo <= getattr(s, p.name) <= p.hi:
            return False
    for a, rel, b in s.RELATIONS:
        x, y = getattr(s, a), getattr(s, b)
        if not (x < y if rel == "<" else x <= y):
            return False
    return True
