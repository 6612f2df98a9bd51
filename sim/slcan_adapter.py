"""A simulated USB-CAN adapter speaking SLCAN (the LAWICEL ASCII protocol of CANable, CANUSB
and most cheap adapters) on a serial port, with a CAN bus on its other side.

The host side is a serial device (one end of a :class:`sim.null_modem.NullModem`, where
python-can's ``slcan`` interface opens the other end). The CAN side is a python-can bus of this
process (``virtual`` in the tests and the simulation): frames the host sends go out on it, frames
on it come to the host while the channel is open. Commands, each ending in CR:

=========  ==========================================================================
``Sn``     bit rate n (0 = 10k ... 8 = 1M, 9 = 83.3k), only while closed
``O``      open the channel; ``L`` open it listen-only; ``C`` close it
``tiiildd`` a standard frame (``T`` extended, ``r`` / ``R`` remote): answered ``z`` / ``Z``
``V``      version (``V1013``); ``N`` serial number (``NFP01``); ``F`` status flags
=========  ==========================================================================

A command it cannot take (unknown, a frame while closed or listen-only, a bit rate while open,
a malformed frame) is answered BEL, as the adapters do. The CAN side has a bit rate of its own
(``bus_bitrate``): an adapter opened at another rate sees no frames and its frames reach nobody
(on a real bus: error frames, then bus-off); ``F`` then reports a bus error (bit 5) and
``errors`` counts the lost frames.
"""

from __future__ import annotations

import threading

import can

__all__ = ["SlcanAdapter", "SLCAN_BITRATES"]

SLCAN_BITRATES = {"0": 10000, "1": 20000, "2": 50000, "3": 100000, "4": 125000, "5": 250000,
                  "6": 500000, "7": 750000, "8": 1000000, "9": 83300}
OK, BEL = b"\r", b"\a"


class SlcanAdapter:
    def __init__(self, device: str, can_bus: can.BusABC, bus_bitrate: int = 250000,
                 tty_baudrate: int = 115200) -> None:
        import serial
        self.bus = can_bus
        self.bus_bitrate = bus_bitrate
        self.bitrate: int | None = None
        self.is_open = False
        self.listen_only = False
        self.to_bus = 0          # frames the host sent that went out on the bus
        self.to_host = 0         # frames from the bus given to the host
        self.errors = 0          # frames lost to a bit-rate mismatch
        self.refused = 0         # commands answered BEL
        self._port = serial.Serial(device, baudrate=tty_baudrate, timeout=0.02)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._host_side, name="slcan-host",
                                          daemon=True),
                         threading.Thread(target=self._bus_side, name="slcan-bus", daemon=True)]
        for t in self._threads:
            t.start()

    # -- the host side --------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        with self._lock:
            self._port.write(data)

    def _host_side(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            try:
                chunk = self._port.read(64)
            except Exception:        # noqa: BLE001 - the port went away: the adapter is gone
                return
            buf.extend(chunk)
            while b"\r" in buf:
                line, _, rest = bytes(buf).partition(b"\r")
                buf = bytearray(rest)
                self._write(self._command(line.decode("ascii", "replace")))

    @property
    def _synced(self) -> bool:
        return self.bitrate == self.bus_bitrate

    def _command(self, cmd: str) -> bytes:
        if not cmd:
            return OK
        c = cmd[0]
        if c == "S" and len(cmd) == 2 and cmd[1] in SLCAN_BITRATES and not self.is_open:
            self.bitrate = SLCAN_BITRATES[cmd[1]]
            return OK
        if c in "OL" and len(cmd) == 1 and not self.is_open and self.bitrate is not None:
            self.is_open, self.listen_only = True, c == "L"
            return OK
        if c == "C" and len(cmd) == 1:
            self.is_open = False
            return OK
        if c == "V" and len(cmd) == 1:
            return b"V1013\r"
        if c == "N" and len(cmd) == 1:
            return b"NFP01\r"
        if c == "F" and len(cmd) == 1 and self.is_open:
            return f"F{0x20 if not self._synced else 0:02X}\r".encode()
        if c in "tTrR" and self.is_open and not self.listen_only:
            msg = self._parse(cmd)
            if msg is None:
                self.refused += 1
                return BEL
            if self._synced:
                self.bus.send(msg)
                self.to_bus += 1
            else:
                self.errors += 1
            return b"z\r" if c in "tr" else b"Z\r"
        self.refused += 1
        return BEL

    @staticmethod
    def _parse(cmd: str) -> can.Message | None:
        ext = cmd[0] in "TR"
        n = 8 if ext else 3
        try:
            ident = int(cmd[1:1 + n], 16)
            dlc = int(cmd[1 + n])
            data = bytes.fromhex(cmd[2 + n:]) if cmd[0] in "tT" else b""
        except (ValueError, IndexError):
            return None
        if dlc > 8 or (cmd[0] in "tT" and len(data) != dlc) or ident >= (1 << (29 if ext else 11)):
            return None
        return can.Message(arbitration_id=ident, is_extended_id=ext, dlc=dlc, data=data,
                           is_remote_frame=cmd[0] in "rR")

    # -- the bus side ---------------------------------------------------------------------------
    def _bus_side(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.02)
            if msg is None or not self.is_open:
                continue
            if not self._synced:
                self.errors += 1
                continue
            if msg.is_remote_frame:
                text = (f"R{msg.arbitration_id:08X}{msg.dlc}" if msg.is_extended_id
                        else f"r{msg.arbitration_id:03X}{msg.dlc}")
            else:
                text = (f"T{msg.arbitration_id:08X}{msg.dlc}" if msg.is_extended_id
                        else f"t{msg.arbitration_id:03X}{msg.dlc}") + msg.data.hex().upper()
            try:
                self._write(text.encode() + b"\r")
            except Exception:        # noqa: BLE001
                return
            self.to_host += 1

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self._port.close()

    def __enter__(self) -> "SlcanAdapter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
