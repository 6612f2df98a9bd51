"""The S7-200 SMART process image: I, Q, M, V, SM, AIW, AQW and HC.

Addresses are strings as STEP 7-MicroWIN SMART writes them:

=========  =====================================================  ==========================
area       forms                                                  size here
=========  =====================================================  ==========================
I, Q, M    ``I0.1``, ``IB0``, ``IW0``, ``ID0`` (and Q, M alike)   32 bytes each (I0.0-I31.7)
V          ``V10.3``, ``VB100``, ``VW100``, ``VD204``              16384 bytes (ST30)
SM         ``SM0.1``, ``SMB28``, ``SMW22``, ``SMD38``              1536 bytes
AIW, AQW   ``AIW16``, ``AQW0`` (even byte addresses only)          AIW0-AIW110, AQW0-AQW110
HC         ``HC0`` .. ``HC5`` (32-bit high-speed counter values)  6 counters
=========  =====================================================  ==========================

Words and double words are big-endian, as on the S7: ``VW100`` is VB100 (high byte) and
VB101 (low byte); ``VD204`` spans VB204..VB207. Reads are unsigned by default; pass
``signed=True`` for the INT/DINT view. A malformed or out-of-range address raises
:class:`AddressError`, whose message names the address.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Address", "AddressError", "ProcessImage", "parse_address",
           "BYTE_AREA_SIZES", "ANALOG_WORDS", "HSC_COUNT"]


class AddressError(ValueError):
    """A malformed, out-of-range or misused process-image address."""


#: bytes in each bit-addressable area
BYTE_AREA_SIZES = {"I": 32, "Q": 32, "M": 32, "V": 16384, "SM": 1536}
#: analog words per area: AIW0..AIW110 is 56 words
ANALOG_WORDS = 56
#: high-speed counters HC0..HC5
HSC_COUNT = 6

_WIDTH_BYTES = {"X": 1, "B": 1, "W": 2, "D": 4}

_ADDR_RE = re.compile(
    r"^(?:(?P<bitarea>SM|I|Q|M|V)(?P<bbyte>\d+)\.(?P<bit>\d+)"
    r"|(?P<area>SM|I|Q|M|V)(?P<width>[BWD])(?P<byte>\d+)"
    r"|(?P<analog>AIW|AQW)(?P<abyte>\d+)"
    r"|HC(?P<hc>\d+))$"
)


@dataclass(frozen=True, slots=True)
class Address:
    """A parsed address. ``width`` is X (bit), B, W or D; ``index`` is the byte address
    (for AIW/AQW the even byte address, for HC the counter number)."""

    text: str
    area: str
    width: str
    index: int
    bit: int = 0

    @property
    def bits(self) -> int:
        return 1 if self.width == "X" else 8 * _WIDTH_BYTES[self.width]


_CACHE: dict[str, Address] = {}


def parse_address(text: str) -> Address:
    """Parse and range-check an address string; raise AddressError naming it."""
    cached = _CACHE.get(text) if isinstance(text, str) else None
    if cached is not None:
        return cached
    if not isinstance(text, str):
        raise AddressError(f"address must be a string like 'VW100', got {text!r}")
    norm = text.strip().upper()
    m = _ADDR_RE.match(norm)
    if m is None:
        raise AddressError(f"malformed address {text!r} (expected e.g. I0.1, QB0, MW4, "
                           f"VW100, VD204, SM0.1, AIW16, AQW0, HC0)")
    if m["bitarea"]:
        area, byte, bit = m["bitarea"], int(m["bbyte"]), int(m["bit"])
        if bit > 7:
            raise AddressError(f"address {text!r}: bit number {bit} is not in 0..7")
        addr = Address(norm, area, "X", byte, bit)
    elif m["area"]:
        addr = Address(norm, m["area"], m["width"], int(m["byte"]))
    elif m["analog"]:
        byte = int(m["abyte"])
        if byte % 2:
            raise AddressError(f"address {text!r}: analog words start at even byte "
                               f"addresses (AIW0, AIW2, ... AIW110)")
        if byte // 2 >= ANALOG_WORDS:
            raise AddressError(f"address {text!r}: analog words run from "
                               f"{m['analog']}0 to {m['analog']}{2 * ANALOG_WORDS - 2}")
        addr = Address(norm, m["analog"], "W", byte)
    else:
        n = int(m["hc"])
        if n >= HSC_COUNT:
            raise AddressError(f"address {text!r}: high-speed counters are HC0..HC{HSC_COUNT - 1}")
        addr = Address(norm, "HC", "D", n)
    if addr.area in BYTE_AREA_SIZES:
        size = BYTE_AREA_SIZES[addr.area]
        last = addr.index + _WIDTH_BYTES[addr.width] - 1
        if last >= size:
            raise AddressError(f"address {text!r} is out of range: area {addr.area} has bytes "
                               f"0..{size - 1}")
    if len(_CACHE) < 4096:
        _CACHE[text] = addr
    return addr


def _to_unsigned(value: int, bits: int, text: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise AddressError(f"{text}: value must be an integer, got {value!r}")
    lo, hi = -(1 << (bits - 1)), (1 << bits) - 1
    if not lo <= value <= hi:
        raise AddressError(f"{text}: value {value} does not fit {bits} bits "
                           f"({lo}..{hi})")
    return value & hi


class ProcessImage:
    """The process image of one CPU. Byte areas are ``bytearray``s (``I``, ``Q``, ``M``, ``V``,
    ``SM``); analog words are lists of signed INT (``AIW``, ``AQW``, indexed by byte address
    // 2); ``HC`` holds the signed 32-bit counter values."""

    __slots__ = ("I", "Q", "M", "V", "SM", "AIW", "AQW", "HC", "_areas")

    def __init__(self) -> None:
        self.I = bytearray(BYTE_AREA_SIZES["I"])
        self.Q = bytearray(BYTE_AREA_SIZES["Q"])
        self.M = bytearray(BYTE_AREA_SIZES["M"])
        self.V = bytearray(BYTE_AREA_SIZES["V"])
        self.SM = bytearray(BYTE_AREA_SIZES["SM"])
        self.AIW = [0] * ANALOG_WORDS
        self.AQW = [0] * ANALOG_WORDS
        self.HC = [0] * HSC_COUNT
        self._areas = {"I": self.I, "Q": self.Q, "M": self.M, "V": self.V, "SM": self.SM}

    # -- generic access by address string ---------------------------------------------------
    def read(self, address: str, signed: bool = False) -> int | bool:
        """Value at ``address``: bool for a bit, int otherwise. Byte areas read unsigned unless
        ``signed``; AIW/AQW (INT) and HC (DINT) always read signed, and :meth:`read_unsigned`
        gives their raw bit pattern."""
        a = parse_address(address)
        if a.area in ("AIW", "AQW"):
            return (self.AIW if a.area == "AIW" else self.AQW)[a.index // 2]
        if a.area == "HC":
            return self.HC[a.index]
        buf = self._areas[a.area]
        if a.width == "X":
            return bool(buf[a.index] >> a.bit & 1)
        n = _WIDTH_BYTES[a.width]
        return int.from_bytes(buf[a.index:a.index + n], "big", signed=signed)

    def read_unsigned(self, address: str) -> int:
        """The raw bit pattern of a word/dword address as an unsigned number."""
        a = parse_address(address)
        v = self.read(address)
        if a.width == "X":
            raise AddressError(f"{address}: a bit has no unsigned word view")
        return int(v) & ((1 << a.bits) - 1)

    def write(self, address: str, value: int | bool) -> None:
        """Write ``value`` at ``address``; accepts signed or unsigned values that fit."""
        a = parse_address(address)
        if a.width == "X":
            if value not in (0, 1) or not isinstance(value, (bool, int)):
                raise AddressError(f"{address}: a bit takes True/False or 0/1, got {value!r}")
            self.set_bit(a.area, a.index, a.bit, bool(value))
            return
        if a.area in ("AIW", "AQW"):
            u = _to_unsigned(value, 16, address)
            (self.AIW if a.area == "AIW" else self.AQW)[a.index // 2] = u - 65536 if u & 0x8000 else u
            return
        if a.area == "HC":
            u = _to_unsigned(value, 32, address)
            self.HC[a.index] = u - (1 << 32) if u & 0x80000000 else u
            return
        n = _WIDTH_BYTES[a.width]
        u = _to_unsigned(value, 8 * n, address)
        self._areas[a.area][a.index:a.index + n] = u.to_bytes(n, "big")

    # -- fast helpers for programs and drivers (no parsing) ---------------------------------
    def get_bit(self, area: str, byte: int, bit: int) -> bool:
        return bool(self._areas[area][byte] >> bit & 1)

    def set_bit(self, area: str, byte: int, bit: int, value: bool) -> None:
        buf = self._areas[area]
        if value:
            buf[byte] |= 1 << bit
        else:
            buf[byte] &= ~(1 << bit) & 0xFF

    def get_word(self, area: str, byte: int, signed: bool = False) -> int:
        return int.from_bytes(self._areas[area][byte:byte + 2], "big", signed=signed)

    def set_word(self, area: str, byte: int, value: int) -> None:
        self._areas[area][byte:byte + 2] = (value & 0xFFFF).to_bytes(2, "big")

    def get_dword(self, area: str, byte: int, signed: bool = False) -> int:
        return int.from_bytes(self._areas[area][byte:byte + 4], "big", signed=signed)

    def set_dword(self, area: str, byte: int, value: int) -> None:
        self._areas[area][byte:byte + 4] = (value & 0xFFFFFFFF).to_bytes(4, "big")

    # -- system memory ----------------------------------------------------------------------
    def update_system_bits(self, first_scan: bool, now_ms: int) -> None:
        """Set the SMB0 status bits at the start of a scan: SM0.0 always on, SM0.1 on the first
        scan only, SM0.4 a 60 s clock (30 s off, 30 s on), SM0.5 a 1 s clock (0.5 s off, 0.5 s
        on); the clocks derive from the scan's time, so they are exact in virtual time."""
        b = 0x01
        if first_scan:
            b |= 0x02
        if (now_ms // 30000) & 1:
            b |= 0x10
        if (now_ms // 500) & 1:
            b |= 0x20
        self.SM[0] = b
