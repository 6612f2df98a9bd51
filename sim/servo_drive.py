"""A simulated servo drive for the weeding mechanism: a Modbus RTU slave on RS485, with RTU
framing over a loopback TCP socket (what ``socket://127.0.0.1:PORT`` gives a serial client) or,
with ``serial="serial:DEVICE?baud=..."`` (host.link_url's form), on a serial port: the other end
of a null-modem pair (sim.null_modem) or a second USB-RS485 adapter wired to the first.

Holding registers (unit id ``device_id``):

===  ===============  ==========================================================
0    command          0 close the comb, 1 open it (written by the PLC)
1    state            0 closed, 1 opening, 2 open, 3 closing
2    opening          0..1000 per mille of the full opening
3    faults           bit 0: communication watchdog expired (the drive opened the comb)
4    commands         number of command writes received (wraps at 65536)
===  ===============  ==========================================================

The comb moves as :class:`sim.comb.ServoComb` in wall-clock time. If no request arrives for
``watchdog_ms`` the drive opens the comb by itself (a seedling is never cut because the link
broke) and sets fault bit 0 until the next command. ``answering = False`` makes it drop every
request, as a drive with a broken RS485 line would.
"""

from __future__ import annotations

import asyncio
import threading
import time

from pymodbus import FramerType
from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from sim.comb import CombSpec, ServoComb

__all__ = ["SimServoDrive", "REG_COMMAND", "REG_STATE", "REG_OPENING", "REG_FAULTS",
           "REG_COMMANDS"]

REG_COMMAND, REG_STATE, REG_OPENING, REG_FAULTS, REG_COMMANDS = range(5)


class SimServoDrive:
    def __init__(self, port: int = 0, host: str = "127.0.0.1", device_id: int = 1,
                 spec: CombSpec = CombSpec(), watchdog_ms: float = 500.0,
                 serial: str | None = None) -> None:
        self.host, self.port, self.device_id = host, port, device_id
        self.serial = None
        if serial is not None:
            from host.link_url import parse_link_url
            self.serial = parse_link_url(serial)
            if self.serial.kind != "serial":
                raise ValueError(f"simulated drive: {serial!r} is not a serial:DEVICE link")
        elif not 0 < port < 65536:
            raise ValueError(f"simulated drive: port {port} is not in 1..65535")
        self.comb = ServoComb(spec)
        self.watchdog_ms = watchdog_ms
        self.answering = True
        self.commands = 0
        self.watchdog_tripped = False
        self._t0 = time.monotonic()
        self._last_request = 0.0
        self._thread: threading.Thread | None = None
        self._loop = None
        self._server = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None

    def now_ms(self) -> float:
        return (time.monotonic() - self._t0) * 1000.0

    def _state(self, t: float) -> tuple[int, int]:
        p = self.comb.position(t)
        if self.comb.command:
            return (2 if p >= 1.0 else 1), int(round(p * 1000))
        return (0 if p <= 0.0 else 3), int(round(p * 1000))

    async def _action(self, fc, start, address, count, registers, values):
        if not self.answering:
            await asyncio.sleep(2.0)   # never answer in time: the master times out
            return ExcCodes.DEVICE_BUSY
        t = self.now_ms()
        self._last_request = t
        if values is not None:
            if fc not in (6, 16) or address != REG_COMMAND or len(values) != 1 or \
                    values[0] not in (0, 1):
                return ExcCodes.ILLEGAL_VALUE if address == REG_COMMAND else \
                    ExcCodes.ILLEGAL_ADDRESS
            self.comb.set_command(bool(values[0]), t)
            self.commands += 1
            self.watchdog_tripped = False
        state, opening = self._state(t)
        registers[REG_COMMAND - start] = 1 if self.comb.command else 0
        registers[REG_STATE - start] = state
        registers[REG_OPENING - start] = opening
        registers[REG_FAULTS - start] = 1 if self.watchdog_tripped else 0
        registers[REG_COMMANDS - start] = self.commands & 0xFFFF
        return None

    async def _watchdog(self) -> None:
        while not self._stop.is_set():
            await asyncio.sleep(0.05)
            t = self.now_ms()
            if t - self._last_request > self.watchdog_ms and not self.comb.command:
                self.comb.set_command(True, t)
                self.watchdog_tripped = True

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        dev = SimDevice(id=self.device_id,
                        simdata=[SimData(0, count=5, values=0, datatype=DataType.REGISTERS)],
                        action=self._action)
        u = self.serial
        if u is not None:
            self._server = ModbusSerialServer(dev, framer=FramerType.RTU, port=u.device,
                                              baudrate=u.baudrate, parity=u.parity,
                                              stopbits=u.stopbits, bytesize=u.bytesize)
        else:
            self._server = ModbusTcpServer(dev, framer=FramerType.RTU,
                                           address=(self.host, self.port))
        try:
            await self._server.serve_forever(background=True)
        except BaseException as exc:  # noqa: BLE001
            self._error = exc
            self._ready.set()
            return
        self._last_request = self.now_ms()
        self._ready.set()
        wd = asyncio.create_task(self._watchdog())
        await self._stop.wait()
        wd.cancel()
        await self._server.shutdown()

    def start(self) -> "SimServoDrive":
        self._thread = threading.Thread(target=lambda: asyncio.run(self._serve()),
                                        name="sim-servo-drive", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._error is not None:
            where = self.serial.device if self.serial else f"{self.host}:{self.port}"
            raise RuntimeError(f"simulated servo drive could not listen on {where}: "
                               f"{self._error}")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
