"""The process image <-> a PROGRAM's variables: what the CPU's I/O update does between scans.

A PROGRAM of plc/ declares its I/O as data (``LOCATED``: variable -> IEC address, type, S7-200
SMART address), its parameter block (``PARAMS_VAR``, a STRUCT at ``ParamBlock.BASE`` in V
memory) and its status words (``STATUS_VAR``, an ARRAY of INT at ``STATUS_BASE``). :class:`ImageIO`
copies the image into those variables before the scan body and back after it. The same copy
feeds the Python program and its generated ST (host/st), so both see the same words.
"""

from __future__ import annotations

import struct
from operator import attrgetter

from plc.decl import BOOL, host
from plc.image import ProcessImage, parse_address
from plc.params import block_equal, block_valid

__all__ = ["ImageIO", "ScanProgram"]


class ImageIO:
    """Reads and writes the located variables, the V-memory parameter block and the status
    words of one PROGRAM instance (one per instance: it remembers the block it last wrote)."""

    def __init__(self, cls) -> None:
        self.inputs = []      # (name, kind, index, bit)
        self.outputs = []
        for name, (_iec, t, s7, direction) in cls.LOCATED.items():
            a = parse_address(s7)
            if a.area == "HC":
                kind, index, bit = "HC", a.index, None
            elif a.area == "AIW":
                kind, index, bit = "AIW", a.index // 2, None
            elif t is BOOL and a.width == "X" and a.area in ("I", "Q", "M", "V"):
                kind, index, bit = a.area, a.index, a.bit
            elif a.area == "V" and a.width in ("B", "W"):
                kind, index, bit = "V" + a.width, a.index, None
            else:
                raise ValueError(f"{cls.__name__}.{name}: {s7} is not bound")
            (self.inputs if direction == "in" else self.outputs).append((name, kind, index, bit))
        block = getattr(cls, "PARAMS_BLOCK", None)      # a program may have none
        self.params_var = getattr(cls, "PARAMS_VAR", None)
        self.param_names = [p.name for p in block.TABLE] if block is not None else []
        self.params_base = block.BASE if block is not None else 0
        self._pstruct = struct.Struct(f">{len(self.param_names)}h")
        self._pfields = attrgetter(*self.param_names) if len(self.param_names) > 1 else None
        self._pbytes = b""      # the block as the last write left it in V memory
        self.status_var = getattr(cls, "STATUS_VAR", None)
        self.status_base = getattr(cls, "STATUS_BASE", 0)
        self.status_n = cls.VAR[self.status_var].size if self.status_var else 0
        self._sstruct = struct.Struct(f">{self.status_n}H")

    def read(self, prog, image: ProcessImage, now_ms: int, int0: bool = False) -> None:
        """The image into the PROGRAM's inputs (an interrupt reads only the located inputs)."""
        prog.now = now_ms
        prog.int0 = int0
        prog.first_scan = image.SM[0] & 0x02 != 0
        for name, kind, index, bit in self.inputs:
            if kind == "HC":
                v = image.HC[index]
            elif kind == "AIW":
                v = image.AIW[index]
            elif kind == "VW":
                v = image.get_word("V", index, signed=True)
            elif kind == "VB":
                v = image.V[index]
            else:
                v = getattr(image, kind)[index] >> bit & 1 == 1
            setattr(prog, name, v)
        if int0 or self.params_var is None:
            return
        b = self.params_base
        if image.V[b:b + self._pstruct.size] == self._pbytes:
            return      # nobody wrote the block since the last scan: vw holds it already
        vw = getattr(prog, self.params_var)
        for name, w in zip(self.param_names,
                           self._pstruct.unpack_from(image.V, b)):
            setattr(vw, name, w)

    def write(self, prog, image: ProcessImage, int0: bool = False) -> None:
        """The PROGRAM's outputs, parameter block and status words into the image (an
        interrupt writes only the located outputs: its immediate outputs)."""
        for name, kind, index, bit in self.outputs:
            if kind == "VW":
                image.set_word("V", index, getattr(prog, name) & 0xFFFF)
                continue
            area = getattr(image, kind)
            if getattr(prog, name):
                area[index] |= 1 << bit
            else:
                area[index] &= ~(1 << bit) & 0xFF
        if int0 or self.params_var is None:
            return
        vw = getattr(prog, self.params_var)
        b = self.params_base
        self._pstruct.pack_into(image.V, b, *self._pfields(vw))
        self._pbytes = bytes(image.V[b:b + self._pstruct.size])
        self._sstruct.pack_into(image.V, self.status_base,
                                *[v & 0xFFFF for v in getattr(prog, self.status_var)])


class ScanProgram:
    """What every PROGRAM of plc/ shares: the image copied in and out around ``body()``
    (host side), and the check of the V-memory parameter block (``vw`` against ``pb``) that
    its body runs first (translated: inlined into each PROGRAM's ST)."""

    _io = None

    @host
    def scan(self, image: ProcessImage, now_ms: int) -> None:
        io = self._io or self._bind()
        io.read(self, image, now_ms)
        self.body()
        io.write(self, image)

    @host
    def interrupt(self, image: ProcessImage, t_ms: int) -> None:
        io = self._io or self._bind()
        io.read(self, image, t_ms, int0=True)
        self.body()
        io.write(self, image, int0=True)

    @host
    def _bind(self) -> ImageIO:
        self._io = ImageIO(type(self))
        return self._io

    def _check_block(self) -> None:
        """SM0.1 publishes the block in force and applies it; later a changed ``vw`` is taken
        if every value is in range and every cross check holds, else counted in
        ``param_errors`` and written back."""
        if self.first_scan:
            self.vw = self.pb.copy()
            self._apply()
        elif not block_equal(self.vw, self.pb):
            if block_valid(self.vw):
                self.pb = self.vw.copy()
                self._apply()
            else:
                self.param_errors += 1
                self.vw = self.pb.copy()       # refused: the values in force go back
