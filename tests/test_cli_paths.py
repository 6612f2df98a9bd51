"""The command line's paths end to end, checked by value: the recognition experiment (both
analog-module models), `serve --read-only`, the servo link (`--servo`, `--sim-servo`), the
boom's `--layout` / `--controller`, `run --realtime --modbus-port` (the `make run` path, short)
and `bench --only` on a tiny budget."""

import contextlib
import io
import json
import signal
import subprocess
import sys

import pytest
from pymodbus.client import ModbusTcpClient

from host.cli import main
from host.experiments.soybean import recognition_bars, recognition_experiment
from host.modbus_map import STATUS_REGS
from host.net import free_loopback_port as free_port
from plc.soybean_params import MODEL_CODES, SoybeanParams
from sim.servo_drive import SimServoDrive
from tests.waits import until as _until


def _json_of(argv):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    text = out.getvalue()
    assert text.count("\n") == 1            # one JSON object, nothing else on stdout
    return json.loads(text)


def _fieldplc(*args):
    return subprocess.Popen([sys.executable, "-m", "host.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _finish(p, timeout=60):
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    return json.loads(out)


def _client(port):
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=2)
    assert _until(c.connect, 30.0, 0.2), f"no Modbus server on port {port}"
    return c


# -- experiment soybean-recognition ------------------------------------------------------------------

@pytest.fixture(scope="module")
def recognition_instant():
    return _json_of(["experiment", "soybean-recognition", "--passes", "1", "--json",
                     "--quiet"])


def test_recognition_cli_is_the_experiment(recognition_instant):
    r = recognition_instant
    assert r["ai_model"] == "instant" and r["passes"] == 1 and len(r["plants"]) == 8
    assert r["bars_missed"] == recognition_bars(r)
    assert {k: v for k, v in r.items() if k != "bars_missed"} == json.loads(json.dumps(
        recognition_experiment(passes=1)))
    # what the paper's Table 4 has at 0.2 m/s for the height condition, and our model
    assert r["rates"]["height"]["0.2"] == 1.0
    assert all(r["rates"]["adaptive"][v] == 1.0 for v in ("0.2", "0.3", "0.4", "0.5"))
    for model, row in r["rates"].items():
        assert all(k * 0.125 == pytest.approx(v) for v in row.values()
                   for k in [round(v * 8)])  # eight plants: multiples of 1/8


def test_recognition_cli_with_the_integrating_module(recognition_instant):
    r = _json_of(["experiment", "soybean-recognition", "--passes", "1", "--ai", "integrating",
                  "--json", "--quiet"])
    assert r["ai_model"] == "integrating"
    assert {k: v for k, v in r.items() if k != "bars_missed"} == json.loads(json.dumps(
        recognition_experiment(passes=1, ai_model="integrating")))
    # the module's integration smears the narrow stems: some model sees other counts
    assert r["recognised"] != recognition_instant["recognised"]


# -- serve ----------------------------------------------------------------------------------------

def test_serve_read_only_refuses_writes_and_reports_them():
    port = free_port()
    p = _fieldplc("serve", "--port", str(port), "--read-only", "--seconds", "60", "--json")
    try:
        c = _client(port)
        assert _until(lambda: c.read_holding_registers(0, count=1, device_id=1).registers ==
                      [MODEL_CODES["paper-optimized"]])
        r = c.write_register(SoybeanParams.address_of("m_mm") // 2 - 500, 12, device_id=1)
        assert r.isError() and r.exception_code == 1
        assert c.read_holding_registers(4, count=1, device_id=1).registers == [9]
        c.close()
        p.send_signal(signal.SIGTERM)
        res = _finish(p)
    finally:
        if p.poll() is None:
            p.kill()
    assert res["read_only"] is True and res["modbus_refused"]["1"] == 1
    assert res["stopped_early"] is True


def test_serve_with_the_simulated_servo_drive():
    res = _finish(_fieldplc("serve", "--port", str(free_port()), "--sim-servo",
                            str(free_port()), "--seconds", "3", "--json"))
    s = res["servo"]
    # the drive never refuses and the link ends healthy; an answer later than the link's
    # 0.1 s on a loaded machine (CI, two workers) is a timeout the link recovers from by
    # sending again, not a failure (one in a fresh-clone run, session 16)
    assert s["exceptions"] == 0 and s["fault"] is False
    assert s["timeouts"] <= max(1, s["requests"] // 20), s
    assert s["sent"] >= 3                   # closed at start, then open / close for plants
    assert res["plants"] >= 2


def test_serve_with_a_servo_drive_at_a_url():
    port = free_port()
    drive = SimServoDrive(port).start()
    try:
        res = _finish(_fieldplc("serve", "--port", str(free_port()), "--servo",
                                f"socket://127.0.0.1:{port}", "--seconds", "3", "--json"))
    finally:
        drive.stop()
    s = res["servo"]
    # every command the link counts as sent reached the drive; one more reached it for each
    # write whose answer came too late (a loaded machine), which the link sent again
    assert 3 <= s["sent"] <= drive.commands <= s["sent"] + s["timeouts"], (s, drive.commands)
    assert s["requests"] >= 20 and s["timeouts"] <= s["requests"] // 4, s


def test_serve_refuses_a_bad_servo_url():
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port", str(free_port()),
                        "--servo", "udp://x:1", "--seconds", "1"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "socket://HOST:PORT" in p.stderr
    assert "Traceback" not in p.stderr


def test_serve_says_a_servo_link_that_cannot_open_and_its_summary():
    # a mistyped port: the scan goes on (M0.0 set), and the console says why, once, and the
    # summary what the link delivered
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port", str(free_port()),
                        "--servo", "serial:/dev/fieldplc-no-such-port", "--seconds", "2",
                        "--no-retain"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "Traceback" not in p.stderr
    said = [ln for ln in p.stderr.splitlines() if ln.startswith("servo link serial:")]
    assert len(said) == 1 and "cannot open serial port /dev/fieldplc-no-such-port" in said[0]
    assert "servo FAULT" in p.stderr
    assert "0 commands delivered" in p.stdout and "FAULT at the end: cannot open serial port" \
        in p.stdout


def test_serve_summary_of_a_working_servo_link():
    # (a wait the drive's thread keeps on a loaded machine: with the default 0.1 s, one
    # answer in a CI run with both test workers busy came late, and the link ended in FAULT)
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port", str(free_port()),
                        "--sim-servo", str(free_port()), "--servo-timeout", "2", "--seconds",
                        "3", "--no-retain"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("servo link socket://")]
    assert len(line) == 1 and "FAULT" not in line[0] and "0 refusals" in line[0]
    assert int(line[0].split(": ")[1].split()[0]) >= 3      # commands delivered


def test_serve_refuses_a_servo_timeout_out_of_range(capsys):
    assert main(["serve", "--servo", "socket://127.0.0.1:1", "--servo-timeout", "0",
                 "--seconds", "1"]) == 2
    assert "--servo-timeout 0 s is outside 0.001..60 s" in capsys.readouterr().err
    assert main(["serve", "--program", "boom", "--servo-timeout", "1", "--seconds", "1"]) == 2
    assert "--servo-timeout is an option of --program soybean" in capsys.readouterr().err


def test_serve_boom_with_layout_and_controller():
    res = _finish(_fieldplc("serve", "--program", "boom", "--port", str(free_port()),
                            "--layout", "oblique", "--controller", "improved", "--speed", "1.0",
                            "--seconds", "5", "--json"))
    assert (res["program"], res["layout"], res["controller"]) == ("boom", "oblique", "improved")
    assert res["speed_m_s"] == 1.0 and res["simulated_s"] == 5.0
    assert res["points"] >= 5 and res["both_commanded"] == 0
    assert res["mean_abs_cm"] < 10.0        # ours keeps the boom on an oblique row at 1 m/s
    assert res["frames_accepted"] > 100     # 30 fps for 5 s, minus the distorted ones


def test_serve_boom_refuses_an_unknown_layout_or_controller(capsys):
    assert main(["serve", "--program", "boom", "--layout", "zigzag", "--seconds", "1"]) == 2
    assert "zigzag" in capsys.readouterr().err
    assert main(["serve", "--program", "boom", "--controller", "pid", "--seconds", "1"]) == 2
    assert "pid" in capsys.readouterr().err


# -- run --realtime --modbus-port (make run) ---------------------------------------------------------

def test_run_realtime_with_the_modbus_server(tmp_path):
    port = free_port()
    p = _fieldplc("run", "--realtime", "--seconds", "4", "--modbus-port", str(port), "--log",
                  str(tmp_path / "s"), "--json", "--quiet")
    try:
        c = _client(port)
        plants = STATUS_REGS.start
        assert _until(lambda: c.read_holding_registers(0, count=1, device_id=1).registers ==
                      [MODEL_CODES["paper-optimized"]])
        seen = []
        _until(lambda: seen.append(c.read_holding_registers(plants, count=1,
                                                            device_id=1).registers[0]) or
               seen[-1] >= 2, 30.0, 0.05)
        c.close()
        res = _finish(p)
    finally:
        if p.poll() is None:
            p.kill()
    assert seen == sorted(seen) and seen[-1] >= 2   # the plant counter counted up live
    # 4 s of 10 ms ticks: each one scanned, or skipped after an overrun (a loaded machine)
    assert res["scans"] + res["skipped_ticks"] == 400 and res["realtime"] is True
    assert res["scans"] >= 300
    assert res["skipped_ticks"] == 0 or res["overruns"] > 0
    assert res["modbus_requests"] >= len(seen) + 1
    assert res["plants"] >= 2 and len(res["log"]) == 1
    assert res["log"][0].startswith(str(tmp_path / "s"))
    # real time runs the same code as virtual time: without an overrun (a skipped tick is
    # another run), the same seed gives the same session
    if res["overruns"] == 0:
        virtual = _json_of(["run", "--seconds", "4", "--json", "--quiet"])
        keys = ("plants", "plants_safe", "plants_recognised", "weeds", "weeds_as_plants",
                "weeds_weeded", "faults", "scans")
        assert {k: res[k] for k in keys} == {k: virtual[k] for k in keys}


def test_run_modbus_port_needs_realtime(capsys):
    assert main(["run", "--modbus-port", "5020", "--seconds", "1", "--quiet"]) == 2
    assert "--realtime" in capsys.readouterr().err


# -- bench --only, tiny ---------------------------------------------------------------------------------

def test_bench_soybean_and_boom_parts():
    r = _json_of(["bench", "--only", "soybean,boom", "--json"])
    assert set(r) == {"scan_us", "realtime_factor"}
    for part in ("soybean", "soybean_adaptive", "boom", "boom_improved"):
        s = r["scan_us"][part]
        assert 0 < s["median"] <= s["p99"]
        assert r["realtime_factor"][part] > 1.0   # virtual time runs faster than the wall


def test_bench_links_part():
    """Every comb command the scan wrote reached the simulated drive, each timed against a
    bare request in the same run; INT0 ran five times a cycle in real time."""
    r = _json_of(["bench", "--only", "links", "--json"])
    ln = r["links"]
    sc = ln["servo_command_ms"]
    assert sc["commands"] == sc["arrived"] == 40 and 0 < sc["median"] <= sc["p95"]
    assert ln["servo_request_ms"]["median"] > 0
    assert ln["servo_command_ratio"] == round(sc["median"] / ln["servo_request_ms"]["median"],
                                              2)
    assert 1300 <= ln["interrupts"] <= 1500     # 3 s of 2 ms interrupts (an overrun skips some)
    lat = ln["interrupt_lateness_ms"]
    assert 0 <= lat["p50"] <= lat["p99"] <= lat["max"]


def test_bench_modbus_part_on_one_second():
    r = _json_of(["bench", "--only", "modbus", "--seconds", "1", "--json"])
    m, rt = r["modbus"], r["realtime"]
    assert m["clients"] >= 1 and m["requests_per_s"] > 0 and m["p99_ms"] > 0
    assert rt["seconds"] == 1.0 and rt["lateness_p99_ms"] >= rt["lateness_p50_ms"] >= 0
    assert rt["overruns"] == len(rt["overrun_at_ms"])
    # the baselines of the same run: a stock pymodbus server, a bare 10 ms loop, a flood
    assert m["stock"]["requests_per_s"] > 0 and m["stock"]["p99_ms"] > 0
    assert m["p99_ratio"] == round(m["p99_ms"] / m["stock"]["p99_ms"], 3)
    # the comparison ran in turns from one load generator, ours alone in segments
    assert m["turns"]["slice_s"] > 0 and m["turns"]["seconds"] == 1.0
    assert len(m["alone"]["segments_p99_ms"]) == m["alone"]["segments"] >= 1
    assert m["alone"]["requests_per_s"] > 0
    assert m["throughput_ratio"] == round(m["max_requests_per_s"]
                                          / m["stock"]["max_requests_per_s"], 3)
    assert rt["bare_p99_ms"] is not None and rt["lateness_ratio"] is not None
    # like with like: ours' p99 over all the segments' scans over the bare loop's over all
    # its cycles of the same segments; the medians of the segments' p99s beside them
    assert rt["lateness_ratio"] == round(rt["lateness_p99_ms"] / rt["bare_p99_ms"], 3)
    assert rt["segments_p99_ms"] is not None and rt["bare_segments_p99_ms"] is not None
    # under the load too, a second bare loop beside the first: the statistic's spread
    assert rt["control"]["a_p99_ms"] == rt["bare_p99_ms"]
    assert rt["control"]["ratio"] == round(rt["control"]["b_p99_ms"] / rt["bare_p99_ms"], 3)
    idle = rt["idle"]
    assert idle["bare_p99_ms"] is not None and idle["lateness_p99_ms"] >= 0
    assert idle["turns"] >= 1 and idle["bare_turns_p99_ms"] is not None
    assert idle["lateness_ratio"] == round(idle["lateness_p99_ms"] / idle["bare_p99_ms"], 3)
    # the control: two bare loops side by side, the statistic's spread on this machine
    ctl = idle["control"]
    assert ctl["ratio"] == round(ctl["a_p99_ms"] / ctl["b_p99_ms"], 3)
    assert rt["bare_missed_cycles"] >= 0 and idle["bare_missed_cycles"] >= 0
    fl = rt["flood"]
    assert fl["connections"] == 1000 and fl["refused"] >= 500    # closed at once, not queued
    assert fl["closed_by_server"] + fl["not_closed"] + fl["failed"] == 1000


@pytest.mark.parametrize("argv, figure", [
    (["experiment", "vision-kalman", "--frames", "3"], "vision-kalman.png"),
    (["run", "--seconds", "2", "--log", "LOG"], "session.png"),
])
def test_a_figure_that_cannot_be_written_does_not_cost_the_results(tmp_path, argv, figure):
    # a full disk at the figures (/dev/full refuses every write with ENOSPC) ended the
    # command with the error alone: the results of an hour's experiment were not printed
    import os
    plots = tmp_path / "plots"
    plots.mkdir()
    os.symlink("/dev/full", plots / figure)
    argv = [str(tmp_path / "log") if a == "LOG" else a for a in argv]
    p = subprocess.run([sys.executable, "-m", "host.cli", *argv, "--plots", str(plots),
                        "--json", "--quiet"], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "FIELDPLC_PLOTS_INDEX": str(tmp_path / "i.json")})
    assert p.returncode == 1, p.stderr[-800:]
    res = json.loads(p.stdout)                      # the results, whole
    assert res["plots"] == [] and res["plots_error"] == ("figures not written: No space left "
                                                         "on device")
    assert "error: figures not written: No space left on device" in p.stderr
    assert "Traceback" not in p.stderr
