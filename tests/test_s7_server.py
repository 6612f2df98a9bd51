"""serve --s7-port: python-snap7's client reads the image as an HMI reads an S7-200 SMART (I, Q,
M, V as DB1), is refused what a CPU refuses (0x0A, 0x05), and may write only the parameter
block, range-checked, a refused write changing nothing."""

import json
import subprocess
import sys
import time

import pytest

snap7 = pytest.importorskip("snap7")

from snap7.client import Client  # noqa: E402
from snap7.type import Areas  # noqa: E402

from host.modbus_map import MAPS  # noqa: E402
from host.net import free_loopback_port as free_port  # noqa: E402
from tests.waits import until  # noqa: E402

H0 = MAPS["soybean"].hold_start            # VW1000: the parameter block
STATUS = H0 + 2 * MAPS["soybean"].status_regs.start


def _serve(s7_port, *extra, seconds="60"):
    return subprocess.Popen([sys.executable, "-m", "host.cli", "serve", "--port",
                             str(free_port()), "--s7-port", str(s7_port), "--seconds", seconds,
                             "--json", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _client(port, published_first=True):
    """A client connected, by default once the server's first scan has published the image
    (before it, every read is refused with 0x03, as the server is built to: a loaded machine
    lets the listener come up a scan before the program does)."""
    c = Client()

    def up():
        try:
            c.connect("127.0.0.1", 0, 1, port)
            return True
        except Exception:  # noqa: BLE001 - not listening yet
            return False
    assert until(up, 30.0)
    if not published_first:
        return c

    def published():
        try:
            c.db_read(1, H0, 2)
            return True
        except Exception:  # noqa: BLE001 - 0x03 until the first scan has published
            return False
    assert until(published, 30.0)
    return c


def _word(b, k=0):
    return int.from_bytes(b[k:k + 2], "big", signed=True)


def test_an_hmi_reads_the_image_and_writes_only_the_parameter_block():
    port = free_port()
    p = _serve(port)
    try:
        c = _client(port)
        defaults = [q.default for q in MAPS["soybean"].block.TABLE]
        block = c.db_read(1, H0, 2 * len(defaults))
        assert [_word(block, 2 * k) for k in range(len(defaults))] == defaults
        # the AIW-fed status words move as the plants pass (objects seen, distances ...)
        first = bytes(c.db_read(1, STATUS, 26))
        assert until(lambda: bytes(c.db_read(1, STATUS, 26)) != first, 40.0)
        assert len(c.read_area(Areas.PE, 0, 0, 4)) == 4
        assert len(c.read_area(Areas.PA, 0, 0, 1)) == 1
        assert len(c.read_area(Areas.MK, 0, 0, 2)) == 2
        with pytest.raises(Exception, match="0x0a"):
            c.db_read(2, 0, 2)                           # no DB2: V memory is DB1
        with pytest.raises(Exception, match="0x05"):
            c.db_read(1, 16380, 8)                       # past the end of V memory
        with pytest.raises(Exception, match="0x03"):
            c.db_write(1, STATUS, bytearray(b"\x00\x01"))   # a status word: read only
        with pytest.raises(Exception, match="0x03"):
            c.db_write(1, H0 + 2, bytearray(b"\x7f\xff"))   # d_min_mm 32767: out of range
        assert c.db_read(1, H0, 2 * len(defaults)) == block  # refused: nothing changed
        c.db_write(1, H0 + 6, bytearray((12).to_bytes(2, "big")))    # n_mm = 12: in range
        assert until(lambda: _word(c.db_read(1, H0 + 6, 2)) == 12)
        c.disconnect()
    finally:
        p.send_signal(2)
        out, err = p.communicate(timeout=60)
    res = json.loads(out)
    assert res["s7_refused"] == {"access": 1, "address": 0, "value": 1}
    assert res["s7_requests"] >= 10


def test_read_only_refuses_every_write():
    port = free_port()
    p = _serve(port, "--read-only")
    try:
        c = _client(port)
        with pytest.raises(Exception, match="0x03"):
            c.db_write(1, H0 + 6, bytearray((12).to_bytes(2, "big")))
        time.sleep(0.2)
        assert _word(c.db_read(1, H0 + 6, 2)) == 9
        c.disconnect()
    finally:
        p.send_signal(2)
        out, _ = p.communicate(timeout=60)
    assert json.loads(out)["s7_refused"]["access"] == 1


def test_a_port_in_use_is_named():
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    port = s.getsockname()[1]
    try:
        p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port", str(free_port()),
                            "--s7-port", str(port), "--seconds", "1"], capture_output=True,
                           text=True, timeout=60)
    finally:
        s.close()
    assert p.returncode == 2 and f"S7 server on 127.0.0.1:{port} could not listen" in p.stderr
    assert "Traceback" not in p.stderr


def test_a_read_before_the_first_scan_is_refused_not_zeros():
    """Until a scan has published the image, a read is refused (0x03, as a write is then), not
    answered with the block as it stands before the program ran (zeros an HMI would show, or
    write back)."""
    from host.s7_server import S7Driver
    from plc.image import ProcessImage

    img = ProcessImage()
    img.set_word("V", H0 + 6, 9)
    port = free_port()
    drv = S7Driver("127.0.0.1", port)
    drv.open(img)
    try:
        c = _client(port, published_first=False)
        with pytest.raises(Exception, match="0x03"):
            c.db_read(1, H0, 8)
        with pytest.raises(Exception, match="0x03"):
            c.read_area(Areas.PE, 0, 0, 4)
        drv.write_outputs(img, 10)                 # the first scan's outputs
        assert _word(c.db_read(1, H0 + 6, 2)) == 9
        c.disconnect()
    finally:
        drv.close()
