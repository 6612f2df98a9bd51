"""A Modbus TCP load generator for benchmarks: N concurrent clients on loopback, each sending
requests back to back (or paced, ``--rate``, the clients' schedules staggered evenly over the
period) for a fixed time; prints one JSON object (requests/s, latency percentiles). Run as a
separate process so that it does not share the soft-PLC's interpreter:

    python -m host.modbus_load --port 5020 --clients 8 --seconds 10

With ``--ports A,B --slice S`` every client holds a connection to each server and the load
goes to them in turns of ``S`` seconds (A, B, A, B, ...): two servers compared in the same
phases of the machine, a few hundred milliseconds apart, each figure per server (``ports``).
On this 2-core virtual machine the speed a server is given moves by a fifth within seconds
(session 15: the same stock server 0.93-1.21 of itself in 3 s runs one after the other), so
two servers measured in turns of several seconds differ by that much by chance.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import struct
import sys
import time

__all__ = ["send_at", "slot", "time_in_slots", "run"]


def send_at(start: float, k: int, rate: float, phase: float = 0.0) -> float:
    """When a paced client's request ``k`` goes out: an absolute schedule at ``rate`` per second
    from ``start``, shifted by ``phase`` of one period. N clients with the phases 0, 1/N, ...
    (N-1)/N together send one request every 1/(N rate) s; with one phase (``--lockstep``) they
    send bursts of N at once, and the last of each burst waits for the N-1 before it: a queue
    of the generator's making in every figure (session 15: the stock server's p50 0.55-0.83
    ms in bursts, 0.38-0.58 ms staggered, at 4000 requests/s, four 5 s runs each way)."""
    return start + (k + phase) / rate


def slot(t: float, start: float, slice_s: float, n: int) -> int:
    """Which of ``n`` servers the time ``t`` belongs to, in turns of ``slice_s`` from ``start``
    (0 when there is one server or no slicing)."""
    if n <= 1 or slice_s <= 0:
        return 0
    return int(max(0.0, t - start) // slice_s) % n


def time_in_slots(start: float, end: float, slice_s: float, n: int) -> list[float]:
    """Seconds of [start, end] that belong to each of the ``n`` servers."""
    if n <= 1 or slice_s <= 0:
        return [max(0.0, end - start)]
    out = [0.0] * n
    t, j = start, 0
    while t < end:
        nxt = min(end, start + (j + 1) * slice_s)
        out[j % n] += nxt - t
        t, j = nxt, j + 1
    return out


async def _client(host: str, ports: list[int], until: float, lats: list[list[float]],
                  errors: list[str], rate: float, phase: float, start: float,
                  slice_s: float):
    """One client with a connection to each server, sending Modbus TCP requests built once (no
    client library in the loop: the load generator must not be what limits the measurement)
    to the server whose turn it is."""
    conns = []
    try:
        for p in ports:
            conns.append(await asyncio.open_connection(host, p))
    except OSError:
        errors.append("connect")
        for _, w in conns:
            w.close()
        return
    reqs = [struct.pack(">HHHBBHH", 0, 0, 6, 1, 3, 0, 10),   # 10 holding registers
            struct.pack(">HHHBBHH", 0, 0, 6, 1, 4, 8, 2)]    # AIW16, AIW18
    k = 0
    n = len(ports)
    try:
        while True:
            now = time.perf_counter()
            if now >= until:
                break
            if rate > 0:  # paced: request k goes out at its time on an absolute schedule
                due = send_at(start, k, rate, phase)
                if due >= until:
                    break
                if due > now:
                    await asyncio.sleep(due - now)
                which = slot(due, start, slice_s, n)
            else:
                which = slot(now, start, slice_s, n)
            reader, writer = conns[which]
            req = bytearray(reqs[k & 1])
            struct.pack_into(">H", req, 0, k & 0xFFFF)
            t0 = time.perf_counter()
            writer.write(req)
            head = await asyncio.wait_for(reader.readexactly(7), 2.0)
            tid, _, length, _ = struct.unpack(">HHHB", head)
            body = await asyncio.wait_for(reader.readexactly(length - 1), 2.0)
            lats[which].append(time.perf_counter() - t0)
            if tid != k & 0xFFFF:
                errors.append(f"wrong transaction id from port {ports[which]}")
            elif body[0] & 0x80:
                code = body[1] if len(body) > 1 else 0
                errors.append(f"exception {code:02d} from port {ports[which]}")
            k += 1
    except asyncio.IncompleteReadError:
        errors.append("closed by the server")
    except asyncio.TimeoutError:
        errors.append("no answer in 2 s")
    except OSError:
        errors.append("connection error")
    finally:
        for _, w in conns:
            w.close()


def _figures(lat: list[float], secs: float) -> dict:
    lat.sort()

    def p(q):
        return round(lat[min(len(lat) - 1, int(q * (len(lat) - 1)))] * 1000.0, 3) if lat else 0.0
    return {"requests": len(lat), "requests_per_s": round(len(lat) / secs, 1) if secs else 0.0,
            "p50_ms": p(0.5), "p99_ms": p(0.99)}


async def run(host: str, ports: list[int], clients: int, seconds: float, rate: float = 0.0,
              stagger: bool = True, slice_s: float = 0.0) -> dict:
    """The load on ``ports`` (in turns of ``slice_s`` when there are several) for ``seconds``:
    one JSON-ready dict; with several ports the figures of each under ``ports``."""
    lats: list[list[float]] = [[] for _ in ports]
    errors: list[str] = []
    t0 = time.perf_counter()
    # one schedule and one set of turns for all clients from a common start, once they have
    # connected (back to back as well when the load is shared out in turns)
    lead = min(0.1, seconds / 10)
    start = t0 + lead if rate > 0 or len(ports) > 1 else t0
    until = t0 + seconds
    await asyncio.gather(*(_client(host, ports, until, lats, errors, rate / clients,
                                   i / clients if stagger else 0.0, start, slice_s)
                           for i in range(clients)))
    end = max(until, time.perf_counter()) if rate > 0 else time.perf_counter()
    spans = time_in_slots(start, end, slice_s, len(ports))
    figs = [_figures(lat, s) for lat, s in zip(lats, spans)]
    kinds: dict[str, int] = {}
    for e in errors:
        kinds[e] = kinds.get(e, 0) + 1
    out = {"clients": clients, "rate": rate, "errors": len(errors), "error_kinds": kinds,
           **figs[0]}
    if len(ports) > 1:
        out["slice_s"] = slice_s
        out["ports"] = [{"port": p, **f} for p, f in zip(ports, figs)]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.modbus_load")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=5020)
    ap.add_argument("--ports", default=None, metavar="A,B",
                    help="several servers, loaded in turns of --slice seconds")
    ap.add_argument("--slice", type=float, default=0.5, metavar="S")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=0.0,
                    help="total requests per second over all clients (0: back to back)")
    ap.add_argument("--lockstep", action="store_true",
                    help="paced: every client sends at the same instants (bursts of N)")
    a = ap.parse_args(argv)
    try:
        ports = [int(p) for p in a.ports.split(",")] if a.ports else [a.port]
    except ValueError:
        ap.error(f"--ports takes port numbers separated by commas, got {a.ports!r}")
    if not all(0 < p < 65536 for p in ports):
        ap.error(f"a port must be in 1..65535, got {ports}")
    if a.clients < 1 or a.seconds <= 0 or a.rate < 0 or a.slice <= 0:
        ap.error("--clients >= 1, --seconds > 0, --rate >= 0 and --slice > 0")
    res = asyncio.run(run(a.host, ports, a.clients, a.seconds, a.rate, not a.lockstep,
                          a.slice if len(ports) > 1 else 0.0))
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
