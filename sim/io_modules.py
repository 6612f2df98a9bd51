"""The simulated bench as Modbus I/O modules (``fieldplc sim-io --config FILE.toml``): every
module of a remote-I/O file (host.remote_io) served on its own address, its registers the
simulated world's I/O points, so that the whole chain runs on one machine:

    simulated world -> simulated I/O module -> Modbus -> soft-PLC (serve --io FILE) -> outputs

The world is the soybean bench of the experiments (sim.soybean_bench.SoybeanBench) on the wall
clock: a read of an input computes the point at the moment of the request (the lower sensor's
analog channel as AIW16 would read it, the encoder as HC0 ...) and gives the module value that
the file's scaling turns back into it (``value = (image value - offset) / scale``); a write of
an output (Q0.0, the comb) drives the simulated comb at that moment. The file's own scaling is
used both ways, so the soft-PLC sees what the in-process bench would have put in its image, at
the times it polls.

Modules on ``tcp://`` serve Modbus TCP, on ``socket://`` RTU over TCP, on ``serial:`` RTU on that
serial device (one end of a null modem, or a second adapter).
"""

from __future__ import annotations

import asyncio
import functools
import logging
import threading
import time

from host.remote_io import IoConfig, IoModule
from plc.image import ProcessImage, parse_address

__all__ = ["SimIoModules"]


class SimIoModules:
    """Serves ``config``'s modules from ``world`` (a driver with ``read_inputs(image, t)`` and
    ``write_outputs(image, t)``, times in ms since ``start``)."""

    def __init__(self, config: IoConfig, world) -> None:
        self.config = config
        self.world = world
        # each module's points by table, looked up once (a request only reads its own)
        self._points: dict[tuple[str, str], list] = {}
        for p in (*config.inputs, *config.outputs):
            self._points.setdefault((p.module, p.table), []).append(p)
        self.image = ProcessImage()
        self.requests = 0
        self.refused = 0
        self._lock = threading.Lock()
        self._t0 = None
        self._thread: threading.Thread | None = None
        self._loop = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._servers = []
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

    def now_ms(self) -> float:
        return (time.monotonic() - self._t0) * 1000.0

    # -- the registers -------------------------------------------------------------------------
    def _device(self, mod: IoModule):
        from pymodbus.simulator import DataType, SimData, SimDevice
        pts = [p for p in (*self.config.inputs, *self.config.outputs) if p.module == mod.name]

        def words(table, bits):
            top = max((p.address + (1 if bits else p.words) for p in pts if p.table == table),
                      default=0)
            return (top // 16 + 2) if bits else top + 1
        blocks = []
        for table, bits in (("coil", True), ("discrete", True), ("holding", False),
                            ("input", False)):
            dt = DataType.BITS if bits else DataType.REGISTERS
            blocks.append([SimData(0, count=words(table, bits), values=0 if not bits else False,
                                   datatype=dt)])
        return SimDevice(id=mod.device_id, simdata=tuple(blocks),
                         action=functools.partial(self._action, mod))

    async def _action(self, mod, fc, start, address, count, registers, values):
        with self._lock:
            t = self.now_ms()
            self.requests += 1
            if values is not None:
                return self._write(mod, fc, address, values, t)
            # (after a write pymodbus reads the written registers back for its answer)
            table = {1: "coil", 5: "coil", 15: "coil", 2: "discrete", 3: "holding",
                     6: "holding", 16: "holding", 4: "input"}.get(fc)
            if table is None:
                return None
            pts = self._points.get((mod.name, table), [])
            self.world.read_inputs(self.image, t)
            if table in ("coil", "discrete"):
                first_bit = start * 16
                for p in pts:
                    k = p.address - first_bit
                    if 0 <= k < 16 * len(registers):
                        v = bool(self.image.read(p.point))
                        w = registers[k // 16]
                        registers[k // 16] = (w | (1 << (k % 16))) if v else \
                            (w & ~(1 << (k % 16)))
                return None
            for p in pts:
                if p.output:
                    continue          # an output register reads back what was written
                regs = p.encode(p.from_image(self.image.read(p.point, signed=True)))
                for j, r in enumerate(regs):
                    if 0 <= p.address - start + j < len(registers):
                        registers[p.address - start + j] = r
            return None

    def _write(self, mod, fc, address, values, t):
        from pymodbus.constants import ExcCodes
        table = "coil" if fc in (5, 15) else "holding"
        end = address + len(values)
        done = False
        for p in self.config.outputs:
            if p.module != mod.name or p.table != table:
                continue
            n = 1 if p.is_bit_table else p.words
            if not (address <= p.address and p.address + n <= end):
                continue          # not written, or only part of it (a 32-bit output needs both)
            k = p.address - address
            if p.is_bit_table:
                self.image.write(p.point, bool(values[k]))
            else:
                a = parse_address(p.point)
                v = p.to_image(p.decode_raw(values[k:k + n]))
                self.image.write(p.point, v & ((1 << a.bits) - 1))
            done = True
        if not done:
            self.refused += 1
            return ExcCodes.ILLEGAL_ADDRESS
        self.world.write_outputs(self.image, t)
        return None

    # -- serving -------------------------------------------------------------------------------
    async def _serve(self) -> None:
        from pymodbus import FramerType
        from pymodbus.server import ModbusSerialServer, ModbusTcpServer
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        mod = None
        try:
            for mod in self.config.modules.values():
                u = mod.url
                dev = self._device(mod)
                if u.kind == "serial":
                    srv = ModbusSerialServer(dev, framer=FramerType.RTU, port=u.device,
                                             baudrate=u.baudrate, parity=u.parity,
                                             stopbits=u.stopbits, bytesize=u.bytesize)
                else:
                    srv = ModbusTcpServer(dev, address=(u.host, u.port),
                                          framer=FramerType.SOCKET if u.kind == "mbap"
                                          else FramerType.RTU)
                await srv.serve_forever(background=True)
                self._servers.append(srv)
        except BaseException as exc:  # noqa: BLE001 - reported by start()
            # the module that could not listen, by name and URL (pymodbus says only "Could not
            # start listen, please check address.")
            why = str(exc) or type(exc).__name__
            if mod is not None and isinstance(exc, (OSError, RuntimeError)) and \
                    getattr(mod.url, "kind", "") != "serial":
                from host.net import bind_refusal
                why = bind_refusal(mod.url.host, mod.url.port) or why
            self._error = f"module {mod.name} on {mod.url}: {why}" if mod is not None else why
            self._ready.set()
            for srv in self._servers:
                await srv.shutdown()
            return
        self._ready.set()
        await self._stop.wait()
        for srv in self._servers:
            await srv.shutdown()

    def start(self) -> "SimIoModules":
        self._t0 = time.monotonic()
        self.world.open(self.image)
        self._thread = threading.Thread(target=lambda: asyncio.run(self._serve()),
                                        name="sim-io", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._error is not None:
            self.stop()
            raise RuntimeError(f"simulated I/O modules could not listen: {self._error}")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:
                pass
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
