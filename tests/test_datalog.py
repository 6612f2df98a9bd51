"""The 10 ms data log and its replay."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from host.datalog import COLUMNS, DataLog, LogError, replay
from host.session import run_session


@pytest.mark.parametrize("model", ["paper-optimized", "adaptive"])
def test_a_recorded_log_replays_bit_for_bit(tmp_path, model):
    res = run_session(4.0, 0.4, model, 3, False, log_prefix=str(tmp_path / "log"))
    rep = replay(res["log"])
    assert rep.scans == 400 and rep.mismatches == 0


def test_replay_finds_a_changed_output(tmp_path):
    res = run_session(3.0, 0.3, "paper-optimized", 3, False, log_prefix=str(tmp_path / "log"))
    path = res["log"][0]
    lines = open(path).read().splitlines()
    head = [i for i, ln in enumerate(lines) if ln.startswith("t_ms")][0]
    cols = lines[head + 50].split(",")
    cols[COLUMNS.index("plants")] = str(int(cols[COLUMNS.index("plants")]) + 1)
    lines[head + 50] = ",".join(cols)
    open(path, "w").write("\n".join(lines) + "\n")
    rep = replay([path])
    assert rep.mismatches == 1
    assert rep.first_mismatch["differs"] == {"plants": {"logged": cols[COLUMNS.index("plants")],
                                                       "replayed": str(int(cols[COLUMNS.index("plants")]) - 1)}}


def test_logs_rotate_by_size_and_replay_across_parts(tmp_path):
    from host.runtime import Runtime, VirtualClock
    import numpy as np
    from plc.soybean_program import SoybeanProgram
    from sim.plants import draw_plant_population, lay_out_row
    from sim.soybean_bench import SoybeanBench

    rng = np.random.default_rng(2)
    objs = lay_out_row(rng, draw_plant_population(rng, 20))
    prog = SoybeanProgram()
    log = DataLog(str(tmp_path / "r"), prog, max_bytes=20_000)
    Runtime(prog, [SoybeanBench(objs, 0.3, rng), log], clock=VirtualClock()).run(scans=1500)
    assert len(log.files) >= 3
    for f in log.files:
        assert os.path.getsize(f) < 20_000 + 400
        assert open(f).readline().startswith("# fieldplc data log")
    rep = replay(log.files)
    assert rep.scans == 1500 and rep.mismatches == 0


def test_a_killed_process_leaves_a_readable_log(tmp_path):
    prefix = str(tmp_path / "k")
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "run", "--realtime", "--seconds",
                          "60", "--log", prefix, "--quiet"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        f = prefix + "-0000.csv"
        deadline = time.monotonic() + 50     # generous: a loaded machine is slow, not wrong
        while time.monotonic() < deadline and (not os.path.exists(f) or
                                               os.path.getsize(f) < 20_000):
            time.sleep(0.1)
        assert os.path.exists(f) and os.path.getsize(f) >= 20_000, "the log never grew"
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    rep = replay([f])
    assert rep.scans > 50 and rep.mismatches == 0


@pytest.mark.parametrize("content, words", [
    ("t_ms,x\n1,2\n", "not a fieldplc data log"),
    ("", "not a fieldplc data log"),
    ("# program parameters at start: zz\n", "not hex"),
])
def test_bad_logs_are_named(tmp_path, content, words):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(LogError, match=words):
        replay([str(p)])


def test_replay_cli_missing_file():
    p = subprocess.run([sys.executable, "-m", "host.cli", "replay", "/nonexistent.csv"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "/nonexistent.csv" in p.stderr and "Traceback" not in p.stderr


def test_replay_cli_json(tmp_path):
    res = run_session(2.0, 0.3, "paper-optimized", 1, False, log_prefix=str(tmp_path / "c"))
    p = subprocess.run([sys.executable, "-m", "host.cli", "replay", *res["log"], "--json"],
                       capture_output=True, text=True, check=True)
    obj = json.loads(p.stdout)
    assert obj["match"] and obj["scans"] == 200


def _damaged(tmp_path, edit):
    """A 3 s log with ``edit(lines, head)`` applied to its lines (head: the header's index)."""
    res = run_session(3.0, 0.3, "paper-optimized", 3, False, log_prefix=str(tmp_path / "d"))
    path = res["log"][0]
    lines = open(path).read().splitlines(keepends=True)
    head = [i for i, ln in enumerate(lines) if ln.startswith("t_ms")][0]
    text = edit(lines, head)
    open(path, "w").write(text)
    return path, head


def test_a_row_cut_short_in_the_middle_is_damage_not_the_end(tmp_path):
    # it used to end the replay there and report every output matching (26 of 300 scans)
    def edit(lines, head):
        lines[head + 40] = lines[head + 40][:25] + "\n"
        return "".join(lines)
    path, head = _damaged(tmp_path, edit)
    with pytest.raises(LogError, match=rf"line {head + 41}: a row cut short .* rows after it"):
        replay([path])


def test_a_carriage_return_inside_a_row_is_damage_named_by_its_line(tmp_path):
    # (found by flipping random bytes of a log: csv's own error ended replay in a traceback)
    def edit(lines, head):
        lines[head + 40] = lines[head + 40][:10] + "\r" + lines[head + 40][11:]
        return "".join(lines)
    path, head = _damaged(tmp_path, edit)
    with pytest.raises(LogError, match=rf"line {head + 41}: not a CSV row \(new-line "
                                       rf"character seen in unquoted field.*damaged there"):
        replay([path])


@pytest.mark.parametrize("where", ["comment", "row"])
def test_a_byte_that_is_not_text_names_its_line(tmp_path, where):
    # a binary file or a damaged byte ended in UnicodeDecodeError's traceback; in the
    # parameter line's comments it was "not hex"
    res = run_session(3.0, 0.3, "paper-optimized", 3, False, log_prefix=str(tmp_path / "d"))
    path = res["log"][0]
    data = open(path, "rb").read().split(b"\n")
    head = [i for i, ln in enumerate(data) if ln.startswith(b"t_ms")][0]
    i = 1 if where == "comment" else head + 30
    data[i] = data[i][:3] + b"\xff\xfe" + data[i][3:]
    open(path, "wb").write(b"\n".join(data))
    with pytest.raises(LogError, match=rf"line {i + 1}: not UTF-8 text"):
        replay([path])
    p = subprocess.run([sys.executable, "-m", "host.cli", "replay", path],
                       capture_output=True, text=True)
    assert p.returncode == 2 and f"line {i + 1}: not UTF-8" in p.stderr
    assert "Traceback" not in p.stderr


def test_a_binary_file_is_not_a_log(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(LogError, match="line 1: not UTF-8 text"):
        replay([str(p)])


def test_a_last_row_cut_short_is_said_and_not_replayed(tmp_path):
    def edit(lines, head):
        return "".join(lines)[:-7]            # killed mid-write: no newline, a field short
    path, head = _damaged(tmp_path, edit)
    rep = replay([path])
    assert rep.scans == 299 and rep.mismatches == 0
    assert rep.cut_short == [{"file": path, "line": head + 301}]
    p = subprocess.run([sys.executable, "-m", "host.cli", "replay", path], capture_output=True,
                       text=True)
    assert p.returncode == 0 and f"line {head + 301}: the last row is cut short" in p.stdout


@pytest.mark.parametrize("column, value, says", [
    ("AIW16", "12a", "column AIW16 = '12a' is not an integer"),
    # int() took these, the logger never writes them
    ("AIW16", " 12", "column AIW16 = ' 12' is not an integer"),
    ("HC0", "1_000", "column HC0 = '1_000' is not an integer"),
    ("isr", "1/--2/3", "column isr: '1/--2/3' is not a sample"),
    ("isr", "1/2", "column isr: '1/2' is not a sample"),
    ("params", "00ff", "column params is not the parameter block"),
])
def test_a_bad_value_names_its_line_and_column(tmp_path, column, value, says):
    def edit(lines, head):
        cols = lines[head + 10].rstrip("\n").split(",")
        cols[COLUMNS.index(column)] = value
        lines[head + 10] = ",".join(cols) + "\n"
        return "".join(lines)
    path, head = _damaged(tmp_path, edit)
    with pytest.raises(LogError, match=rf"line {head + 11}: {says}"):
        replay([path])


# -- the boom program's log: its located I/O by S7 address --------------------------------------

def _boom_log(tmp_path, engine="python", seconds=3.0, layout="s-shape"):
    from host.boom_session import run_tracking
    m, _, _ = run_tracking(layout, "improved", 1.0, seconds * 1.0, seed=7,
                           duration_ms=int(seconds * 1000), engine=engine,
                           log_prefix=str(tmp_path / "boom"))
    return m["log"]


@pytest.mark.parametrize("engine", ["python", "st"])
def test_a_boom_log_replays_bit_for_bit_on_either_engine(tmp_path, engine):
    files = _boom_log(tmp_path, engine)
    head = open(files[0]).read().splitlines()
    assert head[0].startswith("# fieldplc data log, boom program")
    assert "t_ms,HC1,HC2,I0.4,I0.5,VW1200,VW1202,VB1206,V1207.0,V1207.1,params,Q0.0,Q0.2," \
           "Q0.3,status" in head
    for replay_engine in ("python", "st"):
        rep = replay(files, engine=replay_engine)
        assert rep.scans == 300 and rep.mismatches == 0, rep.first_mismatch
    # the boom moved: the log holds changing outputs, not 300 copies of one row
    rows = [ln.split(",") for ln in head if ln[:1].isdigit()]
    assert len({r[-1] for r in rows}) > 10 and len({tuple(r[11:14]) for r in rows}) > 1


@pytest.mark.parametrize("column, change", [("Q0.2", lambda v: str(1 - int(v))),
                                            ("status", lambda v: "ff" + v[2:])])
def test_replay_finds_a_changed_boom_output(tmp_path, column, change):
    path = _boom_log(tmp_path)[0]
    lines = open(path).read().splitlines()
    head = [i for i, ln in enumerate(lines) if ln.startswith("t_ms")][0]
    names = lines[head].split(",")
    cols = lines[head + 120].split(",")
    was = cols[names.index(column)]
    cols[names.index(column)] = change(was)
    lines[head + 120] = ",".join(cols)
    open(path, "w").write("\n".join(lines) + "\n")
    rep = replay([path])
    assert rep.mismatches == 1 and rep.first_mismatch["line"] == head + 121
    assert rep.first_mismatch["differs"] == {column: {"logged": cols[names.index(column)],
                                                      "replayed": was}}


def test_a_changed_guidance_input_changes_what_the_boom_does(tmp_path):
    # replay feeds the logged inputs: an offset forced to +80 cm from the second second on is
    # a different run (the logged outputs no longer match)
    path = _boom_log(tmp_path)[0]
    lines = open(path).read().splitlines()
    head = [i for i, ln in enumerate(lines) if ln.startswith("t_ms")][0]
    k = lines[head].split(",").index("VW1202")
    for i in range(head + 100, len(lines)):
        cols = lines[i].split(",")
        cols[k] = "800"
        lines[i] = ",".join(cols)
    open(path, "w").write("\n".join(lines) + "\n")
    assert replay([path]).mismatches > 0


def test_a_damaged_boom_log_is_named(tmp_path):
    path = _boom_log(tmp_path)[0]
    lines = open(path).read().splitlines()
    head = [i for i, ln in enumerate(lines) if ln.startswith("t_ms")][0]
    lines[head + 10] = lines[head + 10].replace(",", ",x", 1)         # t_ms no integer... HC1
    open(path, "w").write("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=rf"line {head + 11}: column HC1 = 'x\d+' is not an "
                                       r"integer"):
        replay([path])
    for bad in ("--5", "\u00b2"):          # isdigit() passed these: a StopIteration, no column
        lines[head + 10] = ",".join([lines[head + 10].split(",")[0], bad,
                                     *lines[head + 10].split(",")[2:]])
        open(path, "w").write("\n".join(lines) + "\n")
        with pytest.raises(LogError, match=rf"line {head + 11}: column HC1 = '{bad}' is not an "
                                           r"integer"):
            replay([path])
    lines[head + 10] = lines[head + 10][:15]                          # cut short mid-log
    open(path, "w").write("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=rf"line {head + 11}: a row cut short"):
        replay([path])


def test_serve_boom_writes_its_log(tmp_path):
    from host.net import free_loopback_port
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--program", "boom",
                        "--seconds", "2", "--port", str(free_loopback_port()), "--no-retain",
                        "--log", str(tmp_path / "b")], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    assert f"data log: {tmp_path / 'b'}-0000.csv" in p.stdout
    rep = replay([str(tmp_path / "b-0000.csv")])
    assert rep.mismatches == 0 and rep.scans >= 150


def test_a_log_that_cannot_be_written_stops_and_the_program_runs_on(tmp_path):
    # a full disk ended the run (serve too): the runtime took the log's OSError for the
    # program's, and the run's results were lost with it
    import errno
    from host.runtime import Runtime, VirtualClock
    import numpy as np
    from plc.soybean_program import SoybeanProgram
    from sim.plants import draw_plant_population, lay_out_row
    from sim.soybean_bench import SoybeanBench

    class Full:
        def write(self, text):
            raise OSError(errno.ENOSPC, "No space left on device")

        def flush(self):
            pass

        def close(self):
            raise OSError(errno.ENOSPC, "No space left on device")

    rng = np.random.default_rng(2)
    objs = lay_out_row(rng, draw_plant_population(rng, 20))
    prog = SoybeanProgram()
    log = DataLog(str(tmp_path / "r"), prog)
    rt = Runtime(prog, [SoybeanBench(objs, 0.3, rng), log], clock=VirtualClock())
    for _ in range(50):
        rt.step()
    real, log._f = log._f, Full()                 # the disk is full from the 51st row on
    log._writer = __import__("csv").writer(log._f)
    for _ in range(30):
        rt.step()                                 # no error: the program runs on
    real.close()
    rt.close()
    assert rt.tick == 80 and log.rows == 50 and log.lost == 30
    assert log.error == (f"cannot write {tmp_path / 'r'}-0000.csv: No space left on device; "
                         f"the log stopped at t = 500 ms (50 rows logged)")
    assert log.summary() == {"log": log.files, "log_error": log.error, "log_rows_lost": 30}
    rep = replay(log.files)                       # what was logged is all there
    assert rep.scans == 50 and rep.mismatches == 0


def test_run_says_a_log_that_stopped_and_reports_its_results(tmp_path):
    # /dev/full refuses every write with ENOSPC, as a full disk does
    os.symlink("/dev/full", tmp_path / "s-0000.csv")
    p = subprocess.run([sys.executable, "-m", "host.cli", "run", "--seconds", "2", "--log",
                        str(tmp_path / "s"), "--json", "--quiet"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-800:]
    res = json.loads(p.stdout)
    assert res["scans"] == 200 and res["log_rows_lost"] == 200
    assert "No space left on device" in res["log_error"]
    assert f"data log: {res['log_error']}; 200 rows not logged" in p.stderr
    assert "Traceback" not in p.stderr


def test_a_second_log_at_a_prefix_keeps_the_first_and_replay_takes_one_log(tmp_path):
    # the second run overwrote part 0 and left the first run's later parts beside it:
    # `replay PREFIX-*.csv` then found the program different in every scan after part 0
    import glob
    from host.runtime import Runtime, VirtualClock
    import numpy as np
    from plc.soybean_program import SoybeanProgram
    from sim.plants import draw_plant_population, lay_out_row
    from sim.soybean_bench import SoybeanBench

    def logged(scans):
        rng = np.random.default_rng(2)
        objs = lay_out_row(rng, draw_plant_population(rng, 20))
        prog = SoybeanProgram()
        log = DataLog(str(tmp_path / "r"), prog, max_bytes=20_000)
        Runtime(prog, [SoybeanBench(objs, 0.3, rng), log], clock=VirtualClock()).run(
            scans=scans)
        return log

    first = logged(1500)
    assert len(first.files) >= 3 and not first.kept
    second = logged(100)
    assert second.files == [str(tmp_path / "r-0000.csv")]
    assert len(second.kept) == len(first.files)
    assert all(k.startswith(str(tmp_path / "r@")) for k in second.kept)
    assert sorted(glob.glob(str(tmp_path / "r-*.csv"))) == second.files
    assert second.summary()["log_previous_kept"] == second.kept
    assert replay([str(tmp_path / "r-*.csv")]).mismatches == 0
    kept = replay(second.kept)
    assert kept.scans == 1500 and kept.mismatches == 0         # the first run, whole
    with pytest.raises(LogError, match=r"is part 1 of run .*, not of run .*: the files are "
                                       r"not one log"):
        replay([second.files[0], second.kept[1]])
    with pytest.raises(LogError, match=r"is part 1 of its log: a replay starts at part 0"):
        replay(second.kept[1:])
    with pytest.raises(LogError, match=r"is part 2 of its log, where part 1 belongs"):
        replay([second.kept[0], second.kept[2]])


_GOOD_LOG: dict = {}


def _good_log(kind: str = "soybean") -> bytes:
    """A 1 s log's bytes (the soybean program's or the boom's), made once."""
    if kind not in _GOOD_LOG:
        import pathlib
        import tempfile
        with tempfile.TemporaryDirectory() as d:
            if kind == "soybean":
                f = run_session(1.0, 0.3, "paper-optimized", 3, False,
                                log_prefix=f"{d}/g")["log"][0]
            else:
                f = _boom_log(pathlib.Path(d), seconds=1.0)[0]
            _GOOD_LOG[kind] = open(f, "rb").read()
    return _GOOD_LOG[kind]


from hypothesis import HealthCheck, given, settings                      # noqa: E402
from hypothesis import strategies as st                                  # noqa: E402


@settings(max_examples=100, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(["set", "del", "ins"]), st.floats(0, 1),
                          st.one_of(st.binary(min_size=1, max_size=4),
                                    st.sampled_from([b"\r", b"\n", b",", b'"', b"\x00", b"#",
                                                     b"\xff", b"-", b"--", b" ", b"_",
                                                     "\u00b2".encode(), b"9" * 30]))),
                min_size=1, max_size=6), st.sampled_from(["soybean", "boom"]))
def test_a_damaged_log_replays_or_is_named_never_a_traceback(tmp_path, edits, kind):
    # (the property behind the random byte flips that found csv's own error and, in a boom
    # log, a StopIteration in session 20)
    data = bytearray(_good_log(kind))
    for op, where, b in edits:
        i = int(where * (len(data) - 1))
        if op == "set":
            data[i:i + len(b)] = b
        elif op == "del":
            del data[i:i + len(b)]
        else:
            data[i:i] = b
    p = tmp_path / "x-0000.csv"
    p.write_bytes(bytes(data))
    try:
        rep = replay([str(p)])
    except LogError as exc:
        assert str(exc)                                  # named
    else:
        assert rep.scans >= 0 and rep.mismatches <= rep.scans


def test_a_part_that_cannot_be_opened_stops_the_log_after_the_rows_it_holds(tmp_path,
                                                                            monkeypatch):
    import errno
    from host.runtime import Runtime, VirtualClock
    import numpy as np
    from plc.soybean_program import SoybeanProgram
    from sim.plants import draw_plant_population, lay_out_row
    from sim.soybean_bench import SoybeanBench

    rng = np.random.default_rng(2)
    objs = lay_out_row(rng, draw_plant_population(rng, 20))
    prog = SoybeanProgram()
    log = DataLog(str(tmp_path / "r"), prog, max_bytes=20_000)
    rt = Runtime(prog, [SoybeanBench(objs, 0.3, rng), log], clock=VirtualClock())
    rt.step()                                          # part 0 open
    real = log._next_part

    def refused():
        real()
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(log, "_next_part", refused)
    for _ in range(1499):
        rt.step()
    rt.close()
    assert log.error.startswith(f"cannot write {tmp_path / 'r'}-0001.csv: No space left")
    assert log.rows + log.lost == 1500 and log.rows > 0
    rep = replay(log.files[:1])                        # the rows of part 0, every one of them
    assert rep.scans == log.rows and rep.mismatches == 0
