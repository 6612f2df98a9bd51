"""Remote I/O (host/remote_io.py): the TOML file and its refusals, the registers' encoding, the
poller against the simulated modules (sim/io_modules.py) on loopback, stale inputs failing safe,
and the whole chain: fieldplc sim-io -> Modbus -> fieldplc serve --io."""

import json
import math
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.net import free_loopback_port as free_port
from host.remote_io import (IO_STATUS_BASE, TYPES, IoConfigError, IoPoint, RemoteIO,
                            load_io_config)
from host.runtime import RealClock, Runtime
from host.session import soybean_world
from sim.io_modules import SimIoModules
from tests.budget import examples
from tests.waits import command_delays, until

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "io" / "soybean.toml"


def _with_ports(text: str, old: tuple, ports=None) -> str:
    """``text`` with each loopback port of ``old`` replaced by one of ``ports`` (free ones when
    not given), all in one pass: one after another, a free port such as 55037 given for 5502
    was then taken for 5503's and became 384277 (a flaky failure of the full suite)."""
    ports = ports or [free_port() for _ in old]
    new = {str(o): str(p) for o, p in zip(old, ports)}
    return re.sub(r"127\.0\.0\.1:(" + "|".join(new) + r")\b",
                  lambda m: f"127.0.0.1:{new[m.group(1)]}", text)


def _config(tmp_path, ports=None, patient=False):
    """The example file with free ports (the tests run side by side); ``patient``: answer times
    and staleness a loaded test machine keeps to (2 s), so that only a broken link counts."""
    text = EXAMPLE.read_text()
    text = _with_ports(text, (5502, 5503, 5504), ports)
    if patient:
        text = re.sub(r"stale_ms = \d+", "stale_ms = 2000\ntimeout_ms = 2000", text)
    p = tmp_path / "io.toml"
    p.write_text(text)
    return p


def test_the_test_files_ports_are_replaced_in_one_pass():
    text = "a 127.0.0.1:5502 b 127.0.0.1:5503 c 127.0.0.1:5504 d 127.0.0.1:55021"
    assert _with_ports(text, (5502, 5503, 5504), [55037, 38427, 5502]) == (
        "a 127.0.0.1:55037 b 127.0.0.1:38427 c 127.0.0.1:5502 d 127.0.0.1:55021")


# -- the file ------------------------------------------------------------------------------------

def test_the_example_file_maps_the_soybean_programs_io():
    cfg = load_io_config(str(EXAMPLE))
    assert set(cfg.modules) == {"analog", "counter", "dout"}
    assert [p.point for p in cfg.inputs] == ["AIW16", "AIW18", "HC0"]
    assert [p.point for p in cfg.outputs] == ["Q0.0"]
    aiw = cfg.inputs[0]
    assert aiw.on_stale == "fault" and cfg.inputs[2].on_stale == "hold"
    # 20 mA is the EM AE04's 27648 in its 0-20 mA range, 4 mA its 5530
    assert aiw.decode([20000]) == 27648 and aiw.decode([4000]) == 5530


BAD = [
    ("", "no [modules.NAME] table"),
    ("[modules.a]\nurl = 'tcp://h:1'\n", "no [[inputs]] and no [[outputs]]"),
    ("[modules.a]\n", "[modules.a]: 'url' is missing"),
    ("[modules.a]\nurl = 'ftp://h'\n", "[modules.a]: link 'ftp://h'"),
    ("[modules.a]\nurl = 'tcp://h:1'\npoll = 5\n", "unknown key(s) poll"),
    ("[modules.a]\nurl = 'tcp://h:1'\npoll_ms = 0\n", "'poll_ms' = 0 is not 1..10000 ms"),
    ("[modules.a]\nurl = 'tcp://h:1'\ndevice_id = 'x'\n", "'device_id' = 'x' is not"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'AIW17'\nmodule = 'a'\n"
     "table = 'input'\naddress = 0\n", "analog words start at even byte addresses"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'Q0.0'\nmodule = 'a'\n"
     "table = 'coil'\naddress = 0\n", "an input is an I, AIW, HC, M or V address"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[outputs]]\npoint = 'AIW16'\nmodule = 'a'\n"
     "table = 'holding'\naddress = 0\n", "an output is a Q, AQW, M or V address"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'AIW16'\nmodule = 'b'\n"
     "table = 'input'\naddress = 0\n", "no module 'b' (modules: a)"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'AIW16'\nmodule = 'a'\n"
     "table = 'fifo'\naddress = 0\n", "'table' = 'fifo' is not input or holding or discrete"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'AIW16'\nmodule = 'a'\n"
     "table = 'input'\naddress = 70000\n", "'address' = 70000 is not a register number"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'AIW16'\nmodule = 'a'\n"
     "table = 'input'\naddress = 0\ntype = 'int64'\n", "'type' = 'int64' is not int16"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'I0.4'\nmodule = 'a'\n"
     "table = 'input'\naddress = 0\n", "a bit point takes a bool"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'AIW16'\nmodule = 'a'\n"
     "table = 'input'\naddress = 0\nscale = 0\n", "'scale' = 0.0 is not a finite number"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'HC0'\nmodule = 'a'\n"
     "table = 'input'\naddress = 0\ntype = 'int32'\non_stale = 'fault'\n",
     "on_stale = 'fault' is for analog inputs"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[[inputs]]\npoint = 'AIW16'\nmodule = 'a'\n"
     "table = 'input'\naddress = 0\non_stale = 'panic'\n", "'on_stale' = 'panic' is not"),
    ("[modules.a]\nurl = 'tcp://h:1'\n" + "[[inputs]]\npoint = 'AIW16'\nmodule = 'a'\n"
     "table = 'input'\naddress = 0\n" * 2, "AIW16 is mapped twice"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[inputs]\n", "'inputs' must be an array of tables"),
    ("[modules.a]\nurl = 'tcp://h:1'\n[extra]\n", "unknown section(s) extra"),
    ("[modules.a\n", "not valid TOML"),
]


@pytest.mark.parametrize("text, says", BAD)
def test_a_bad_file_is_refused_naming_the_entry_and_why(tmp_path, text, says):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(IoConfigError) as e:
        load_io_config(str(p))
    assert says in str(e.value) and str(p) in str(e.value)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(IoConfigError, match="no such file"):
        load_io_config(str(tmp_path / "none.toml"))


def test_a_binary_file_or_a_folder_is_named_not_a_traceback(tmp_path):
    # serve --io on a binary file ended in UnicodeDecodeError's traceback
    p = tmp_path / "x.toml"
    p.write_bytes(b"\x88\xff[modules]")
    with pytest.raises(IoConfigError, match="x.toml: not a remote-I/O file .*UTF-8"):
        load_io_config(str(p))
    with pytest.raises(IoConfigError, match="a folder, not a remote-I/O file"):
        load_io_config(str(tmp_path))


# -- the registers -------------------------------------------------------------------------------

def _pt(typ, word_order="big", byte_swap=False, point="VD100", scale=1.0, offset=0.0):
    return IoPoint(point, "m", "holding", 0, typ, scale, offset, word_order, byte_swap)


@given(st.sampled_from(["int16", "uint16", "int32", "uint32"]),
       st.sampled_from(["big", "little"]), st.booleans(), st.data())
@settings(max_examples=examples(200), deadline=None)
def test_integer_registers_round_trip_in_any_word_and_byte_order(typ, order, swap, data):
    size, fmt = TYPES[typ]
    bits = 16 * size
    lo, hi = (0, (1 << bits) - 1) if fmt.isupper() else (-(1 << (bits - 1)),
                                                          (1 << (bits - 1)) - 1)
    v = data.draw(st.integers(lo, hi))
    p = _pt(typ, order, swap)
    regs = p.encode(v)
    assert len(regs) == size and all(0 <= r <= 0xFFFF for r in regs)
    assert p.decode_raw(regs) == v


def test_word_order_and_byte_swap_put_the_bytes_where_modules_do():
    assert _pt("int32").encode(0x11223344) == [0x1122, 0x3344]
    assert _pt("int32", "little").encode(0x11223344) == [0x3344, 0x1122]
    assert _pt("int32", byte_swap=True).encode(0x11223344) == [0x2211, 0x4433]
    assert _pt("float32").decode_raw(_pt("float32").encode(1.5)) == 1.5
    assert _pt("int16", point="AIW16", scale=2.0).decode([30000]) == 32767     # clamped INT
    assert _pt("float32", point="AIW16").decode(_pt("float32").encode(math.nan)) == 0


# -- the poller against the simulated modules ---------------------------------------------------

class Toggle:
    """Q0.0 set for 200 ms of every 400 ms."""

    def scan(self, image, now_ms):
        image.set_bit("Q", 0, 0, (now_ms % 400) < 200)


def _run(program, drivers, seconds):
    rt = Runtime(program, drivers, clock=RealClock())
    th = threading.Thread(target=rt.run, kwargs={"duration_ms": int(seconds * 1000)},
                          daemon=True)
    th.start()
    return rt, th


def test_inputs_come_from_the_modules_and_outputs_reach_the_world(tmp_path):
    cfg = load_io_config(str(_config(tmp_path, patient=True)))
    world = soybean_world(20, 0.3, 7)
    sim = SimIoModules(cfg, world).start()
    io = RemoteIO(cfg)
    rt, th = _run(Toggle(), [io], 20.0)
    try:
        assert until(lambda: io.polls > 50 and io.writes >= 3)
        # the image holds what the in-process bench gives at about the same moment
        img = rt.image
        from plc.image import ProcessImage
        ref = ProcessImage()
        world.read_inputs(ref, sim.now_ms())
        assert abs(img.HC[0] - ref.HC[0]) < 0.3 * 10 * 100      # within 100 ms of belt
        assert img.AIW[8] not in (0, 32767) and img.AIW[9] not in (0, 32767)
        assert not img.get_bit("M", 0, 1) and img.get_word("V", IO_STATUS_BASE + 2) == 0
        assert until(lambda: world.comb.commands >= 3)          # Q0.0 drives the comb
    finally:
        rt.request_stop()
        th.join(10)
        sim.stop()
    assert io.errors == 0 and io.summary()["last_error"] == {}


def test_a_changed_output_goes_out_at_once_not_at_its_modules_next_poll(tmp_path):
    """The comb's output module polled every 500 ms: Q0.0 changed by the scan reaches the
    module within the scan and one request (it waited for the module's next poll: 250 ms on
    the median)."""
    text = _config(tmp_path, patient=True).read_text()
    text = re.sub(r"(\[modules\.dout\][^\[]*?)poll_ms = \d+", r"\g<1>poll_ms = 500", text)
    assert "poll_ms = 500" in text
    (tmp_path / "io.toml").write_text(text)
    cfg = load_io_config(str(tmp_path / "io.toml"))
    world = soybean_world(20, 0.3, 7)
    sim = SimIoModules(cfg, world).start()
    io = RemoteIO(cfg)

    class Command:
        open = False

        def scan(self, image, now_ms):
            image.set_bit("Q", 0, 0, self.open)

    prog = Command()
    rt, th = _run(prog, [io], 20.0)
    try:
        assert until(lambda: io.polls > 10)
        took = command_delays(prog, lambda: world.comb.command)
    finally:
        rt.request_stop()
        th.join(10)
        sim.stop()
    assert took[3] < 0.1, took


def test_a_silent_module_is_stale_and_fails_safe(tmp_path):
    cfg = load_io_config(str(_config(tmp_path)))
    sim = SimIoModules(cfg, soybean_world(20, 0.3, 7)).start()
    io = RemoteIO(cfg)
    rt, th = _run(Toggle(), [io], 30.0)
    try:
        assert until(lambda: io.polls > 20 and rt.image.AIW[8] != 32767)
        hc = rt.image.HC[0]
        sim.stop()                                   # the modules go away
        img = rt.image
        # each module's inputs age out on their own last poll: wait for all three
        assert until(lambda: img.get_word("V", IO_STATUS_BASE + 2) == 3)   # three stale
        assert img.get_bit("M", 0, 1)
        assert img.AIW[8] == 32767 and img.AIW[9] == 32767   # "no value": a broken wire
        assert img.HC[0] >= hc                       # the counter holds its last count
        assert until(lambda: io.errors > 0 and img.get_word("V", IO_STATUS_BASE) > 0)
        scans = rt.stats.scans
        assert until(lambda: rt.stats.scans > scans + 20)    # the scan never waits for it
    finally:
        rt.request_stop()
        th.join(10)
    assert "cannot connect" in " ".join(io.summary()["last_error"].values()) or \
        "no answer" in " ".join(io.summary()["last_error"].values())


# -- the chain on the command line ---------------------------------------------------------------

def _cli(*args):
    return subprocess.Popen([sys.executable, "-m", "host.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_sim_io_and_serve_io_run_the_whole_chain(tmp_path):
    cfg = _config(tmp_path, patient=True)
    sim = _cli("sim-io", "--config", str(cfg), "--seconds", "9", "--json")
    try:
        line = sim.stderr.readline()
        assert "fieldplc sim-io: the soybean bench" in line, line
        serve = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--io", str(cfg),
                                "--port", str(free_port()), "--seconds", "5", "--json"],
                               capture_output=True, text=True, timeout=120)
        out, err = sim.communicate(timeout=60)
    finally:
        if sim.poll() is None:
            sim.kill()
    assert serve.returncode == 0, serve.stderr
    res = json.loads(serve.stdout)
    assert res["decided_plants"] >= 5 and res["faults"] == 0
    assert res["io"]["stale_inputs"] == 0 and res["io"]["writes"] >= 5
    assert res["io"]["polls"] > 500
    world = json.loads(out)
    assert world["comb_commands"] >= 5 and world["requests"] > 1000 and world["refused"] == 0


def cfg_modules(path):
    return load_io_config(str(path)).modules


def test_serve_io_without_modules_fails_safe(tmp_path):
    cfg = _config(tmp_path)
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--io", str(cfg), "--port",
                        str(free_port()), "--seconds", "2", "--json"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["faults"] >= 1 and res["decided_plants"] == 0      # the sensor fault: comb open
    assert res["io"]["stale_inputs"] == 3 and res["io"]["polls"] == 0
    assert "cannot connect" in res["io"]["last_error"]["analog"]
    # and without --json the console says it, a line for each module
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--io", str(cfg), "--port",
                        str(free_port()), "--seconds", "2"], capture_output=True, text=True,
                       timeout=60)
    said = [ln for ln in p.stderr.splitlines() if ln.startswith("remote I/O module ")]
    assert p.returncode == 0 and len(said) == len(cfg_modules(cfg)), p.stderr
    assert all("cannot connect" in ln for ln in said)


@pytest.mark.parametrize("args, says", [
    (["serve", "--io", "/nonexistent.toml"], "/nonexistent.toml: no such file"),
    (["sim-io", "--config", "/nonexistent.toml"], "/nonexistent.toml: no such file"),
])
def test_a_bad_io_file_on_the_command_line_is_refused(args, says):
    p = subprocess.run([sys.executable, "-m", "host.cli", *args, "--seconds", "1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr


def test_the_boom_example_file_and_serve_boom_io_failing_safe(tmp_path):
    """The boom's file maps its counters, end switches and drive outputs (a switch nobody can
    read counts as pressed: on_stale = true); with no module answering, serve --program boom
    runs and reports every input stale."""
    cfg = load_io_config(str(EXAMPLE.parent / "boom.toml"))
    assert [p.point for p in cfg.inputs] == ["HC1", "HC2", "I0.4", "I0.5"]
    assert [p.on_stale for p in cfg.inputs[2:]] == [True, True]
    text = _with_ports((EXAMPLE.parent / "boom.toml").read_text(), (5512, 5513, 5514))
    p = tmp_path / "boom.toml"
    p.write_text(text)
    r = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--program", "boom", "--io",
                        str(p), "--port", str(free_port()), "--seconds", "2", "--json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["program"] == "boom" and res["io"]["stale_inputs"] == 4
    assert res["io"]["polls"] == 0 and "cannot connect" in res["io"]["last_error"]["counter"]


def test_a_module_that_cannot_listen_is_named_with_its_port(tmp_path):
    # pymodbus said only "Could not start listen, please check address." for any of them
    import socket
    ports = [free_port() for _ in range(3)]
    taken = socket.socket()
    taken.bind(("127.0.0.1", ports[1]))
    taken.listen()
    try:
        cfg = load_io_config(str(_config(tmp_path, ports)))
        with pytest.raises(RuntimeError, match=rf"module counter on tcp://127.0.0.1:{ports[1]}: "
                                               rf"Address already in use"):
            SimIoModules(cfg, soybean_world(5, 0.3, 7)).start()
    finally:
        taken.close()
