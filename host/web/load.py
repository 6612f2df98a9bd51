"""Browsers' load on the web monitor, from a process of its own: ``python -m host.web.load
--port N --clients 5 --seconds 30`` keeps that many WebSocket clients reading the stream and
prints one JSON object: messages and trace samples received a second, over all clients."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time


async def _client(url: str, seconds: float, counts: list[int]) -> None:
    import aiohttp

    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(url) as ws:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                try:
                    msg = await ws.receive(timeout=max(0.1, end - time.monotonic()))
                except asyncio.TimeoutError:
                    break
                if msg.type != aiohttp.WSMsgType.TEXT:
                    break
                m = json.loads(msg.data)
                counts[0] += 1
                if m.get("type") == "update":
                    counts[1] += len(m["samples"]["t"])


async def _run(url: str, clients: int, seconds: float) -> dict:
    counts = [0, 0]
    t0 = time.monotonic()
    await asyncio.gather(*(_client(url, seconds, counts) for _ in range(clients)))
    dt = time.monotonic() - t0
    return {"clients": clients, "seconds": round(dt, 2),
            "messages_per_s": round(counts[0] / dt, 1),
            "samples_per_s": round(counts[1] / dt, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.web.load")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--clients", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args(argv)
    if not 1 <= a.clients <= 200 or not 0 < a.seconds <= 3600:
        print("--clients must be in 1..200 and --seconds in (0, 3600]", file=sys.stderr)
        return 2
    res = asyncio.run(_run(f"ws://{a.host}:{a.port}/ws", a.clients, a.seconds))
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
