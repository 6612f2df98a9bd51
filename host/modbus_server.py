"""Modbus TCP server driver: the process image on the S7-200 SMART MBUS_SLAVE map.

Built on pymodbus 3.16's current server API (``SimDevice`` / ``SimData`` with an ``action``
callback, ``ModbusTcpServer``), no deprecated datastore classes. The server runs its asyncio
loop in a thread of its own. It meets the scan only between scans:

* after each scan (``write_outputs``) the driver publishes an immutable snapshot of Q, I, AIW and
  the holding-register words; every read is answered from the latest snapshot, so a client never
  sees half a scan;
* a valid write is queued and applied to V memory before the next scan (``read_inputs``);
* writes are validated in the server: a value out of range is refused with exception 03 and not
  applied; a write outside the parameter block (coils, status words, unmapped registers) with
  exception 02; ``read_only`` refuses every write with exception 01; unmapped reads give 02.
"""

from __future__ import annotations

import asyncio
import collections
import threading

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from host.modbus_map import (COILS, DISCRETE_INPUTS, HOLD_START, INPUT_REGISTERS, PARAM_REGS,
                             STATUS_REGS)
from plc.image import ProcessImage
from plc.soybean_params import PARAMS, ParameterError, SoybeanParams

__all__ = ["ModbusTcpDriver"]

_N_HR = STATUS_REGS.stop


def _signed(v: int) -> int:
    return v - 65536 if v & 0x8000 else v


class ModbusTcpDriver:
    """A runtime driver that serves the image over Modbus TCP on ``host:port``."""

    name = "modbus-tcp"

    def __init__(self, host: str = "127.0.0.1", port: int = 5020, read_only: bool = False,
                 device_id: int = 0) -> None:
        self.host, self.port, self.read_only, self.device_id = host, port, read_only, device_id
        self._writes: collections.deque[tuple[int, list[int]]] = collections.deque()
        self._snapshot: tuple[bytes, bytes, tuple[int, ...], tuple[int, ...]] = (
            bytes(32), bytes(32), (0,) * INPUT_REGISTERS, (0,) * _N_HR)
        self._pending = [p.default for p in PARAMS]  # the block as the writes so far leave it
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: ModbusTcpServer | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.requests = 0
        self.refused = {1: 0, 2: 0, 3: 0}

    # -- the pymodbus side (server thread) ------------------------------------------------------
    def _device(self) -> SimDevice:
        n_par = len(PARAMS)
        return SimDevice(
            id=self.device_id,
            simdata=(
                [SimData(0, count=COILS, values=False, datatype=DataType.BITS, readonly=True)],
                [SimData(0, count=DISCRETE_INPUTS, values=False, datatype=DataType.BITS,
                         readonly=True)],
                [SimData(0, count=n_par, values=0, datatype=DataType.REGISTERS),
                 SimData(STATUS_REGS.start, count=len(STATUS_REGS), values=0,
                         datatype=DataType.REGISTERS, readonly=True)],
                [SimData(0, count=INPUT_REGISTERS, values=0, datatype=DataType.REGISTERS,
                         readonly=True)],
            ),
            action=self._action,
        )

    async def _action(self, fc: int, start: int, address: int, count: int,
                      registers: list[int], values) -> ExcCodes | None:
        self.requests += 1
        if values is not None:
            return self._check_write(fc, address, values)
        q, i, aiw, hr = self._snapshot
        if fc == 1 or fc == 2:
            src = q if fc == 1 else i
            first, last = address // 16, (address + count - 1) // 16
            for r in range(first, last + 1):
                registers[r - start] = src[2 * r] | src[2 * r + 1] << 8
        elif fc == 4:
            for k in range(address, address + count):
                registers[k - start] = aiw[k] & 0xFFFF
        else:
            for k in range(address, address + count):
                registers[k - start] = hr[k]
        return None

    def _check_write(self, fc: int, address: int, values) -> ExcCodes | None:
        if self.read_only:
            self.refused[1] += 1
            return ExcCodes.ILLEGAL_FUNCTION
        if fc not in (6, 16) or address < PARAM_REGS.start or \
                address + len(values) > PARAM_REGS.stop:
            self.refused[2] += 1
            return ExcCodes.ILLEGAL_ADDRESS
        words = list(self._pending)
        for k, v in enumerate(values):
            words[address + k] = _signed(int(v))
        try:
            SoybeanParams.from_words(words)
        except ParameterError:
            self.refused[3] += 1
            return ExcCodes.ILLEGAL_VALUE
        self._pending = words
        self._writes.append((address, [int(v) & 0xFFFF for v in values]))
        return None

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._server = ModbusTcpServer(self._device(), address=(self.host, self.port))
        try:
            await self._server.serve_forever(background=True)
        except BaseException as exc:  # report a bind error to the opening thread
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        await self._server.serving

    def _run(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # noqa: BLE001 - reported to the runtime thread
            self._error = exc
            self._ready.set()

    # -- the runtime side (scan thread) -----------------------------------------------------------
    def open(self, image: ProcessImage) -> None:
        self._pending = [image.get_word("V", HOLD_START + 2 * k, signed=True) for k in PARAM_REGS]
        if not any(self._pending):
            self._pending = [p.default for p in PARAMS]
        self.write_outputs(image, 0)
        self._thread = threading.Thread(target=self._run, name="modbus-tcp", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._error is not None:
            err = self._error
            self.close()
            raise RuntimeError(f"Modbus TCP server could not listen on {self.host}:{self.port}: "
                               f"{err}")

    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        V = image.V
        while self._writes:
            address, values = self._writes.popleft()
            for k, v in enumerate(values):
                a = HOLD_START + 2 * (address + k)
                V[a] = v >> 8
                V[a + 1] = v & 0xFF

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        V = image.V
        hr = tuple((V[HOLD_START + 2 * k] << 8) | V[HOLD_START + 2 * k + 1]
                   for k in range(_N_HR))
        self._snapshot = (bytes(image.Q), bytes(image.I), tuple(image.AIW), hr)
        # the program may refuse a block (it writes the values in force back): follow it
        if not self._writes:
            self._pending = [_signed(hr[k]) for k in PARAM_REGS]

    def close(self) -> None:
        loop, server = self._loop, self._server
        if loop is not None and server is not None and loop.is_running():
            fut = asyncio.run_coroutine_threadsafe(server.shutdown(), loop)
            try:
                fut.result(5.0)
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
