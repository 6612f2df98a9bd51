"""The ``fieldplc`` command line.

Every ``--json`` prints exactly one JSON object on stdout; progress and tables go to stderr
(tables go to stdout only when ``--json`` is not given).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from host import __version__


class UsageError(Exception):
    """A bad argument or parameter: reported as one line, exit code 2."""


def _record_plots(name: str, paths) -> None:
    """The figures a command wrote, for the web monitor's page (host.plots_index)."""
    from host.plots_index import record
    record(name, list(paths or []))


def _emit_json(obj: dict) -> None:
    from host.console import emit_json
    emit_json(obj)


# -- commands ---------------------------------------------------------------------------------

def cmd_version(args: argparse.Namespace) -> int:
    if args.json:
        _emit_json({"fieldplc": __version__, "python": sys.version.split()[0]})
    else:
        print(f"fieldplc {__version__}")
    return 0


def _option_given(args: argparse.Namespace, flag: str, dest: str) -> bool:
    """``flag`` was written out (even with its default value), or ``dest`` holds a value other
    than its parser default (an abbreviation of the flag): the test behind every refusal of an
    option the command would ignore. The defaults are the parser's (``option_defaults``)."""
    defaults = getattr(args, "option_defaults", {})
    return (flag in getattr(args, "given_flags", set()) or
            (dest in defaults and getattr(args, dest, None) != defaults[dest]))


# run's options that --program example does not read: (flag, dest)
_SOYBEAN_RUN_OPTIONS = (("--speed", "speed"), ("--model", "model"), ("--seed", "seed"),
                        ("--modbus-port", "modbus_port"), ("--log", "log"),
                        ("--plots", "plots"), ("--explain", "explain"), ("--engine", "engine"))


def cmd_run(args: argparse.Namespace) -> int:
    if not 0 < args.seconds <= 86400:       # (NaN fails it too)
        raise UsageError(f"--seconds must be in (0, 86400], got {args.seconds}")
    if args.program == "example":
        soybean_only = [f for f, dest in _SOYBEAN_RUN_OPTIONS if _option_given(args, f, dest)]
        if soybean_only:
            raise UsageError(f"{', '.join(soybean_only)}: not an option of --program example "
                             f"(it takes --seconds, --realtime, --quiet and --json)")
        return _run_example(args)
    # before the banner: nothing has run yet
    _check_speed("soybean", args.speed)
    _check_model(args.model)
    if args.modbus_port and not 0 < args.modbus_port < 65536:
        raise UsageError(f"--modbus-port must be in 1..65535, got {args.modbus_port}")
    from host.console import progress, table
    from host.session import run_session

    mode = "real" if args.realtime else "virtual"
    if not args.json:
        print(f"soybean bench: model {args.model}, belt {args.speed:g} m/s, {args.seconds:g} s "
              f"({mode} time, 10 ms scan)", file=sys.stderr)
    total = int(args.seconds * 100)
    extra = []
    modbus = None
    if args.modbus_port:
        if not args.realtime:
            raise UsageError("--modbus-port needs --realtime (clients see the wall clock)")
        from host.modbus_server import ModbusTcpDriver
        modbus = ModbusTcpDriver("127.0.0.1", args.modbus_port)
        extra.append(modbus)
        print(f"Modbus TCP server on 127.0.0.1:{args.modbus_port} while the session runs",
              file=sys.stderr)
    with progress(total, "scans", not args.quiet) as step:
        try:
            res = run_session(args.seconds, args.speed, args.model, args.seed, args.realtime,
                              on_scan=lambda now, prog: step(_live(now, prog)),
                              extra_drivers=extra,
                              log_prefix=args.log, engine=args.engine,
                              explain=args.explain, trace=bool(args.plots))
        except (ValueError, RuntimeError) as exc:
            raise UsageError(str(exc)) from None
    if modbus is not None:
        res["modbus_requests"] = modbus.requests
    if args.plots and res["log"]:
        from host.plots_index import figures
        from host.session_plot import plot_log
        figures("run", res, lambda: [plot_log(res["log"], os.path.join(args.plots,
                                                                       "session.png"))])
    if args.explain:
        from host.experiments import explain
        explain.finish(res, args.plots)
    if args.json:
        _emit_json(res)
        _say_log_error(res)
        return 0
    rows = [["plants", res["plants"]],
            ["plants passed safely", f"{res['plants_safe'] * 100:.1f} %"],
            ["weeds", res["weeds"]],
            ["weeds taken for plants", f"{res['weeds_as_plants'] * 100:.1f} %"],
            ["weeds weeded", f"{res['weeds_weeded'] * 100:.1f} %"],
            ["sensor faults", res["faults"]],
            ["scans", res["scans"]],
            ["scan cost median / p99", f"{res['scan_us']['median']} / {res['scan_us']['p99']} us"]]
    if args.realtime:
        rows += [["lateness p50 / p99", f"{res['lateness_ms']['p50']} / "
                                        f"{res['lateness_ms']['p99']} ms"],
                 ["overruns", res["overruns"]]]
    table("soybean session", ["", "value"], rows)
    for f in res["log"]:
        print(f"data log: {f}")
    sys.stdout.flush()
    _say_log_error(res)
    for f in res.get("plots", []):
        print(f"plot: {f}")
    if args.explain:
        explain.print_records(res)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from host.datalog import LogError, replay

    try:
        rep = replay(args.logs, engine=args.engine)
    except LogError as exc:
        raise UsageError(str(exc)) from None
    obj = rep.as_json()
    if args.json:
        _emit_json(obj)
    else:
        print(f"replayed {rep.scans} scans from {len(rep.files)} file(s): "
              f"{'every output matches' if not rep.mismatches else f'{rep.mismatches} scans differ'}")
        if rep.first_mismatch:
            print(f"first difference: {rep.first_mismatch}")
        for c in rep.cut_short:
            print(f"{c['file']} line {c['line']}: the last row is cut short (the logging "
                  f"process stopped mid-write); not replayed")
    return 0 if rep.mismatches == 0 else 1


def _check_speed(program: str, speed: float) -> None:
    """The belt's (soybean) or the vehicle's (boom) ``--speed``, checked before anything
    starts (the session and the simulated vehicle check it again where they run)."""
    if program == "boom":
        from host.boom_session import check_vehicle_speed as check
    else:
        from host.session import check_belt_speed as check
    try:
        check(speed)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _check_model(model: str) -> None:
    """The soybean ``--model``, checked before anything starts."""
    from host.session import check_model
    try:
        check_model(model)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


# serve's options that only one program reads: (flag, dest, program)
_SERVE_OPTIONS = (("--model", "model", "soybean"), ("--servo", "servo", "soybean"),
                  ("--sim-servo", "sim_servo", "soybean"),
                  ("--servo-timeout", "servo_timeout", "soybean"),
                  ("--controller", "controller", "boom"), ("--layout", "layout", "boom"),
                  ("--can-interface", "can_interface", "boom"),
                  ("--can-channel", "can_channel", "boom"),
                  ("--can-bitrate", "can_bitrate", "boom"))


def _check_serve_options(args: argparse.Namespace) -> None:
    """An option of the other program is an error naming the program that reads it, never
    silently ignored (``--model`` on the boom, ``--layout`` on the soybean program)."""
    for flag, dest, program in _SERVE_OPTIONS:
        if program != args.program and _option_given(args, flag, dest):
            raise UsageError(f"{flag} is an option of --program {program}, not of "
                             f"--program {args.program}")


def cmd_serve(args: argparse.Namespace) -> int:
    """The real-time soft-PLC: soybean program, simulated bench, Modbus TCP server."""
    import time as _time

    from host.runtime import Driver
    from host.session import run_session

    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be in 1..65535, got {args.port}")
    if args.seconds is not None and not 0 < args.seconds <= 86400:
        raise UsageError(f"--seconds must be in (0, 86400], got {args.seconds}")
    _check_speed(args.program, args.speed)
    _check_serve_options(args)
    if args.program == "soybean":
        _check_model(args.model)
    web = _web_monitor(args)
    if args.program == "boom":
        return _serve_boom(args, web)
    modbus = _modbus_server(args, "soybean")
    s7 = _s7_server(args, "soybean")
    retain = _retain(args, "soybean")
    extra = [modbus] + ([s7] if s7 else []) + ([web] if web else []) + \
        ([retain] if retain else [])
    drive = link = None
    if args.sim_servo:
        from sim.servo_drive import SimServoDrive
        where = args.sim_servo
        try:
            if where.isdigit():
                drive = SimServoDrive(int(where)).start()
                args.servo = args.servo or f"socket://127.0.0.1:{where}"
            elif where.startswith("serial:"):
                if not args.servo:
                    raise UsageError("--sim-servo serial:DEVICE needs --servo serial:OTHER, the "
                                     "other end of the line the drive is on")
                drive = SimServoDrive(serial=where).start()
            else:
                raise UsageError(f"--sim-servo {where!r}: expected a TCP port or "
                                 f"serial:DEVICE[?baud=...]")
        except (RuntimeError, ValueError) as exc:
            raise UsageError(str(exc)) from None
    if args.servo:
        from host.servo_link import ServoLink
        wait = args.servo_timeout
        if not 0.001 <= wait <= 60.0:
            raise UsageError(f"--servo-timeout {wait:g} s is outside 0.001..60 s")
        try:
            link = ServoLink(args.servo, timeout_s=wait / 2.0)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        extra.append(link)
    state = {"rt": None, "prog": None, "last": 0.0}
    io = _remote_io(args)
    watches = _retain_watch(retain) + _server_watches(modbus, s7, web)
    if link is not None:
        watches.append(LinkWatch(f"servo link {link.url}",
                                 lambda: link.error if link.fault else "",
                                 "the drive answers again"))
    if io is not None:
        for name in io.last_error:
            watches.append(LinkWatch(f"remote I/O module {name}",
                                     lambda name=name: io.last_error[name],
                                     "the module answers again"))

    class Status(Driver):
        name = "status-line"

        def write_outputs(self, image, now_ms):
            t = _time.monotonic()
            if t - state["last"] < 0.5 or state["rt"] is None:
                return
            state["last"] = t
            rt, prog = state["rt"], state["prog"]
            servo = ""
            # the device links' state changes, each on a line of its own (a mistyped port,
            # a drive or an I/O module that stopped answering must not pass unseen)
            LinkWatch.say(watches)
            if link is not None:
                servo = f"  servo {'FAULT' if link.fault else 'ok   '}"
            lat = sorted(rt.stats.lateness_ns[-500:])
            p99 = lat[int(0.99 * (len(lat) - 1))] / 1e6 if lat else 0.0
            c = prog.classifier
            sys.stderr.write(f"\r{now_ms / 1000:8.1f} s  plants {c.plants:5d}  weeds "
                             f"{c.rejected:5d}  faults {prog.fault_events:3d}  comb "
                             f"{'open ' if prog.comb_open else 'shut '}  lateness p99 "
                             f"{p99:6.3f} ms  overruns {rt.stats.overruns:3d}  modbus "
                             f"{modbus.requests:7d} req{servo} ")
            sys.stderr.flush()

    def started(rt, prog):
        state["rt"], state["prog"] = rt, prog
        rt.keep_samples = True
        _log_watch(rt, watches)
        if web is not None:
            web.attach(rt)
        if retain is not None:
            retain.attach(prog)

    bench = (f"remote I/O of {args.io}" if io is not None
             else f"the simulated bench at {args.speed:g} m/s")
    print(f"fieldplc serve: soybean program ({args.model}) on {bench}, "
          f"Modbus TCP on {args.host}:{args.port}"
          f"{' (read-only)' if args.read_only else ''}"
          f"{f', live page on {web.url}' if web else ''}; Ctrl-C to stop", file=sys.stderr)
    try:
        res = run_session(args.seconds, args.speed, args.model, args.seed, True,
                          extra_drivers=[*extra, Status()], row_seconds=args.seconds or 3600.0,
                          on_start=started, log_prefix=args.log, engine=args.engine, io=io)
    except (ValueError, RuntimeError) as exc:
        raise UsageError(str(exc)) from None
    finally:
        if drive is not None:
            drive.stop()
    if link is not None:
        res["servo"] = {"link": str(link.url), "sent": link.sent, "requests": link.requests,
                        "timeouts": link.timeouts,
                        "exceptions": link.exceptions, "fault": link.fault,
                        "error": link.error}
    sys.stderr.write("\n")
    res["read_only"] = args.read_only
    res.update(_modbus_counts(modbus))
    res.update(_s7_counts(s7))
    if retain is not None:
        res["retain"] = retain.summary()
    _say_server_errors(res, modbus, s7, web)
    if args.json:
        _emit_json(res)
    elif io is not None:
        print(f"stopped after {res['seconds']:.1f} s: {res['decided_plants']} plants decided, "
              f"remote I/O {res['io']['polls']} polls, {res['io']['errors']} errors, "
              f"{modbus.requests} Modbus requests, lateness p99 {res['lateness_ms']['p99']} ms, "
              f"{res['overruns']} overruns")
    else:
        print(f"stopped after {res['seconds']:.1f} s: {res['plants']} plants "
              f"({res['plants_safe'] * 100:.1f} % passed safely), {modbus.requests} Modbus "
              f"requests, lateness p99 {res['lateness_ms']['p99']} ms, "
              f"{res['overruns']} overruns")
    if link is not None and not args.json:
        print(_servo_summary(res["servo"]))
    _say_retain_errors(retain)
    _say_log_error(res)
    return 0


class LinkWatch:
    """A device link's error text as serve's console says it: a change is said once it has
    held for two looks in a row (a link that flaps between two polls is not a line each
    time), the error itself or ``recovered`` when it cleared."""

    def __init__(self, label: str, error, recovered: str) -> None:
        self.label, self.error, self.recovered = label, error, recovered
        self.said = ""
        self._seen = None

    def check(self) -> str | None:
        now = self.error() or ""
        held = now == self._seen
        self._seen = now
        if not held or now == self.said:
            return None
        self.said = now
        return f"{self.label}: {now or self.recovered}"

    @staticmethod
    def say(watches) -> None:
        """Each of ``watches``' changes on a line of its own, between status lines."""
        for w in watches:
            said = w.check()
            if said:
                sys.stderr.write(f"\n{said}\n")


def _retain_watch(retain) -> list:
    """serve's watch on the RETAIN file: a save that fails is said at once (a full disk, a
    file made read-only), and again when saving works again."""
    if retain is None:
        return []
    return [LinkWatch("retain", lambda: retain.error, f"{retain.path} saved again")]


def _say_retain_errors(retain) -> None:
    """At the end of serve: the RETAIN saves that failed (on stderr, with --json too)."""
    if retain is not None and retain.errors:
        print(f"retain: {retain.errors} of {retain.errors + retain.saves} saves of "
              f"{retain.path} failed; the last: {retain.last_error}", file=sys.stderr)


def _server_watches(*servers) -> list:
    """serve's watch on its server processes (Modbus, S7, the web monitor): one that ended on
    its own (killed, out of memory) is said at once; the program runs on."""
    return [LinkWatch("server", lambda d=d: d.error, "") for d in servers if d is not None]


def _say_server_errors(res: dict, *servers) -> None:
    """At the end of serve: the servers that ended on their own, in the JSON
    (``servers_stopped``) and on stderr."""
    stopped = [d.error for d in servers if d is not None and d.error]
    if stopped:
        res["servers_stopped"] = stopped
        for e in stopped:
            print(f"server: {e}", file=sys.stderr)


def _log_watch(rt, watches: list) -> None:
    """serve's watch on its data log (``--log``): a log that stopped (a full disk) is said at
    once; the program runs on."""
    log = next((d for d in rt.drivers if getattr(d, "name", "") == "data-log"), None)
    if log is not None:
        watches.append(LinkWatch("data log", lambda: log.error, ""))


def _say_log_error(res: dict) -> None:
    """At the end of run and serve: the previous log of the prefix, moved aside, and a data log
    that stopped, with the rows it did not log (on stderr, with --json too)."""
    kept = res.get("log_previous_kept")
    if kept:
        where = kept[0][:-len("-0000.csv")] + "-*.csv" if kept[0].endswith("-0000.csv") \
            else kept[0]
        print(f"data log: the log already at this prefix was kept, as {where} "
              f"({len(kept)} file{'s' if len(kept) > 1 else ''})", file=sys.stderr)
    if res.get("log_error"):
        print(f"data log: {res['log_error']}; {res['log_rows_lost']} rows not logged",
              file=sys.stderr)


def _servo_summary(sv: dict) -> str:
    """The servo link's line of serve's summary: what it delivered, and its fault if it ended
    in one."""
    line = (f"servo link {sv['link']}: {sv['sent']} commands delivered, {sv['timeouts']} "
            f"timeouts, {sv['exceptions']} refusals")
    return line + (f"; FAULT at the end: {sv['error']}" if sv["fault"] else "")


def _live(now_ms: int, prog) -> str | None:
    """Live counts for the progress bar, every half second of scans."""
    if now_ms % 500:
        return None
    c = prog.classifier
    return (f"plants {c.plants}  rejected {c.rejected}  faults {prog.fault_events}  "
            f"comb {'open' if prog.comb_open else 'shut'}")


def _modbus_counts(modbus) -> dict:
    """The server's request and refusal counts for a session's JSON."""
    return {"modbus_requests": modbus.requests,
            "modbus_refused": {str(k): v for k, v in modbus.refused.items()},
            "modbus_connections": modbus.connections}


def cmd_sim_io(args: argparse.Namespace) -> int:
    """The simulated soybean bench served as the Modbus I/O modules of a remote-I/O file."""
    import signal
    import threading

    from host.remote_io import IoConfigError, load_io_config
    from host.session import judged, soybean_world
    from sim.io_modules import SimIoModules

    if args.seconds is not None and not 0 < args.seconds <= 86400:
        raise UsageError(f"--seconds must be in (0, 86400], got {args.seconds}")
    _check_speed("soybean", args.speed)
    try:
        cfg = load_io_config(args.config)
        bench = soybean_world(args.seconds, args.speed, args.seed,
                              row_seconds=args.seconds or 3600.0)
    except (IoConfigError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    sim = SimIoModules(cfg, bench)
    stop = threading.Event()
    old = {sig: signal.signal(sig, lambda *a: stop.set())
           for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            sim.start()
        except RuntimeError as exc:
            raise UsageError(str(exc)) from None
        where = ", ".join(f"{m.name} on {m.url}" for m in cfg.modules.values())
        print(f"fieldplc sim-io: the soybean bench at {args.speed:g} m/s as modules {where}; "
              f"Ctrl-C to stop", file=sys.stderr, flush=True)
        stop.wait(args.seconds)
        t = sim.now_ms()
        sim.stop()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    counts, _ = judged(bench, t)
    res = {"seconds": round(t / 1000.0, 3), "speed_m_s": args.speed, "seed": args.seed,
           "config": args.config, "requests": sim.requests, "refused": sim.refused,
           "comb_commands": bench.comb.commands, **counts}
    if args.json:
        _emit_json(res)
    else:
        print(f"stopped after {res['seconds']:.1f} s: {sim.requests} requests, "
              f"{counts['plants']} plants ({counts['plants_safe'] * 100:.1f} % passed safely), "
              f"{counts['weeds']} weeds ({counts['weeds_weeded'] * 100:.1f} % weeded)")
    return 0


def _serve_boom_remote(args, io, bus, modbus, status, web, seconds, s7=None, retain=None,
                       started=None) -> int:
    """The boom program with its I/O on remote modules and its guidance from ``bus`` (none:
    the program holds, as without a camera)."""
    from host.can_link import GuidanceReceiver
    from host.session import remote_session
    from host.st.engine import make_program
    from plc.boom_params import BoomParams
    from plc.boom_program import BoomProgram

    program = make_program(BoomProgram(BoomParams(controller=args.controller)), args.engine)
    rx = GuidanceReceiver(bus, threaded=True) if bus is not None else None
    drivers = [*([rx] if rx else []), modbus, status, *([s7] if s7 else []),
               *([web] if web else []), *([retain] if retain else [])]
    try:
        res = remote_session(program, io, seconds, True, drivers, started, args.log,
                             {"program": "boom", "controller": args.controller,
                              "engine": args.engine})
    except (ValueError, RuntimeError) as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bus is not None:
            bus.shutdown()
    sys.stderr.write("\n")
    if rx is not None:
        res["can"] = {"interface": args.can_interface, "channel": args.can_channel,
                      **rx.summary()}
    res.update(read_only=args.read_only, **_modbus_counts(modbus), **_s7_counts(s7),
               **({"retain": retain.summary()} if retain else {}))
    _say_server_errors(res, modbus, s7, web)
    if args.json:
        _emit_json(res)
    else:
        print(f"stopped after {res['seconds']:.1f} s: remote I/O {res['io']['polls']} polls, "
              f"{res['io']['errors']} errors, {modbus.requests} Modbus requests")
    _say_retain_errors(retain)
    _say_log_error(res)
    return 0


def _retain(args: argparse.Namespace, program: str):
    """``--retain FILE`` (default out/retain-PROGRAM.json; ``--no-retain``, or no --retain with
    FIELDPLC_RETAIN=off as the test suite sets it: none), with ``--cold-start``: the RETAIN
    store (host.retain), attached to the program on start."""
    if args.no_retain or (not args.retain and os.environ.get("FIELDPLC_RETAIN") == "off"):
        if args.cold_start:
            raise UsageError("--cold-start clears the retain file: it needs --retain, not "
                             "--no-retain")
        return None
    from host.modbus_map import MAPS
    from host.retain import RetainStore
    path = args.retain or os.path.join("out", f"retain-{program}.json")
    return RetainStore(path, MAPS[program], cold=args.cold_start,
                       log=lambda m: print(m, file=sys.stderr, flush=True))


def _modbus_server(args: argparse.Namespace, program: str):
    from host.modbus_server import ModbusTcpDriver
    try:
        return ModbusTcpDriver(args.host, args.port, read_only=args.read_only, program=program,
                               max_clients=args.max_clients, idle_timeout_s=args.idle_timeout)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _s7_server(args: argparse.Namespace, program: str):
    """``--s7-port N``: the S7comm server (host.s7_server), or None."""
    if not args.s7_port:
        return None
    from host.s7_server import S7Driver
    try:
        return S7Driver(args.host, args.s7_port, read_only=args.read_only, program=program,
                        max_clients=args.max_clients)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _s7_counts(s7) -> dict:
    return {} if s7 is None else {"s7_requests": s7.requests, "s7_refused": s7.refused}


def _remote_io(args: argparse.Namespace):
    """``--io FILE``: the program's I/O on Modbus modules (host.remote_io), or None."""
    if not args.io:
        return None
    from host.remote_io import IoConfigError, RemoteIO, load_io_config
    try:
        return RemoteIO(load_io_config(args.io))
    except IoConfigError as exc:
        raise UsageError(str(exc)) from None


def _web_monitor(args: argparse.Namespace):
    """``serve --http PORT``: the live web monitor's driver (None without it)."""
    if args.http is None:
        return None
    from host.plots_index import index_path
    from host.web.monitor import WebMonitorDriver
    if not 0 < args.http < 65536:
        raise UsageError(f"--http must be a port in 1..65535, got {args.http}")
    if args.http == args.port:
        raise UsageError(f"--http {args.http} is the Modbus port too: give another")
    return WebMonitorDriver(args.http_host, args.http, program=args.program,
                            read_only=args.read_only, plots_index=index_path())


def _serve_boom(args: argparse.Namespace, web=None) -> int:
    """The boom program in real time on the simulated field, guidance over a virtual CAN bus,
    the image on Modbus TCP with the boom's holding-register map."""
    import time as _time

    from host.boom_session import run_tracking
    from host.runtime import Driver

    if args.layout not in ("parallel", "oblique", "s-shape", "field"):
        raise UsageError(f"--layout {args.layout!r} is not parallel, oblique, s-shape or field")
    if args.controller not in ("paper", "improved"):
        raise UsageError(f"--controller {args.controller!r} is not paper or improved")
    from host.can_link import check_can_args
    try:
        check_can_args(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    modbus = _modbus_server(args, "boom")
    s7 = _s7_server(args, "boom")
    retain = _retain(args, "boom")
    io = _remote_io(args)
    bus = None      # opened last: every option above is checked before an adapter is taken
    if args.can_interface != "virtual":
        # a real adapter: the guidance comes from the machine's bus, not the simulated camera
        from host.can_link import bus_from_args
        try:
            bus = bus_from_args(args)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    last = [0.0]
    watches = [LinkWatch(f"remote I/O module {name}", lambda name=name: io.last_error[name],
                         "the module answers again") for name in (io.last_error if io else ())]
    watches += _retain_watch(retain) + _server_watches(modbus, s7, web)

    def started(rt, prog):
        _log_watch(rt, watches)
        if web is not None:
            web.attach(rt)
        if retain is not None:
            retain.attach(prog)

    class Status(Driver):
        name = "status-line"

        def write_outputs(self, image, now_ms):
            t = _time.monotonic()
            if t - last[0] < 0.5:
                return
            last[0] = t
            LinkWatch.say(watches)
            st = 1400
            sys.stderr.write(f"\r{now_ms / 1000:8.1f} s  boom {image.get_word('V', st) / 10:6.1f}"
                             f" mm  target {image.get_word('V', st + 2) / 10:6.1f} mm  state "
                             f"{image.get_word('V', st + 4)}  frames "
                             f"{image.get_word('V', st + 10):6d}  replaced "
                             f"{image.get_word('V', st + 12):4d}  modbus {modbus.requests:6d} ")
            sys.stderr.flush()

    source = (f"guidance from CAN {args.can_interface}:{args.can_channel}" if bus is not None
              else "guidance over a virtual CAN bus")
    print(f"fieldplc serve: boom program ({args.controller}) on the simulated field "
          f"({args.layout}, {args.speed:g} m/s), {source}, Modbus TCP on "
          f"{args.host}:{args.port}{f', live page on {web.url}' if web else ''}; Ctrl-C to "
          f"stop", file=sys.stderr)
    seconds = args.seconds or 86400.0
    if io is not None:
        return _serve_boom_remote(args, io, bus, modbus, Status(), web, seconds, s7, retain,
                                  started)
    try:
        from host.experiments.boom import field_scenario, sand_track
        # the experiment's worlds: the sand track's layouts, or the field with navigation on
        scenario = (field_scenario("on", args.speed, 0.46, 1.23) if args.layout == "field"
                    else sand_track(args.layout, args.speed))
        m, bench, prog = run_tracking(scenario, args.controller, args.speed,
                                      seconds * args.speed, args.seed, realtime=True,
                                      duration_ms=int(seconds * 1000),
                                      extra_drivers=[modbus, Status(),
                                                     *([s7] if s7 else []),
                                                     *([web] if web else []),
                                                     *([retain] if retain else [])],
                                      engine=args.engine, on_start=started,
                                      guidance_bus=bus, log_prefix=args.log)
    except (ValueError, RuntimeError) as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bus is not None:
            bus.shutdown()
    sys.stderr.write("\n")
    m = {"program": "boom", "controller": args.controller, "layout": args.layout,
         "speed_m_s": args.speed, "read_only": args.read_only, **m,
         "frames_accepted": prog.filter.accepted, "frames_replaced": prog.filter.replaced,
         **_modbus_counts(modbus), **_s7_counts(s7),
         **({"retain": retain.summary()} if retain else {})}
    if bus is not None:
        m["can"] = {"interface": args.can_interface, "channel": args.can_channel, **m["can"]}
    _say_server_errors(m, modbus, s7, web)
    if args.json:
        _emit_json(m)
    elif bus is not None:
        print(f"stopped: {m['can']['received']} guidance frames from {args.can_interface}:"
              f"{args.can_channel} ({m['can']['bad_frames']} refused), "
              f"{modbus.requests} Modbus requests")
    elif m.get("mean_abs_cm") is None:
        print(f"stopped before the nozzle reached the recorded rows (no deviation measured), "
              f"{modbus.requests} Modbus requests")
    else:
        print(f"stopped: mean deviation {m['mean_abs_cm']:.2f} cm, within 15 cm "
              f"{m['within_15cm'] * 100:.1f} %, {modbus.requests} Modbus requests")
    if not args.json:
        for f in m.get("log", []):
            print(f"data log: {f}")
    _say_retain_errors(retain)
    _say_log_error(m)
    return 0


def _run_example(args: argparse.Namespace) -> int:
    from host.runtime import RealClock, Runtime, VirtualClock, stop_on_signals
    from plc.examples import BlinkCounter

    clock = RealClock() if args.realtime else VirtualClock()
    rt = Runtime(BlinkCounter(), clock=clock)
    with stop_on_signals(rt):
        rt.run(duration_ms=int(args.seconds * 1000))
    summary = rt.stats.summary()
    summary["blinks"] = rt.image.read("VW0")
    summary["simulated_s"] = rt.now_ms / 1000.0
    if args.json:
        _emit_json(summary)
    else:
        print(f"scans {summary['scans']}, blinks (VW0) {summary['blinks']}, scan median "
              f"{summary['scan_us']['median']} us, p99 {summary['scan_us']['p99']} us")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from host.bench import PARTS, run_bench

    only = [p.strip() for p in args.only.split(",") if p.strip()] \
        if args.only is not None else None
    try:
        if only == []:
            raise ValueError(f"--only {args.only!r} names no part; give one or more of "
                             f"{', '.join(PARTS)}, or leave --only out for all")
        if args.seconds is not None and not 1 <= args.seconds <= 3600:
            raise ValueError(f"--seconds must be in 1..3600, got {args.seconds}")
        result = run_bench(only, args.seconds)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        _emit_json(result)
    else:
        print(json.dumps(result, indent=2))
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from host.experiments.calibration import (CalibrationError, fit, read_csv, residual_plot,
                                              simulate_readings)
    import os

    try:
        if args.csv:
            readings = read_csv(args.csv)
            name = f"{args.sensor} (csv)"
        else:
            readings = simulate_readings(args.sensor, args.seed)
            name = args.sensor
        res = fit(readings, args.sensor)
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    plot = args.plot or os.path.join("out", f"calibrate-{args.sensor}.png")
    obj = res.as_json()
    from host.plots_index import figures
    # (a plot that cannot be written is said after the fit, which is printed all the same)
    drawn = figures(None, obj, lambda: [residual_plot(res, plot)], key="plot")
    obj["plot"] = plot if drawn else None
    obj["source"] = args.csv or "simulated"
    if args.json:
        _emit_json(obj)
        return 0
    from host.console import table
    paper = {"laser": (0.0007239, 8.005), "ultrasonic": (0.00156, -3.648)}[args.sensor]
    print(f"{name}: d_cm = {res.slope_cm_per_count:.7f} * raw + {res.intercept_cm:.4f}   "
          f"R^2 = {res.r2:.6f}   ({len(res.points)} distances, {res.dropped} readings dropped)")
    print(f"paper formula ({'1' if args.sensor == 'laser' else '2'}): d_cm = {paper[0]} * raw "
          f"+ {paper[1]}")
    rows = [[f"{d * 10:.0f}", f"{raw:.1f}", f"{r * 10:+.3f}"]
            for (raw, d), r in zip(res.points, res.residuals_cm)]
    table("residuals", ["distance / mm", "mean raw", "residual / mm"], rows)
    if obj["plot"]:
        print(f"residual plot: {plot}")
    return 0


def _speeds_table(title: str, data: dict, paper: dict | None, fmt=lambda v: f"{v * 100:.2f} %"):
    from host.console import table
    rows = []
    for model, row in data.items():
        for speed, v in row.items():
            p = (paper or {}).get(model, {}).get(speed)
            rows.append([model, speed, fmt(v), "" if p is None else fmt(p)])
    table(title, ["model", "speed / m/s", "ours", "paper"], rows)


_SOY = ("soybean-points", "soybean-recognition")
# the experiments each option of ``fieldplc experiment`` is read by: an option given to another
# experiment would be ignored, so it is refused (option, dest, users; the defaults are the
# parser's, ``option_defaults``)
_EXPERIMENT_OPTIONS = (
    ("--repeats", "repeats", ("soybean-points",)),
    ("--ai", "ai", _SOY),
    ("--models", "models", ("soybean-recognition",)),
    ("--explain", "explain", ("soybean-recognition",)),
    ("--passes", "passes", ("soybean-recognition", "boom-tracking", "spray-deposition",
                            "closed-loop")),
    ("--field-passes", "field_passes", ("boom-tracking",)),
    ("--plots", "plots", (*_SOY, "boom-tracking", "spray-deposition", "vision-accuracy",
                          "vision-kalman", "closed-loop")),
    ("--frames", "frames", ("vision-accuracy", "vision-robustness", "vision-kalman")),
    ("--pipeline", "pipeline", ("vision-kalman", "closed-loop")),
    ("--size", "size", ("closed-loop",)),
    ("--wind", "wind", ("spray-deposition",)),
    ("--nozzle-height", "nozzle_height", ("spray-deposition",)),
    ("--jobs", "jobs", ()),             # --seeds, and closed-loop's cells (below)
)
# (--engine is not among them: DESIGN.md gives it to every experiment, and one without a PLC
# program runs the same either way)
# what a --seeds sweep passes on to each seed's run (the rest draws one run: --seed)
_SWEEP_OPTIONS = {"--repeats", "--ai", "--models", "--explain", "--passes", "--field-passes",
                  "--jobs"}


def _check_experiment_options(args: argparse.Namespace) -> None:
    """An option the chosen experiment does not read is an error that says which experiments
    read it, never silently ignored (``--size`` on vision-accuracy, ``--wind`` on a sweep)."""
    for flag, dest, users in _EXPERIMENT_OPTIONS:
        if not _option_given(args, flag, dest):
            continue
        if args.seeds is not None:
            if flag not in _SWEEP_OPTIONS:
                raise UsageError(f"{flag} is not passed on to the runs of --seeds: use it with "
                                 f"--seed N")
        elif flag == "--jobs" and args.name != "closed-loop":
            raise UsageError("--jobs runs the seeds of --seeds in parallel (and closed-loop's "
                             "cells): give --seeds A-B")
        if users and args.name not in users:
            raise UsageError(f"{flag} is not an option of {args.name} (it is read by "
                             f"{', '.join(users)})")
    if args.name == "soybean-recognition" and args.plots and not args.explain:
        raise UsageError("soybean-recognition --plots draws the --explain records: give "
                         "--explain too")


def cmd_experiment(args: argparse.Namespace) -> int:
    from host.console import progress, table
    from host.experiments import soybean as S

    _check_experiment_options(args)
    if args.name == "soybean-points":
        try:
            S.check_repeats(args.repeats)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.seeds is not None:
        return _seed_sweep(args)
    if args.name == "soybean-points":
        total = 4 * 4 * args.repeats
        with progress(total, "Table 3 passes", not args.quiet) as step:
            res = S.points_experiment(seed=args.seed, repeats=args.repeats, progress=step,
                                      ai_model=args.ai, engine=args.engine)
        res["bars_missed"] = S.points_bars(res)
        if args.plots:
            from host.experiments.soybean_plots import write_figures
            from host.plots_index import figures
            figures(args.name, res, lambda: write_figures(args.plots, seed=args.seed))
        if args.json:
            _emit_json(res)
            return 0
        rows = []
        for speed, row in res["points"].items():
            rows.append([speed] + [f"{sum(c) / len(c):.2f} ({','.join(map(str, c))}) / "
                                   f"{S.PAPER_TABLE3[speed][d]}" for d, c in row.items()])
        table("Table 3: points per object, ours mean (repeats) / paper compare",
              ["speed / m/s", "3 mm", "5 mm", "8 mm", "10 mm"], rows)
        print("bars missed: " + ("none" if not res["bars_missed"] else
                                 "; ".join(res["bars_missed"])))
        for p in res.get("plots", []):
            print(f"plot: {p}")
        return 0
    if args.name == "soybean-recognition":
        passes = _recognition_passes(args)
        models = _recognition_models(args)
        total = S.total_passes(passes, models)
        with progress(total, "Tables 4-5 passes", not args.quiet) as step:
            res = S.recognition_experiment(seed=args.seed, passes=passes, progress=step,
                                           ai_model=args.ai, engine=args.engine, models=models,
                                           explain=args.explain, trace=bool(args.plots))
        res["bars_missed"] = S.recognition_bars(res)
        if args.explain:
            from host.experiments import explain
            _record_plots(args.name, explain.finish(res, args.plots))
        if args.json:
            _emit_json(res)
            return 0
        paper = {**S.PAPER_TABLE4, **S.PAPER_TABLE5}
        _speeds_table("Tables 4-5: recognition rate (plants that passed the comb safely)",
                      res["rates"], paper)
        _speeds_table("weeds taken for plants", res["weeds_as_plants"], None)
        print("bars missed: " + ("none" if not res["bars_missed"] else
                                 "; ".join(res["bars_missed"])))
        if args.explain:
            explain.print_records(res)
        return 0
    if args.name == "boom-tracking":
        return _boom_tracking(args)
    from host.experiments import spray_command, vision_command
    if args.name in vision_command.NAMES:
        return vision_command.run(args)
    if args.name in spray_command.NAMES:
        return spray_command.run(args)
    raise UsageError(f"unknown experiment {args.name!r}")


def _recognition_models(args: argparse.Namespace) -> tuple[str, ...]:
    """soybean-recognition --models: the classifier variants to run (default all)."""
    from plc.soybean_params import MODELS
    if args.models is None:
        return MODELS
    names = tuple(m.strip() for m in args.models.split(",") if m.strip())
    bad = [m for m in names if m not in MODELS]
    if not names or bad:
        raise UsageError(f"--models {args.models!r}: {', '.join(bad) or 'empty'} is not one "
                         f"of {', '.join(MODELS)}")
    return names


def _recognition_passes(args: argparse.Namespace) -> int:
    """soybean-recognition: passes of the 8 plants (default 20, the paper's)."""
    passes = 20 if args.passes is None else args.passes
    if not 1 <= passes <= 1000:
        raise UsageError(f"--passes must be in 1..1000, got {passes}")
    return passes


def _boom_passes(args: argparse.Namespace) -> int:
    """boom-tracking: runs of a sand-track cell (default 12); checks --field-passes too."""
    passes = 12 if args.passes is None else args.passes
    if not 1 <= passes <= 200 or not 1 <= args.field_passes <= 200:
        raise UsageError(f"--passes ({passes}) and --field-passes ({args.field_passes}) must "
                         f"be in 1..200")
    return passes


SWEEPS = ("soybean-points", "soybean-recognition", "boom-tracking", "spray-deposition")


def _seed_sweep(args: argparse.Namespace) -> int:
    """``--seeds``: the experiment once per seed, every cell across the seeds."""
    from host.console import progress, table
    from host.experiments import seeds as K

    if args.name not in SWEEPS:
        raise UsageError(f"--seeds runs {', '.join(SWEEPS)}; {args.name} takes --seed N")
    if not args.seed_default:
        raise UsageError("give --seed N or --seeds A-B, not both")
    if args.plots:
        raise UsageError("--plots draws one run: use it with --seed, not --seeds")
    try:
        seeds = K.parse_seeds(args.seeds)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    jobs = K.default_jobs() if args.jobs is None else args.jobs
    if not 1 <= jobs <= 64:
        raise UsageError(f"--jobs must be in 1..64, got {jobs}")
    with progress(len(seeds), f"{args.name} seeds", not args.quiet) as step:
        if args.name == "soybean-points":
            res = K.points_sweep(seeds, repeats=args.repeats, jobs=jobs, progress=step,
                                 ai_model=args.ai, engine=args.engine)
        elif args.name == "soybean-recognition":
            res = K.recognition_sweep(seeds, passes=_recognition_passes(args), jobs=jobs,
                                      progress=step, ai_model=args.ai, engine=args.engine,
                                      models=_recognition_models(args), explain=args.explain)
        elif args.name == "boom-tracking":
            res = K.boom_sweep(seeds, passes=_boom_passes(args), field_passes=args.field_passes,
                               jobs=jobs, progress=step, engine=args.engine)
        else:
            passes = 12 if args.passes is None else args.passes
            if not 1 <= passes <= 50:
                raise UsageError(f"--passes must be in 1..50, got {passes}")
            res = K.spray_sweep(seeds, passes=passes, jobs=jobs, progress=step)
    if args.name == "soybean-recognition" and args.explain:
        from host.experiments import explain
        explain.finish(res, None)
    if args.json:
        _emit_json(res)
        return 0
    n = len(seeds)

    def pct(v):
        return f"{v * 100:.2f} %"
    if args.name == "soybean-points":
        rows = [[speed, d, c["paper"], f"{c['min']:.2f}", f"{c['mean']:.2f}", f"{c['max']:.2f}",
                 f"{c['seeds_within_bar']}/{n}"]
                for speed, row in res["cells"].items() for d, c in row.items()]
        table("Table 3 across seeds: mean points per object",
              ["speed m/s", "object mm", "paper", "min", "mean", "max", "seeds within ±1"], rows)
    elif args.name == "soybean-recognition":
        rows = []
        for model, row in res["cells"].items():
            for speed, c in row.items():
                bar = ("" if c.get("seeds_within_bar") is None else
                       f"{c['seeds_within_bar']}/{n}")
                paper = f"{c['paper'] * 100:.2f}" if c["paper"] is not None else (
                    f">={c['bar'] * 100:.0f}" if "bar" in c else "")
                w = res["weeds_as_plants"][model][speed]
                rows.append([model, speed, paper, f"{c['min'] * 100:.2f}",
                             f"{c['mean'] * 100:.2f}", f"{c['max'] * 100:.2f}", bar,
                             f"{w['mean'] * 100:.2f}", f"{w['max'] * 100:.2f}"])
        table("Tables 4-5 across seeds (%)",
              ["model", "m/s", "paper", "min", "mean", "max", "in bar", "weeds", "max"], rows,
              caption="weeds: share of weeds taken for plants, mean and max over the seeds")
        w = res["diameter_window"]
        print(f"diameter: the bars at 0.3 and 0.4 m/s leave the expected 0.3 m/s rate "
              f"{pct(w['p03_window'][0])}..{pct(w['p03_window'][1])} (all three models that "
              f"use the condition: {pct(w['common'][0])}..{pct(w['common'][1])}); "
              f"{w['plants']} plants scatter a rate by {pct(w['binomial_sd'])} (binomial sd)")
    elif args.name == "spray-deposition":
        rows = [[k, pct(c["min"]), pct(c["mean"]), pct(c["max"])] for k, c in
                [*((f"saving {k}", v) for k, v in res["saving"].items()),
                 *((f"B/D above {k}", v) for k, v in res["rows_above"].items()),
                 ("full coverage, widest column", res["full_spread"]),
                 *((f"gap at {v} m/s (pt)", g) for v, g in res["gap_inter_row"].items())]]
        table("Spray deposition across seeds", ["", "min", "mean", "max"], rows)
    else:
        rows = [[layout, ctl, f"{c['mean_abs_cm']['min']:.2f}", f"{c['mean_abs_cm']['mean']:.2f}",
                 f"{c['mean_abs_cm']['max']:.2f}", pct(c["within_15cm"]["min"])]
                for layout, ctls in res["layouts"].items() for ctl, c in ctls.items()]
        table("Sand track across seeds: mean |deviation| / cm",
              ["layout", "controller", "min", "mean", "max", "within 15 cm, lowest"], rows)
    for p in res["per_seed"]:
        print(f"seed {p['seed']}: " + ("all bars met" if not p["bars_missed"] else
                                       "; ".join(p["bars_missed"])))
    print(f"seeds meeting every bar: {res['seeds_meeting_all_bars']}/{n}")
    if args.name == "soybean-recognition" and args.explain:
        explain.print_records(res)
    return 0


def _boom_tracking(args: argparse.Namespace) -> int:
    from host.console import progress, table
    from host.experiments import boom as B

    passes = _boom_passes(args)
    seed = B.DEFAULT_SEED if args.seed_default else args.seed
    tracks: dict = {}
    with progress(B.total_runs(passes, args.field_passes), "boom-tracking runs",
                  not args.quiet) as step:
        res = B.tracking_experiment(seed=seed, passes=passes, field_passes=args.field_passes,
                                    progress=step, tracks=tracks, engine=args.engine)
    res["bars_missed"] = B.tracking_bars(res)
    if args.plots:
        from host.experiments.boom_plots import write_tracks
        from host.plots_index import figures
        figures(args.name, res, lambda: write_tracks(tracks, args.plots))
    if args.json:
        _emit_json(res)
        return 0
    rows = [[layout, f"{c['paper']['mean_abs_cm']:.2f}", f"{B.PAPER_SAND_TRACK[layout]}",
             f"{c['improved']['mean_abs_cm']:.2f}", f"{c['paper']['within_15cm'] * 100:.1f} %",
             f"{c['improved']['within_15cm'] * 100:.1f} %"]
            for layout, c in res["layouts"].items()]
    table("Sand track at 0.5 m/s: mean |deviation| / cm",
          ["layout", "paper ctl", "paper (sec. 3.4)", "improved", "paper within 15",
           "improved within 15"], rows)
    rows = []
    # the field rows come in pairs, paper then improved, in Table 3's order
    for r, imp, p in zip(res["field"][::2], res["field"][1::2], B.PAPER_TABLE3):
        rows.append([r["navigation"], f"{r['speed_m_s']}", f"{r['mean_abs_cm']:.2f} / {p[4]}",
                     f"{r['std_cm']:.2f} / {p[5]}",
                     f"{r['within_15cm'] * 100:.1f} / {p[6] * 100:.1f}",
                     f"{r['within_30cm'] * 100:.1f} / {p[7] * 100:.1f}",
                     f"{imp['mean_abs_cm']:.2f}"])
    table("Field (Table 3): paper controller ours / paper; improved mean",
          ["navigation", "speed m/s", "mean cm", "std cm", "within 15 %", "within 30 %",
           "improved mean cm"], rows)
    rows = [[speed] + [f"{m['mean_abs_cm']:.2f} cm, {m['within_15cm'] * 100:.1f} %"
                       for m in cells.values()]
            for speed, cells in res["improved_speed_sweep"].items()]
    table("Improved controller by speed (sand track)", ["speed m/s", *B.LAYOUTS], rows)
    print("bars missed: " + ("none" if not res["bars_missed"] else
                             "; ".join(res["bars_missed"])))
    for p in res.get("plots", []):
        print(f"plot: {p}")
    return 0


# -- parser -----------------------------------------------------------------------------------

def _engine_arg(s) -> None:
    s.add_argument("--engine", choices=("python", "st"), default="python",
                   help="run the programs as their Python (default) or as the generated ST of "
                        "plc/st/ in the interpreter (the same outputs scan by scan)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fieldplc",
        description="IEC 61131-3 style PLC logic for soybean seedling avoidance and a "
                    "row-oriented spraying boom, run as a soft-PLC on simulated or real I/O.")
    p.add_argument("--version", action="version", version=f"fieldplc {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    s = sub.add_parser("version", help="print the version")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_version)

    s = sub.add_parser("run", help="run a program on the simulated bench and report")
    s.add_argument("--program", choices=("soybean", "example"), default="soybean")
    s.add_argument("--seconds", type=float, default=10.0, help="belt time (default 10)")
    s.add_argument("--speed", type=float, default=0.3, help="belt speed m/s (default 0.3)")
    s.add_argument("--model", default="paper-optimized",
                   help="classifier variant (default paper-optimized)")
    s.add_argument("--seed", type=int, default=None, help="seed (default fixed)")
    s.add_argument("--realtime", action="store_true",
                   help="wait on the wall clock (default: virtual time, as fast as possible)")
    s.add_argument("--modbus-port", type=int, default=0,
                   help="serve the image over Modbus TCP on 127.0.0.1:PORT (needs --realtime)")
    s.add_argument("--log", metavar="PREFIX", help="write the 10 ms data log to PREFIX-NNNN.csv")
    s.add_argument("--plots", metavar="DIR", help="with --log: plot the session into DIR; "
                                                  "with --explain: a plot of every record")
    from host.experiments import explain as explain_cli
    explain_cli.add_arguments(s)
    _engine_arg(s)
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    # (not --seed's: main() puts the fixed seed in when none is given, so only a --seed
    # written out counts)
    s.set_defaults(func=cmd_run, option_defaults={
        dest: s.get_default(dest) for _flag, dest in _SOYBEAN_RUN_OPTIONS if dest != "seed"})

    s = sub.add_parser("replay", help="re-run the program on a data log and compare every "
                                      "output scan by scan")
    s.add_argument("logs", nargs="+", metavar="LOG", help="log files (parts in order)")
    _engine_arg(s)
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_replay)

    s = sub.add_parser("sim-io", help="the simulated soybean bench as the Modbus I/O modules of "
                                      "a remote-I/O file (for serve --io)")
    s.add_argument("--config", required=True, metavar="FILE.toml",
                   help="the remote-I/O file (examples/io/soybean.toml)")
    s.add_argument("--speed", type=float, default=0.3, help="belt speed m/s (default 0.3)")
    s.add_argument("--seed", type=int, default=None, help="the row's seed (default: serve's)")
    s.add_argument("--seconds", type=float, default=None, help="stop after S seconds")
    s.add_argument("--json", action="store_true", help="print one JSON object when stopped")
    s.set_defaults(func=cmd_sim_io)

    s = sub.add_parser("serve", help="the real-time soft-PLC with simulated I/O and the Modbus "
                                     "TCP server, until Ctrl-C / SIGTERM")
    s.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    s.add_argument("--port", type=int, default=5020, help="TCP port (default 5020)")
    s.add_argument("--program", choices=("soybean", "boom"), default="soybean")
    s.add_argument("--speed", type=float, default=0.3,
                   help="belt (soybean) or vehicle (boom) speed m/s (default 0.3)")
    s.add_argument("--model", default="paper-optimized", help="soybean classifier variant")
    s.add_argument("--controller", default="paper", help="boom controller: paper or improved")
    s.add_argument("--layout", default="s-shape", help="boom crop rows: parallel, oblique, "
                                                       "s-shape or field")
    s.add_argument("--seed", type=int, default=None, help="seed (default fixed)")
    s.add_argument("--read-only", action="store_true", help="refuse every Modbus write")
    s.add_argument("--seconds", type=float, default=None, help="stop after S seconds")
    s.add_argument("--log", metavar="PREFIX", help="write the 10 ms data log to "
                   "PREFIX-NNNN.csv (for replay)")
    s.add_argument("--servo", metavar="URL",
                   help="send the comb command to a servo drive over Modbus RTU: "
                        "socket://HOST:PORT or serial:/dev/ttyUSB0[?baud=19200&parity=E"
                        "&stopbits=1&bytesize=8] (docs/bench.md)")
    s.add_argument("--servo-timeout", type=float, metavar="S", default=0.1,
                   help="how long the servo link waits for the drive's answer before it counts "
                        "a timeout (default 0.1 s; a slow line or a loaded PC may need more)")
    _engine_arg(s)
    s.add_argument("--sim-servo", metavar="PORT|serial:DEVICE", default="",
                   help="also run the simulated servo drive: on 127.0.0.1:PORT (and link to it), "
                        "or as an RTU slave on a serial port, the other end of --servo's line")
    s.add_argument("--http", type=int, metavar="PORT", default=None,
                   help="serve the live web monitor on PORT (docs/bench.md)")
    s.add_argument("--http-host", default="127.0.0.1",
                   help="the web monitor's bind address (default 127.0.0.1)")
    from host.can_link import add_can_arguments
    add_can_arguments(s)        # --program boom: the guidance from a real adapter
    s.add_argument("--retain", metavar="FILE", default=None,
                   help="keep the RETAIN data (the parameter block, the counters) in FILE across "
                        "restarts (default out/retain-PROGRAM.json; docs/bench.md)")
    s.add_argument("--no-retain", action="store_true", help="keep nothing across restarts")
    s.add_argument("--cold-start", action="store_true",
                   help="start from the defaults and reset the retain file (a memory reset)")
    s.add_argument("--max-clients", type=int, default=8, metavar="N",
                   help="Modbus (and S7) clients served at once; one more is refused at once "
                        "(default 8, as the S7-200 SMART)")
    s.add_argument("--idle-timeout", type=float, default=60.0, metavar="S",
                   help="disconnect a Modbus client silent for S seconds (default 60)")
    s.add_argument("--s7-port", type=int, default=0, metavar="PORT",
                   help="also serve the image over S7comm on PORT, as the S7-200 SMART to HMIs "
                        "and PUT/GET: I, Q, M, V as DB1 (docs/s7-map.md; 102 needs root)")
    s.add_argument("--io", metavar="FILE.toml",
                   help="the program's inputs and outputs on Modbus I/O modules instead of the "
                        "simulated bench (docs/bench.md, examples/io/)")
    s.add_argument("--json", action="store_true", help="print one JSON object when stopped")
    s.set_defaults(func=cmd_serve, option_defaults={
        dest: s.get_default(dest) for _flag, dest, _program in _SERVE_OPTIONS})

    s = sub.add_parser("calibrate", help="calibrate a ranging sensor (sec. 2.2.1), simulated or "
                                         "from a CSV of real measurements")
    s.add_argument("--sensor", choices=("laser", "ultrasonic"), required=True)
    s.add_argument("--csv", metavar="FILE", help="fit (raw, distance_mm|distance_cm) from FILE")
    s.add_argument("--seed", type=int, default=1, help="simulation seed (default 1)")
    s.add_argument("--plot", metavar="PNG", help="residual plot (default out/calibrate-SENSOR.png)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_calibrate)

    from host.experiments import spray_command, vision_command
    s = sub.add_parser("experiment", help="run an experiment on the simulated bench")
    s.add_argument("name", choices=("soybean-points", "soybean-recognition", "boom-tracking",
                                    *vision_command.NAMES, *spray_command.NAMES))
    s.add_argument("--seed", type=int, default=None, help="seed (default fixed)")
    s.add_argument("--seeds", metavar="A-B,...", default=None,
                   help="run once per seed (e.g. 1-24 or 1,5,9) and report every cell across "
                        "the seeds")
    s.add_argument("--jobs", type=int, default=None,
                   help="--seeds, closed-loop: worker processes, one seed or one cell each "
                        "(default: the CPU count, at most 8)")
    s.add_argument("--ai", choices=("instant", "integrating"), default="instant",
                   help="soybean experiments: the EM AE04 as an instant conversion every 2.5 ms "
                        "(default) or as its manual gives it (2.5 ms integration, 0.625 ms "
                        "update)")
    s.add_argument("--repeats", type=int, default=3, help="soybean-points repeats (default 3)")
    s.add_argument("--passes", type=int, default=None,
                   help="soybean-recognition passes of the 8 plants (default 20); "
                        "boom-tracking runs a sand-track cell (default 12); spray-deposition "
                        "runs a cell (default 12); closed-loop passes a cell (default 3)")
    _engine_arg(s)
    s.add_argument("--field-passes", type=int, default=6,
                   help="boom-tracking runs a field cell (default 6)")
    s.add_argument("--plots", metavar="DIR", help="soybean-points: write Figures 18, 19, 23, "
                                                  "24; boom-tracking, closed-loop: boom tracks "
                                                  "(Figure 19); vision-kalman: Figure 18; "
                                                  "vision-accuracy: both pipelines drawn on "
                                                  "its first two frames; "
                                                  "spray-deposition: Figure 20 and more")
    vision_command.add_arguments(s)
    spray_command.add_arguments(s)
    explain_cli.add_arguments(s)
    s.add_argument("--models", metavar="M,...", default=None,
                   help="soybean-recognition: only these classifier variants (default all)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_experiment, option_defaults={
        dest: s.get_default(dest) for _flag, dest, _users in _EXPERIMENT_OPTIONS})

    from host.st import command as st_command
    from host.st import compare as st_compare
    from host.vision import command as vision_cli
    st_command.add_parser(sub)
    st_compare.add_parser(sub)
    vision_cli.add_parser(sub)

    s = sub.add_parser("bench", help="measure scan cost, virtual-time speed and more")
    s.add_argument("--only", metavar="PART,...",
                   help="comma-separated parts to run (runtime, soybean, boom, modbus, st, "
                        "vision, web, links)")
    s.add_argument("--seconds", type=float, default=None,
                   help="length of the real-time Modbus load run (default 60)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_bench)
    return p


def _writable_folder(folder: str, what: str) -> None:
    """``folder`` exists (made if need be) and can be written to, or a UsageError that names
    ``what`` (the option) and why: before a command runs, not after an hour of it."""
    folder = folder or "."
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise UsageError(f"cannot write to {what} {folder}: not a folder")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot write to {what} {folder}: {exc.strerror or exc}") from None
    # not the permission bits (root passes them; /proc, a read-only mount, a full disk refuse
    # all the same): a file made there and removed again
    import tempfile
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".fieldplc-probe-")
    except OSError as exc:
        raise UsageError(f"cannot write to {what} {folder}: {exc.strerror or exc}") from None
    os.close(fd)
    try:
        os.unlink(probe)
    except OSError:
        pass


def _command_name(args) -> str:
    """The command as typed: ``vision detect``, ``run`` ..."""
    sub = getattr(args, "vision_command", None)
    return f"{args.command} {sub}" if sub else args.command


def _check_output_paths(args) -> None:
    """The folders a command will write its figures, drawings, data log and RETAIN file to."""
    for opt in ("plots", "draw"):
        v = getattr(args, opt, None)
        if v:
            _writable_folder(v, f"--{opt}")
    log = getattr(args, "log", None)
    if log:
        if log.endswith(os.sep) or os.path.isdir(log):
            # (the parts would be named "-0000.csv" inside it)
            raise UsageError(f"--log {log}: a folder; --log takes a prefix, such as "
                             f"{os.path.join(log, 'soybean')}")
        _writable_folder(os.path.dirname(log), "--log")
    plot = getattr(args, "plot", None)
    if plot:
        if os.path.isdir(plot):
            raise UsageError(f"--plot {plot}: a folder, not a file")
        _writable_folder(os.path.dirname(plot), "--plot")
    retain = getattr(args, "retain", None)
    if retain and not getattr(args, "no_retain", False):
        if os.path.isdir(retain):
            raise UsageError(f"--retain {retain}: a folder, not a file")
        from host.infile import not_a_file
        why = not_a_file(retain)
        if why:
            # its saves rename a new file into its place: as root, over the device itself
            raise UsageError(f"--retain {retain}: {why}")
        _writable_folder(os.path.dirname(retain), "--retain")


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:
        # Ctrl-C before the command is under way (building the parser imports OpenCV, half a
        # second): a word, not a traceback
        print("interrupted", file=sys.stderr)
        return 130


def _main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # the options written out (an option given its default value is given all the same)
    args.given_flags = {a.split("=", 1)[0] for a in (sys.argv[1:] if argv is None else argv)
                        if a.startswith("--")}
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed < 2 ** 63:
        print(f"fieldplc {_command_name(args)}: error: --seed must be in 0..2^63-1, got {seed}",
              file=sys.stderr)
        return 2
    args.seed_default = getattr(args, "seed", 0) is None
    if args.seed_default:
        from host.experiments.soybean import DEFAULT_SEED
        args.seed = DEFAULT_SEED
    from host.plots_index import PLOT_ERRORS
    PLOT_ERRORS.clear()           # (one command's: main() may run several in one process)
    try:
        _check_output_paths(args)
        rc = args.func(args)
        for msg in PLOT_ERRORS:
            # after the results, which are printed whole all the same
            print(f"fieldplc {_command_name(args)}: error: {msg}", file=sys.stderr)
        return max(rc, 1) if PLOT_ERRORS else rc
    except UsageError as exc:
        print(f"fieldplc {_command_name(args)}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (``| head``): stop quietly, as a Unix tool does (an
        # OSError too: it comes first)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as exc:
        # a file that could not be written after all (a full disk, a folder removed meanwhile)
        print(f"fieldplc {_command_name(args)}: error: {exc.filename or ''}"
              f"{': ' if exc.filename else ''}{exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
