"""The S7 protocol of the S7-200 SMART (``serve --s7-port N``): an S7comm server (python-snap7's
pure-Python server) that exposes the process image as the CPU does to HMIs and to PUT/GET:

=======  =====================  =========================================================
area     S7 address             content
=======  =====================  =========================================================
I        ``PE`` (inputs)        I0.0 ... I31.7 (32 bytes)
Q        ``PA`` (outputs)       Q0.0 ... Q31.7
M        ``MK`` (flags)         M0.0 ... M31.7
V        ``DB1``                VB0 ... VB16383 (the S7-200 SMART's V memory is DB1 to an HMI);
                                the status words, the parameter block, the links' words
=======  =====================  =========================================================

Reads of anything else are answered as a CPU answers them: item return code 0x0A (the object
does not exist: another area, another DB) or 0x05 (the address is outside the area). The same
write rules as Modbus: only the program's parameter block in V memory is writable; a write is
checked against every parameter's range with the rest of the block, and a refused write changes
nothing. A refused write gets item return code 0x03 (access to the object not allowed: outside
the parameter block, or ``--read-only``) or 0x05 (outside V memory), the counts say which; a
value out of its range is refused with 0x03 and counted apart.

The server runs in a process of its own (host.server_process), reading the scan's image from a
shared block written once a scan, so it never holds the scan's interpreter lock. At most
``max_clients`` (8, as the CPU's HMI connections) are served at once.
"""

from __future__ import annotations

import struct
from multiprocessing import shared_memory

from host.modbus_map import MAPS
from host.server_process import (SharedImageDriver, begin_write, end_write, load_words,
                                 published, read_consistent, report, store_word)
from plc.image import BYTE_AREA_SIZES, ProcessImage
from plc.params import ParameterError

__all__ = ["S7Driver", "S7_AREAS"]

# header: seq, applied, requests, refused (access, address, value) as u64
_HDR = struct.Struct("<6Q")
S7_AREAS = ("I", "Q", "M", "V")
_OFF = {}
_o = _HDR.size
for _a in S7_AREAS:
    _OFF[_a] = _o
    _o += BYTE_AREA_SIZES[_a]
_SIZE = _o


class _View:
    """The shared block: the scan writes the areas (and ``applied``), the server the counts."""

    def __init__(self, shm: shared_memory.SharedMemory) -> None:
        self.buf = shm.buf

    def header(self) -> tuple[int, ...]:
        return load_words(self.buf, 6)

    def set_counter(self, index: int, value: int) -> None:
        store_word(self.buf, index, value)

    def publish(self, applied: int, image: ProcessImage) -> None:
        buf = self.buf
        seq = begin_write(buf, applied)
        for a in S7_AREAS:
            src = image._areas[a]
            buf[_OFF[a]:_OFF[a] + len(src)] = src
        end_write(buf, seq)

    def read(self, area: str, start: int, n: int) -> tuple[int, bytes]:
        return read_consistent(self.buf, _OFF[area] + start, n)


# -- the server process --------------------------------------------------------------------------

def _make_server(view: _View, writes, read_only: bool, program: str, max_clients: int):
    from snap7.server import Server
    from snap7.datatypes import S7Area

    hmap = MAPS[program]
    # the parameter block: VW(h0) ... VW(h0 + 2n - 2); the status words after it read only
    h0, n = hmap.hold_start + 2 * hmap.param_regs.start, len(hmap.param_regs)
    areas = {S7Area.PE: "I", S7Area.PA: "Q", S7Area.MK: "M"}

    class _S7(Server):
        accepted = 0
        pending = [p.default for p in hmap.block.TABLE]
        requests = 0
        refused = [0, 0, 0]

        def _count(self) -> None:
            view.set_counter(2, self.requests)
            for k in range(3):
                view.set_counter(3 + k, self.refused[k])

        def _area(self, area, db_number):
            if area == S7Area.DB:
                return "V" if db_number == 1 else None
            return areas.get(area)

        def _read_from_memory_area(self, area, db_number, start, count):
            self.requests += 1
            self._count()
            name = self._area(area, db_number)
            if name is None:
                return 0x0A, bytearray()
            if start < 0 or count < 0 or start + count > BYTE_AREA_SIZES[name]:
                return 0x05, bytearray()
            if not published(view.buf):     # no scan has published the image yet (as writes)
                return 0x03, bytearray()
            return 0xFF, bytearray(view.read(name, start, count)[1])

        def _check_write(self, area, db_number, start, data) -> int:
            """0xFF (written) or the item return code of the refusal."""
            self.requests += 1
            name = self._area(area, db_number)
            if name is None:
                self.refused[1] += 1
                return 0x0A
            if start < 0 or start + len(data) > BYTE_AREA_SIZES[name]:
                self.refused[1] += 1
                return 0x05
            if read_only or name != "V" or start < h0 or start + len(data) > h0 + 2 * n \
                    or not data:
                self.refused[0] += 1
                return 0x03
            if not published(view.buf):     # no scan has published the block in force yet
                self.refused[0] += 1
                return 0x03
            applied, raw = view.read("V", h0, 2 * n)
            if applied == self.accepted:      # every accepted write is in the image
                self.pending = [w - 65536 if w & 0x8000 else w
                                for w in struct.unpack(f">{n}H", raw)]
            block = bytearray(struct.pack(f">{n}H", *[w & 0xFFFF for w in self.pending]))
            block[start - h0:start - h0 + len(data)] = data
            words = [w - 65536 if w & 0x8000 else w for w in struct.unpack(f">{n}H", block)]
            try:
                hmap.block.from_words(words)
            except ParameterError:
                self.refused[2] += 1
                return 0x03
            first = (start - h0) // 2
            last = (start - h0 + len(data) - 1) // 2
            self.pending = words
            self.accepted += 1
            writes.put((hmap.param_regs.start + first,
                        [w & 0xFFFF for w in words[first:last + 1]]))
            return 0xFF

        def _handle_write_area(self, request, client_address):
            addr_info = self._parse_write_address(request)
            if not addr_info:
                return self._build_error_response(request, 0x8001)
            area, db_number, start, _count, data = addr_info
            code = self._check_write(area, db_number, start, bytes(data))
            self._count()
            header = struct.pack(">BBHHHHBB", 0x32, 3, 0, request["sequence"], 2, 1, 0, 0)
            return header + struct.pack(">BB", 0x05, 0x01) + bytes([code])

    return _S7(log=False, max_clients=max_clients)


def _server_main(shm_name, writes, host, port, read_only, program, max_clients, ready, stop,
                 errors, status):
    import logging

    from host.server_process import die_with_parent
    die_with_parent()
    logging.getLogger("snap7").setLevel(logging.CRITICAL)
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        try:
            srv = _make_server(_View(shm), writes, read_only, program, max_clients)
            import socket
            # snap7 binds with SO_REUSEPORT, which would share a port that is in use: look
            # first, with a plain socket
            probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                probe.bind((host, port))
            finally:
                probe.close()
            rc = srv.start_to(host, port)
            if rc not in (0, None):
                raise OSError(f"snap7 server start returned {rc}")
        except Exception as exc:      # noqa: BLE001 - reported to the parent
            report(ready, status, errors, exc)
            return
        report(ready, status)
        import time
        # polled, not stop.wait(): a process killed while it waits on the event's condition
        # leaves the condition waiting for it, and the parent's stop.set() hung for ever
        while not stop.is_set():
            time.sleep(0.05)
        srv.stop()
    finally:
        shm.close()


# -- the runtime side ----------------------------------------------------------------------------

class S7Driver(SharedImageDriver):
    """A runtime driver that serves the image over S7comm on ``host:port``."""

    name = "s7"

    def __init__(self, host: str = "127.0.0.1", port: int = 102, read_only: bool = False,
                 program: str = "soybean", max_clients: int = 8) -> None:
        if program not in MAPS:
            raise ValueError(f"no S7 map for program {program!r}; known: {', '.join(MAPS)}")
        if not 0 < port < 65536:
            raise ValueError(f"--s7-port must be in 1..65535, got {port}")
        self.host, self.port, self.read_only, self.program = host, port, read_only, program
        self.max_clients = max_clients
        self.hmap = MAPS[program]
        self._applied = 0

    _final = (0, 0, 0, 0)

    @property
    def requests(self) -> int:
        return self._view.header()[2] if self._view is not None else self._final[0]

    @property
    def refused(self) -> dict[str, int]:
        h = self._view.header() if self._view is not None else (0, 0, 0) + self._final[1:]
        return {"access": h[3], "address": h[4], "value": h[5]}

    def open(self, image: ProcessImage) -> None:
        self._start_server(_SIZE, _View, lambda: self.write_outputs(image, 0), _server_main,
                           "s7-server", f"S7 server on {self.host}:{self.port}",
                           (self.host, self.port, self.read_only, self.program,
                            self.max_clients))

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        self._view.publish(self._applied, image)

    def close(self) -> None:
        def last_look(view):
            h = view.header()
            self._final = (h[2], h[3], h[4], h[5])
        self._stop_server(last_look)


del _a, _o
