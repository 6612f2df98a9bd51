"""RETAIN, as a PLC keeps it (``serve --retain FILE``, on by default; ``--cold-start``).

What a program of plc/ declares RETAIN (its ``RETAIN`` and its FB instances' ``RETAIN``: the
parameter block and the counters an operator keeps) survives a restart of the soft-PLC, as the
S7-200 SMART's retentive ranges survive a power cycle:

* the parameter block in force (``pb``, which the first scan publishes to V memory, the
  retentive range) and the counters, the program's variables (``classifier.plants`` ...);
* a thread of its own writes the file whenever one of them changed, atomically (a temporary file
  beside it, fsync, rename, fsync of the folder): a reader finds the old file or the new one,
  never a torn one, whenever the process dies;
* before the first scan :meth:`RetainStore.restore` puts them back and says what it restored, or
  why it did not (no file yet, a corrupt file, a file of another program or layout: then the
  program starts cold, with its defaults, and the file is left as it was until the first save);
* ``--cold-start`` starts from the defaults, as a CPU's memory reset does, and overwrites the
  file with them.

The layout is a digest of the program's name, its parameter table (names, ranges, defaults) and
the retained variables: a file written by another version of the program is not applied.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading

from host.infile import MiB, not_a_file, read_limited
from plc.decl import INT

__all__ = ["RetainStore", "retained_names"]

FORMAT = 1
#: a retain file is a parameter block and a few counters (some hundred bytes)
MAX_RETAIN_BYTES = 16 * MiB


def retained_names(program) -> list[str]:
    """The program's retained variables as dotted paths (``fault_events``,
    ``classifier.plants`` ...), the parameter blocks (kept in V memory) left out."""
    from plc import decl
    cls = getattr(program, "_cls", type(program))
    out = [n for n in cls.__dict__.get("RETAIN", ()) if n not in ("vw", "pb")]
    for name, (_sec, t) in decl.declared(cls).items():
        if isinstance(t, type) and "RETAIN" in t.__dict__:
            out += [f"{name}.{m}" for m in t.__dict__["RETAIN"]]
    return out


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _declared_type(program, path: str):
    """The IEC type ``path`` (``classifier.plants``) is declared with in ``program``'s class
    (an FB instance's by its declared FB class: the ST engine's instances are its own)."""
    from plc import decl
    t = getattr(program, "_cls", type(program))
    for part in path.split("."):
        t = decl.declared(t)[part][1]
    return t


def _get(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _set(obj, path: str, value) -> None:
    parts = path.split(".")
    for part in parts[:-1]:
        obj = getattr(obj, part)
    setattr(obj, parts[-1], value)


class RetainStore:
    """The retentive data of ``program`` in ``path`` (a runtime driver: it saves at the end of
    a scan when something retained changed)."""

    name = "retain"

    def __init__(self, path: str, hmap, cold: bool = False, log=None, program=None) -> None:
        self.path = path
        self.hmap = hmap              # host.modbus_map.HoldingMap: the block's table
        self.cold = cold
        self.log = log
        self.message = ""
        self.program = None
        if program is not None:
            self.attach(program)
        self.saves = 0
        self.errors = 0
        self.last_error = ""
        self.error = ""               # the last save's error, "" once a save succeeds again
        self._last = None
        self._pending = None
        self._cond = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None

    def attach(self, program) -> None:
        """The program whose retentive data this is (before the runtime opens)."""
        self.program = program
        self._key = None
        self._v_block = (self.hmap.hold_start + 2 * self.hmap.param_regs.start,
                         2 * len(self.hmap.param_regs))
        self.names = retained_names(program)
        self._types = {n: _declared_type(program, n) for n in self.names}
        self.layout = self._layout()

    def _layout(self) -> str:
        cls = getattr(self.program, "_cls", type(self.program))
        table = [(p.name, p.lo, p.hi, p.default) for p in self.hmap.block.TABLE]
        text = json.dumps([cls.__name__, table, self.names, self.hmap.hold_start])
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # -- the state -----------------------------------------------------------------------------
    def _block(self) -> list[int]:
        pb = self.program.pb              # the block in force (RETAIN pb)
        return [int(getattr(pb, p.name)) for p in self.hmap.block.TABLE]

    def snapshot(self, image) -> dict:
        return {"params": self._block(),
                "counters": {n: int(_get(self.program, n)) for n in self.names}}

    # -- restore -------------------------------------------------------------------------------
    def read(self) -> tuple[dict | None, str]:
        """(the stored state, or None, and what happened)."""
        if not os.path.exists(self.path):
            return None, f"retain: {self.path} does not exist yet: cold start"
        try:
            data = read_limited(self.path, MAX_RETAIN_BYTES, "a retain file", OSError)
            doc = json.loads(data.decode("utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            return None, f"retain: {self.path} is corrupt ({exc}): cold start"
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            return None, f"retain: {self.path} is not a retain file of this format: cold start"
        if doc.get("layout") != self.layout:
            return None, (f"retain: {self.path} is from another program or layout "
                          f"({doc.get('program')}, layout {doc.get('layout')}; this one "
                          f"{self.layout}): cold start")
        params, counters = doc.get("params"), doc.get("counters")
        if not isinstance(params, list) or len(params) != len(self.hmap.param_regs) or \
                not isinstance(counters, dict) or set(counters) != set(self.names):
            return None, f"retain: {self.path} is incomplete: cold start"
        # every value an integer its variable can hold (a damaged file's "abc", 1e999, 1.5,
        # null or 2**70 ended serve's start in a traceback, or put into an INT what it cannot
        # hold)
        for k, w in enumerate(params):
            if not _is_int(w) or not INT.lo <= w <= INT.hi:
                return None, (f"retain: {self.path}: parameter word {k} = {w!r} is no value "
                              f"of an INT: cold start")
        for n, v in counters.items():
            t = self._types[n]
            if not _is_int(v) or not t.lo <= v <= t.hi:
                return None, (f"retain: {self.path}: {n} = {v!r} is no value of its type "
                              f"{t.name}: cold start")
        try:
            self.hmap.block.from_words(params)
        except (ValueError, TypeError) as exc:
            return None, f"retain: {self.path} holds a parameter block the program refuses " \
                         f"({exc}): cold start"
        return doc, ""

    def restore(self, image) -> str:
        """Before the first scan: the retained state into V memory and the program; the line
        to log."""
        doc, why = self.read()
        if doc is None:
            return why
        # the block in force and its V-memory copy: the first scan (SM0.1) publishes and
        # applies it, as a CPU's retentive V range after a restart
        for var in ("pb", "vw"):
            blk = getattr(self.program, var)
            for p, w in zip(self.hmap.block.TABLE, doc["params"]):
                setattr(blk, p.name, int(w))
        for n, v in doc["counters"].items():
            _set(self.program, n, int(v))
        self._last = self.snapshot(image)
        counts = ", ".join(f"{n} {v}" for n, v in doc["counters"].items())
        return (f"retain: restored the parameter block ({len(doc['params'])} words) and "
                f"{counts} from {self.path}")

    def cold_start(self, image) -> str:
        self._last = self.snapshot(image)
        self._write(self._last)
        return f"retain: cold start (--cold-start): {self.path} reset to the defaults"

    def summary(self) -> dict:
        return {"file": self.path, "restored": self.message.startswith("retain: restored"),
                "message": self.message, "saves": self.saves, "errors": self.errors,
                **({"last_error": self.last_error} if self.last_error else {})}

    # -- save ----------------------------------------------------------------------------------
    def _write(self, state: dict) -> None:
        cls = getattr(self.program, "_cls", type(self.program))
        doc = {"format": FORMAT, "program": cls.__name__,
               "layout": self.layout, **state}
        folder = os.path.dirname(os.path.abspath(self.path))
        tmp = f"{self.path}.tmp{os.getpid()}"
        try:
            # (inside the try: a folder that cannot be made is a failed save, not the end of
            # the writer thread and of every save after it)
            os.makedirs(folder, exist_ok=True)
            why = not_a_file(self.path)
            if why:
                # the rename would put the file in the device's place (as root: /dev/null)
                raise OSError(f"{why}: not replaced")
            with open(tmp, "wb") as f:
                f.write(json.dumps(doc).encode("utf-8"))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
            try:
                fd = os.open(folder, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            except OSError:
                pass
            self.saves += 1
            self.error = ""
        except OSError as exc:
            self.errors += 1
            self.last_error = self.error = f"cannot write {self.path}: {exc.strerror or exc}"
            try:
                os.unlink(tmp)
            except OSError:
                pass

    def _writer(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                state, self._pending = self._pending, None
                stop = self._stop
            if state is not None:
                self._write(state)
            if stop:
                return

    # -- runtime driver ------------------------------------------------------------------------
    def open(self, image) -> None:
        if self.program is None:
            raise RuntimeError("retain: no program attached")
        if not self.message:       # once, before the first scan (a runtime may reopen)
            self.message = self.cold_start(image) if self.cold else self.restore(image)
            if self.log is not None:
                self.log(self.message)
        if self._last is None:
            self._last = self.snapshot(image)
        self._stop = False
        self._thread = threading.Thread(target=self._writer, name="retain", daemon=True)
        self._thread.start()

    def read_inputs(self, image, now_ms: int) -> None:
        pass

    def write_outputs(self, image, now_ms: int) -> None:
        # the scan's cheap look: the block as the scan left it in V memory (the block in
        # force, which the program publishes every scan) and the counters
        b, n = self._v_block
        key = (image.V[b:b + n], [_get(self.program, name) for name in self.names])
        if key == self._key:
            return
        self._key = key
        state = self.snapshot(image)
        if state != self._last:
            self._last = state
            with self._cond:
                self._pending = state
                self._cond.notify()

    def close(self) -> None:
        if self._thread is None:
            return
        with self._cond:
            self._stop = True
            self._cond.notify()
        self._thread.join(10.0)
        self._thread = None
