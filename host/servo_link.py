"""The servo drive link: a Modbus RTU master (pymodbus async client) that sends the comb
command to the drive and reads its status back, without ever blocking the scan.

The scan only touches two queues: ``write_outputs`` (and ``write_interrupt_outputs``, after a
timed interrupt that wrote Q0.0 as an immediate output) queues a command when Q0.0 changes and
wakes the link, and ``read_inputs`` copies the last status the link thread received into the
image. The link's own asyncio loop (a thread of its own) sends a queued command at once (not
after the pause between status polls: that cost a comb command 35 ms on the median, up to the
whole ``poll_ms``), polls the status every ``poll_ms``, counts timeouts and exception replies,
and reconnects by itself.

Image (V memory after the soybean status words, and M0.0):

=========  ==========================================================
M0.0       link fault: the last request timed out or was refused
VW1130     drive state (0 closed, 1 opening, 2 open, 3 closing; -1 unknown)
VW1132     opening, per mille
VW1134     timeouts (wraps)
VW1136     exception replies (wraps)
VW1138     commands sent (wraps)
=========  ==========================================================

The transport is RTU framing over TCP (``socket://HOST:PORT``, as a serial device server or the
simulated drive gives it) or over a serial port (``serial:/dev/ttyUSB0?baud=19200&parity=E``, a
USB-RS485 adapter; host.link_url gives every form). Whatever the transport, a link that cannot
be opened (no such port, nothing listening), a drive that does not answer or answers garbled
(a wrong baud rate or parity) sets M0.0 and counts timeouts; ``error`` says the last reason.
"""

from __future__ import annotations

import asyncio
import collections
import logging

from pymodbus.exceptions import ModbusException

from host.link_url import cannot_open, modbus_client, parse_link_url
from host.loop_thread import LoopThread
from plc.image import ProcessImage
from sim.servo_drive import REG_COMMAND, REG_STATE

__all__ = ["ServoLink", "LINK_STATUS_BASE"]

LINK_STATUS_BASE = 1130


def parse_socket_url(url: str) -> tuple[str, int]:
    """``socket://127.0.0.1:5021`` -> ("127.0.0.1", 5021); a clear error otherwise."""
    if not url.startswith("socket://"):
        raise ValueError(f"servo link {url!r}: expected socket://HOST:PORT")
    u = parse_link_url(url)
    return u.host, u.port


class ServoLink(LoopThread):
    name = "servo-link"
    thread_name = "servo-link"

    def __init__(self, url: str, device_id: int = 1, timeout_s: float = 0.05,
                 poll_ms: int = 50) -> None:
        try:
            self.url = parse_link_url(url)
        except ValueError as exc:
            # (parse_link_url's error says what the form should be, and names every form
            # when the scheme is none of them)
            raise ValueError(f"servo {exc}") from None
        self.host, self.port = self.url.host, self.url.port
        self.device_id = device_id
        self.timeout_s = timeout_s
        self.poll_ms = poll_ms
        self._commands: collections.deque[int] = collections.deque()
        self._last_cmd: int | None = None
        self.state = -1
        self.opening = 0
        self.timeouts = 0
        self.exceptions = 0
        self.sent = 0
        self.requests = 0           # requests made (commands and status reads), answered or not
        self.reconnects = 0
        self.fault = False
        self.error = ""             # why the link last failed ("" while it works)
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

    # -- link thread ----------------------------------------------------------------------------
    async def _request(self, coro_fn):
        self.requests += 1
        try:
            r = await asyncio.wait_for(coro_fn(), self.timeout_s * 2)
        except (asyncio.TimeoutError, ModbusException, OSError):
            self.timeouts += 1
            self.fault = True
            self.error = f"no valid answer from drive {self.device_id} on " \
                         f"{self.url.device or self.url} within {self.timeout_s * 2:g} s" + \
                         (f" (line {self.url.line}: a drive set to other line settings " \
                          f"answers garbled)" if self.url.kind == "serial" else "")
            return None
        if r.isError():
            self.exceptions += 1
            self.fault = True
            self.error = f"the drive refused a request (exception {r.exception_code})"
            return False  # the drive answered, and refused: resending will not help
        self.fault = False
        self.error = ""
        return r

    async def _run(self) -> None:
        client = modbus_client(self.url, self.timeout_s)
        while not self._stop.is_set():
            if not client.connected:
                try:
                    ok = await asyncio.wait_for(client.connect(), 1.0)
                except (asyncio.TimeoutError, OSError):
                    ok = False
                if not ok:
                    self.timeouts += 1
                    self.fault = True
                    self.error = cannot_open(self.url)
                    client.close()
                    await asyncio.sleep(0.1)
                    continue
                self.reconnects += 1
            if self._commands:
                cmd = self._commands[0]
                r = await self._request(lambda: client.write_register(
                    REG_COMMAND, cmd, device_id=self.device_id))
                if r is None:
                    client.close()  # no answer: start again on a fresh connection
                else:
                    self._commands.popleft()  # delivered, or refused for good
                    self.sent += 1 if r is not False else 0
                continue
            r = await self._request(lambda: client.read_holding_registers(
                REG_COMMAND, count=5, device_id=self.device_id))
            if r is not None and r is not False:
                self.state = r.registers[REG_STATE]
                self.opening = r.registers[2]
            elif r is None:
                client.close()
            await self._sleep(self.poll_ms / 1000.0)
        client.close()

    # -- runtime driver (open and close: LoopThread) --------------------------------------------
    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        image.set_bit("M", 0, 0, self.fault)
        b = LINK_STATUS_BASE
        for k, v in enumerate((self.state, self.opening, self.timeouts, self.exceptions,
                               self.sent)):
            image.set_word("V", b + 2 * k, v)

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        cmd = image.Q[0] & 1
        if cmd != self._last_cmd:
            self._last_cmd = cmd
            if len(self._commands) > 8:      # a dead link: only the newest command matters
                self._commands.clear()
            self._commands.append(cmd)
            self.wake()                      # sent now, not after the status poll's pause

    def write_interrupt_outputs(self, image: ProcessImage, t_ms: int) -> None:
        """Q0.0 as a timed interrupt wrote it (an immediate output): queued at its time."""
        self.write_outputs(image, t_ms)
