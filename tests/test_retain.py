"""RETAIN as a PLC keeps it: what plc/ declares RETAIN (the parameter block, the counters)
survives a restart of serve, is stored atomically (never torn, whenever the process dies),
restored before the first scan with a line saying what or why not, and --cold-start clears it."""

import json
import os
import random
import re
import signal
import subprocess
import sys
import time

import pytest
from pymodbus.client import ModbusTcpClient

from host.modbus_map import MAPS
from host.net import free_loopback_port as free_port
from host.retain import RetainStore, retained_names
from host.runtime import Runtime, VirtualClock
from plc.boom_program import BoomProgram
from plc.soybean import SoybeanClassifier
from plc.soybean_program import SoybeanProgram
from tests.waits import until

N_MM = 3                    # holding register of n_mm (VW1006), default 9, range 0..100
SOY = MAPS["soybean"]


# -- the declarations ----------------------------------------------------------------------------

def test_retain_is_declared_in_plc_and_in_the_st():
    from plc import decl
    from host.st.command import ST_DIR
    for cls in (SoybeanProgram, SoybeanClassifier, BoomProgram):
        declared = decl.declared(cls)
        assert cls.RETAIN and all(n in declared for n in cls.RETAIN), cls.__name__
    st = (ST_DIR / "soybean_program.st").read_text()
    block = re.search(r"VAR RETAIN\n(.*?)END_VAR", st, re.S).group(1)
    assert {"vw", "pb", "fault_events"} == set(re.findall(r"^\s*(\w+)\s*:", block, re.M))
    fb = (ST_DIR / "soybean.st").read_text()
    out = re.search(r"VAR_OUTPUT RETAIN\n(.*?)END_VAR", fb, re.S).group(1)
    assert {"plants", "objects", "rejected"} == set(re.findall(r"^\s*(\w+)\s*:", out, re.M))
    assert retained_names(SoybeanProgram()) == ["fault_events", "classifier.plants",
                                                "classifier.objects", "classifier.rejected"]


# -- the store -----------------------------------------------------------------------------------

def _run(path, engine="python", cold=False, scans=300, n_mm=None):
    from host.session import soybean_world
    from host.st.engine import make_program
    prog = make_program(SoybeanProgram(), engine)
    msgs = []
    store = RetainStore(str(path), SOY, cold=cold, log=msgs.append, program=prog)
    rt = Runtime(prog, [soybean_world(10, 0.3, 3), store], clock=VirtualClock())
    rt.run(scans=5)
    if n_mm is not None:
        rt.image.set_word("V", SOY.hold_start + 2 * N_MM, n_mm)   # as a client writes it
    rt.run(scans=scans)
    return prog, store, msgs, rt


@pytest.mark.parametrize("engine", ["python", "st"])
def test_the_block_and_the_counters_come_back_after_a_restart(tmp_path, engine):
    path = tmp_path / "r.json"
    prog, store, msgs, _ = _run(path, engine, n_mm=12)
    assert msgs == [f"retain: {path} does not exist yet: cold start"]
    # (the writer thread coalesces the changes made while it writes: in virtual time 300 scans
    # can all fall within one fsync, so one save is all a busy machine may take)
    assert prog.pb.n_mm == 12 and prog.classifier.plants > 0 and store.saves >= 1
    kept = (prog.classifier.plants, prog.classifier.objects, prog.classifier.rejected)
    doc = json.loads(path.read_text())
    assert doc["params"][N_MM] == 12 and doc["counters"]["classifier.plants"] == kept[0]
    prog2, _, msgs2, rt2 = _run(path, engine, scans=1)
    assert msgs2[0].startswith(f"retain: restored the parameter block (28 words) and "
                               f"fault_events 0, classifier.plants {kept[0]}")
    assert prog2.pb.n_mm == 12 and rt2.image.get_word("V", SOY.hold_start + 2 * N_MM) == 12
    assert (prog2.classifier.plants, prog2.classifier.objects) >= kept[:2]


def test_cold_start_takes_the_defaults_and_resets_the_file(tmp_path):
    path = tmp_path / "r.json"
    _run(path, n_mm=12)
    prog, _, msgs, _ = _run(path, cold=True, scans=1)
    assert msgs == [f"retain: cold start (--cold-start): {path} reset to the defaults"]
    assert prog.pb.n_mm == 9 and json.loads(path.read_text())["params"][N_MM] == 9


@pytest.mark.parametrize("damage, says", [
    (lambda d: "{not json", "is corrupt"),
    (lambda d: json.dumps({**d, "layout": "0123456789abcdef"}), "from another program or layout"),
    (lambda d: json.dumps({**d, "params": d["params"][:-1]}), "is incomplete"),
    (lambda d: json.dumps({**d, "format": 99}), "not a retain file of this format"),
    (lambda d: json.dumps({**d, "params": [500] + d["params"][1:]}),
     "holds a parameter block the program refuses"),
])
def test_a_file_that_cannot_be_used_is_named_and_the_start_is_cold(tmp_path, damage, says):
    path = tmp_path / "r.json"
    _run(path, n_mm=12)
    path.write_text(damage(json.loads(path.read_text())))
    prog, _, msgs, _ = _run(path, scans=1)
    assert says in msgs[0] and msgs[0].endswith("cold start") and prog.pb.n_mm == 9


def test_a_boom_file_is_not_a_soybean_file(tmp_path):
    path = tmp_path / "r.json"
    store = RetainStore(str(path), MAPS["boom"], program=BoomProgram())
    from plc.image import ProcessImage
    store._write(store.snapshot(ProcessImage()))
    _, _, msgs, _ = _run(path, scans=1)
    assert "from another program or layout (BoomProgram" in msgs[0]


# -- serve, killed and restarted -----------------------------------------------------------------

ENV = {k: v for k, v in os.environ.items() if k != "FIELDPLC_RETAIN"}


def _serve(path, *extra):
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "serve", "--port", str(port),
                          "--retain", str(path), "--seconds", "120", "--json", *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=2)
    assert until(lambda: p.poll() is None and c.connect(), 60.0), p.stderr.read() if \
        p.poll() is not None else "no server"
    # the first scan has published the block in force (before it every request is answered
    # busy, 06)
    assert until(lambda: not c.read_holding_registers(0, count=1).isError(), 30.0)
    return p, c


def _stored(path):
    return json.loads(path.read_text())["params"][N_MM]


def _restarted(path):
    """serve started again on ``path``: n_mm as Modbus reads it, then stopped with SIGTERM;
    (registers, stdout, stderr)."""
    p, c = _serve(path)
    try:
        regs = c.read_holding_registers(N_MM, count=1).registers
    finally:
        c.close()
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    return regs, out, err


def test_a_parameter_written_over_modbus_survives_sigkill_and_restart(tmp_path):
    path = tmp_path / "retain.json"
    p, c = _serve(path)
    try:
        r = c.write_register(N_MM, 12)
        assert not r.isError(), r
        assert until(lambda: path.exists() and _stored(path) == 12)
    finally:
        c.close()
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=30)
    regs, out, err = _restarted(path)
    assert regs == [12]
    assert f"retain: restored the parameter block (28 words)" in err
    assert json.loads(out)["retain"]["restored"] is True


def test_a_parameter_written_over_s7_survives_sigkill_and_restart(tmp_path):
    snap7 = pytest.importorskip("snap7")
    from snap7.client import Client
    path = tmp_path / "retain.json"
    s7 = free_port()
    p, c = _serve(path, "--s7-port", str(s7))
    c.close()
    k = Client()
    try:
        assert until(lambda: (k.connect("127.0.0.1", 0, 1, s7), True)[1], 30.0)
        k.db_write(1, SOY.hold_start + 2 * N_MM, bytearray((13).to_bytes(2, "big")))
        assert until(lambda: path.exists() and _stored(path) == 13)
        k.disconnect()
    finally:
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=30)
    regs, _, _ = _restarted(path)
    assert regs == [13]


def test_sigkill_during_writes_never_leaves_a_torn_file(tmp_path):
    """A client writes n_mm = 10, 11, 10, ... as fast as it can; the process is killed at a
    random moment, five times: the file is whole every time, its block one the program takes,
    n_mm one of the values written."""
    path = tmp_path / "retain.json"
    rng = random.Random(5)
    for _ in range(5):
        p, c = _serve(path)
        try:
            end = time.monotonic() + rng.uniform(0.3, 1.5)
            v = 10
            while time.monotonic() < end:
                c.write_register(N_MM, v)
                v = 21 - v
        finally:
            c.close()
            p.send_signal(signal.SIGKILL)
            p.communicate(timeout=30)
        doc = json.loads(path.read_text())            # whole: it parses
        SOY.block.from_words(doc["params"])           # and the program takes it
        assert doc["params"][N_MM] in (9, 10, 11)


def test_cold_start_on_the_command_line(tmp_path):
    path = tmp_path / "retain.json"
    p, c = _serve(path)
    try:
        c.write_register(N_MM, 12)
        assert until(lambda: path.exists() and _stored(path) == 12)
    finally:
        c.close()
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=30)
    p, c = _serve(path, "--cold-start")
    try:
        assert c.read_holding_registers(N_MM, count=1).registers == [9]
        assert _stored(path) == 9
    finally:
        c.close()
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=30)


def test_cold_start_without_a_retain_file_is_refused():
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--no-retain", "--cold-start",
                        "--seconds", "1"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--cold-start clears the retain file" in p.stderr


def test_a_save_that_fails_is_counted_said_and_cleared_when_saving_works_again(tmp_path):
    # a save that failed (a full disk, the folder gone) was only counted in the JSON: serve's
    # console said nothing, and the file kept the old block without a word
    folder = tmp_path / "d"
    folder.mkdir()
    path = folder / "r.json"
    prog, store, _, rt = _run(path, scans=5)
    folder.rename(tmp_path / "gone")
    folder.write_text("a file where the folder was")          # every save now fails
    from host.cli import _retain_watch
    watch = _retain_watch(store)[0]
    rt.image.set_word("V", SOY.hold_start + 2 * N_MM, 12)
    rt.run(scans=3)
    assert until(lambda: store.errors >= 1)
    assert store.error.startswith(f"cannot write {path}: ") and store.last_error == store.error
    assert watch.check() is None                               # said once it holds a check
    assert watch.check() == f"retain: cannot write {path}: {store.error.split(': ', 1)[1]}"
    folder.unlink()
    folder.mkdir()
    rt.image.set_word("V", SOY.hold_start + 2 * N_MM, 13)
    rt.run(scans=3)
    assert until(lambda: store.error == "")
    watch.check()
    assert watch.check() == f"retain: {path} saved again"
    assert store.last_error and store.summary()["errors"] == store.errors
    rt.close()
    assert _stored(path) == 13


def test_a_retain_file_that_cannot_be_written_is_refused_before_the_start(tmp_path):
    # the permission bits let root through: /proc refuses a new file all the same, and serve
    # used to run with every save failing
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--retain", "/proc/r.json",
                        "--seconds", "1", "--port", str(free_port())],
                       capture_output=True, text=True, timeout=60, env=ENV)
    assert p.returncode == 2 and "cannot write to --retain /proc" in p.stderr
    assert "Traceback" not in p.stderr and "Modbus TCP on" not in p.stderr


@pytest.mark.parametrize("where, value, says", [
    ("counter", "abc", "= 'abc' is no value of its type INT"),
    ("counter", 1.5, "= 1.5 is no value of its type INT"),
    ("counter", None, "= None is no value of its type INT"),
    ("counter", 2 ** 70, f"= {2 ** 70} is no value of its type INT"),
    ("counter", True, "= True is no value of its type INT"),
    ("param", float("inf"), "parameter word 3 = inf is no value of an INT"),
    ("param", [], "parameter word 3 = [] is no value of an INT"),
    ("param", 40000, "parameter word 3 = 40000 is no value of an INT"),
])
def test_a_retain_file_with_a_value_its_variable_cannot_hold_is_a_cold_start(tmp_path, where,
                                                                             value, says):
    # a damaged file's value ended serve's start in a traceback (int() of a list, of inf),
    # or went into an INT counter that cannot hold it (2**70, 1.5 as 1)
    path = tmp_path / "r.json"
    _run(path, n_mm=12, scans=20)[3].close()
    doc = json.loads(path.read_text())
    if where == "counter":
        doc["counters"]["classifier.plants"] = value
    else:
        doc["params"][N_MM] = value
    path.write_text(json.dumps(doc))
    prog, store, msgs, rt = _run(path, scans=3)
    rt.close()
    assert any(says in m and m.endswith("cold start") for m in msgs), msgs
    assert prog.classifier.plants < 32768 and prog.pb.n_mm == 9      # the defaults


from hypothesis import HealthCheck, given, settings                      # noqa: E402
from hypothesis import strategies as st                                  # noqa: E402

_JSONISH = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(),
                        lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(), c,
                                                                            max_size=3),
                        max_leaves=5)


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_any_damage_to_a_retain_file_is_a_cold_start_or_a_sound_restore(tmp_path, data):
    # (the property behind the mutated files that ended serve's start in a traceback)
    path = tmp_path / "r.json"
    if not path.exists():
        _run(path, n_mm=12, scans=20)[3].close()
    doc = json.loads(path.read_text())
    key = data.draw(st.sampled_from(["params", "counters", "format", "layout", "whole"]))
    if key == "params":
        doc["params"][data.draw(st.integers(0, len(doc["params"]) - 1))] = data.draw(_JSONISH)
    elif key == "counters":
        doc["counters"][data.draw(st.sampled_from(sorted(doc["counters"])))] = \
            data.draw(_JSONISH)
    elif key == "whole":
        doc = data.draw(_JSONISH)
    else:
        doc[key] = data.draw(_JSONISH)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    prog = SoybeanProgram()
    store = RetainStore(str(bad), SOY, program=prog)
    got, why = store.read()
    if got is None:
        assert why.startswith("retain: ") and why.endswith("cold start")
    else:
        # restored: every value one its variable holds
        assert all(-32768 <= w <= 32767 for w in got["params"])
        assert all(-32768 <= v <= 32767 for v in got["counters"].values())
