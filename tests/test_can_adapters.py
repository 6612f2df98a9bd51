"""CAN through a real adapter's protocol: python-can's ``slcan`` interface over a null-modem pair
of pseudo-terminals, a simulated SLCAN adapter (sim/slcan_adapter.py) on the other end bridging
to a virtual bus; the boom program taking its guidance from it; python-can's own configuration;
the refusals."""

import json
import os
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import can
import pytest
import serial

from host.can_link import (GuidanceReceiver, GuidanceSender, bus_from_args, decode_guidance,
                           open_bus)
from host.net import free_loopback_port as free_port
from plc.image import ProcessImage
from sim.null_modem import NullModem
from sim.slcan_adapter import SlcanAdapter
from tests.waits import until

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs pseudo-terminals")

_n = iter(range(10**6))


@pytest.fixture
def rig():
    """A null modem, the adapter on its end b bridged to a virtual bus (``road``), and a second
    node on that bus (``node``, the vision computer)."""
    name = f"road-{os.getpid()}-{next(_n)}"
    with NullModem() as nm:
        road, node = open_bus("virtual", name), open_bus("virtual", name)
        ad = SlcanAdapter(nm.b, road, bus_bitrate=250000)
        try:
            yield SimpleNamespace(line=nm, adapter=ad, node=node)
        finally:
            ad.close()
            road.shutdown()
            node.shutdown()


def _host(rig, bitrate=250000):
    return open_bus("slcan", rig.line.a, bitrate, sleep_after_open=0)


# -- the adapter's protocol ----------------------------------------------------------------------

def test_the_adapter_answers_the_slcan_commands(rig):
    port = serial.Serial(rig.line.a, baudrate=115200, timeout=1.0)

    def ask(cmd):
        port.write(cmd.encode() + b"\r")
        out = bytearray()
        while not out.endswith(b"\r") and not out.endswith(b"\a"):
            b = port.read(1)
            assert b, f"no answer to {cmd!r}"
            out += b
        return bytes(out)
    try:
        assert ask("V") == b"V1013\r" and ask("N") == b"NFP01\r"
        assert ask("O") == b"\a"                       # no bit rate yet
        assert ask("S5") == b"\r" and ask("O") == b"\r"
        assert ask("S6") == b"\a"                      # not while open
        assert ask("F") == b"F00\r"
        assert ask("t1232AABB") == b"z\r"
        msg = rig.node.recv(1.0)
        assert (msg.arbitration_id, bytes(msg.data), msg.is_extended_id) == (0x123, b"\xaa\xbb",
                                                                            False)
        assert ask("T1ABCDEF01FF") == b"Z\r"
        assert rig.node.recv(1.0).arbitration_id == 0x1ABCDEF0
        assert ask("t12") == b"\a" and ask("t1233AABB") == b"\a" and ask("t8001") == b"\a"
        assert ask("X") == b"\a"
        assert ask("C") == b"\r" and ask("t1230") == b"\a"    # closed: no frames
        assert ask("L") == b"\r" and ask("t1230") == b"\a"    # listen-only: none sent
    finally:
        port.close()
    assert rig.adapter.to_bus == 2 and rig.adapter.refused == 8


def test_frames_go_both_ways_through_python_cans_slcan(rig):
    host = _host(rig)
    try:
        assert until(lambda: rig.adapter.is_open)
        GuidanceSender(rig.node).send(1.5, -3.25, 200.0)
        got = host.recv(2.0)
        assert got is not None
        g = decode_guidance(got)
        assert (g.heading_deg, g.offset_cm, g.valid) == (1.5, -3.25, True)
        host.send(can.Message(arbitration_id=0x321, data=b"\x01\x02\x03", is_extended_id=False))
        back = rig.node.recv(2.0)
        assert back.arbitration_id == 0x321 and bytes(back.data) == b"\x01\x02\x03"
    finally:
        host.shutdown()


def test_a_wrong_bitrate_passes_no_frame_and_the_adapter_says_so(rig):
    host = _host(rig, bitrate=500000)
    try:
        assert until(lambda: rig.adapter.is_open)
        GuidanceSender(rig.node).send(1.5, -3.25, 200.0)
        assert host.recv(0.5) is None
        host.send(can.Message(arbitration_id=0x321, data=b"\x01", is_extended_id=False))
        assert rig.node.recv(0.5) is None
        assert until(lambda: rig.adapter.errors == 2)
    finally:
        host.shutdown()


def test_the_receiver_reads_a_real_adapter_in_a_thread_of_its_own(rig):
    """threaded: the scan takes the frames python-can's notifier queued; it never reads the
    serial port itself."""
    host = _host(rig)
    rx = GuidanceReceiver(host, threaded=True)
    image = ProcessImage()
    rx.open(image)
    try:
        assert until(lambda: rig.adapter.is_open)
        sender = GuidanceSender(rig.node)
        for k in range(5):
            sender.send(0.25 * k, 1.0, 200.0)
        assert until(lambda: (rx.read_inputs(image, 0), rx.received)[1] == 5)
        assert rx.latest.heading_deg == 1.0 and rx.bad_frames == 0
        t = time.perf_counter()
        for _ in range(100):
            rx.read_inputs(image, 0)                 # nothing queued: returns at once
        assert time.perf_counter() - t < 0.05
    finally:
        rx.close()
        host.shutdown()


# -- the boom program on a real adapter ----------------------------------------------------------

def _serve(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port", str(free_port()),
                           *args], capture_output=True, text=True, timeout=timeout)


def test_serve_boom_takes_its_guidance_from_the_adapter(rig):
    stop = threading.Event()

    def camera():                                      # the vision computer at 30 frames/s
        s = GuidanceSender(rig.node)
        while not stop.is_set():
            if rig.adapter.is_open:
                s.send(0.5, 4.0, 200.0)
            time.sleep(1 / 30)
    th = threading.Thread(target=camera, daemon=True)
    th.start()
    try:
        p = _serve("--program", "boom", "--can-interface", "slcan", "--can-channel", rig.line.a,
                   "--can-bitrate", "250000", "--seconds", "3", "--json")
    finally:
        stop.set()
        th.join(5)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    c = res["can"]
    assert (c["interface"], c["channel"]) == ("slcan", rig.line.a)
    assert c["received"] >= 45 and c["bad_frames"] == 0          # 3 s at 30 frames/s, about
    assert res["frames_accepted"] >= 45
    assert "mean_abs_cm" not in res        # no simulated camera: no deviation to report
    assert f"guidance from CAN slcan:{rig.line.a}" in p.stderr


@pytest.mark.parametrize("args, says", [
    (["--program", "boom", "--can-interface", "slcan"], "needs --can-channel"),
    (["--program", "boom", "--can-interface", "slcan", "--can-channel",
      "/dev/fieldplc-no-such-adapter"], "CAN bus slcan:/dev/fieldplc-no-such-adapter"),
    (["--program", "boom", "--can-bitrate", "123456"], "not a CAN bit rate"),
    (["--program", "boom", "--can-interface", "udp_multicast", "--can-channel", "x"],
     "udp_multicast is refused"),
    (["--can-interface", "slcan", "--can-channel", "/dev/null"],
     "--can-interface is an option of --program boom"),
])
def test_serve_refuses_bad_can_options(args, says):
    p = _serve(*args, "--seconds", "1")
    assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr


# -- python-can's own configuration --------------------------------------------------------------

def _args(**kw):
    base = dict(can_interface="config", can_channel=None, can_bitrate=None,
                can_default_channel="fieldplc")
    return SimpleNamespace(**{**base, **kw})


def test_the_config_interface_reads_python_cans_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("HOME", str(tmp_path))              # no config file of the user's
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", f"cfg-{os.getpid()}")
    a = _args()
    bus = bus_from_args(a)
    other = open_bus("virtual", f"cfg-{os.getpid()}")
    try:
        other.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        assert bus.recv(1.0).arbitration_id == 0x10
    finally:
        bus.shutdown()
        other.shutdown()
    assert a.can_channel == "(python-can's configuration)"


def test_the_config_interface_refuses_udp_multicast_and_nothing_configured(monkeypatch,
                                                                            tmp_path):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    with pytest.raises(ValueError, match="names no usable interface"):
        bus_from_args(_args())
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    with pytest.raises(ValueError, match="udp_multicast is refused"):
        bus_from_args(_args())
    (tmp_path / "can.conf").write_text("[default]\ninterface = udp_multicast\nchannel = x\n")
    monkeypatch.delenv("CAN_INTERFACE")
    with pytest.raises(ValueError, match="udp_multicast is refused"):
        bus_from_args(_args())
