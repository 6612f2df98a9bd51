"""The servo link on a serial port (Modbus RTU through pyserial and pymodbus' serial client),
end to end over a null-modem pair of pseudo-terminals with the simulated drive as the RTU slave
on the other end; the link URL forms and their refusals. (A pseudo-terminal keeps no parity:
Linux clears PARENB on it, so both ends say parity=N here.)"""

import os
import subprocess
import sys

import pytest

from host.link_url import parse_link_url
from host.net import free_loopback_port as free_port
from host.servo_link import LINK_STATUS_BASE, ServoLink
from sim.null_modem import NullModem
from sim.servo_drive import SimServoDrive
from tests.test_servo_link import Command, Toggle, _start
from tests.waits import until

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")

N = "parity=N"


@pytest.fixture
def line():
    with NullModem() as nm:
        yield nm


# -- the URL -------------------------------------------------------------------------------------

def test_link_urls_and_their_defaults():
    u = parse_link_url("serial:/dev/ttyUSB0")
    assert (u.kind, u.device, u.baudrate, u.parity, u.stopbits, u.bytesize) == \
        ("serial", "/dev/ttyUSB0", 19200, "E", 1, 8)
    assert u.line == "19200 8E1"
    u = parse_link_url("serial:///dev/ttyS1?baud=9600&parity=n&stopbits=2&bytesize=7")
    assert (u.device, u.baudrate, u.parity, u.stopbits, u.bytesize) == ("/dev/ttyS1", 9600, "N",
                                                                         2, 7)
    assert parse_link_url(str(u)) == u
    t = parse_link_url("socket://127.0.0.1:5021")
    assert (t.kind, t.host, t.port) == ("tcp", "127.0.0.1", 5021)


@pytest.mark.parametrize("bad, says", [
    ("serial:", "no serial device"),
    ("serial:/dev/ttyUSB0?baud=12345", "baud='12345' is not one of 1200"),
    ("serial:/dev/ttyUSB0?baud=fast", "baud='fast'"),
    ("serial:/dev/ttyUSB0?parity=X", "parity='X' is not one of N, E, O"),
    ("serial:/dev/ttyUSB0?stopbits=3", "stopbits='3'"),
    ("serial:/dev/ttyUSB0?bytesize=9", "bytesize='9'"),
    ("serial:/dev/ttyUSB0?speed=9600", "unknown setting 'speed'"),
    ("serial:/dev/ttyUSB0?baud", "key=value"),
    ("rtu:/dev/ttyUSB0", "expected socket://HOST:PORT, tcp://HOST:PORT or serial:DEVICE"),
])
def test_a_bad_link_url_is_refused_with_the_reason(bad, says):
    with pytest.raises(ValueError, match=None) as e:
        ServoLink(bad)
    assert says in str(e.value)


# -- the null modem ------------------------------------------------------------------------------

def _raw(path, baud):
    import serial
    return serial.Serial(path, baudrate=baud, parity="N", timeout=1.0)


def test_the_null_modem_passes_bytes_both_ways_at_matching_settings(line):
    a, b = _raw(line.a, 19200), _raw(line.b, 19200)
    try:
        a.write(b"\x01\x03\x00\x00")
        assert b.read(4) == b"\x01\x03\x00\x00"
        b.write(b"back")
        assert a.read(4) == b"back"
    finally:
        a.close()
        b.close()
    assert line.bytes_garbled == 0


def test_the_null_modem_garbles_at_a_wrong_baud_rate_and_passes_nothing_when_cut(line):
    a, b = _raw(line.a, 19200), _raw(line.b, 9600)
    try:
        a.write(bytes(range(16)))
        got = b.read(16)
        assert got and got != bytes(range(16))[:len(got)] and len(got) < 16
        b.baudrate = 19200
        line.cut()
        a.write(b"lost")
        b.timeout = 0.3
        assert b.read(4) == b""
        line.mend()
        a.write(b"ok")
        assert b.read(2) == b"ok"
    finally:
        a.close()
        b.close()


# -- the link over the line ----------------------------------------------------------------------

def test_commands_reach_the_drive_over_the_serial_line(line):
    drive = SimServoDrive(serial=f"serial:{line.b}?{N}").start()
    link = ServoLink(f"serial:{line.a}?{N}", timeout_s=0.5)
    prog = Command()
    rt, th = _start(prog, [link])
    try:
        assert until(lambda: link.state == 0 and rt.image.get_word("V", LINK_STATUS_BASE) == 0)
        prog.open = True
        assert until(lambda: link.state == 2 and link.opening == 1000)
        prog.open = False
        assert until(lambda: link.state == 0 and link.sent == 3)
    finally:
        rt.request_stop()
        th.join(10)
        drive.stop()
    assert drive.commands == 3 and link.timeouts == 0 and link.exceptions == 0
    assert link.error == "" and not rt.image.get_bit("M", 0, 0)
    assert line.bytes_garbled == 0 and line.bytes_relayed > 0


def test_a_wrong_baud_rate_is_the_link_fault_and_the_scan_goes_on(line):
    drive = SimServoDrive(serial=f"serial:{line.b}?{N}&baud=9600").start()
    link = ServoLink(f"serial:{line.a}?{N}")
    rt, th = _start(Toggle(), [link])
    try:
        assert until(lambda: link.fault and link.timeouts >= 3 and rt.image.get_bit("M", 0, 0))
        scans = rt.stats.scans
        assert until(lambda: rt.stats.scans > scans + 20)
    finally:
        rt.request_stop()
        th.join(10)
        drive.stop()
    assert link.sent == 0 and drive.commands == 0     # not one garbled frame taken for a command
    assert "no valid answer from drive 1 on " + line.a in link.error
    assert "line 19200 8N1" in link.error
    assert line.bytes_garbled > 0


def test_a_missing_port_is_named_and_the_scan_goes_on():
    link = ServoLink("serial:/dev/fieldplc-no-such-port?parity=N")
    rt, th = _start(Toggle(), [link])
    try:
        assert until(lambda: link.fault and link.timeouts >= 1 and rt.image.get_bit("M", 0, 0))
        scans = rt.stats.scans
        assert until(lambda: rt.stats.scans > scans + 10)
    finally:
        rt.request_stop()
        th.join(10)
    assert link.error == "cannot open serial port /dev/fieldplc-no-such-port: no such device"


def test_a_drive_that_stops_answering_on_the_line_and_comes_back(line):
    drive = SimServoDrive(serial=f"serial:{line.b}?{N}", watchdog_ms=300).start()
    link = ServoLink(f"serial:{line.a}?{N}")
    rt, th = _start(Toggle(), [link], seconds=60.0)
    try:
        assert until(lambda: link.sent >= 2)
        line.cut()                              # the RS485 pair broken
        assert until(lambda: link.fault and rt.image.get_bit("M", 0, 0))
        assert until(lambda: drive.watchdog_tripped)   # the drive opened the comb by itself
        sent = link.sent
        line.mend()
        assert until(lambda: not link.fault and link.sent > sent)
        assert until(lambda: not rt.image.get_bit("M", 0, 0))
    finally:
        rt.request_stop()
        th.join(10)
        drive.stop()


# -- the command line ----------------------------------------------------------------------------

def _serve(*args):
    return subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port", str(free_port()),
                           *args], capture_output=True, text=True, timeout=120)


def test_serve_with_the_simulated_drive_on_a_serial_line(line):
    import json
    p = _serve("--servo", f"serial:{line.a}?{N}", "--sim-servo", f"serial:{line.b}?{N}",
               "--seconds", "3", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)["servo"]
    assert s["link"] == f"serial:{line.a}?baud=19200&parity=N&stopbits=1&bytesize=8"
    # the drive answered: the status was read and most requests were answered. A loaded CI
    # machine may let an answer miss the link's 0.1 s now and then, even the last one (then
    # ``error`` says so at the end; five times in about twenty fresh-clone runs); a line that
    # does not work times out on every request, and that fails here
    assert s["sent"] >= 3 and s["requests"] >= 20, s
    assert s["timeouts"] <= s["requests"] // 4, s
    assert s["error"] in ("", f"no valid answer from drive 1 on {line.a} within 0.1 s (line "
                          f"19200 8N1: a drive set to other line settings answers garbled)"), s


@pytest.mark.parametrize("args, says", [
    (["--sim-servo", "serial:/dev/null"], "needs --servo serial:OTHER"),
    (["--sim-servo", "ttyUSB1"], "expected a TCP port or serial:DEVICE"),
    (["--servo", "serial:/dev/ttyUSB0?baud=100"], "baud='100' is not one of"),
])
def test_serve_refuses_bad_serial_options(args, says):
    p = _serve(*args, "--seconds", "1")
    assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr
