"""The ``fieldplc`` command line.

Every ``--json`` prints exactly one JSON object on stdout; progress and tables go to stderr
(tables go to stdout only when ``--json`` is not given).
"""

from __future__ import annotations

import argparse
import json
import sys

from host import __version__


class UsageError(Exception):
    """A bad argument or parameter: reported as one line, exit code 2."""


def _emit_json(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj, sort_keys=False) + "\n")
    sys.stdout.flush()


# -- commands ---------------------------------------------------------------------------------

def cmd_version(args: argparse.Namespace) -> int:
    if args.json:
        _emit_json({"fieldplc": __version__, "python": sys.version.split()[0]})
    else:
        print(f"fieldplc {__version__}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from host.runtime import RealClock, Runtime, VirtualClock, stop_on_signals
    from plc.examples import BlinkCounter

    if args.seconds <= 0 or args.seconds > 86400:
        raise UsageError(f"--seconds must be in (0, 86400], got {args.seconds}")
    clock = RealClock() if args.realtime else VirtualClock()
    rt = Runtime(BlinkCounter(), clock=clock)
    print(f"running the example program for {args.seconds:g} s "
          f"({'real' if args.realtime else 'virtual'} time, 10 ms cycle) ...", file=sys.stderr)
    with stop_on_signals(rt):
        rt.run(duration_ms=int(args.seconds * 1000))
    summary = rt.stats.summary()
    summary["blinks"] = rt.image.read("VW0")
    summary["simulated_s"] = rt.now_ms / 1000.0
    if args.json:
        _emit_json(summary)
    else:
        print(f"scans            {summary['scans']}")
        print(f"simulated time   {summary['simulated_s']:.2f} s")
        print(f"blinks (VW0)     {summary['blinks']}")
        print(f"scan cost        median {summary['scan_us']['median']} us, "
              f"p99 {summary['scan_us']['p99']} us")
        if args.realtime:
            print(f"lateness         p50 {summary['lateness_ms']['p50']} ms, "
                  f"p99 {summary['lateness_ms']['p99']} ms")
            print(f"overruns         {summary['overruns']} "
                  f"(skipped ticks {summary['skipped_ticks']})")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from host.bench import run_bench

    only = [p.strip() for p in args.only.split(",") if p.strip()] if args.only else None
    try:
        result = run_bench(only)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        _emit_json(result)
    else:
        print(json.dumps(result, indent=2))
    return 0


# -- parser -----------------------------------------------------------------------------------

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

    s = sub.add_parser("run", help="run the example program in the scan runtime and print "
                                   "its scan statistics")
    s.add_argument("--seconds", type=float, default=5.0, help="how long (default 5)")
    s.add_argument("--realtime", action="store_true",
                   help="wait on the wall clock (default: virtual time, as fast as possible)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("bench", help="measure scan cost, virtual-time speed and more")
    s.add_argument("--only", metavar="PART,...", help="comma-separated parts to run")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"fieldplc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
