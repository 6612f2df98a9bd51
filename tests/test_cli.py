"""The command line: help, version, run and bench, with one JSON object on stdout."""

import json
import subprocess
import sys

import pytest

from host.cli import main


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("version", "run", "bench"):
        assert cmd in out


def test_version_json(capsys):
    assert main(["version", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    from importlib.metadata import version
    assert obj["fieldplc"] == version("fieldplc") == "0.1.0"


def test_run_example_json_is_one_object(capsys):
    assert main(["run", "--program", "example", "--seconds", "2", "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    obj = json.loads(out)
    assert obj["scans"] == 200 and obj["simulated_s"] == 2.0
    assert obj["blinks"] >= 1


def test_run_soybean_session_json(capsys):
    assert main(["run", "--seconds", "8", "--json", "--quiet"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["scans"] == 800 and obj["plants"] >= 10
    assert obj["plants_safe"] >= 0.9 and 0.0 <= obj["weeds_as_plants"] <= 1.0
    # virtual time has no overruns; the key is there for real-time runs
    assert obj["overruns"] == obj["overruns_off_cpu"] == 0


def test_run_refuses_bad_speed_and_model(capsys):
    assert main(["run", "--speed", "3", "--quiet"]) == 2
    assert "0.1-2 m/s" in capsys.readouterr().err
    assert main(["run", "--model", "fast", "--quiet"]) == 2
    assert "fast" in capsys.readouterr().err


def test_run_refuses_bad_seconds(capsys):
    assert main(["run", "--seconds", "-1"]) == 2
    assert "--seconds" in capsys.readouterr().err


def test_bench_unknown_part_is_named(capsys):
    assert main(["bench", "--only", "nosuch", "--json"]) == 2
    err = capsys.readouterr().err
    assert "nosuch" in err and "known" in err


def test_console_script_bench_runtime():
    """The installed entry point: stdout holds exactly one JSON object."""
    p = subprocess.run([sys.executable, "-m", "host.cli", "bench", "--only", "runtime", "--json"],
                       capture_output=True, text=True, timeout=120, check=True)
    obj = json.loads(p.stdout)
    assert obj["scan_us"]["runtime_overhead"]["median"] > 0
    assert obj["realtime_factor"]["example"] > 1


def test_generated_parameter_doc_is_current():
    from host.docs_gen import main as docs_main
    assert docs_main(["--check"]) == 0


@pytest.mark.parametrize("argv, says", [
    (["experiment", "soybean-points", "--plots", "{file}/sub"], "cannot write to --plots"),
    (["experiment", "vision-kalman", "--plots", "{file}"], "cannot write to --plots"),
    (["run", "--seconds", "1", "--log", "{file}/x"], "cannot write to --log"),
    (["vision", "detect", "{file}", "--draw", "{file}"], "fieldplc vision detect: error: "
                                                          "cannot write to --draw"),
    (["serve", "--seconds", "1", "--retain", "{file}/r.json"], "cannot write to --retain"),
    (["serve", "--seconds", "1", "--retain", "{dir}"], "a folder, not a file"),
])
def test_an_output_path_that_cannot_be_written_is_refused_before_the_run(argv, says, tmp_path,
                                                                         capsys):
    # the command stops at once with the option's name, not with a traceback after its run
    # (the soybean-points figures came after a minute of experiment)
    f = tmp_path / "a-file"
    f.write_text("x")
    argv = [a.format(file=f, dir=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert says in err and str(tmp_path) in err, err


def test_an_output_folder_is_made_when_missing(tmp_path, capsys):
    prefix = tmp_path / "new" / "deeper" / "session"
    assert main(["run", "--seconds", "1", "--log", str(prefix), "--json"]) == 0
    logs = json.loads(capsys.readouterr().out)["log"]
    assert logs and all(p.startswith(str(prefix)) for p in logs)


def test_a_link_state_is_said_once_it_holds_and_again_when_it_clears():
    from host.cli import LinkWatch
    err = [""]
    w = LinkWatch("remote I/O module dout", lambda: err[0], "the module answers again")
    assert [w.check(), w.check()] == [None, None]          # working from the start: nothing
    err[0] = "tcp://127.0.0.1:1: cannot connect"
    assert w.check() is None                               # one look: it may be a blip
    assert w.check() == "remote I/O module dout: tcp://127.0.0.1:1: cannot connect"
    assert w.check() is None                               # said once
    err[0] = ""
    assert w.check() is None
    err[0] = "tcp://127.0.0.1:1: cannot connect"          # a link that flaps between looks
    assert w.check() is None
    err[0] = ""
    assert [w.check(), w.check()] == [None, "remote I/O module dout: the module answers again"]


def test_a_reader_that_goes_away_ends_the_command_quietly():
    # `fieldplc ... --json | head -c 1`: a broken pipe is no error to report (exit 141, as a
    # Unix tool), though it is an OSError, which other commands' failures are reported as
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "run", "--seconds", "2", "--json",
                          "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(60) == 141 and "error" not in err and "Traceback" not in err


@pytest.mark.parametrize("argv, says", [
    (["experiment", "vision-accuracy", "--size", "640x360"],
     "--size is not an option of vision-accuracy (it is read by closed-loop)"),
    (["experiment", "soybean-recognition", "--frames", "3"],
     "--frames is not an option of soybean-recognition"),
    (["experiment", "vision-robustness", "--field-passes", "2"],
     "--field-passes is not an option of vision-robustness"),
    (["experiment", "boom-tracking", "--ai", "integrating"],
     "--ai is not an option of boom-tracking"),
    (["experiment", "spray-deposition", "--seeds", "1-2", "--wind", "2"],
     "--wind is not passed on to the runs of --seeds"),
    (["experiment", "soybean-points", "--jobs", "2"], "--jobs runs the seeds of --seeds"),
    (["experiment", "closed-loop", "--jobs", "0"], "--jobs must be in 1..64, got 0"),
    (["experiment", "closed-loop", "--passes", "51"], "--passes must be in 1..50, got 51"),
    (["experiment", "soybean-recognition", "--plots", "{dir}"], "give --explain too"),
    (["experiment", "soybean-points", "--seed", "-5"], "--seed must be in 0..2^63-1, got -5"),
    (["vision", "detect", "--synthetic", "1", "--seed", "-1"], "--seed must be in 0..2^63-1"),
    (["run", "--speed", "0"], "--speed 0 m/s is outside the conveyor's 0.1-2 m/s"),
    (["sim-io", "--config", "examples/io/soybean.toml", "--speed", "inf", "--seconds", "1"],
     "--speed inf m/s is outside the conveyor's 0.1-2 m/s"),
    (["bench", "--only", ","], "--only ',' names no part"),
    (["run", "--seconds", "1", "--log", "{dir}"], "a folder; --log takes a prefix"),
    (["run", "--seconds", "1", "--log", "out/"], "--log out/: a folder; --log takes a prefix"),
    # a NaN passed every range check written as two comparisons and ended in int()'s traceback
    (["run", "--seconds", "nan"], "--seconds must be in (0, 86400], got nan"),
    (["run", "--program", "example", "--seconds", "nan"], "--seconds must be in (0, 86400]"),
    (["run", "--model", "foo"], "--model 'foo' is not one of height, diameter"),
    (["run", "--realtime", "--modbus-port", "99999"], "--modbus-port must be in 1..65535"),
    (["run", "--program", "example", "--model", "adaptive"],
     "--model: not an option of --program example"),
    (["experiment", "soybean-points", "--repeats", "0"], "--repeats must be in 1..100, got 0"),
    (["experiment", "soybean-points", "--seeds", "1-2", "--repeats", "-1"],
     "--repeats must be in 1..100, got -1"),
    (["vision", "detect", "--synthetic", "0"], "--synthetic must be in 1..1000, got 0"),
    (["vision", "video", "--synthetic", "0"], "--synthetic must be in 1..10000, got 0"),
    (["vision", "video", "{dir}", "--synthetic", "2"], "not both"),
    (["vision", "video", "--synthetic", "2", "--speed", "nan"],
     "--speed nan m/s is outside the vehicle's 0.05-3 m/s"),
    (["vision", "video", "--synthetic", "2", "--speed", "-1"], "--speed -1 m/s is outside"),
    (["vision", "video", "{dir}", "--speed", "1"], "--speed is the --synthetic vehicle's"),
    (["serve", "--program", "boom", "--model", "adaptive", "--seconds", "1"],
     "--model is an option of --program soybean, not of --program boom"),
    (["serve", "--program", "boom", "--servo", "socket://127.0.0.1:9", "--seconds", "1"],
     "--servo is an option of --program soybean"),
    (["serve", "--layout", "oblique", "--seconds", "1"],
     "--layout is an option of --program boom, not of --program soybean"),
    (["serve", "--controller", "paper", "--seconds", "1"], "--controller is an option of"),
    # (the soybean program took --can-interface virtual, the default written out, silently)
    (["serve", "--can-interface", "virtual", "--seconds", "1"],
     "--can-interface is an option of --program boom"),
    (["serve", "--can-channel", "1", "--seconds", "1"], "--can-channel is an option of"),
    (["serve", "--program", "boom", "--sim-servo", "5999", "--seconds", "1"],
     "--sim-servo is an option of --program soybean"),
    (["serve", "--model", "foo", "--seconds", "1"], "--model 'foo' is not one of"),
])
def test_an_option_the_command_would_ignore_or_cannot_take_is_refused_at_once(argv, says,
                                                                            tmp_path, capsys):
    # (an experiment's option given to another one was silently ignored: --size on
    # vision-accuracy rendered full-HD frames, --wind on a spray sweep ran the default wind;
    # a negative seed ended in numpy's traceback)
    assert main([a.format(dir=tmp_path) for a in argv]) == 2
    cap = capsys.readouterr()
    assert says in cap.err and "Traceback" not in cap.err, cap.err
    assert cap.out == "" and "soybean bench:" not in cap.err    # before anything ran
    assert "Ctrl-C to stop" not in cap.err


@pytest.mark.parametrize("argv, says", [
    (["serve", "--seconds", "1", "--speed", "5"], "--speed 5 m/s is outside the conveyor's"),
    (["serve", "--program", "boom", "--seconds", "1", "--speed", "9"],
     "--speed 9 m/s is outside the vehicle's 0.05-3 m/s"),
])
def test_serve_refuses_a_bad_speed_before_it_starts(argv, says, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert says in err and "Ctrl-C to stop" not in err


def test_a_servo_link_error_names_the_forms_once():
    from host.servo_link import ServoLink
    with pytest.raises(ValueError) as e:
        ServoLink("foo://x")
    assert str(e.value).count("expected socket://HOST:PORT") == 1


def test_the_hypervisors_steal_is_read_from_proc_stat():
    import os

    from host.bench import steal_ms
    stat = ("cpu  2083027 872 203835 2352611 2950 0 47958 6743 0 0\n"
            "cpu0 979519 387 99165 1240213 603 0 23605 3374 0 0\n")
    assert steal_ms(stat) == 6743 * 1000.0 / os.sysconf("SC_CLK_TCK")
    assert steal_ms("intr 5\n") is None and steal_ms("cpu  1 2 3\n") is None
    here = steal_ms()
    assert here is None or here >= 0.0


@pytest.mark.parametrize("taken", ["--s7-port", "--http"])
def test_a_server_that_cannot_listen_leaves_nothing_behind(taken):
    # the Modbus server opened first and was left running, its shared memory unreleased
    # (Python's resource tracker warned of it at exit), when a later server's port was taken
    import socket
    from host.net import free_loopback_port
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        port = s.getsockname()[1]
        p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--port",
                            str(free_loopback_port()), taken, str(port), "--seconds", "2",
                            "--no-retain"], capture_output=True, text=True, timeout=60)
    finally:
        s.close()
    # the OS's reason (pymodbus and aiohttp gave their own words: "please check address")
    assert p.returncode == 2 and "could not listen" in p.stderr
    assert "Address already in use" in p.stderr
    assert "leaked" not in p.stderr and "Traceback" not in p.stderr


def _interrupted_in_startup(err: str) -> bool:
    """A SIGINT that came while the interpreter itself was starting (site, runpy compiling
    the module: slow under load), before any of our code ran: Python's own traceback, every
    frame of it frozen or a .pth line, none in our files."""
    import re
    frames = re.findall(r'File "([^"]+)"', err)
    return "KeyboardInterrupt" in err and bool(frames) and all(f.startswith("<") for f in frames)


@pytest.mark.parametrize("delay", [0.1, 0.25, 0.4])
def test_ctrl_c_while_the_command_starts_is_a_word_not_a_traceback(delay):
    # Ctrl-C in the first half second (the parser imports OpenCV) ended in KeyboardInterrupt's
    # traceback; after it serve's own handler stops it (exit 0 with its summary). A signal
    # that lands while the interpreter is still starting (under load, 0.1 s can be before it
    # has compiled host/cli.py) is the interpreter's, not ours: that attempt is made again
    import signal
    import time
    from host.net import free_loopback_port
    for attempt in range(6):
        p = subprocess.Popen([sys.executable, "-m", "host.cli", "serve", "--port",
                              str(free_loopback_port()), "--no-retain", "--seconds", "20"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
        if not _interrupted_in_startup(err):
            break
    else:
        pytest.skip(f"six SIGINTs after {delay} s all came before the interpreter had started")
    assert "Traceback" not in err, err[-600:]
    # (130, or now and then -2, the same SIGINT as the shell shows it: the interpreter, not
    # this code, turns a few of them into its own exit by the signal)
    assert (p.returncode in (130, -2) and err.strip().splitlines()[-1] == "interrupted") or \
        (p.returncode == 0 and out.startswith("stopped after"))


def test_a_traceback_in_our_code_is_not_taken_for_the_interpreters_start():
    startup = ('Traceback (most recent call last):\n  File "<frozen runpy>", line 189, in '
               '_run_module_as_main\n  File "<frozen importlib._bootstrap_external>", line '
               '1004, in source_to_code\nKeyboardInterrupt\n')
    assert _interrupted_in_startup(startup)
    ours = startup.replace('KeyboardInterrupt', '  File "/x/host/cli.py", line 9, in '
                           '<module>\nKeyboardInterrupt')
    assert not _interrupted_in_startup(ours)
    assert not _interrupted_in_startup("interrupted\n")
