"""The 10 ms data log (the paper's PLC record, sec. 2.1.2) and its replay.

:class:`LocatedLog` is the same for a PROGRAM by its declared I/O (the boom program): one column
per located input and output, named by its S7-200 SMART address, the parameter block when it
changed and the status words; replay feeds the inputs back by address and compares the
outputs and the status words.

:class:`DataLog` is a runtime driver that writes one CSV row per scan: every input the soybean
program reads (HC0, I0, AIW16, AIW18, the timed-interrupt samples, the parameter block when it
changed) and its outputs (Q0, faults, plants, record values, distances). Files start with
``#`` comment lines naming the columns' units, then a CSV header; a part is closed and the next
one opened when it reaches ``max_bytes``; every row is flushed to the OS, so a killed process
leaves a readable file.

:func:`replay` re-runs the program on the logged inputs, with the logged scan times, and reports
scan by scan whether every output matches.
"""

from __future__ import annotations

import csv
import glob
import os
import re
import time
from dataclasses import dataclass, field

from host.infile import limited_lines, not_a_file
from host.runtime import Driver, Runtime, VirtualClock
from plc.image import ProcessImage, parse_address
from plc.soybean_params import PARAM_BASE, PARAMS, ParameterError, SoybeanParams
from plc.soybean_program import SoybeanProgram

__all__ = ["DataLog", "LocatedLog", "make_log", "replay", "ReplayReport", "LogError", "COLUMNS",
           "OUTPUTS"]

COLUMNS = ("t_ms", "HC0", "I0", "AIW16", "AIW18", "isr", "params",
           "Q0", "faults", "plants", "lower_c", "upper_c", "lower_d_mm", "upper_d_mm")
OUTPUTS = ("Q0", "faults", "plants", "lower_c", "upper_c", "lower_d_mm", "upper_d_mm")
UNITS = ("t_ms: ms (logical scan time); HC0: counts (HSC0, 32-bit signed); I0: byte IB0; "
         "AIW16/AIW18: EM AE04 raw counts, 0-20 mA range (lower/upper sensor); "
         "isr: timed-interrupt samples 'HC0/AIW16/AIW18' separated by ';'; "
         "params: the V-memory parameter block VW1000.. as hex when it changed; "
         "Q0: byte QB0 (bit 0 comb open, bit 1 fault); faults: bits; plants: count; "
         "lower_c/upper_c: record value c; lower_d_mm/upper_d_mm: mm (formula (1))")
_PBYTES = 2 * len(PARAMS)


class LogError(ValueError):
    """A log that cannot be read or replayed (missing file, bad header, bad row)."""


class _PartedLog(Driver):
    """What both logs share: ``<prefix>-0000.csv``, ``<prefix>-0001.csv``, ... a part closed
    and the next opened at ``max_bytes``, each part opening with its comment lines (the
    program, the units, the parameter block at start) and the CSV header, every row flushed to
    the OS. A subclass names ``kind``, ``units`` and ``columns`` and fills ``_in`` before the
    scan; :meth:`_write` writes the row after it.

    A log that cannot be written any more (a full disk, a removed drive) stops, and the program
    runs on: a soft-PLC does not stop its machine for its log. ``error`` then says which file,
    why and from which scan on, ``lost`` counts the rows not logged; the rows written before
    stay as they are (a row the failure cut short is the last line, which replay leaves out
    and names). Only a log that cannot start at all stops the start."""

    name = "data-log"
    kind = units = ""
    columns: tuple = ()

    def __init__(self, prefix: str, program, max_bytes: int = 8 << 20) -> None:
        if max_bytes < 4096:
            raise ValueError(f"max_bytes must be at least 4096, got {max_bytes}")
        self.prefix = prefix
        self.program = program
        self.max_bytes = max_bytes
        self.part = -1
        self.files: list[str] = []
        self.rows = 0
        self._f = None
        self._writer = None
        self._params = b""
        self._in: list = []
        self.error = ""             # why the log stopped, "" while it runs
        self.lost = 0               # rows not logged since it stopped
        self.run_id = ""            # in every part's first line: the parts of one run
        self.kept: list[str] = []   # a previous log of the prefix, moved aside (its new names)

    def _next_part(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        self.part += 1
        path = f"{self.prefix}-{self.part:04d}.csv"
        d = os.path.dirname(path)
        if d:
            os.makedirs(d, exist_ok=True)
        self._f = open(path, "w", newline="")
        self._f.write(f"# fieldplc data log, {self.kind} program, 10 ms PLC record, part "
                      f"{self.part}, run {self.run_id}\n")
        self._f.write(f"# units: {self.units}\n")
        words = self.program.params.to_words()
        self._f.write("# program parameters at start: "
                      + b"".join((w & 0xFFFF).to_bytes(2, "big") for w in words).hex() + "\n")
        self._writer = csv.writer(self._f)
        self._writer.writerow(self.columns)
        self._params = b""  # every part starts with the parameter block
        self.files.append(path)

    def _keep_previous(self) -> None:
        """A log already at the prefix (the last run's) is moved aside whole, to
        ``PREFIX@YYYYmmdd-HHMMSS-NNNN.csv`` (its part 0's time), not overwritten: its part 0
        replaced by this run's and its later parts left beside it made one "log" that replay
        found different from the program in every scan after the first part."""
        folder = os.path.dirname(self.prefix) or "."
        base = os.path.basename(self.prefix)
        pat = re.compile(re.escape(base) + r"-(\d{4,})\.csv$")
        try:
            # (files only: a part made a link to /dev/null, say, is written through as before)
            names = sorted((int(m.group(1)), n) for n in os.listdir(folder)
                           if (m := pat.match(n)) and os.path.isfile(os.path.join(folder, n)))
        except OSError:
            return                      # no folder yet: nothing to keep
        if not names:
            return
        first = os.path.join(folder, names[0][1])
        stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(os.path.getmtime(first)))
        aside, k = f"{self.prefix}@{stamp}", 1
        while glob.glob(glob.escape(aside) + "-*.csv"):
            k += 1
            aside = f"{self.prefix}@{stamp}.{k}"
        for n, name in names:
            new = f"{aside}-{n:04d}.csv"
            os.rename(os.path.join(folder, name), new)
            self.kept.append(new)

    def open(self, image: ProcessImage) -> None:
        if self._f is None and not self.error:
            try:
                self._keep_previous()
                self.run_id = (time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()) + "/" +
                               os.urandom(4).hex())
                self._next_part()
            except OSError as exc:
                raise RuntimeError(f"data log: cannot write {self.prefix}-"
                                   f"{max(self.part, 0):04d}.csv: {exc.strerror or exc}") from None

    def _write(self, row: list) -> None:
        if self.error:
            self.lost += 1
            return
        try:
            self._writer.writerow(row)
            self._f.flush()
        except OSError as exc:
            self._stop(exc, row[0])
            self.lost += 1
            return
        self.rows += 1
        if self._f.tell() >= self.max_bytes:
            try:
                self._next_part()
            except OSError as exc:
                self._stop(exc, row[0])         # (this row is in the part before)

    def _stop(self, exc: OSError, t_ms) -> None:
        """The log cannot be written: say so, release the file, log nothing more."""
        path = f"{self.prefix}-{self.part:04d}.csv"
        self.error = (f"cannot write {path}: {exc.strerror or exc}; the log stopped at "
                      f"t = {t_ms} ms ({self.rows} rows logged)")
        if self._f is not None:
            try:
                self._f.close()             # (flushes what it can: a row cut short at most)
            except OSError:
                pass
            self._f = None

    def close(self) -> None:
        if self._f is not None:
            f, self._f = self._f, None
            try:
                f.close()
            except OSError as exc:
                self.error = self.error or f"cannot write {self.files[-1]}: " \
                                           f"{exc.strerror or exc} (at the end)"

    def summary(self) -> dict:
        """The log's files and, once it stopped, why and how many rows it did not log; the
        previous log of the prefix, moved aside at the start."""
        return {"log": list(self.files),
                **({"log_previous_kept": list(self.kept)} if self.kept else {}),
                **({"log_error": self.error, "log_rows_lost": self.lost} if self.error else {})}


class DataLog(_PartedLog):
    """Writes ``<prefix>-0000.csv``, ``<prefix>-0001.csv``, ... ; ``program`` is the soybean
    program whose state (c, distances, plants) is logged beside the image."""

    kind, units, columns = "soybean", UNITS, COLUMNS

    def __init__(self, prefix: str, program: SoybeanProgram, max_bytes: int = 8 << 20) -> None:
        super().__init__(prefix, program, max_bytes)
        self._isr: list[str] = []

    def read_interrupt_inputs(self, image: ProcessImage, t_ms: int) -> None:
        self._isr.append(f"{image.HC[0]}/{image.AIW[8]}/{image.AIW[9]}")

    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        block = bytes(image.V[PARAM_BASE:PARAM_BASE + _PBYTES])
        params = block.hex() if block != self._params else ""
        self._params = block
        self._in = [now_ms, image.HC[0], image.I[0], image.AIW[8], image.AIW[9],
                    ";".join(self._isr), params]
        self._isr = []

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        p = self.program
        self._write(self._in + [image.Q[0], p.faults, p.classifier.plants, p.lower.c,
                                p.upper.c, f"{p.lower.d_prev:.3f}", f"{p.upper.d_prev:.3f}"])


LOCATED_UNITS = ("t_ms: ms (logical scan time); every other column is the S7-200 SMART address "
                 "it names, as the image holds it (HC: counts, VW: signed word, VB: byte, bits "
                 "0/1); params: the parameter block as hex when it changed; status: the status "
                 "words as hex")


class LocatedLog(_PartedLog):
    """The data log of a PROGRAM by its declared I/O (``LOCATED``): every scan's located
    inputs (after every other driver has written them: put it last), the parameter block as
    hex when it changed, the located outputs and the status words as hex. Files, parts and
    flushing as :class:`DataLog`; the first line names the program (``replay`` reads it)."""

    units = LOCATED_UNITS

    def __init__(self, prefix: str, program, max_bytes: int = 8 << 20) -> None:
        cls = getattr(program, "_cls", type(program))     # the ST engine names its class
        if cls.__name__ not in _LOCATED_PROGRAMS:
            raise ValueError(f"no located data log for {cls.__name__}")
        super().__init__(prefix, program, max_bytes)
        self.kind = _LOCATED_PROGRAMS[cls.__name__]
        self.layout = _layout(cls)
        self.columns = self.layout.columns

    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        lay = self.layout
        block = bytes(image.V[lay.p0:lay.p1])
        params = block.hex() if block != self._params else ""
        self._params = block
        self._in = [now_ms, *(int(image.read(a, signed=w)) for a, w in lay.signed), params]

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        self._write(self._in + [int(image.read(a)) for a in self.layout.outs] +
                    [self.layout.status(image)])


_LOCATED_PROGRAMS = {"BoomProgram": "boom"}


@dataclass(frozen=True)
class _Layout:
    """Where a PROGRAM's located log columns live: its inputs and outputs by S7 address (in
    declaration order; words read signed, as the program reads them), its parameter block and
    its status words in V memory."""
    ins: tuple
    outs: tuple
    signed: tuple           # (address, read signed) of every input
    p0: int
    p1: int
    s0: int
    s1: int

    @property
    def columns(self) -> tuple:
        return ("t_ms", *self.ins, "params", *self.outs, "status")

    def status(self, image: ProcessImage) -> str:
        return bytes(image.V[self.s0:self.s1]).hex()


def _layout(cls) -> _Layout:
    ins = tuple(s7 for _iec, _t, s7, d in cls.LOCATED.values() if d == "in")
    outs = tuple(s7 for _iec, _t, s7, d in cls.LOCATED.values() if d == "out")
    block = cls.PARAMS_BLOCK
    s0 = cls.STATUS_BASE
    return _Layout(ins, outs, tuple((a, parse_address(a).width in ("W", "D")) for a in ins),
                   block.BASE, block.BASE + 2 * len(block.TABLE),
                   s0, s0 + 2 * cls.VAR[cls.STATUS_VAR].size)


def make_log(prefix: str, program):
    """The data log for ``program`` (Python or ST engine): the soybean program's own, or the
    located one."""
    if getattr(program, "_cls", type(program)) is SoybeanProgram:
        return DataLog(prefix, program)
    return LocatedLog(prefix, program)


# -- replay ----------------------------------------------------------------------------------------

@dataclass
class ReplayReport:
    files: list[str]
    scans: int
    mismatches: int
    first_mismatch: dict | None
    # the last lines cut short (a process killed mid-write), not replayed: file and line
    cut_short: list = field(default_factory=list)

    def as_json(self) -> dict:
        return {"files": self.files, "scans": self.scans, "mismatches": self.mismatches,
                "match": self.mismatches == 0, "first_mismatch": self.first_mismatch,
                "cut_short": self.cut_short}


_START = "# program parameters at start: "


def _start_params(path: str) -> list[int]:
    text = None
    try:
        with _open_log(path) as f:
            for _, ln in _text_lines(path, f):
                if not ln.startswith("#"):
                    break
                if ln.startswith(_START):
                    text = ln[len(_START):].strip()
                    break
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror}") from None
    if text is None:
        raise LogError(f"{path}: not a fieldplc data log (no '{_START.strip('# ')}' line)")
    try:
        raw = bytes.fromhex(text)
    except ValueError:
        raise LogError(f"{path}: the '{_START.strip('# ')}' line is not hex") from None
    return [int.from_bytes(raw[2 * i:2 * i + 2], "big", signed=True)
            for i in range(len(raw) // 2)]


_INT_COLUMNS = ("t_ms", "HC0", "I0", "AIW16", "AIW18")


_INT = re.compile(r"-?[0-9]+")


def _int(where: str, column: str, text: str) -> int:
    """A column's integer as the logger writes it (ASCII digits, a minus at most), or a
    LogError naming it: int() alone takes " 12", "1_000" and other digits, and a check by
    isdigit() passed "--5" and "²" (an error that named no column)."""
    if not _INT.fullmatch(text):
        raise LogError(f"{where}: column {column} = {text!r} is not an integer")
    return int(text)


def _inputs(where: str, row: dict) -> tuple:
    """A row's inputs as the program reads them: (t_ms, HC0, I0, AIW16, AIW18, the interrupt
    samples [(HC0, AIW16, AIW18), ...], the parameter block's bytes or None), or a LogError
    naming the column that is not what the logger writes."""
    ints = [_int(where, c, row[c]) for c in _INT_COLUMNS]
    isr = []
    for part in row["isr"].split(";"):
        if not part:
            continue
        xs = part.split("/")
        if len(xs) != 3 or not all(_INT.fullmatch(x) for x in xs):
            raise LogError(f"{where}: column isr: {part!r} is not a sample HC0/AIW16/AIW18")
        isr.append(tuple(int(x) for x in xs))
    return (*ints, isr, _block_bytes(where, row["params"], _PBYTES))


def _block_bytes(where: str, text: str, nbytes: int) -> bytes | None:
    """A row's ``params`` column: the block's ``nbytes`` bytes, None when empty (unchanged),
    or a LogError naming it."""
    if not text:
        return None
    try:
        block = bytes.fromhex(text)
    except ValueError:
        block = b""
    if len(block) != nbytes:
        raise LogError(f"{where}: column params is not the parameter block as {2 * nbytes} hex "
                       f"digits")
    return block


def _rows(paths: list[str], cut: list | None = None):
    """(path, line number, row, its inputs: :func:`_inputs`) of every data row of a soybean
    log (:func:`_csv_rows`)."""
    for path, no, r in _csv_rows(paths, COLUMNS, cut):
        yield path, no, r, _inputs(f"{path} line {no}", r)


def _csv_rows(paths: list[str], columns: tuple, cut: list | None = None):
    """(path, line number, row as a dict) of every data row. A row cut short is allowed only
    as the last line of a file (a process killed mid-write), not replayed, and named in
    ``cut``; anywhere else it is a LogError with the line, as is a header that is not
    ``columns``."""
    for path in paths:
        f = _open_log(path)
        with f:
            header = None
            short = None                # (line number, fields) of a row cut short
            for no, ln in _text_lines(path, f):
                if ln.startswith("#"):
                    continue
                if header is None:
                    header = _fields(path, no, ln)
                    if tuple(header) != columns:
                        raise LogError(f"{path}: not a fieldplc data log (header {header})")
                    continue
                if not ln.strip():
                    continue
                if short is not None:
                    raise LogError(f"{path} line {short[0]}: a row cut short ({short[1]} of "
                                   f"{len(columns)} fields) with rows after it: the log is "
                                   f"damaged there")
                row = _fields(path, no, ln)
                if len(row) != len(columns) or not ln.endswith("\n"):
                    short = (no, len(row))
                    continue
                yield path, no, dict(zip(columns, row))
            if header is None:
                raise LogError(f"{path}: not a fieldplc data log (no header)")
            if short is not None and cut is not None:
                cut.append({"file": path, "line": short[0]})


def _fields(path: str, no: int, line: str) -> list[str]:
    """A line's CSV fields, or a LogError naming it (a carriage return or a NUL inside a
    field: the log is damaged there)."""
    try:
        return next(csv.reader([line]), [])
    except csv.Error as exc:
        raise LogError(f"{path} line {no}: not a CSV row ({exc}): the log is damaged "
                       f"there") from None


#: no line the logger writes comes near this (a row is some hundred bytes): a longer one is
#: not a data log (/dev/zero, a binary file without line ends)
MAX_LINE = 1 << 20


def _open_log(path: str):
    """``path`` opened in binary, or a LogError naming it (a device, a folder, the OS's
    reason)."""
    why = not_a_file(path)
    if why:
        raise LogError(f"{path}: {why}")
    try:
        return open(path, "rb")
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror}") from None


def _text_lines(path: str, f):
    """(line number, line) of a file opened in binary, each line decoded as UTF-8 (line ends
    kept, as ``newline=""`` keeps them); a line that is not UTF-8, or longer than
    ``MAX_LINE``, is a LogError naming it."""
    for no, raw in limited_lines(f, path, MAX_LINE, "a fieldplc data log", LogError):
        try:
            yield no, raw.decode("utf-8")
        except UnicodeDecodeError:
            raise LogError(f"{path} line {no}: not UTF-8 text (a binary file, or the log is "
                           f"damaged there)") from None


class _Feed(Driver):
    name = "replay-feed"

    def __init__(self) -> None:
        self.inputs: tuple = ()         # the row's, as _inputs gives them
        self.isr: list[tuple[int, int, int]] = []
        self.isr_used = 0

    def read_interrupt_inputs(self, image, t_ms) -> None:
        if self.isr_used < len(self.isr):
            hc, lo, up = self.isr[self.isr_used]
            image.HC[0], image.AIW[8], image.AIW[9] = hc, lo, up
        self.isr_used += 1

    def read_inputs(self, image, now_ms) -> None:
        _, image.HC[0], image.I[0], image.AIW[8], image.AIW[9], _, params = self.inputs
        if params is not None:
            image.V[PARAM_BASE:PARAM_BASE + _PBYTES] = params


def replay(paths: list[str], engine: str = "python") -> ReplayReport:
    """Re-run the program the log names (soybean or boom) on the logged inputs and compare
    every logged output (``engine="st"``: its generated ST)."""
    files: list[str] = []
    for p in paths:
        found = sorted(glob.glob(p)) if any(c in p for c in "*?[") else [p]
        if not found:
            raise LogError(f"no log file matches {p}")
        files += found
    _one_log(files)
    kind = _program_of(files[0])
    if kind != "soybean":
        return _replay_located(files, kind, engine)
    feed = _Feed()
    words = _start_params(files[0])
    try:
        params = SoybeanParams.from_words(words)
    except ParameterError as exc:
        raise LogError(f"{files[0]}: bad start parameters: {exc}") from None
    from host.st.engine import make_program
    program = make_program(SoybeanProgram(params), engine)
    rt = Runtime(program, [feed], clock=VirtualClock(), keep_samples=False)
    tally = _Tally()
    cut: list = []
    for path, n, r, inputs in _rows(files, cut):
        feed.inputs = inputs
        feed.isr = inputs[5]
        feed.isr_used = 0
        try:
            rt.scan_at(inputs[0])
        except ValueError as exc:
            raise LogError(f"{path} line {n}: {exc}") from None
        got = {"Q0": str(rt.image.Q[0]), "faults": str(program.faults),
               "plants": str(program.classifier.plants), "lower_c": str(program.lower.c),
               "upper_c": str(program.upper.c), "lower_d_mm": f"{program.lower.d_prev:.3f}",
               "upper_d_mm": f"{program.upper.d_prev:.3f}"}
        bad = {k: (r[k], got[k]) for k in OUTPUTS if r[k] != got[k]}
        if feed.isr_used != len(feed.isr):
            bad["isr"] = (len(feed.isr), feed.isr_used)
        tally.add(path, n, inputs[0], bad)
    rt.close()
    return tally.report(files, cut)


class _Tally:
    """The scans replayed, those whose outputs differed, and the first difference."""

    def __init__(self) -> None:
        self.scans = self.mismatches = 0
        self.first: dict | None = None

    def add(self, path: str, line: int, t_ms: int, bad: dict) -> None:
        """One scan; ``bad``: column -> (logged, replayed) of every output that differed."""
        self.scans += 1
        if bad:
            self.mismatches += 1
            if self.first is None:
                self.first = {"file": path, "line": line, "t_ms": t_ms,
                              "differs": {k: {"logged": a, "replayed": b}
                                          for k, (a, b) in bad.items()}}

    def report(self, files: list[str], cut: list) -> ReplayReport:
        if self.scans == 0:
            raise LogError("the log has no rows")
        return ReplayReport(files, self.scans, self.mismatches, self.first, cut)


_PART = re.compile(r"# fieldplc data log, .*, part (\d+)(?:, run (\S+))?\s*$")


def _one_log(files: list[str]) -> None:
    """The files are the parts of one run, from part 0 in order (their first lines say which
    part of which run), or a LogError naming the file that is not: a log starts at part 0 (the
    program's state before), and a part of another run replayed after this one's differs from
    the program in every scan. Logs without part numbers (none are written now) pass."""
    run0 = None
    for k, path in enumerate(files):
        m = _PART.match(_first_line(path))
        if m is None:
            return
        part, run = int(m.group(1)), m.group(2)
        if k == 0:
            run0 = run
        if part != k:
            raise LogError(f"{path} is part {part} of its log, where part {k} belongs: a "
                           f"replay takes a log's parts from part 0, in order" if k else
                           f"{path} is part {part} of its log: a replay starts at part 0 "
                           f"(the program's state before part {part} is in the parts before)")
        if run != run0 and run is not None and run0 is not None:
            raise LogError(f"{path} is part {part} of run {run}, not of run {run0} like "
                           f"{files[0]}: the files are not one log")


def _first_line(path: str) -> str:
    """A log's first line ("" for an empty file), or a LogError naming it."""
    try:
        with _open_log(path) as f:
            return next(_text_lines(path, f), (0, ""))[1]
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror}") from None


def _program_of(path: str) -> str:
    """The program a log's first line names ("soybean" when it names none: the logs before
    the boom had one)."""
    first = _first_line(path)
    for kind in _LOCATED_PROGRAMS.values():
        if first.startswith(f"# fieldplc data log, {kind} program"):
            return kind
    return "soybean"


class _LocatedFeed(Driver):
    name = "replay-feed"

    def __init__(self, ins, p0: int) -> None:
        self.ins, self.p0 = ins, p0
        self.values: list[int] = []
        self.params: bytes | None = None

    def read_inputs(self, image, now_ms) -> None:
        for a, v in zip(self.ins, self.values):
            image.write(a, v)
        if self.params is not None:
            image.V[self.p0:self.p0 + len(self.params)] = self.params


def _replay_located(files: list[str], kind: str, engine: str) -> ReplayReport:
    from host.st.engine import make_program
    from plc.boom_program import BoomProgram

    cls = {"boom": BoomProgram}[kind]
    try:
        params = cls.PARAMS_BLOCK.from_words(_start_params(files[0]))
    except ParameterError as exc:
        raise LogError(f"{files[0]}: bad start parameters: {exc}") from None
    program = make_program(cls(params), engine)
    lay = _layout(cls)
    feed = _LocatedFeed(lay.ins, lay.p0)
    rt = Runtime(program, [feed], clock=VirtualClock(), keep_samples=False)
    tally = _Tally()
    cut: list = []
    for path, n, r in _csv_rows(files, lay.columns, cut):
        where = f"{path} line {n}"
        t = _int(where, "t_ms", r["t_ms"])
        feed.values = [_int(where, a, r[a]) for a in lay.ins]
        feed.params = _block_bytes(where, r["params"], lay.p1 - lay.p0)
        try:
            rt.scan_at(t)
        except ValueError as exc:
            raise LogError(f"{where}: {exc}") from None
        got = {a: str(int(rt.image.read(a))) for a in lay.outs}
        got["status"] = lay.status(rt.image)
        tally.add(path, n, t, {k: (r[k], v) for k, v in got.items() if r[k] != v})
    rt.close()
    return tally.report(files, cut)
