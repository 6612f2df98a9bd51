"""Modbus TCP server driver: the process image on the S7-200 SMART MBUS_SLAVE map.

Built on pymodbus 3.16's current server API (``SimDevice`` / ``SimData`` with an ``action``
callback, ``ModbusTcpServer``), no deprecated datastore classes. The server runs in a process
of its own, so that its Python work never holds the scan's interpreter lock, and it meets the
scan only between scans:

* after each scan (``write_outputs``) the driver publishes Q, I, AIW and the holding-register
  words into shared memory under a sequence lock; every read is answered from the latest
  complete snapshot, so a client never sees half a scan;
* a valid write is queued and applied to V memory before the next scan (``read_inputs``);
* writes are validated in the server: a value out of range is refused with exception 03 and not
  applied; a write outside the parameter block (coils, status words, unmapped registers) with
  exception 02; ``read_only`` refuses every write with exception 01; unmapped reads give 02;
* a function the MBUS_SLAVE does not have gets exception 01 under its own code, a quantity out
  of the protocol's range exception 03 (``limited_tcp_server``'s handler: pymodbus alone
  answers both 0x80 01);
* a read (functions 1-4) wholly inside a mapped block, once a scan has published, is answered
  by :meth:`_Server.fast_read` straight from the shared block, the reply built as pymodbus
  builds it, byte for byte; every other frame (writes, exceptions, other device ids) goes
  through pymodbus as before. A read is what an HMI or SCADA sends all day, and pymodbus'
  decode, datastore, action callback and encode cost several times the read itself
  (``tests/test_modbus_fast.py`` holds the two paths to the same bytes).
"""

from __future__ import annotations

import asyncio
import struct
from multiprocessing import shared_memory

from host.modbus_map import COILS, DISCRETE_INPUTS, INPUT_REGISTERS, MAPS, HoldingMap
from host.server_process import (SharedImageDriver, begin_write, end_write,
                                 listen_and_report, load_words, published, read_consistent,
                                 store_word)
from plc.image import ProcessImage
from plc.params import ParameterError

__all__ = ["ModbusTcpDriver"]

# a read request's frame (MBAP header, function, address, quantity) and its reply's head
_READ_REQ = struct.Struct(">HHHBBHH")
_READ_REPLY = struct.Struct(">HHHBBB")

# shared memory: seq, applied, requests, refused 01/02/03, connections refused (over the
# limit), connections closed idle (u64 each), then the snapshot
_HDR = struct.Struct("<8Q")

MAX_CLIENTS = 8          # the S7-200 SMART's Modbus TCP server connections
IDLE_TIMEOUT_S = 60.0    # a client silent this long is disconnected


def _snap_struct(n_hr: int) -> struct.Struct:
    return struct.Struct(f"<32s32s{INPUT_REGISTERS}h{n_hr}H")


def _signed(v: int) -> int:
    return v - 65536 if v & 0x8000 else v


class _Shared:
    """The shared block. The scan process is the only writer of the snapshot (and of
    ``applied``); the server process the only writer of the request counters."""

    def __init__(self, shm: shared_memory.SharedMemory, n_hr: int) -> None:
        self.shm = shm
        self.buf = shm.buf
        self.snap = _snap_struct(n_hr)

    def header(self) -> tuple[int, ...]:
        return load_words(self.buf, 8)

    def set_counter(self, index: int, value: int) -> None:
        store_word(self.buf, index, value)

    def publish(self, applied: int, q: bytes, i: bytes, aiw, hr) -> None:
        seq = begin_write(self.buf, applied)
        self.snap.pack_into(self.buf, _HDR.size, q, i, *aiw, *hr)
        end_write(self.buf, seq)

    # byte offsets of the snapshot's parts
    OFF_Q = _HDR.size
    OFF_I = OFF_Q + 32
    OFF_AIW = OFF_I + 32
    OFF_HR = OFF_AIW + 2 * INPUT_REGISTERS

    def read_bytes(self, offset: int, n: int) -> tuple[int, bytes]:
        """(applied, n bytes at offset) from one complete snapshot."""
        return read_consistent(self.buf, offset, n)


# -- the server process ----------------------------------------------------------------------------

class _Server:
    def __init__(self, shared: _Shared, writes, read_only: bool, device_id: int,
                 hmap: HoldingMap) -> None:
        self.shared, self.writes = shared, writes
        self.read_only, self.device_id = read_only, device_id
        self.hmap = hmap
        self.params = hmap.param_regs
        self.requests = 0
        self.refused = [0, 0, 0]
        self.accepted = 0
        self.pending = [p.default for p in hmap.block.TABLE]

    def device(self):
        from pymodbus.simulator import DataType, SimData, SimDevice

        return SimDevice(
            id=self.device_id,
            simdata=(
                [SimData(0, count=COILS, values=False, datatype=DataType.BITS, readonly=True)],
                [SimData(0, count=DISCRETE_INPUTS, values=False, datatype=DataType.BITS,
                         readonly=True)],
                [SimData(0, count=len(self.params), values=0, datatype=DataType.REGISTERS),
                 SimData(self.hmap.status_regs.start, count=len(self.hmap.status_regs),
                         values=0, datatype=DataType.REGISTERS, readonly=True)],
                [SimData(0, count=INPUT_REGISTERS, values=0, datatype=DataType.REGISTERS,
                         readonly=True)],
            ),
            action=self.action,
        )

    def _count(self) -> None:
        self.shared.set_counter(2, self.requests)
        for k in range(3):
            self.shared.set_counter(3 + k, self.refused[k])

    async def action(self, fc, start, address, count, registers, values):
        self.requests += 1
        sh = self.shared
        try:
            if values is not None:
                n = len(self.params)
                applied, raw = sh.read_bytes(sh.OFF_HR, 2 * n)
                if applied == self.accepted:   # every accepted write is in the image
                    self.pending = [_signed(v) for v in struct.unpack(f"<{n}H", raw)]
                return self.check_write(fc, address, values)
            if not published(sh.buf):
                # no scan has published the image yet: what the block holds now is not the
                # program's (an HMI would show zeros, or write them back): busy, try again
                from pymodbus.constants import ExcCodes
                return ExcCodes.DEVICE_BUSY
            if fc in (1, 2):
                # for a bit block pymodbus hands in the bit address and the number of 16-bit
                # words that hold the requested bits (not the number of bits)
                first = address // 16
                last = first + count - 1
                _, src = sh.read_bytes((sh.OFF_Q if fc == 1 else sh.OFF_I) + 2 * first,
                                       2 * (last - first + 1))
                for r in range(first, last + 1):
                    j = 2 * (r - first)
                    registers[r - start] = src[j] | src[j + 1] << 8
            elif fc == 4:
                _, raw = sh.read_bytes(sh.OFF_AIW + 2 * address, 2 * count)
                registers[address - start:address - start + count] = struct.unpack(
                    f"<{count}H", raw)
            else:
                _, raw = sh.read_bytes(sh.OFF_HR + 2 * address, 2 * count)
                registers[address - start:address - start + count] = struct.unpack(
                    f"<{count}H", raw)
            return None
        finally:
            # a read only moves the request count; a write may move the refusals too
            if values is None:
                sh.set_counter(2, self.requests)
            else:
                self._count()

    def fast_read(self, data: bytes, at: int = 0):
        """The reply to the read at ``data[at:]`` without pymodbus: (reply bytes, frame length)
        when it is one complete Modbus TCP frame of function 1-4 for this device, its quantity
        within the protocol's range and its addresses wholly inside one mapped block, and a
        scan has published the image; None for every other frame (pymodbus serves it: its
        exceptions, the busy answer, writes, a device id not this server's)."""
        if len(data) - at < 12:
            return None
        tid, pid, length, dev, fc, address, count = _READ_REQ.unpack_from(data, at)
        if pid or length != 6 or not 1 <= fc <= 4 or \
                (self.device_id and dev != self.device_id):
            return None
        sh = self.shared
        if fc <= 2:
            if not 1 <= count <= 2000 or \
                    address + count > (COILS if fc == 1 else DISCRETE_INPUTS):
                return None
            first, last = address >> 3, (address + count - 1) >> 3
            if not published(sh.buf):
                return None
            _, src = sh.read_bytes((sh.OFF_Q if fc == 1 else sh.OFF_I) + first,
                                   last - first + 1)
            # coil k = Q(k // 8).(k % 8): the bits from ``address`` on, packed from bit 0 of
            # the first byte, the last byte's unused bits 0
            n = (count + 7) >> 3
            body = ((int.from_bytes(src, "little") >> (address & 7)) &
                    ((1 << count) - 1)).to_bytes(n, "little")
        else:
            if not 1 <= count <= 125:
                return None
            if fc == 4:
                if address + count > INPUT_REGISTERS:
                    return None
                off = sh.OFF_AIW
            else:
                p, s_ = self.params, self.hmap.status_regs
                if not (address + count <= p.stop or
                        (s_.start <= address and address + count <= s_.stop)):
                    return None
                off = sh.OFF_HR
            if not published(sh.buf):
                return None
            _, raw = sh.read_bytes(off + 2 * address, 2 * count)
            n = 2 * count
            body = bytearray(n)          # the block's little-endian words, big-endian on the wire
            body[0::2] = raw[1::2]
            body[1::2] = raw[0::2]
        self.requests += 1
        sh.set_counter(2, self.requests)
        return _READ_REPLY.pack(tid, 0, n + 3, dev, fc, n) + body, 12

    def check_write(self, fc, address, values):
        from pymodbus.constants import ExcCodes

        if self.read_only:
            self.refused[0] += 1
            return ExcCodes.ILLEGAL_FUNCTION
        if fc not in (6, 16) or address < self.params.start or \
                address + len(values) > self.params.stop:
            self.refused[1] += 1
            return ExcCodes.ILLEGAL_ADDRESS
        if not published(self.shared.buf):
            # no scan has published the block in force yet (a client as fast as the start):
            # busy, try again, rather than judge the write against an empty block
            return ExcCodes.DEVICE_BUSY
        words = list(self.pending)
        for k, v in enumerate(values):
            words[address + k] = _signed(int(v))
        try:
            self.hmap.block.from_words(words)
        except ParameterError:
            self.refused[2] += 1
            return ExcCodes.ILLEGAL_VALUE
        self.pending = words
        self.accepted += 1
        self.writes.put((address, [int(v) & 0xFFFF for v in values]))
        return None


# the function codes of the S7-200 SMART's MBUS_SLAVE (read coils, discrete inputs, holding and
# input registers; write one coil, one register, many coils, many registers); any other is
# answered exception 01 (illegal function) under its own code, as the CPU answers it
MBUS_SLAVE_FUNCTIONS = (1, 2, 3, 4, 5, 6, 15, 16)


def mbus_slave_refusal(data: bytes):
    """For a complete Modbus TCP frame at the start of ``data`` whose function code is valid
    (1-127) but not one of MBUS_SLAVE_FUNCTIONS: (function code, transaction id, unit id,
    frame length); else None (a frame to serve, an incomplete one, or one that is no Modbus
    TCP frame at all: pymodbus' framer deals with those)."""
    if len(data) < 8:
        return None
    fc = data[7]                       # every request the server serves stops here
    if not 0 < fc < 0x80 or fc in MBUS_SLAVE_FUNCTIONS:
        return None
    tid, pid, length = struct.unpack_from(">HHH", data)
    if pid != 0 or not 2 <= length <= 254 or len(data) < 6 + length:
        return None
    return fc, tid, data[6], 6 + length


def limited_tcp_server(device, address, max_clients: int, idle_s: float, counters,
                       fast_read=None):
    """A pymodbus Modbus TCP server that serves at most ``max_clients`` connections (one more
    is closed at once, not queued: ``counters.refused``) and disconnects a client silent for
    ``idle_s`` seconds (``counters.idle``), as a CPU's server does. ``fast_read(data, at)``,
    when given, answers the frames it can (``_Server.fast_read``) before pymodbus sees them:
    every complete one it answers at the head of the received bytes, in order, and never one
    while a reply of pymodbus' is still to be sent on the connection (the replies keep the
    requests' order)."""
    import time

    from pymodbus.server import ModbusTcpServer
    from pymodbus.server.requesthandler import ServerRequestHandler

    from pymodbus.constants import ExcCodes
    from pymodbus.exceptions import ModbusIOException
    from pymodbus.pdu import ExceptionResponse
    from pymodbus.transaction import TransactionManager

    class _Handler(ServerRequestHandler):
        def __init__(self, *a):
            super().__init__(*a)
            self.last_rx = time.monotonic()
            self.pending = False         # a request handed to pymodbus, its reply not sent yet

        def server_send(self, pdu, addr):
            self.pending = False
            super().server_send(pdu, addr)
            if self.recv_buffer and self.transport is not None:
                # frames that came behind the one pymodbus served (a client that pipelines):
                # served now, not when the client sends again
                self.loop.call_soon(self.drain)

        def send(self, data, addr=None):
            # ModbusProtocol.send without its ``recv_buffer = b""``: on a stream that drops
            # whatever the client sent behind the request being answered
            if self.transport is not None:
                self.transport.write(data)

        def drain(self):
            if self.recv_buffer and not self.pending and self.transport is not None:
                cut = self.callback_data(self.recv_buffer, None)
                self.recv_buffer = self.recv_buffer[cut:]

        def callback_data(self, data, addr=None):
            self.last_rx = time.monotonic()
            used = 0
            if fast_read is not None and not self.pending and self.transport is not None:
                while (got := fast_read(data, used)) is not None:
                    self.transport.write(got[0])
                    used += got[1]
                if used:
                    self.last_pdu = None
                    if used == len(data):
                        return used
                    data = data[used:]
            return used + self.served(data, addr)

        def served(self, data, addr):
            """How much of ``data`` the frame at its head took, served as pymodbus serves it
            (with the two answers of a CPU below), or 0 while it is incomplete."""
            refusal = mbus_slave_refusal(data)
            if refusal is not None:
                # a function the MBUS_SLAVE does not have: exception 01 under its own code,
                # before pymodbus serves it (it answers some, such as 8 and 43, itself)
                fc, tid, dev, n = refusal
                self.last_pdu = None
                self.server_send(ExceptionResponse(fc, exception_code=ExcCodes.ILLEGAL_FUNCTION,
                                                   device_id=dev, transaction=tid), addr)
                return n
            # ServerRequestHandler.callback_data, with the exception a CPU gives for a frame
            # pymodbus cannot decode: pymodbus 3.16 answers every such frame 0x80 01 (function
            # 0, illegal function), which no client matches to its request; a read of 0 or
            # of 126 registers, a write whose byte count disagrees with its quantity, is 03
            # (illegal data value) under the request's function code (fc | 0x80)
            try:
                used = TransactionManager.callback_data(self, data, addr)
            except ModbusIOException as exc:
                fc = data[7] if len(data) >= 8 else 0
                code = ExcCodes.ILLEGAL_VALUE if fc in MBUS_SLAVE_FUNCTIONS else \
                    ExcCodes.ILLEGAL_FUNCTION
                if not 0 < fc < 0x80:
                    fc = 0
                self.server_send(ExceptionResponse(fc, exception_code=code, device_id=exc.dev_id,
                                                   transaction=exc.transaction_id), addr)
                return len(data)
            if self.last_pdu:
                self.pending = True
                self.loop.call_soon(self.handle_later)
            return used

    class _Refuse(asyncio.Protocol):
        def connection_made(self, transport):
            transport.close()

    class _Server(ModbusTcpServer):
        def handle_new_connection(self):
            if len(self.active_connections) >= max_clients:
                counters.refused += 1
                return _Refuse()
            return super().handle_new_connection()

        def callback_new_connection(self):
            return _Handler(self, self.trace_packet, self.trace_pdu, self.trace_connect)

        async def reap_idle(self, stop):
            while not stop.is_set():
                await asyncio.sleep(min(1.0, idle_s / 4))
                now = time.monotonic()
                for h in list(self.active_connections.values()):
                    if now - getattr(h, "last_rx", now) > idle_s:
                        counters.idle += 1
                        h.close()

    return _Server(device, address=address)


class _Counters:
    refused = 0
    idle = 0


def _server_main(shm_name, writes, host, port, read_only, device_id, program, max_clients,
                 idle_s, fast_reads, ready, stop, errors, status):
    import logging

    from host.server_process import die_with_parent, serve_promptly
    die_with_parent()
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    serve_promptly()
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        hmap = MAPS[program]
        server = _Server(_Shared(shm, hmap.n_hr), writes, read_only, device_id, hmap)

        counters = _Counters()

        async def main():
            srv = limited_tcp_server(server.device(), (host, port), max_clients, idle_s,
                                     counters, server.fast_read if fast_reads else None)
            if not await listen_and_report(srv.serve_forever(background=True), ready, status,
                                           errors):
                return

            class _Flag:                 # the stop event, polled from the loop
                @staticmethod
                def is_set():
                    return stop.is_set()
            reaper = asyncio.create_task(srv.reap_idle(_Flag))
            while not stop.is_set():
                await asyncio.sleep(0.05)
                server.shared.set_counter(6, counters.refused)
                server.shared.set_counter(7, counters.idle)
            reaper.cancel()
            await srv.shutdown()

        asyncio.run(main())
    finally:
        shm.close()


# -- the runtime side -------------------------------------------------------------------------------

class ModbusTcpDriver(SharedImageDriver):
    """A runtime driver that serves the image over Modbus TCP on ``host:port``."""

    name = "modbus-tcp"

    def __init__(self, host: str = "127.0.0.1", port: int = 5020, read_only: bool = False,
                 device_id: int = 0, program: str = "soybean", max_clients: int = MAX_CLIENTS,
                 idle_timeout_s: float = IDLE_TIMEOUT_S, fast_reads: bool = True) -> None:
        """``fast_reads=False`` serves every read through pymodbus as well (_Server.fast_read:
        the same replies, slower; what tests compare the fast path with)."""
        if program not in MAPS:
            raise ValueError(f"no Modbus map for program {program!r}; known: {', '.join(MAPS)}")
        if not 1 <= max_clients <= 1024:
            raise ValueError(f"--max-clients must be in 1..1024, got {max_clients}")
        if not 0.1 <= idle_timeout_s <= 86400:
            raise ValueError(f"--idle-timeout must be in 0.1..86400 s, got {idle_timeout_s}")
        self.host, self.port, self.read_only, self.device_id = host, port, read_only, device_id
        self.program = program
        self.max_clients, self.idle_timeout_s = max_clients, idle_timeout_s
        self.fast_reads = bool(fast_reads)
        self.hmap = MAPS[program]
        self._size = _HDR.size + _snap_struct(self.hmap.n_hr).size
        self._applied = 0

    @property
    def requests(self) -> int:
        return self._view.header()[2] if self._view is not None else self._final[0]

    @property
    def refused(self) -> dict[int, int]:
        h = self._view.header() if self._view is not None else (0, 0, 0) + self._final[1:]
        return {1: h[3], 2: h[4], 3: h[5]}

    @property
    def connections(self) -> dict[str, int]:
        """Connections refused over the limit and closed for silence."""
        h = self._view.header() if self._view is not None else (0,) * 3 + self._final[1:]
        return {"refused": h[6], "idle_closed": h[7]}

    _final = (0, 0, 0, 0, 0, 0)

    def open(self, image: ProcessImage) -> None:
        self._start_server(self._size, lambda shm: _Shared(shm, self.hmap.n_hr),
                           lambda: self.write_outputs(image, 0), _server_main, "modbus-tcp",
                           f"Modbus TCP server on {self.host}:{self.port}",
                           (self.host, self.port, self.read_only, self.device_id, self.program,
                            self.max_clients, self.idle_timeout_s, self.fast_reads))

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        self._view.publish(self._applied, bytes(image.Q), bytes(image.I), image.AIW,
                           self._holding_registers(image))

    def close(self) -> None:
        def last_look(view):
            h = view.header()
            self._final = (h[2], h[3], h[4], h[5], h[6], h[7])
        self._stop_server(last_look)
