"""A server in a process of its own (the Modbus TCP server, the web monitor): started with the
``spawn`` method, waited for until it listens or has said why it cannot, and stopped. The
server's entry point is called as ``target(*args, ready, stop, errors, status)``: it sets
``status.value`` to 1 once listening (2 when it cannot, with the reason put on ``errors``),
then ``ready``, and returns when ``stop`` is set."""

from __future__ import annotations

import multiprocessing as mp
import queue
import struct
from multiprocessing import shared_memory

__all__ = ["ServerProcess", "SharedImageDriver", "WriteQueue", "die_with_parent",
           "serve_promptly",
           "begin_write", "end_write", "consistent", "read_consistent", "report",
           "load_word", "store_word", "load_words", "published"]


# A shared block between the scan (its only writer) and a server process: its first two u64
# are a sequence, odd while the scan writes, and the count of writes the scan has applied.
#
# The u64 words that one process writes while another reads them (the sequence, the
# counters) are read and written whole, as one machine word: struct's "<Q" packs and unpacks
# them byte by byte, and a reader in another process saw 0 in 264181 of 12.2 million reads
# of a word being counted up (session 15; a Modbus read was answered 06, busy, as if no scan
# had published, once in some 100000 requests). A memoryview cast to "Q" moves the word in
# one aligned 8-byte access (0 of 17.2 million reads).

def load_word(buf, index: int) -> int:
    """The u64 word ``index`` of a shared block, read whole."""
    return buf[8 * index:8 * index + 8].cast("Q")[0]


def store_word(buf, index: int, value: int) -> None:
    """Write the u64 word ``index`` of a shared block whole."""
    buf[8 * index:8 * index + 8].cast("Q")[0] = value


def load_words(buf, n: int) -> tuple[int, ...]:
    """The first ``n`` u64 words of a shared block, each read whole (not all at one instant:
    what must be read together is read under the sequence, :func:`consistent`)."""
    return tuple(buf[:8 * n].cast("Q"))


def published(buf) -> bool:
    """A scan has published the image: the sequence counts two a publication, from the one
    the driver makes when it opens the block (a server answers busy until then)."""
    return load_word(buf, 0) >= 4


def begin_write(buf, applied: int) -> int:
    """The writer's half of the sequence lock: mark the block being written (and the writes
    applied); returns the sequence to give :func:`end_write`."""
    seq = load_word(buf, 0)
    store_word(buf, 0, seq + 1)
    store_word(buf, 1, applied)
    return seq


def end_write(buf, seq: int) -> None:
    store_word(buf, 0, seq + 2)


def consistent(buf, read):
    """The reader's half: ``read()`` of one complete snapshot (retried while the scan writes)."""
    while True:
        s1 = load_word(buf, 0)
        if s1 & 1:
            continue
        value = read()
        if load_word(buf, 0) == s1:
            return value


def read_consistent(buf, offset: int, n: int) -> tuple[int, bytes]:
    """(applied, the n bytes at offset) of one complete snapshot."""
    return consistent(buf, lambda: (load_word(buf, 1), bytes(buf[offset:offset + n])))


def report(ready, status, errors=None, exc: BaseException | None = None) -> None:
    """A server process's word to its parent: listening, or (with ``exc``) why it cannot."""
    if exc is not None:
        errors.put(str(exc) or type(exc).__name__)
        status.value = 2
    else:
        status.value = 1
    ready.set()


async def listen_and_report(start, ready, status, errors) -> bool:
    """In a server process's asyncio loop: await ``start`` (the server's listen), then tell the
    parent it listens, or why it cannot (``report``); False when it could not start."""
    try:
        await start
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        report(ready, status, errors, exc)
        return False
    report(ready, status)
    return True


SERVER_PRIORITY = 40     # SCHED_FIFO: below the scan thread's 50, above ordinary processes


def serve_promptly() -> bool:
    """In a server process: SCHED_FIFO ``SERVER_PRIORITY`` where the OS permits it (as root),
    so that a request is served when it comes, below the scan and above ordinary processes.
    True if it was granted."""
    import os
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(SERVER_PRIORITY))
        return True
    except (OSError, AttributeError):
        return False


def die_with_parent() -> None:
    """In a server process: end when the soft-PLC that started it dies, however it dies (a
    SIGKILL leaves no chance to set the stop event): Linux's parent-death signal, and a thread
    that watches the parent's pid where that is not available."""
    import os
    import signal
    import threading
    parent = os.getppid()
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, signal.SIGTERM, 0, 0, 0) == 0:   # PR_SET_PDEATHSIG
            if os.getppid() != parent:                     # it died before the call
                os._exit(0)
            return
    except (OSError, AttributeError):
        pass

    def watch():
        import time
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


class WriteQueue:
    """The queue of validated writes from a server process to the scan, with a count of the
    writes put on it in shared memory: the scan looks at the count, a word, and touches the
    queue (a lock and a pipe) only when a write is waiting."""

    def __init__(self, ctx) -> None:
        self.q = ctx.Queue()
        self.posted = ctx.Value("Q", 0, lock=False)

    def put(self, item) -> None:
        self.q.put(item)
        self.posted.value += 1    # (one writer: the server process)

    def get_nowait(self):
        return self.q.get_nowait()


def _os_reason(address: tuple | None, err) -> str:
    """``err``, or where the server's library gave a vague one (pymodbus: "Could not start
    listen, please check address.") the OS's own reason ``address`` cannot be bound."""
    from host.net import bind_refusal
    text = str(err)
    why = bind_refusal(*address) if address is not None else None
    return text if why is None or why in text else why


class ServerProcess:
    """One server process. ``writes`` is a queue the server may put into (validated writes for
    the scan); ``what`` names the server in the errors (``"Modbus TCP server on HOST:PORT"``)."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._ctx = mp.get_context("spawn")
        self.writes = WriteQueue(self._ctx)
        self._taken = 0
        self._stop = self._ctx.Event()
        self._proc = None

    def start(self, target, name: str, args: tuple, timeout_s: float = 30.0,
              address: tuple | None = None) -> None:
        ready = self._ctx.Event()
        errors = self._ctx.Queue()
        status = self._ctx.Value("i", 0)
        proc = self._ctx.Process(target=target, name=name, daemon=True,
                                 args=(*args, ready, self._stop, errors, status))
        try:
            proc.start()
        except (RuntimeError, OSError) as exc:
            raise RuntimeError(f"{self.what} could not be started: {exc}") from None
        self._proc = proc
        if not ready.wait(timeout_s):
            self.stop()
            raise RuntimeError(f"{self.what} did not start")
        if status.value != 1:
            try:
                err = errors.get(timeout=5.0)
            except queue.Empty:
                err = "unknown error"
            self.stop()
            raise RuntimeError(f"{self.what} could not listen: {_os_reason(address, err)}")

    def apply_writes(self, V: bytearray, hold_start: int) -> int:
        """Apply the writes the server validated and queued, ``(register, [words])``, to the
        holding registers in V memory (register k = VW(hold_start + 2k), big-endian as the S7):
        called before a scan. Returns how many writes were applied."""
        n = 0
        while self.writes.posted.value != self._taken:
            try:
                address, values = self.writes.get_nowait()
            except queue.Empty:
                return n           # put, not through the pipe yet: the next scan takes it
            except (OSError, ValueError):
                return n
            self._taken += 1
            for k, v in enumerate(values):
                a = hold_start + 2 * (address + k)
                V[a] = (v >> 8) & 0xFF
                V[a + 1] = v & 0xFF
            n += 1
        return n

    def exitcode(self) -> int | None:
        """The server process's exit code once it has ended (by itself: a crash, a kill), else
        None."""
        p = self._proc
        if p is None or p.is_alive():
            return None
        return p.exitcode

    def stop(self) -> None:
        if self._proc is None or self._proc.is_alive():
            # (a server that died, killed in the middle of the event's own bookkeeping, would
            # leave set() waiting for it: a dead server needs no telling)
            self._stop.set()
        if self._proc is not None:
            self._proc.join(10.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(5.0)
            self._proc = None


class SharedImageDriver:
    """The runtime side of such a server (a runtime driver): the scan publishes the image into a
    shared-memory view that the server process reads, and applies the writes the server queued
    before each scan. A subclass sets ``hmap`` (the program's Modbus map: ``hold_start``,
    ``n_hr``) and the ``host`` and ``port`` its server listens on, calls :meth:`_start_server` from ``open`` and :meth:`_stop_server` from
    ``close``."""

    hmap = None
    _shm = _view = _server = None
    _applied = 0          # writes applied to V memory so far
    error = ""            # the server process's end, once it ended on its own
    _scans = 0
    CHECK_SCANS = 50      # how often the scan looks whether the server still runs (0.5 s)

    def _start_server(self, size: int, make_view, publish, target, name: str, what: str,
                      args: tuple) -> None:
        """A zeroed shared block of ``size`` bytes and ``make_view(block)`` over it, ``publish()``
        once, then the server ``target`` started as ``target(block name, writes, *args, ...)``;
        a server that cannot start closes the driver and raises."""
        self._shm = shared_memory.SharedMemory(create=True, size=size)
        self._shm.buf[:size] = bytes(size)
        self._view = make_view(self._shm)
        publish()
        self._server = ServerProcess(what)
        try:
            # (every such driver serves on its host and port)
            self._server.start(target, name, (self._shm.name, self._server.writes, *args),
                               address=(self.host, self.port))
        except RuntimeError:
            self.close()
            raise

    def close(self) -> None:
        self._stop_server()

    def _stop_server(self, last_look=None) -> None:
        """Stop the server, give the view to ``last_look(view)`` (what is read from it after the
        server stopped), and release the shared block."""
        if self._server is not None:
            self._server.stop()
            self._server = None
        if self._view is not None and last_look is not None:
            last_look(self._view)
        self._view = None
        if self._shm is not None:
            self._shm.close()
            self._shm.unlink()
            self._shm = None

    def read_inputs(self, image, now_ms: int) -> None:
        self._applied += self._server.apply_writes(image.V, self.hmap.hold_start)
        self._scans += 1
        if self._scans % self.CHECK_SCANS == 0 and not self.error:
            # a server process that ended on its own (killed, out of memory) serves no client
            # from then on: said, not left to pass unseen (the program runs on)
            code = self._server.exitcode()
            if code is not None:
                self.error = (f"{self._server.what} stopped (exit code {code}) at t = "
                              f"{now_ms} ms: its clients are not served until serve is "
                              f"started again")

    def _holding_registers(self, image) -> list[int]:
        """The parameter block in V memory as the holding registers (big-endian words)."""
        return list(struct.unpack_from(f">{self.hmap.n_hr}H", image.V, self.hmap.hold_start))
