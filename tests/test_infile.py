"""Files a user names are read bounded (host.infile): a device is refused by name, a file or pipe
past its kind's limit is refused by name, and a RETAIN save never renames a file over a device.
Before this, ``vision detect /dev/zero`` (and replay, calibrate --csv, serve --io, sim-io
--config, serve --retain) grew by a gigabyte a second until the machine ran out of memory, and
``serve --retain /dev/null`` would have put its JSON in the place of /dev/null, as root."""

import os
import resource
import socket
import subprocess
import sys

import pytest

from host.infile import MiB, limited_lines, not_a_file, read_limited
from host.net import free_loopback_port

ENV = {k: v for k, v in os.environ.items() if k != "FIELDPLC_RETAIN"}


def _capped():
    # a regression must not take the machine with it: 2 GiB of address space, then MemoryError
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


@pytest.mark.parametrize("args", [
    ["vision", "detect", "/dev/zero", "--json"],
    ["calibrate", "--sensor", "laser", "--csv", "/dev/zero", "--json"],
    ["replay", "/dev/zero", "--json"],
    ["sim-io", "--config", "/dev/zero"],
    ["serve", "--io", "/dev/zero", "--seconds", "1"],
], ids=lambda a: " ".join(a[:3]))
def test_a_device_given_as_a_file_is_refused_by_name(args):
    # (reads only: no case here writes, so a regression cannot harm the device)
    p = subprocess.run([sys.executable, "-m", "host.cli", *args], capture_output=True,
                       text=True, timeout=60, env=ENV, preexec_fn=_capped)
    assert p.returncode == 2, p.stderr[-500:]
    assert "a device, not a file" in p.stderr and "Traceback" not in p.stderr
    assert p.stdout == ""


def test_a_retain_path_that_is_not_a_file_is_refused_before_the_start(tmp_path):
    # A socket stands for a device here. Never a real device: the old code's first save
    # renamed its JSON over the path, and as root over /dev/null (session 20 learned it so)
    path = tmp_path / "r.json"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    try:
        p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--retain", str(path),
                            "--seconds", "1", "--port", str(free_loopback_port())],
                           capture_output=True, text=True,
                           timeout=60, env=ENV)
        assert p.returncode == 2, p.stderr[-500:]
        assert f"--retain {path}: a socket, not a file" in p.stderr
        assert "Traceback" not in p.stderr and "Modbus TCP on" not in p.stderr
        assert not_a_file(path) == "a socket, not a file"
    finally:
        s.close()


def test_a_file_past_its_limit_is_refused_and_one_within_is_read(tmp_path):
    f = tmp_path / "big.bin"
    f.write_bytes(b"x" * 1001)
    with pytest.raises(LookupError, match=r"big.bin: larger than 1000 bytes: not a thing$"):
        read_limited(f, 1000, "a thing", LookupError)
    assert read_limited(f, 1001, "a thing") == b"x" * 1001
    with pytest.raises(ValueError, match="a folder, not a thing"):
        read_limited(tmp_path, 1000, "a thing")
    with pytest.raises(ValueError, match=r"cannot be read \(No such file"):
        read_limited(tmp_path / "none", 1000, "a thing")
    assert not_a_file(f) is None and not_a_file(tmp_path / "none") is None
    assert not_a_file("/dev/null") == "a device, not a file"


def test_an_endless_pipe_is_cut_at_the_limit():
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                    # an endless writer, as `yes` is
        os.close(r)
        try:
            while True:
                os.write(w, b"y" * 65536)
        except OSError:
            os._exit(0)
    os.close(w)
    path = f"/proc/self/fd/{r}"
    try:
        with pytest.raises(ValueError, match=r"larger than 1 MiB: not an image"):
            read_limited(path, MiB, "an image")
        with os.fdopen(r, "rb") as f:
            with pytest.raises(ValueError, match=r"line 1: longer than 4096 bytes: not a log"):
                list(limited_lines(f, "pipe", 4096, "a log"))
    finally:
        os.waitpid(pid, 0)


def test_lines_within_the_limit_come_whole_with_their_numbers(tmp_path):
    f = tmp_path / "t.txt"
    f.write_bytes(b"a\nbb\r\n\nccc")
    with open(f, "rb") as fh:
        assert list(limited_lines(fh, f, 4, "x")) == [(1, b"a\n"), (2, b"bb\r\n"), (3, b"\n"),
                                                      (4, b"ccc")]
    with open(f, "rb") as fh:
        with pytest.raises(ValueError, match="line 2: longer than 3 bytes"):
            list(limited_lines(fh, f, 3, "x"))


def test_a_data_log_with_an_endless_line_is_named_not_read_whole(tmp_path):
    from host.datalog import MAX_LINE, LogError, replay
    f = tmp_path / "x.csv"
    f.write_bytes(b"# fieldplc data log, soybean program\n" + b"0" * (MAX_LINE + 1))
    with pytest.raises(LogError, match=r"x.csv line 2: longer than 1 MiB: not a fieldplc"):
        replay([str(f)])


def test_a_retain_save_does_not_rename_over_what_is_not_a_file(tmp_path):
    # a socket stands for the device: the rename would have put the JSON in its place
    from host.modbus_map import MAPS
    from host.retain import RetainStore
    from plc.soybean_program import SoybeanProgram
    path = tmp_path / "r.json"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    try:
        store = RetainStore(str(path), MAPS["soybean"], program=SoybeanProgram())
        doc, why = store.read()
        assert doc is None and "a socket, not a file" in why
        store._write({"params": [], "counters": {}})
        assert store.errors == 1 and store.saves == 0
        assert store.error == f"cannot write {path}: a socket, not a file: not replaced"
        assert not_a_file(path) == "a socket, not a file"        # still the socket
        assert os.listdir(tmp_path) == ["r.json"]                 # no temporary file left
    finally:
        s.close()
