"""Modbus TCP server on loopback: the MBUS_SLAVE map, validated writes, concurrent and broken
clients, malformed frames, mbpoll, and `fieldplc serve` stopping on SIGTERM."""

import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule
from pymodbus.client import ModbusTcpClient

from host.modbus_map import PARAM_REGS, STATUS_REGS, holding_registers
from host.modbus_server import ModbusTcpDriver
from host.runtime import RealClock, Runtime
from plc.soybean_params import PARAMS, SoybeanParams
from plc.soybean_program import SoybeanProgram
from sim.plants import WeedStats, draw_plant_population, lay_out_row
from sim.soybean_bench import SoybeanBench


from host.net import free_loopback_port as free_port
from tests.waits import until as _until


class Bench:
    """The soybean program on the simulated bench with the Modbus server, in real time, in a
    thread of its own; stops by itself after ``seconds``."""

    def __init__(self, seconds=30.0, read_only=False):
        rng = np.random.default_rng(4)
        objs = lay_out_row(rng, draw_plant_population(rng, 120), weed_stats=WeedStats())
        self.port = free_port()
        self.prog = SoybeanProgram()
        self.modbus = ModbusTcpDriver("127.0.0.1", self.port, read_only=read_only)
        self.rt = Runtime(self.prog, [SoybeanBench(objs, 0.3, rng), self.modbus],
                          clock=RealClock())
        self.thread = threading.Thread(target=self.rt.run,
                                       kwargs={"duration_ms": int(seconds * 1000)}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 10
        while self.rt.stats.scans < 5 and time.monotonic() < deadline:
            time.sleep(0.02)

    def client(self):
        c = ModbusTcpClient("127.0.0.1", port=self.port, timeout=2)
        assert c.connect()
        return c

    def stop(self):
        self.rt.request_stop()
        self.thread.join(10)


@pytest.fixture(scope="module")
def bench():
    b = Bench()
    yield b
    b.stop()


def wait_scans(bench, n=3):
    target = bench.rt.stats.scans + n
    while bench.rt.stats.scans < target:
        time.sleep(0.005)


def test_every_area_of_the_map_on_a_known_image():
    """Every address of every area reads what the image holds there, by the MBUS_SLAVE map:
    coil k = Q(k // 8).(k % 8), discrete input k = I(k // 8).(k % 8), input register k =
    AIW(2k), holding register k = VW(HoldStart + 2k)."""
    from plc.image import ProcessImage

    rng = np.random.default_rng(11)
    img = ProcessImage()
    img.Q[:] = bytes(rng.integers(0, 256, len(img.Q), dtype=np.uint8))
    img.I[:] = bytes(rng.integers(0, 256, len(img.I), dtype=np.uint8))
    aiw = [int(v) for v in rng.integers(-32768, 32768, len(img.AIW))]
    img.AIW[:] = aiw
    words = SoybeanParams(model="adaptive", m_mm=12, c_leaf=5).to_words()
    for k, w in enumerate(words):
        img.set_word("V", PARAM_REGS.start * 2 + 1000 + 2 * k, w)
    status = [int(v) for v in rng.integers(0, 65536, len(STATUS_REGS))]
    for k, w in zip(STATUS_REGS, status):
        img.set_word("V", 1000 + 2 * k, w)
    port = free_port()
    drv = ModbusTcpDriver("127.0.0.1", port)
    drv.open(img)
    try:
        c = ModbusTcpClient("127.0.0.1", port=port, timeout=2)
        assert c.connect()
        # before the first scan has published the image every read is busy (06), never the
        # block as it stands before the program ran (zeros an HMI would show or write back)
        for r in (c.read_coils(0, count=8, device_id=1),
                  c.read_discrete_inputs(0, count=8, device_id=1),
                  c.read_input_registers(0, count=2, device_id=1),
                  c.read_holding_registers(0, count=2, device_id=1)):
            assert r.isError() and r.exception_code == 6
        drv.write_outputs(img, 10)                 # the first scan's outputs
        coils = c.read_coils(0, count=256, device_id=1).bits[:256]
        assert coils == [bool(img.Q[k // 8] >> (k % 8) & 1) for k in range(256)]
        inputs = c.read_discrete_inputs(0, count=256, device_id=1).bits[:256]
        assert inputs == [bool(img.I[k // 8] >> (k % 8) & 1) for k in range(256)]
        regs = c.read_input_registers(0, count=56, device_id=1).registers
        assert [v - 65536 if v & 0x8000 else v for v in regs] == aiw
        assert regs[8] == aiw[8] & 0xFFFF and img.read("AIW16") == aiw[8]  # AIW16 = register 8
        hr = c.read_holding_registers(0, count=len(PARAMS), device_id=1).registers
        assert [v - 65536 if v & 0x8000 else v for v in hr] == words
        st_ = c.read_holding_registers(STATUS_REGS.start, count=len(STATUS_REGS),
                                       device_id=1).registers
        assert st_ == status
        c.close()
    finally:
        drv.close()


def test_the_live_map_follows_the_scan(bench):
    c = bench.client()
    wait_scans(bench)
    r = c.read_input_registers(8, count=2, device_id=1)
    assert not r.isError() and len(r.registers) == 2
    assert all(0 <= v <= 32767 for v in r.registers)   # AIW16/AIW18, raw counts
    r = c.read_holding_registers(0, count=len(PARAMS), device_id=1)
    assert [v - 65536 if v & 0x8000 else v for v in r.registers] == \
        SoybeanParams().to_words()
    # the encoder phases I0.0/I0.1 change as the belt runs, the comb (coil 0 = Q0.0) opens
    # and closes for the plants, and the plant counter (first status word) counts up
    seen_i, seen_q, plants = set(), set(), []
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and not (len(seen_i) > 1 and len(seen_q) == 2 and
                                               len(set(plants)) > 1):
        seen_i.add(tuple(c.read_discrete_inputs(0, count=2, device_id=1).bits[:2]))
        seen_q.add(c.read_coils(0, count=8, device_id=1).bits[0])
        plants.append(c.read_holding_registers(STATUS_REGS.start, count=1,
                                               device_id=1).registers[0])
        time.sleep(0.013)
    c.close()
    assert len(seen_i) > 1 and seen_q == {False, True}
    assert plants == sorted(plants) and plants[-1] > plants[0]
    assert plants[-1] <= bench.prog.classifier.plants


def test_unmapped_reads_are_exception_02(bench):
    c = bench.client()
    for call in (lambda: c.read_holding_registers(PARAM_REGS.stop, count=1, device_id=1),
                 lambda: c.read_holding_registers(STATUS_REGS.stop, count=1, device_id=1),
                 lambda: c.read_input_registers(56, count=1, device_id=1),
                 lambda: c.read_coils(250, count=10, device_id=1)):
        r = call()
        assert r.isError() and r.exception_code == 2
    c.close()


def test_parameter_writes_valid_and_invalid(bench):
    c = bench.client()
    k = SoybeanParams.address_of("m_mm") - 1000
    k //= 2
    r = c.write_register(k, 11, device_id=1)
    assert not r.isError()
    wait_scans(bench)
    assert bench.prog.params.m_mm == 11
    assert c.read_holding_registers(k, count=1, device_id=1).registers == [11]
    r = c.write_register(k, 101, device_id=1)            # range 0..100: refused, not applied
    assert r.isError() and r.exception_code == 3
    wait_scans(bench)
    assert bench.prog.params.m_mm == 11
    # a multi-register write that breaks a cross check (d_min >= d_max) is refused whole
    r = c.write_registers(1, [300, 200], device_id=1)
    assert r.isError() and r.exception_code == 3
    # outside the parameter block: status words, coils
    r = c.write_register(STATUS_REGS.start, 1, device_id=1)
    assert r.isError() and r.exception_code == 2
    r = c.write_coil(0, True, device_id=1)
    assert r.isError() and r.exception_code == 2
    c.write_register(k, 9, device_id=1)
    c.close()


def test_concurrent_clients(bench):
    errors = []

    def worker(i):
        try:
            c = bench.client()
            for _ in range(60):
                r = c.read_holding_registers(0, count=len(PARAMS), device_id=1)
                assert not r.isError()
                r = c.read_input_registers(8, count=2, device_id=1)
                assert not r.isError()
            c.close()
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(8)]
    scans0 = bench.rt.stats.scans
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    # the PLC kept scanning while the clients were served, and every overrun is counted; how
    # late the 10 ms loop runs under this load is a benchmark figure (`fieldplc bench --only
    # realtime`), not a timed test: a slow or busy machine must not fail the suite
    wait_scans(bench, 5)
    assert bench.rt.stats.scans > scans0 + 5
    stats = bench.rt.stats
    assert len(stats.overrun_at_ms) == min(stats.overruns, 100)


def _raw(bench, payload: bytes, read=True):
    s = socket.create_connection(("127.0.0.1", bench.port), timeout=2)
    s.sendall(payload)
    data = b""
    if read:
        try:
            data = s.recv(260)
        except socket.timeout:
            data = b""
    s.close()
    return data


def _mbap(tid, pdu, unit=1):
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


def test_illegal_function_code_and_broken_frames_keep_the_server_serving(bench):
    reply = _raw(bench, _mbap(7, bytes([0x41, 0, 0])))
    # exception 01 under the function's own code, 0x41 | 0x80, as the spec and the CPU give it
    # (pymodbus 3.16 alone answers 0x80 01, which no client matches to its request)
    assert reply == _mbap(7, bytes([0xC1, 0x01]))
    _raw(bench, b"\x00\x01\x00", read=False)                      # truncated header
    _raw(bench, _mbap(8, bytes([3, 0, 0]))[:-1], read=False)       # truncated PDU, then gone
    _raw(bench, b"\xff" * 40, read=False)                          # garbage
    _raw(bench, struct.pack(">HHHB", 9, 0, 2000, 1) + b"\x03", read=False)  # absurd length
    # a client that disconnects in the middle of a request
    s = socket.create_connection(("127.0.0.1", bench.port), timeout=2)
    s.sendall(_mbap(10, bytes([3, 0, 0, 0, 5]))[:5])
    s.close()
    c = bench.client()
    assert not c.read_holding_registers(0, count=2, device_id=1).isError()
    c.close()


@pytest.mark.parametrize("pdu, reply", [
    (bytes([3, 0, 0, 0, 0]), bytes([0x83, 3])),            # 0 registers: illegal data value
    (bytes([3, 0, 0, 0, 126]), bytes([0x83, 3])),          # 126 registers (the most is 125)
    (bytes([4, 0, 0, 0, 0]), bytes([0x84, 3])),
    (bytes([1, 0, 0, 0, 0]), bytes([0x81, 3])),            # 0 coils
    (bytes([2, 0, 0, 0x07, 0xD1]), bytes([0x82, 3])),      # 2001 inputs (the most is 2000)
    (bytes([16, 0, 0, 0, 2, 7, 0, 1, 0]), bytes([0x90, 3])),   # byte count 7 for 2 registers
    (bytes([23, 0, 0, 0, 1, 0, 0, 0, 1, 2, 0, 5]), bytes([0x97, 1])),  # read/write multiple
    (bytes([8, 0, 0, 0x12, 0x34]), bytes([0x88, 1])),      # diagnostics: not the MBUS_SLAVE's
    (bytes([0x2B, 14, 1, 0]), bytes([0xAB, 1])),           # device identification: neither
    (bytes([0x63, 0, 0, 0, 1]), bytes([0xE3, 1])),         # 99: no such function
])
def test_a_request_outside_the_mbus_slave_gets_the_exception_a_cpu_gives(bench, pdu, reply):
    assert _raw(bench, _mbap(21, pdu)) == _mbap(21, reply)
    # and the connection's next request is served
    s = socket.create_connection(("127.0.0.1", bench.port), timeout=2)
    s.sendall(_mbap(22, pdu))
    assert s.recv(260) == _mbap(22, reply)
    s.sendall(_mbap(23, bytes([3, 0, 0, 0, 1])))
    ok = s.recv(260)
    s.close()
    assert ok[:2] == b"\x00\x17" and ok[7] == 3 and ok[8] == 2


def test_mbus_slave_refusal_reads_only_complete_frames():
    from host.modbus_server import mbus_slave_refusal
    frame = _mbap(5, bytes([0x41, 0, 0]))
    assert mbus_slave_refusal(frame) == (0x41, 5, 1, len(frame))
    assert mbus_slave_refusal(frame + b"\x00\x06") == (0x41, 5, 1, len(frame))
    assert mbus_slave_refusal(frame[:-1]) is None                 # not all here yet
    assert mbus_slave_refusal(_mbap(5, bytes([3, 0, 0, 0, 1]))) is None   # one of its own
    assert mbus_slave_refusal(struct.pack(">HHHBB", 5, 1, 2, 1, 0x41)) is None  # protocol 1
    assert mbus_slave_refusal(_mbap(5, bytes([0x80]))) is None    # no function at all


@pytest.mark.skipif(shutil.which("mbpoll") is None, reason="mbpoll (Debian package) missing")
def test_mbpoll_reads_analog_inputs_and_writes_a_parameter(bench):
    # mbpoll numbers registers from 1: input registers 9 and 10 are wire addresses 8 and 9
    p = subprocess.run(["mbpoll", "-m", "tcp", "-a", "1", "-p", str(bench.port), "-t", "3",
                        "-r", "9", "-c", "2", "-1", "127.0.0.1"],
                       capture_output=True, text=True, timeout=20)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "[9]:" in p.stdout and "[10]:" in p.stdout
    k = (SoybeanParams.address_of("n_mm") - 1000) // 2
    p = subprocess.run(["mbpoll", "-m", "tcp", "-a", "1", "-p", str(bench.port), "-t", "4",
                        "-r", str(k + 1), "-1", "127.0.0.1", "8"],
                       capture_output=True, text=True, timeout=20)
    assert p.returncode == 0, p.stdout + p.stderr
    wait_scans(bench)
    assert bench.prog.params.n_mm == 8
    p = subprocess.run(["mbpoll", "-m", "tcp", "-a", "1", "-p", str(bench.port), "-t", "4",
                        "-r", str(k + 1), "-1", "127.0.0.1", "500"],
                       capture_output=True, text=True, timeout=20)
    assert p.returncode != 0 or "Illegal data value" in p.stdout + p.stderr
    assert bench.prog.params.n_mm == 8


def test_read_only_refuses_every_write():
    b = Bench(seconds=10, read_only=True)
    try:
        c = b.client()
        r = c.write_register(4, 10, device_id=1)
        assert r.isError() and r.exception_code == 1
        assert not c.read_holding_registers(0, count=1, device_id=1).isError()
        c.close()
    finally:
        b.stop()


def test_holding_register_table_matches_the_program():
    regs = holding_registers()
    assert [r.name for r in regs if r.writable] == [p.name for p in PARAMS]
    assert all(r.address.startswith("VW") for r in regs)


def _connect(port, seconds=30.0):
    """A client connected to the server that is starting on ``port``."""
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=2)
    assert _until(c.connect, seconds, 0.2), f"no Modbus server came up on port {port}"
    return c


def _register(c, k):
    r = c.read_holding_registers(k, count=1, device_id=1)
    return None if r.isError() else r.registers[0]


def test_serve_stops_on_sigterm():
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "serve", "--port", str(port),
                          "--speed", "0.3", "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        c = _connect(port)
        # the program runs: the belt speed word reads 300 mm/s and the first object has passed
        # the sensors (the first plant is some 150 mm down the belt: 50 scans at 0.3 m/s)
        speed_reg, objects_reg = STATUS_REGS.start + 5, STATUS_REGS.start + 1
        assert _until(lambda: _register(c, speed_reg) == 300 and
                      (_register(c, objects_reg) or 0) >= 1)
        c.close()
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    import json
    obj = json.loads(out)
    assert obj["scans"] > 10 and obj["stopped_early"]


def test_serve_reports_a_port_in_use():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    port = s.getsockname()[1]
    try:
        p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port", str(port),
                            "--seconds", "1"], capture_output=True, text=True, timeout=30)
    finally:
        s.close()
    assert p.returncode == 2
    assert f"127.0.0.1:{port}" in p.stderr and "Traceback" not in p.stderr


class ModbusTraffic(RuleBasedStateMachine):
    """Random reads and writes against the running server; the model is the parameter block
    as the valid writes leave it."""

    bench = None

    def __init__(self):
        super().__init__()
        self.c = self.bench.client()
        self.model = {p.name: getattr(self.bench.prog.params, p.name) for p in PARAMS}

    @rule(k=st.sampled_from(list(PARAM_REGS)), value=st.integers(-50, 2000))
    def write(self, k, value):
        p = PARAMS[k]
        r = self.c.write_register(k, value & 0xFFFF, device_id=1)
        trial = dict(self.model, **{p.name: value})
        try:
            SoybeanParams(**trial)
            ok = True
        except ValueError:
            ok = False
        assert r.isError() != ok, (p.name, value, r)
        if ok:
            self.model = trial
        else:
            assert r.exception_code == 3

    @rule(k=st.integers(0, 70), n=st.integers(1, 8))
    def read(self, k, n):
        r = self.c.read_holding_registers(k, count=n, device_id=1)
        mapped = all(j in PARAM_REGS or j in STATUS_REGS for j in range(k, k + n))
        assert r.isError() != mapped
        if r.isError():
            assert r.exception_code == 2

    @invariant()
    def program_follows(self):
        wait_scans(self.bench, 2)
        assert self.bench.prog.params.as_dict() == self.model

    def teardown(self):
        # leave the defaults for the next example
        for k, p in enumerate(PARAMS):
            self.c.write_register(k, p.default & 0xFFFF, device_id=1)
        wait_scans(self.bench, 2)
        self.c.close()


def test_stateful_modbus_traffic(bench):
    ModbusTraffic.bench = bench
    # restore defaults first
    c = bench.client()
    for k, p in enumerate(PARAMS):
        c.write_register(k, p.default & 0xFFFF, device_id=1)
    c.close()
    wait_scans(bench, 2)
    from hypothesis.stateful import run_state_machine_as_test
    run_state_machine_as_test(ModbusTraffic, settings=settings(max_examples=15,
                                                               stateful_step_count=10,
                                                               deadline=None))


@pytest.mark.parametrize("engine", ["python", "st"])
def test_serve_boom_maps_the_boom_parameter_block(engine):
    """... on either engine: the generated ST checks and takes a write as the Python does."""
    import json as _json

    from host.st.engine import st_program
    from plc.boom_params import BOOM_PARAMS, BoomParams
    st_program()     # compiled once here (and cached), not in the server's first seconds
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "serve", "--program", "boom",
                          "--port", str(port), "--seconds", "6", "--json", "--engine", engine],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        c = _connect(port)
        # the first scan publishes the parameter block
        assert _until(lambda: c.read_holding_registers(0, count=len(BOOM_PARAMS),
                                                       device_id=1).registers ==
                      BoomParams().to_words())
        k = (BoomParams.address_of("l1_mm") - 1300) // 2
        assert not c.write_register(k, 1200, device_id=1).isError()
        bad = c.write_register(k, 50, device_id=1)
        assert bad.isError() and bad.exception_code == 3
        assert _until(lambda: _register(c, k) == 1200)       # applied before a later scan
        c.close()
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert _json.loads(out)["modbus_requests"] >= 4


@pytest.mark.parametrize("kind", ["modbus", "s7", "web"])
def test_a_server_process_that_dies_is_said_and_the_program_runs_on(kind):
    # a server process killed (SIGKILL, the OOM killer) left serve running without a word:
    # its clients were no longer served and nothing said so
    from host.net import free_loopback_port
    from host.runtime import VirtualClock
    from host.s7_server import S7Driver
    from host.web.monitor import WebMonitorDriver
    port = free_loopback_port()
    drv = {"modbus": lambda: ModbusTcpDriver("127.0.0.1", port),
           "s7": lambda: S7Driver("127.0.0.1", port),
           "web": lambda: WebMonitorDriver("127.0.0.1", port)}[kind]()
    rt = Runtime(SoybeanProgram(), [drv], clock=VirtualClock())
    try:
        for _ in range(60):
            rt.step()
        assert drv.error == ""
        drv._server._proc.kill()
        drv._server._proc.join(10)
        for _ in range(60):
            rt.step()                                       # no error: the scan runs on
        assert drv.error.startswith(f"{drv._server.what} stopped (exit code -9) at t = ")
        assert drv.error.endswith("its clients are not served until serve is started again")
    finally:
        # and serve stops: the S7 server's stop event waited for its dead process for ever
        closing = threading.Thread(target=rt.close, daemon=True)
        closing.start()
        closing.join(30)
        assert not closing.is_alive(), "closing the drivers hung"
