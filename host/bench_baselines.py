"""Baselines the bench measures beside the soft-PLC in the same run, so that its figures are
judged as ratios (the absolute ones move with the machine):

* a stock pymodbus server (a plain datastore, no soft-PLC behind it) in a process of its own, as
  the soft-PLC's Modbus server runs: ``stock_server_main`` for host.server_process;
* a bare 10 ms loop (sleep, then spin to the deadline: the runtime's own clock and scheduling,
  nothing in the cycle), in a process of its own: ``python -m host.bench_baselines --bare-loop SECONDS``
  prints its lateness percentiles as one JSON object;
* a connection flood: ``flood(host, port, n)`` opens ``n`` TCP connections at once and holds
  them, as a misbehaving HMI network would.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time

__all__ = ["stock_server_main", "bare_loop", "flood"]


def stock_server_main(host, port, ready, stop, errors, status):
    """A pymodbus Modbus TCP server on a plain datastore (the registers the load reads), in
    a process scheduled as the soft-PLC's server is (``serve_promptly``)."""
    import asyncio
    import logging

    from pymodbus.server import ModbusTcpServer
    from pymodbus.simulator import DataType, SimData, SimDevice

    from host.server_process import die_with_parent, listen_and_report, serve_promptly
    die_with_parent()
    serve_promptly()         # the soft-PLC's server's own scheduling: the same process layout
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

    async def main():
        dev = SimDevice(id=0, simdata=(
            [SimData(0, count=2, values=False, datatype=DataType.BITS)],
            [SimData(0, count=2, values=False, datatype=DataType.BITS)],
            [SimData(0, count=100, values=0, datatype=DataType.REGISTERS)],
            [SimData(0, count=56, values=0, datatype=DataType.REGISTERS)]))
        srv = ModbusTcpServer(dev, address=(host, port))
        if not await listen_and_report(srv.serve_forever(background=True), ready, status,
                                       errors):
            return
        while not stop.is_set():
            await asyncio.sleep(0.05)
        await srv.shutdown()

    asyncio.run(main())


def bare_loop(seconds: float, cycle_ms: int = 10, skip_s: float = 0.0,
              samples: bool = False) -> dict:
    """A 10 ms loop that does nothing but wait for its deadlines, with the runtime's clock:
    its lateness is what the machine itself gives a 10 ms loop. The first ``skip_s`` seconds
    are not counted (the soft-PLC's window beside it starts as late). ``samples``: every
    cycle's lateness (ns) as well, ``lateness_ns``, for a p99 pooled over several loops."""
    from host.runtime import RealClock, _fine_timer_slack, _raise_priority, percentile
    clock = RealClock()
    _raise_priority()        # the runtime's own scheduling (SCHED_FIFO 50 where permitted)
    _fine_timer_slack()
    cycle = cycle_ms * 1_000_000
    t0 = clock.now_ns()
    lat = []
    k = 1
    end = t0 + int(seconds * 1e9)
    while True:
        deadline = t0 + k * cycle
        if deadline > end:
            break
        clock.wait_until(deadline)
        if deadline - t0 >= skip_s * 1e9:
            lat.append(clock.now_ns() - deadline)
        k += 1
    # a cycle woken after the next deadline had passed: what an overrun is to the soft-PLC
    # (its scan ending after the next deadline), here with no scan at all: the machine's own
    # stall
    missed = sum(1 for x in lat if x >= cycle)
    raw = list(lat) if samples else None
    lat.sort()
    out = {"seconds": seconds, "cycles": len(lat), "missed_cycles": missed,
           "lateness_p50_ms": round(percentile(lat, 50) / 1e6, 4),
           "lateness_p99_ms": round(percentile(lat, 99) / 1e6, 4),
           "lateness_max_ms": round((lat[-1] if lat else 0) / 1e6, 4)}
    if raw is not None:
        out["lateness_ns"] = raw
    return out


def flood(host: str, port: int, n: int, hold_s: float) -> dict:
    """``n`` connections opened at once and held ``hold_s`` seconds; how many the server kept
    open (the rest it closed at once)."""
    socks = []
    failed = 0
    for _ in range(n):
        s = socket.socket()
        s.setblocking(False)
        try:
            s.connect_ex((host, port))
            socks.append(s)
        except OSError:
            failed += 1
            s.close()
    time.sleep(hold_s)
    closed = 0
    for s in socks:
        try:
            s.setblocking(False)
            closed += s.recv(1) == b""     # b"": the server closed it
        except BlockingIOError:
            pass                           # open: served, or still in the listen backlog
        except OSError:
            closed += 1                    # reset
        finally:
            s.close()
    # (what is neither closed nor served is still queued in the kernel's listen backlog,
    # waiting for the server's accept: the server itself queues nothing)
    return {"connections": n, "failed": failed, "closed_by_server": closed,
            "not_closed": len(socks) - closed}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bare-loop", type=float, metavar="SECONDS", required=True)
    ap.add_argument("--skip", type=float, metavar="SECONDS", default=0.0,
                    help="leave the first SECONDS out of the figures")
    ap.add_argument("--samples", action="store_true",
                    help="every cycle's lateness in ns as well (lateness_ns)")
    a = ap.parse_args(argv)
    sys.stdout.write(json.dumps(bare_loop(a.bare_loop, skip_s=a.skip, samples=a.samples))
                     + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
