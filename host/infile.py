"""Reading the files a user names, bounded.

A path a user gives (an image, a calibration CSV, a remote-I/O file, a RETAIN file, a data log)
may name something that is not a file: ``/dev/zero`` or a terminal never ends, a pipe may not,
and a file may be far larger than anything of its kind. Read whole, each of these grew the
process by a gigabyte a second until the machine ran out of memory. Here a device is refused by
name, and a file or pipe is read up to a limit of its kind, past which it is refused by name:
the caller's error class carries the message, so every command says it in its own words.
"""

from __future__ import annotations

import os
import stat
from typing import BinaryIO, Iterator

__all__ = ["MiB", "not_a_file", "read_limited", "limited_lines"]

MiB = 1 << 20


def not_a_file(path: str | os.PathLike) -> str | None:
    """Why ``path`` is no file to read or replace (a device, a socket), or None: a regular
    file, a pipe, or nothing there yet. Symbolic links are followed."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None                 # absent or unreadable: the caller's open says which
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device, not a file"
    if stat.S_ISSOCK(mode):
        return "a socket, not a file"
    return None


def read_limited(path: str | os.PathLike, limit: int, what: str,
                 error: type[Exception] = ValueError) -> bytes:
    """The bytes of ``path``, or ``error`` naming it: a device, a folder, a file that cannot be
    read (the OS's reason), or more than ``limit`` bytes ("larger than N MiB: no WHAT")."""
    why = not_a_file(path)
    if why:
        raise error(f"{path}: {why}")
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except IsADirectoryError:
        raise error(f"{path}: a folder, not {what}") from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(data) > limit:
        raise error(f"{path}: larger than {_size(limit)}: not {what}")
    return data


def limited_lines(f: BinaryIO, path: str | os.PathLike, max_line: int, what: str,
                  error: type[Exception] = ValueError) -> Iterator[tuple[int, bytes]]:
    """(line number, line with its end) of a file opened in binary, each line at most
    ``max_line`` bytes, or ``error`` naming the line that is longer."""
    no = 0
    while True:
        raw = f.readline(max_line + 1)
        if not raw:
            return
        no += 1
        if len(raw) > max_line:
            raise error(f"{path} line {no}: longer than {_size(max_line)}: not {what}")
        yield no, raw


def _size(n: int) -> str:
    return f"{n // MiB} MiB" if n >= MiB and n % MiB == 0 else f"{n} bytes"
