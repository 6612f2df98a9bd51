"""The Modbus map: S7-200 SMART MBUS_SLAVE addressing of the process image.

One table for the server, the docs and the tests (zero-based addresses on the wire):

=================  ==========  ==========================================================
area               addresses   process image
=================  ==========  ==========================================================
coils              0-255       Q0.0-Q31.7   (coil k = Q(k // 8).(k % 8)); read-only here
discrete inputs    0-255       I0.0-I31.7
input registers    0-55        AIW0-AIW110  (register k = AIW(2k): AIW16 = register 8)
holding registers  0-...       VW(HOLD_START + 2k): the soybean parameter block, writable,
                               then the status words, read-only; the words between are
                               unmapped
=================  ==========  ==========================================================

HoldStart is VB1000, the soybean parameter block (MBUS_SLAVE ``HoldStart := &VB1000``).
"""

from __future__ import annotations

from dataclasses import dataclass

from plc.boom_params import BOOM_STATUS_BASE, BOOM_STATUS_WORDS, BoomParams
from plc.image import ANALOG_WORDS, BYTE_AREA_SIZES
from plc.params import ParamBlock
from plc.soybean_params import STATUS_BASE, STATUS_WORDS, SoybeanParams

__all__ = ["HOLD_START", "COILS", "DISCRETE_INPUTS", "INPUT_REGISTERS", "PARAM_REGS",
           "STATUS_REGS", "Register", "holding_registers", "HoldingMap", "MAPS"]

COILS = 8 * BYTE_AREA_SIZES["Q"]            # 256
DISCRETE_INPUTS = 8 * BYTE_AREA_SIZES["I"]  # 256
INPUT_REGISTERS = ANALOG_WORDS              # 56
@dataclass(frozen=True)
class HoldingMap:
    """The holding registers of one program: its parameter block from HoldStart (writable,
    validated by the block's class), then its status words (read-only)."""

    block: type[ParamBlock]
    status_base: int
    status_words: tuple

    @property
    def hold_start(self) -> int:
        return self.block.BASE

    @property
    def param_regs(self) -> range:
        return range(0, len(self.block.TABLE))

    @property
    def status_regs(self) -> range:
        first = (self.status_base - self.hold_start) // 2
        return range(first, first + len(self.status_words))

    @property
    def n_hr(self) -> int:
        return self.status_regs.stop


#: the holding-register map of each program (MBUS_SLAVE HoldStart = the block's VB address)
MAPS = {"soybean": HoldingMap(SoybeanParams, STATUS_BASE, STATUS_WORDS),
        "boom": HoldingMap(BoomParams, BOOM_STATUS_BASE, BOOM_STATUS_WORDS)}
#: the soybean program's map, the default of ``fieldplc serve``
HOLD_START = MAPS["soybean"].hold_start
PARAM_REGS = MAPS["soybean"].param_regs
STATUS_REGS = MAPS["soybean"].status_regs


@dataclass(frozen=True)
class Register:
    register: int
    address: str
    name: str
    unit: str
    range: str
    default: str
    writable: bool
    source: str


def holding_registers(program: str = "soybean") -> list[Register]:
    m = MAPS[program]
    out = []
    for k, p in zip(m.param_regs, m.block.TABLE):
        out.append(Register(k, f"VW{m.hold_start + 2 * k}", p.name, p.unit, f"{p.lo}..{p.hi}",
                            str(p.default), True, p.source))
    for k, (name, unit, what) in zip(m.status_regs, m.status_words):
        out.append(Register(k, f"VW{m.hold_start + 2 * k}", name, unit, "-", "-", False, what))
    return out
