"""A server in a process of its own (the Modbus TCP server, the web monitor): started with the
``spawn`` method, waited for until it listens or has said why it cannot, and stopped. The
server's entry point is called as ``target(*args, ready, stop, errors, status)``: it sets
``status.value`` to 1 once listening (2 when it cannot, with the reason put on ``errors``),
then ``ready``, and returns when ``stop`` is set."""

from __future__ import annotations

import multiprocessing as mp
import queue

__all__ = ["ServerProcess"]


class ServerProcess:
    """One server process. ``writes`` is a queue the server may put into (validated writes for
    the scan); ``what`` names the server in the errors (``"Modbus TCP server on HOST:PORT"``)."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._ctx = mp.get_context("spawn")
        self.writes = self._ctx.Queue()
        self._stop = self._ctx.Event()
        self._proc = None

    def start(self, target, name: str, args: tuple, timeout_s: float = 30.0) -> None:
        ready = self._ctx.Event()
        errors = self._ctx.Queue()
        status = self._ctx.Value("i", 0)
        self._proc = self._ctx.Process(target=target, name=name, daemon=True,
                                       args=(*args, ready, self._stop, errors, status))
        self._proc.start()
        if not ready.wait(timeout_s):
            self.stop()
            raise RuntimeError(f"{self.what} did not start")
        if status.value != 1:
            try:
                err = errors.get(timeout=5.0)
            except queue.Empty:
                err = "unknown error"
            self.stop()
            raise RuntimeError(f"{self.what} could not listen: {err}")

    def apply_writes(self, V: bytearray, hold_start: int) -> int:
        """Apply the writes the server validated and queued, ``(register, [words])``, to the
        holding registers in V memory (register k = VW(hold_start + 2k), big-endian as the S7):
        called before a scan. Returns how many writes were applied."""
        n = 0
        while True:
            try:
                address, values = self.writes.get_nowait()
            except (queue.Empty, OSError, ValueError):
                return n
            for k, v in enumerate(values):
                a = hold_start + 2 * (address + k)
                V[a] = (v >> 8) & 0xFF
                V[a + 1] = v & 0xFF
            n += 1

    def stop(self) -> None:
        self._stop.set()
        if self._proc is not None:
            self._proc.join(10.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(5.0)
            self._proc = None
