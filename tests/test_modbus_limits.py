"""The Modbus TCP server's connection limits, as the S7-200 SMART's: at most ``max_clients`` at
once, one more closed at once (not queued), a silent client disconnected after the idle
timeout; the scan goes on meanwhile."""

import socket
import struct
import threading
import time

import pytest

from host.modbus_server import ModbusTcpDriver
from host.net import free_loopback_port as free_port
from host.runtime import RealClock, Runtime
from tests.waits import until


class Idle:
    def scan(self, image, now_ms):
        pass


def _request(sock, tid=1):
    """FC 3, one register at 0 (the first parameter), unit 1: the answer's bytes or b''."""
    sock.sendall(struct.pack(">HHHBBHH", tid, 0, 6, 1, 3, 0, 1))
    try:
        return sock.recv(64)
    except (ConnectionResetError, socket.timeout):
        return b""


def _connect(port):
    s = socket.create_connection(("127.0.0.1", port), timeout=2.0)
    s.settimeout(2.0)
    return s


@pytest.fixture
def server():
    port = free_port()
    drv = ModbusTcpDriver("127.0.0.1", port, max_clients=2, idle_timeout_s=1.0)
    rt = Runtime(Idle(), [drv], clock=RealClock())
    th = threading.Thread(target=rt.run, kwargs={"duration_ms": 60000}, daemon=True)
    th.start()
    assert until(lambda: rt.stats.scans > 5)
    yield port, drv, rt
    rt.request_stop()
    th.join(10)


def test_one_client_more_than_the_limit_is_closed_at_once(server):
    port, drv, rt = server
    a, b = _connect(port), _connect(port)
    try:
        assert len(_request(a)) == 11 and len(_request(b)) == 11
        c = _connect(port)
        t = time.monotonic()
        assert _request(c) == b""                 # closed, not queued
        assert time.monotonic() - t < 1.0
        c.close()
        assert until(lambda: drv.connections["refused"] == 1)
        a.close()                                 # a place is free again
        assert until(lambda: len(_request(d := _connect(port))) == 11 and not d.close())
    finally:
        b.close()


def test_a_silent_client_is_disconnected_after_the_idle_timeout(server):
    port, drv, rt = server
    a = _connect(port)
    assert len(_request(a)) == 11
    scans = rt.stats.scans
    a.settimeout(5.0)
    t = time.monotonic()
    assert a.recv(64) == b""                      # the server closed it
    assert 0.9 < time.monotonic() - t < 4.0
    assert until(lambda: drv.connections["idle_closed"] == 1)
    assert rt.stats.scans > scans + 50            # the scan went on meanwhile
    a.close()


def test_the_limits_are_range_checked():
    with pytest.raises(ValueError, match="--max-clients must be in 1..1024"):
        ModbusTcpDriver(max_clients=0)
    with pytest.raises(ValueError, match="--idle-timeout"):
        ModbusTcpDriver(idle_timeout_s=0.0)
