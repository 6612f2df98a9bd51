"""Remote I/O: the program's inputs and outputs on Modbus I/O modules (``serve --io FILE.toml``).

A TOML file names the modules and maps each of the program's I/O points (an S7 address of the
process image: ``AIW16``, ``HC0``, ``I0.4``, ``Q0.0`` ...) to a register of one of them::

    [modules.analog]                    # a 4-20 mA input module
    url = "tcp://127.0.0.1:5502"        # Modbus TCP; socket://H:P RTU over TCP; serial:DEV?baud=..
    device_id = 1                       # unit id (default 1)
    poll_ms = 5                         # how often its inputs are read (default 5)
    timeout_ms = 100                    # a request's answer time (default 100)
    stale_ms = 50                       # an input older than this is stale (default 50)

    [[inputs]]
    point = "AIW16"                     # the lower sensor's channel
    module = "analog"
    table = "input"                     # input (fc 4) | holding (fc 3) | discrete (fc 2) | coil (fc 1)
    address = 0                         # the module's register (or bit) number, from 0
    type = "uint16"                     # int16 | uint16 | int32 | uint32 | float32 | bool
    scale = 1.3824                      # image value = module value * scale + offset
    offset = 0.0                        #   (here uA of loop current -> the EM AE04's raw, 0-20 mA)
    word_order = "big"                  # 32-bit types: the high word first (big) or last
    byte_swap = false                   # each register's two bytes swapped (some modules)
    on_stale = "fault"                  # fault (INT points: 32767, the S7 module's "no value"),
                                        # hold (keep the last value), or a value to write

    [[outputs]]
    point = "Q0.0"                      # the comb command
    module = "dout"
    table = "coil"                      # coil (fc 5) | holding (fc 6)
    address = 0

A background thread (its own asyncio loop, one pymodbus client per module) reads every module's
inputs each ``poll_ms`` and writes an output as soon as the program changes it (the scan, or a
timed interrupt's immediate output, wakes its module's loop: not at its next poll), so the scan
never waits on the network: ``read_inputs`` copies the newest values into the image. An input not
refreshed for ``stale_ms`` is stale: it gets its ``on_stale`` value (by default the analog
module's 32767, which the programs treat as a broken wire: fail safe), M0.1 is set, and
VW1140 / VW1142 / VW1144 count the failed requests, the stale inputs and the polls (wrapping).
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import struct
import threading
import time
import tomllib
from dataclasses import dataclass, field

from host.infile import MiB, read_limited
from host.link_url import cannot_open, modbus_client
from host.loop_thread import LoopThread
from plc.image import AddressError, ProcessImage, parse_address

__all__ = ["IoConfig", "IoModule", "IoPoint", "RemoteIO", "IoConfigError", "IO_STATUS_BASE",
           "load_io_config"]

IO_STATUS_BASE = 1140          # VW1140 errors, VW1142 stale inputs, VW1144 polls
IO_FAULT_BIT = ("M", 0, 1)     # M0.1

TABLES_IN = {"input": 4, "holding": 3, "discrete": 2, "coil": 1}
TABLES_OUT = {"coil": 5, "holding": 6}
TYPES = {"int16": (1, "h"), "uint16": (1, "H"), "int32": (2, "i"), "uint32": (2, "I"),
         "float32": (2, "f"), "bool": (1, "?")}


#: a remote-I/O file is a page of TOML; one larger than this is refused, not read into memory
MAX_IO_FILE_BYTES = 16 * MiB


class IoConfigError(ValueError):
    """A remote-I/O file that cannot be used; the text names the file, the entry and why."""


@dataclass(frozen=True)
class IoModule:
    name: str
    url: object                  # host.link_url.LinkUrl
    device_id: int = 1
    poll_ms: int = 5
    timeout_ms: int = 100
    stale_ms: int = 50


@dataclass(frozen=True)
class IoPoint:
    point: str                   # the image address
    module: str
    table: str
    address: int
    type: str = "uint16"
    scale: float = 1.0
    offset: float = 0.0
    word_order: str = "big"
    byte_swap: bool = False
    on_stale: object = "fault"   # "fault", "hold" or a number / bool
    output: bool = False

    @property
    def words(self) -> int:
        return TYPES[self.type][0]

    @property
    def is_bit_table(self) -> bool:
        return self.table in ("coil", "discrete")

    # -- module registers <-> image value ----------------------------------------------------
    def decode(self, regs: list) -> float | int | bool:
        """The module's value (registers, or one bit) as the point's image value."""
        if self.is_bit_table or self.type == "bool":
            return bool(regs[0])
        return self.to_image(self.decode_raw(regs))

    def decode_raw(self, regs: list) -> float | int:
        """The module value the registers carry (before the scaling)."""
        words = [int(r) & 0xFFFF for r in regs[:self.words]]
        if self.byte_swap:
            words = [((w & 0xFF) << 8) | (w >> 8) for w in words]
        if self.word_order == "little":
            words.reverse()
        raw = struct.pack(">" + "H" * len(words), *words)
        return struct.unpack(">" + TYPES[self.type][1], raw)[0]

    def to_image(self, v) -> int:
        a = parse_address(self.point)
        x = v * self.scale + self.offset
        if isinstance(x, float) and not math.isfinite(x):
            x = 0.0
        lo, hi = -(1 << (a.bits - 1)), (1 << (a.bits - 1)) - 1
        return max(lo, min(hi, int(round(x))))

    def from_image(self, value: int) -> float:
        """The module value that gives this image value (the inverse of the scaling)."""
        return (value - self.offset) / self.scale

    def encode(self, value: float | int | bool) -> list:
        """The registers (or one bit) that carry the module value ``value``."""
        if self.is_bit_table or self.type == "bool":
            return [bool(value)]
        fmt = TYPES[self.type][1]
        if fmt in "hHiI":
            info = struct.Struct(">" + fmt)
            lo, hi = (0, (1 << (8 * info.size)) - 1) if fmt.isupper() else \
                (-(1 << (8 * info.size - 1)), (1 << (8 * info.size - 1)) - 1)
            value = max(lo, min(hi, int(round(value))))
        raw = struct.pack(">" + fmt, value)
        words = list(struct.unpack(">" + "H" * (len(raw) // 2), raw))
        if self.word_order == "little":
            words.reverse()
        if self.byte_swap:
            words = [((w & 0xFF) << 8) | (w >> 8) for w in words]
        return words


@dataclass
class IoConfig:
    path: str
    modules: dict[str, IoModule]
    inputs: list[IoPoint] = field(default_factory=list)
    outputs: list[IoPoint] = field(default_factory=list)


def _need(where: str, entry: dict, key: str, kind, default=None, check=None, what=""):
    if key not in entry:
        if default is None:
            raise IoConfigError(f"{where}: '{key}' is missing")
        return default
    v = entry[key]
    if kind is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
        raise IoConfigError(f"{where}: '{key}' = {v!r} is not {what or kind.__name__}")
    if check is not None and not check(v):
        raise IoConfigError(f"{where}: '{key}' = {v!r} is not {what}")
    return v


def _entry(where: str, e, allowed: set) -> None:
    """An entry of the file is a table with only the keys it may have."""
    if not isinstance(e, dict):
        raise IoConfigError(f"{where} is not a table")
    unknown = set(e) - allowed
    if unknown:
        raise IoConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")


def _module(path: str, name: str, m) -> IoModule:
    from host.link_url import parse_link_url
    where = f"{path}: [modules.{name}]"
    _entry(where, m, {"url", "device_id", "poll_ms", "timeout_ms", "stale_ms"})
    url_s = _need(where, m, "url", str)
    try:
        url = parse_link_url(url_s)
    except ValueError as exc:
        raise IoConfigError(f"{where}: {exc}") from None
    mod = IoModule(
        name, url,
        _need(where, m, "device_id", int, 1, lambda v: 0 <= v <= 247, "a unit id 0..247"),
        _need(where, m, "poll_ms", int, 5, lambda v: 1 <= v <= 10000, "1..10000 ms"),
        _need(where, m, "timeout_ms", int, 100, lambda v: 1 <= v <= 10000, "1..10000 ms"),
        _need(where, m, "stale_ms", int, 50, lambda v: 1 <= v <= 60000, "1..60000 ms"))
    return mod


def _point(path: str, k: int, e, modules, output: bool) -> IoPoint:
    kind = "outputs" if output else "inputs"
    where = f"{path}: [[{kind}]] #{k + 1}"
    _entry(where, e, {"point", "module", "table", "address", "type", "scale", "offset",
                      "word_order", "byte_swap"} | (set() if output else {"on_stale"}))
    point = _need(where, e, "point", str)
    try:
        a = parse_address(point)
    except AddressError as exc:
        raise IoConfigError(f"{where}: {exc}") from None
    where = f"{where} ({a.text})"
    if output and a.area not in ("Q", "AQW", "M", "V"):
        raise IoConfigError(f"{where}: an output is a Q, AQW, M or V address")
    if not output and a.area not in ("I", "AIW", "HC", "M", "V"):
        raise IoConfigError(f"{where}: an input is an I, AIW, HC, M or V address")
    module = _need(where, e, "module", str)
    if module not in modules:
        raise IoConfigError(f"{where}: no module {module!r} (modules: "
                            f"{', '.join(modules) or 'none'})")
    tables = TABLES_OUT if output else TABLES_IN
    table = _need(where, e, "table", str, check=lambda v: v in tables,
                  what=" or ".join(tables))
    address = _need(where, e, "address", int, check=lambda v: 0 <= v <= 65535,
                    what="a register number 0..65535")
    default_type = "bool" if table in ("coil", "discrete") else "uint16"
    typ = _need(where, e, "type", str, default_type, lambda v: v in TYPES, " | ".join(TYPES))
    if (table in ("coil", "discrete")) != (typ == "bool"):
        raise IoConfigError(f"{where}: a {table} carries a bool, not {typ}" if typ != "bool"
                            else f"{where}: a {table} register carries a number, not a bool "
                                 f"(use a coil or a discrete input)")
    if (a.width == "X") != (typ == "bool"):
        raise IoConfigError(f"{where}: a bit point takes a bool, a word or counter a number "
                            f"type")
    scale = _need(where, e, "scale", float, 1.0, lambda v: math.isfinite(v) and v != 0.0,
                  "a finite number other than 0")
    offset = _need(where, e, "offset", float, 0.0, math.isfinite, "a finite number")
    word_order = _need(where, e, "word_order", str, "big", lambda v: v in ("big", "little"),
                       "big or little")
    byte_swap = bool(_need(where, e, "byte_swap", bool, False))
    on_stale = e.get("on_stale", "fault" if a.area == "AIW" else "hold")
    if not output:
        if on_stale not in ("fault", "hold") and (isinstance(on_stale, str) or
                                                  not isinstance(on_stale, (bool, int, float))):
            raise IoConfigError(f"{where}: 'on_stale' = {on_stale!r} is not fault, hold or a "
                                f"value")
        if on_stale == "fault" and a.area != "AIW":
            raise IoConfigError(f"{where}: on_stale = 'fault' is for analog inputs (32767); "
                                f"say hold or the value to read")
    return IoPoint(a.text, module, table, address, typ, scale, offset, word_order, byte_swap,
                   on_stale, output)


def load_io_config(path: str) -> IoConfig:
    """Read and check a remote-I/O file; IoConfigError naming the file, entry and key."""
    if not os.path.lexists(path):
        raise IoConfigError(f"{path}: no such file")
    data = read_limited(path, MAX_IO_FILE_BYTES, "a remote-I/O file", IoConfigError)
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise IoConfigError(f"{path}: not a remote-I/O file (TOML is UTF-8 text; this is "
                            f"not)") from None
    except tomllib.TOMLDecodeError as exc:
        raise IoConfigError(f"{path}: not valid TOML: {exc}") from None
    unknown = set(doc) - {"modules", "inputs", "outputs"}
    if unknown:
        raise IoConfigError(f"{path}: unknown section(s) {', '.join(sorted(unknown))} "
                            f"(modules, inputs, outputs)")
    mods = doc.get("modules", {})
    if not isinstance(mods, dict) or not mods:
        raise IoConfigError(f"{path}: no [modules.NAME] table")
    modules = {name: _module(path, name, m) for name, m in mods.items()}
    cfg = IoConfig(path, modules)
    for key, out in (("inputs", False), ("outputs", True)):
        entries = doc.get(key, [])
        if not isinstance(entries, list):
            raise IoConfigError(f"{path}: '{key}' must be an array of tables [[{key}]]")
        pts = [_point(path, k, e, modules, out) for k, e in enumerate(entries)]
        seen = {}
        for p in pts:
            if p.point in seen:
                raise IoConfigError(f"{path}: {p.point} is mapped twice in [[{key}]]")
            seen[p.point] = p
        (cfg.outputs if out else cfg.inputs).extend(pts)
    if not cfg.inputs and not cfg.outputs:
        raise IoConfigError(f"{path}: no [[inputs]] and no [[outputs]]")
    return cfg


# -- the driver ----------------------------------------------------------------------------------

def _groups(points: list[IoPoint]) -> list[tuple[str, int, int, list[IoPoint]]]:
    """The module's inputs as few reads as the protocol allows: per table, runs of addresses
    at most 125 registers (2000 bits) long."""
    out = []
    for table in TABLES_IN:
        pts = sorted((p for p in points if p.table == table), key=lambda p: p.address)
        limit = 2000 if table in ("coil", "discrete") else 125
        run: list[IoPoint] = []
        for p in pts:
            end = p.address + (1 if p.is_bit_table else p.words)
            if run and end - run[0].address > limit:
                out.append(_group(table, run))
                run = []
            run.append(p)
        if run:
            out.append(_group(table, run))
    return out


def _group(table, run):
    start = run[0].address
    end = max(p.address + (1 if p.is_bit_table else p.words) for p in run)
    return table, start, end - start, run


class RemoteIO(LoopThread):
    """The runtime driver of a remote-I/O file (see the module docstring)."""

    name = "remote-io"
    thread_name = "remote-io"

    def __init__(self, config: IoConfig) -> None:
        self.config = config
        self._latest: dict[str, tuple[float | int | bool, float]] = {}
        self._pending: dict[str, dict[str, float | int | bool]] = {m: {} for m in
                                                                   config.modules}
        self._last_out: dict[str, object] = {}
        self._lock = threading.Lock()
        self.polls = 0
        self.errors = 0
        self.writes = 0
        self.stale = 0
        self.last_error: dict[str, str] = {m: "" for m in config.modules}
        # what the scan needs of each input, looked up once: (point, a bit?, stale after s)
        self._inputs = [(p, parse_address(p.point).width == "X",
                         config.modules[p.module].stale_ms / 1000.0) for p in config.inputs]
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

    # -- the poller thread ---------------------------------------------------------------------
    async def _request(self, mod: IoModule, coro):
        try:
            r = await asyncio.wait_for(coro, mod.timeout_ms / 1000.0 * 2)
        except Exception as exc:      # noqa: BLE001 - timeouts, refused, closed: all one fault
            self.errors += 1
            self.last_error[mod.name] = (f"{mod.url}: no answer within "
                                         f"{mod.timeout_ms * 2} ms ({type(exc).__name__})")
            return None
        if r.isError():
            self.errors += 1
            self.last_error[mod.name] = (f"{mod.url}: the module refused a request "
                                         f"(exception {getattr(r, 'exception_code', '?')})")
            return None
        return r

    async def _serve_module(self, mod: IoModule) -> None:
        client = modbus_client(mod.url, mod.timeout_ms / 1000.0)
        inputs = [p for p in self.config.inputs if p.module == mod.name]
        groups = _groups(inputs)
        outputs = {p.point: p for p in self.config.outputs if p.module == mod.name}
        dev = mod.device_id
        period = mod.poll_ms / 1000.0
        while not self._stop.is_set():
            t_next = time.monotonic() + period
            if not client.connected:
                try:
                    ok = await asyncio.wait_for(client.connect(), 1.0)
                except Exception:      # noqa: BLE001
                    ok = False
                if not ok:
                    self.errors += 1
                    self.last_error[mod.name] = cannot_open(mod.url)
                    client.close()
                    await self._sleep(0.1)
                    continue
            with self._lock:
                pend = self._pending[mod.name]
                self._pending[mod.name] = {}
            failed = False
            for point, value in pend.items():
                p = outputs[point]
                regs = p.encode(p.from_image(value) if not p.is_bit_table else value)
                if p.table == "coil":
                    r = await self._request(mod, client.write_coil(p.address, bool(regs[0]),
                                                                   device_id=dev))
                elif len(regs) == 1:
                    r = await self._request(mod, client.write_register(p.address, regs[0],
                                                                       device_id=dev))
                else:
                    r = await self._request(mod, client.write_registers(p.address, regs,
                                                                        device_id=dev))
                if r is None:
                    failed = True
                    with self._lock:       # not delivered: send it again (unless superseded)
                        self._pending[mod.name].setdefault(point, value)
                else:
                    self.writes += 1
            for table, start, count, run in groups:
                fn = {"input": client.read_input_registers,
                      "holding": client.read_holding_registers,
                      "discrete": client.read_discrete_inputs,
                      "coil": client.read_coils}[table]
                r = await self._request(mod, fn(start, count=count, device_id=dev))
                if r is None:
                    failed = True
                    break
                data = r.bits if table in ("coil", "discrete") else r.registers
                now = time.monotonic()
                for p in run:
                    k = p.address - start
                    try:
                        v = p.decode(data[k:k + (1 if p.is_bit_table else p.words)])
                    except (struct.error, IndexError):
                        self.errors += 1
                        self.last_error[mod.name] = f"{mod.url}: a short answer for {p.point}"
                        continue
                    self._latest[p.point] = (v, now)
            if failed:
                client.close()            # start again on a fresh connection
            else:
                self.polls += 1
                self.last_error[mod.name] = ""
            await self._sleep(max(0.0, t_next - time.monotonic()), mod.name)
        client.close()

    async def _run(self) -> None:
        await asyncio.gather(*(self._serve_module(m) for m in self.config.modules.values()))

    # -- runtime driver (open and close: LoopThread) --------------------------------------------
    def _apply(self, image: ProcessImage) -> None:
        now = time.monotonic()
        stale = 0
        for p, bit, stale_s in self._inputs:
            got = self._latest.get(p.point)
            if got is None or now - got[1] > stale_s:
                stale += 1
                if p.on_stale == "hold":
                    if got is None:
                        continue
                    value = got[0]
                elif p.on_stale == "fault":
                    value = 32767
                else:
                    value = p.on_stale
            else:
                value = got[0]
            image.write(p.point, bool(value) if bit else int(value))
        self.stale = stale
        image.set_bit(*IO_FAULT_BIT, stale > 0)
        b = IO_STATUS_BASE
        for k, v in enumerate((self.errors, stale, self.polls)):
            image.set_word("V", b + 2 * k, v & 0xFFFF)

    def read_interrupt_inputs(self, image: ProcessImage, t_ms: int) -> None:
        self._apply(image)

    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        self._apply(image)

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        woken = set()
        for p in self.config.outputs:
            v = image.read(p.point, signed=True)
            if self._last_out.get(p.point) != v:
                self._last_out[p.point] = v
                with self._lock:
                    self._pending[p.module][p.point] = v
                if p.module not in woken:
                    # its module sends it now, not after the pause to its next poll (the
                    # comb's output module polls every 20 ms in examples/io/soybean.toml)
                    woken.add(p.module)
                    self.wake(p.module)

    def write_interrupt_outputs(self, image: ProcessImage, t_ms: int) -> None:
        """What a timed interrupt wrote (an immediate output, the adaptive model's Q0.0):
        queued at its time, as the scan's outputs are after the scan."""
        self.write_outputs(image, t_ms)

    def summary(self) -> dict:
        return {"config": self.config.path, "polls": self.polls, "errors": self.errors,
                "writes": self.writes, "stale_inputs": self.stale,
                "last_error": {k: v for k, v in self.last_error.items() if v}}
