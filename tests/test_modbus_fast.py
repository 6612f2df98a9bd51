"""The Modbus server's fast read path (``_Server.fast_read``) against pymodbus' own: the same
image behind two servers, one answering reads itself, one through pymodbus, and every reply the
same bytes; pipelined frames answered in order; the request count the same."""

import socket
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host.modbus_map import PARAM_REGS, STATUS_REGS
from host.modbus_server import ModbusTcpDriver
from host.net import free_loopback_port
from plc.image import ProcessImage
from plc.soybean_params import SoybeanParams


def _image():
    rng = np.random.default_rng(29)
    img = ProcessImage()
    img.Q[:] = bytes(rng.integers(0, 256, len(img.Q), dtype=np.uint8))
    img.I[:] = bytes(rng.integers(0, 256, len(img.I), dtype=np.uint8))
    img.AIW[:] = [int(v) for v in rng.integers(-32768, 32768, len(img.AIW))]
    for k, w in enumerate(SoybeanParams(model="adaptive", m_mm=12).to_words()):
        img.set_word("V", PARAM_REGS.start * 2 + 1000 + 2 * k, w)
    for k in STATUS_REGS:
        img.set_word("V", 1000 + 2 * k, int(rng.integers(0, 65536)))
    return img


class _Pair:
    """Two servers on one image: ``fast`` (the default) and ``slow`` (fast_reads=False)."""

    def __init__(self, device_id=0):
        self.img = _image()
        self.drivers = []
        for fast in (True, False):
            d = ModbusTcpDriver("127.0.0.1", free_loopback_port(), device_id=device_id,
                                fast_reads=fast)
            d.open(self.img)
            d.write_outputs(self.img, 10)          # a scan has published
            self.drivers.append(d)
        self.socks = [socket.create_connection(("127.0.0.1", d.port), timeout=3)
                      for d in self.drivers]

    def ask(self, payload: bytes, replies: int = 1) -> list:
        """Each server's ``replies`` replies to ``payload`` (sent in one piece)."""
        out = []
        for s in self.socks:
            s.sendall(payload)
            out.append([_reply(s) for _ in range(replies)])
        return out

    def close(self):
        for s in self.socks:
            s.close()
        for d in self.drivers:
            d.close()


def _reply(s) -> bytes:
    head = b""
    while len(head) < 6:
        chunk = s.recv(6 - len(head))
        if not chunk:
            return head
        head += chunk
    n = struct.unpack(">H", head[4:6])[0]
    body = b""
    while len(body) < n:
        chunk = s.recv(n - len(body))
        if not chunk:
            break
        body += chunk
    return head + body


def _read(tid, fc, address, count, unit=1):
    return struct.pack(">HHHBBHH", tid, 0, 6, unit, fc, address, count)


@pytest.fixture(scope="module")
def pair():
    p = _Pair()
    yield p
    p.close()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fc=st.integers(1, 4), tid=st.integers(0, 65535), unit=st.integers(0, 255),
       address=st.one_of(st.integers(0, 300), st.integers(0, 65535)),
       count=st.one_of(st.integers(0, 130), st.integers(0, 2100)))
def test_every_read_gets_the_reply_pymodbus_gives(pair, fc, tid, unit, address, count):
    fast, slow = pair.ask(_read(tid, fc, address, count, unit))
    assert fast == slow


def test_the_reads_a_panel_makes_are_answered_fast_and_right(pair):
    """Every area read whole and at its edges, the bits from an odd address: the same bytes, and
    the values the image holds (coil k = Q(k // 8).(k % 8), register k big-endian)."""
    img = pair.img
    cases = [(1, 0, 256), (1, 3, 13), (1, 250, 6), (2, 0, 256), (2, 255, 1), (4, 0, 56),
             (4, 55, 1), (3, 0, len(PARAM_REGS)), (3, STATUS_REGS.start, len(STATUS_REGS)),
             (3, STATUS_REGS.stop - 1, 1)]
    for k, (fc, a, n) in enumerate(cases):
        fast, slow = pair.ask(_read(k, fc, a, n))
        assert fast == slow
        reply = fast[0]
        assert reply[7] == fc and reply[8] == len(reply) - 9
        if fc <= 2:
            src = img.Q if fc == 1 else img.I
            bits = int.from_bytes(reply[9:], "little")
            assert [bits >> j & 1 for j in range(n)] == \
                [src[(a + j) // 8] >> ((a + j) % 8) & 1 for j in range(n)]
        elif fc == 4:
            words = struct.unpack(f">{n}H", reply[9:])
            assert list(words) == [v & 0xFFFF for v in img.AIW[a:a + n]]


def test_pipelined_frames_are_answered_in_order(pair):
    """Reads sent in one segment, an unmapped read (pymodbus' exception 02) or a write between
    them: every frame answered, in the order sent, each as pymodbus answers it alone (stock
    pymodbus answers the first of such a segment only: its send empties the receive buffer)."""
    frames = [_read(1, 3, 0, 2), _read(2, 4, 8, 2), _read(3, 1, 0, 8), _read(4, 3, 0, 1),
              _read(5, 3, PARAM_REGS.stop, 1), _read(6, 4, 0, 1), _read(7, 2, 0, 16),
              struct.pack(">HHHBBHH", 8, 0, 6, 1, 6, 0, SoybeanParams().to_words()[0] & 0xFFFF),
              _read(9, 3, 0, 1)]
    alone = [pair.ask(f)[1][0] for f in frames]
    fast_sock = pair.socks[0]
    fast_sock.sendall(b"".join(frames))
    got = [_reply(fast_sock) for _ in frames]
    assert [r[:2] for r in got] == [struct.pack(">H", k + 1) for k in range(len(frames))]
    assert got[4][7:] == bytes([0x83, 2])                 # unmapped: exception 02
    assert got[7][7] == 6                                 # the write echoed
    assert got == alone


def test_a_read_counts_as_a_request_either_way(pair):
    before = [d.requests for d in pair.drivers]
    pair.ask(_read(7, 3, 0, 1) + _read(8, 4, 0, 1), replies=2)
    after = [d.requests for d in pair.drivers]
    assert [a - b for a, b in zip(after, before)] == [2, 2]


def test_busy_until_a_scan_has_published_on_the_fast_path_too():
    img = _image()
    d = ModbusTcpDriver("127.0.0.1", free_loopback_port())
    d.open(img)
    try:
        s = socket.create_connection(("127.0.0.1", d.port), timeout=3)
        s.sendall(_read(9, 3, 0, 1))
        assert _reply(s)[7:] == bytes([0x83, 6])
        d.write_outputs(img, 10)
        s.sendall(_read(10, 3, 0, 1))
        assert _reply(s)[7:9] == bytes([3, 2])
        s.close()
    finally:
        d.close()


def test_a_server_with_a_device_id_answers_others_as_pymodbus_does():
    p = _Pair(device_id=5)
    try:
        for unit in (5, 0, 1, 6):
            fast, slow = p.ask(_read(unit, 3, 0, 2, unit))
            assert fast == slow
    finally:
        p.close()
