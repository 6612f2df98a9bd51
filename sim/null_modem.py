"""A null-modem cable between two pseudo-terminals: what a pair of USB-RS485 adapters wired
together gives, without the hardware (the role ``socat pty pty`` plays, in pure Python).

``NullModem()`` opens two pseudo-terminal pairs and relays every byte written to one end's
device (``a``, e.g. ``/dev/pts/3``) to the other's (``b``) and back, in a thread of its own.
Each end is opened by its user (the soft-PLC's link, the simulated drive) with its own line
settings, as on a real line; when the two ends' baud rate, parity, data bits or stop bits
differ, the bytes arrive garbled, as a UART at the wrong baud rate receives them (every byte
inverted in its low bits, one in four lost), so a master sees CRC errors and timeouts, never a
valid frame. ``cut()`` / ``mend()`` break and restore the line (nothing passes while cut).

Linux (and other POSIX) only: pseudo-terminals and termios.
"""

from __future__ import annotations

import os
import select
import termios
import threading

__all__ = ["NullModem"]


def _line(fd: int) -> tuple:
    """The line settings the user of this pty set (the slave's termios, seen from the master):
    output speed, and the character size, parity and stop bit flags."""
    attrs = termios.tcgetattr(fd)
    cflag = attrs[2]
    return (attrs[5], cflag & termios.CSIZE, cflag & (termios.PARENB | termios.PARODD),
            cflag & termios.CSTOPB)


class NullModem:
    def __init__(self) -> None:
        self._masters: list[int] = []
        self._slaves: list[int] = []
        for _ in range(2):
            m, s = os.openpty()
            attrs = termios.tcgetattr(s)
            attrs[3] &= ~(termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN)
            attrs[0] &= ~(termios.ICRNL | termios.IXON)
            attrs[1] &= ~termios.OPOST
            termios.tcsetattr(s, termios.TCSANOW, attrs)
            os.set_blocking(m, False)      # a full buffer loses bytes, never stops the relay
            self._masters.append(m)
            self._slaves.append(s)
        self.a, self.b = (os.ttyname(s) for s in self._slaves)
        self.bytes_relayed = 0
        self.bytes_garbled = 0
        self._cut = False
        self._stop_r, self._stop_w = os.pipe()
        self._thread = threading.Thread(target=self._relay, name="null-modem", daemon=True)
        self._thread.start()

    def cut(self) -> None:
        self._cut = True

    def mend(self) -> None:
        self._cut = False

    def _relay(self) -> None:
        ma, mb = self._masters
        other = {ma: mb, mb: ma}
        dropped = 0
        while True:
            ready, _, _ = select.select([ma, mb, self._stop_r], [], [])
            if self._stop_r in ready:
                return
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue       # the end's user closed it: wait for the next one
                if not data or self._cut:
                    continue
                if _line(ma) != _line(mb):
                    out = bytearray()
                    for byte in data:
                        dropped += 1
                        if dropped % 4:
                            out.append(byte ^ 0x5A)
                    self.bytes_garbled += len(data)
                    data = bytes(out)
                try:
                    os.write(other[fd], data)
                    self.bytes_relayed += len(data)
                except OSError:
                    pass           # nobody reads the other end: the bytes are lost, as on a line

    def close(self) -> None:
        if self._thread is not None:
            os.write(self._stop_w, b"x")
            self._thread.join(5.0)
            self._thread = None
            for fd in (*self._masters, *self._slaves, self._stop_r, self._stop_w):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def __enter__(self) -> "NullModem":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
