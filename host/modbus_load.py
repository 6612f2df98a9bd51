"""A Modbus TCP load generator for benchmarks: N concurrent clients on loopback, each sending
requests back to back for a fixed time; prints one JSON object (requests/s, latency
percentiles). Run as a separate process so that it does not share the soft-PLC's interpreter:

    python -m host.modbus_load --port 5020 --clients 8 --seconds 10
"""

from __future__ import annotations

import argparse
import asyncio
import json
import struct
import sys
import time



async def _client(host: str, port: int, until: float, lat: list[float], errors: list[int],
                  rate: float = 0.0):
    """One connection sending Modbus TCP requests built once (no client library in the loop:
    the load generator must not be what limits the measurement)."""
    try:
        reader, writer = await asyncio.open_connection(host, port)
    except OSError:
        errors.append(1)
        return
    reqs = [struct.pack(">HHHBBHH", 0, 0, 6, 1, 3, 0, 10),   # 10 holding registers
            struct.pack(">HHHBBHH", 0, 0, 6, 1, 4, 8, 2)]    # AIW16, AIW18
    k = 0
    start = time.perf_counter()
    try:
        while time.perf_counter() < until:
            if rate > 0:  # paced: request k goes out at start + k / rate (absolute schedule)
                delay = start + k / rate - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
            req = bytearray(reqs[k & 1])
            struct.pack_into(">H", req, 0, k & 0xFFFF)
            t0 = time.perf_counter()
            writer.write(req)
            head = await asyncio.wait_for(reader.readexactly(7), 2.0)
            tid, _, length, _ = struct.unpack(">HHHB", head)
            body = await asyncio.wait_for(reader.readexactly(length - 1), 2.0)
            lat.append(time.perf_counter() - t0)
            if tid != k & 0xFFFF or body[0] & 0x80:
                errors.append(1)
            k += 1
    except (OSError, asyncio.IncompleteReadError, asyncio.TimeoutError):
        errors.append(1)
    finally:
        writer.close()


async def _main(host: str, port: int, clients: int, seconds: float, rate: float = 0.0) -> dict:
    lat: list[float] = []
    errors: list[int] = []
    t0 = time.perf_counter()
    until = t0 + seconds
    await asyncio.gather(*(_client(host, port, until, lat, errors, rate / clients)
                           for _ in range(clients)))
    wall = time.perf_counter() - t0
    lat.sort()
    p = (lambda q: round(lat[min(len(lat) - 1, int(q * (len(lat) - 1)))] * 1000.0, 3)
         if lat else 0.0)
    return {"clients": clients, "rate": rate, "requests": len(lat), "errors": len(errors),
            "requests_per_s": round(len(lat) / wall, 1), "p50_ms": p(0.5), "p99_ms": p(0.99)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.modbus_load")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=5020)
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=0.0,
                    help="total requests per second over all clients (0: back to back)")
    a = ap.parse_args(argv)
    res = asyncio.run(_main(a.host, a.port, a.clients, a.seconds, a.rate))
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
