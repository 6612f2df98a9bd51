"""The web monitor's server process (aiohttp): the page, its HTTP API and the WebSocket stream,
all from the shared block that the scan publishes (host.web.monitor).

HTTP API (JSON):

* ``GET /api/info`` the program, read-only mode, trace channels, parameter table (name, unit,
  range, default, source, V address) and status words;
* ``GET /api/state`` the latest snapshot: time, scan statistics, I, Q, AIW, status words,
  parameter values, writes applied;
* ``POST /api/params`` ``{"name": value, ...}`` (stored integers, as in V memory): validated as
  a Modbus write is; 200 ``{"ok": true, "written": {...}}``, 400 ``{"error": reason}`` for an
  unknown name, a value out of range or a broken cross check, 403 when read-only;
* ``GET /api/plots`` the experiments' last figures (host.plots_index); ``GET
  /plots/{experiment}/{k}`` one of them;
* ``GET /ws`` a WebSocket: one ``hello`` (the info), then ``update`` messages at STREAM_HZ with
  the trace samples since the last one and the state.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import os
from multiprocessing import shared_memory
from pathlib import Path
from urllib.parse import urlsplit

from host.modbus_map import MAPS
from host.web.monitor import CHANNELS, STREAM_HZ, SharedView
from plc.params import ParameterError

__all__ = ["serve_main", "make_app", "Monitor"]

STATIC = Path(__file__).with_name("static")


def _signed(v: int) -> int:
    return v - 65536 if v & 0x8000 else v


class Monitor:
    """The web process's view of the scan: snapshot decoding and validated writes."""

    def __init__(self, view: SharedView, writes, program: str, read_only: bool,
                 plots_index: str | None) -> None:
        self.view, self.writes = view, writes
        self.program, self.read_only = program, read_only
        self.plots_index = plots_index
        self.hmap = MAPS[program]
        self.block = self.hmap.block
        self.channels = CHANNELS[program]
        self.accepted = 0
        self.pending = [p.default for p in self.block.TABLE]
        self.refused = 0

    def info(self) -> dict:
        h0 = self.hmap.hold_start
        return {"program": self.program, "read_only": self.read_only, "stream_hz": STREAM_HZ,
                "channels": [{"name": c.name, "unit": c.unit} for c in self.channels],
                "params": [{"name": p.name, "unit": p.unit, "lo": p.lo, "hi": p.hi,
                            "default": p.default, "source": p.source,
                            "address": f"VW{h0 + 2 * k}",
                            "choices": list(self.block.CHOICES.get(p.name, ()))}
                           for k, p in enumerate(self.block.TABLE)],
                "status_words": [{"name": n, "unit": u, "what": w,
                                  "address": f"VW{self.hmap.status_base + 2 * k}"}
                                 for k, (n, u, w) in enumerate(self.hmap.status_words)]}

    def state(self) -> dict:
        s = self.view.snapshot()
        hr = s["HR"]
        st = self.hmap.status_regs
        now_ms, lat50, lat99, latmax, cost50, cost99 = s["stats"]
        return {"now_ms": int(now_ms), "scans": s["scans"], "overruns": s["overruns"],
                "lateness_ms": {"p50": round(lat50 / 1000, 3), "p99": round(lat99 / 1000, 3),
                                "max": round(latmax / 1000, 3)},
                "scan_us": {"p50": round(cost50, 1), "p99": round(cost99, 1)},
                "I": list(s["I"]), "Q": list(s["Q"]), "AIW": s["AIW"],
                "params": {p.name: _signed(hr[k]) for k, p in enumerate(self.block.TABLE)},
                "status": {name: _signed(hr[r]) for r, (name, _u, _w)
                           in zip(st, self.hmap.status_words)},
                "writes_applied": s["applied"], "writes_refused": self.refused}

    def write(self, values: dict) -> tuple[int, dict]:
        """Validate and queue a write: (HTTP status, reply)."""
        if self.read_only:
            self.refused += 1
            return 403, {"error": "the soft-PLC is read-only (serve --read-only): no parameter "
                                  "is written"}
        if not isinstance(values, dict) or not values:
            self.refused += 1
            return 400, {"error": "send a JSON object of parameter names and values"}
        s = self.view.snapshot()
        names = [p.name for p in self.block.TABLE]
        if s["applied"] == self.accepted:      # every accepted write is in the image
            self.pending = [_signed(v) for v in s["HR"][:len(names)]]
        words = list(self.pending)
        for name, v in values.items():
            if name not in names:
                self.refused += 1
                return 400, {"error": f"unknown {self.block.KIND} parameter {name!r}"}
            if isinstance(v, bool) or not isinstance(v, int):
                choices = self.block.CHOICES.get(name, ())
                if isinstance(v, str) and v in choices:
                    v = choices.index(v)
                else:
                    self.refused += 1
                    return 400, {"error": f"parameter {name} must be an integer, got {v!r}"}
            words[names.index(name)] = v
        try:
            self.block.from_words(words)
        except ParameterError as exc:
            self.refused += 1
            return 400, {"error": str(exc)}
        changed = [k for k in range(len(names)) if words[k] != self.pending[k]]
        self.pending = words
        if changed:
            lo, hi = min(changed), max(changed)
            self.accepted += 1
            self.writes.put((lo, [w & 0xFFFF for w in words[lo:hi + 1]]))
        return 200, {"ok": True, "written": {n: words[names.index(n)] for n in values}}

    def plots(self) -> dict:
        if not self.plots_index or not os.path.exists(self.plots_index):
            return {}
        try:
            with open(self.plots_index, encoding="utf-8") as f:
                index = json.load(f)
        except (OSError, ValueError):
            return {}
        return {name: {"when": e.get("when"), "files": [os.path.basename(p) for p in
                                                         e.get("paths", [])]}
                for name, e in index.items() if isinstance(e, dict)}

    def plot_path(self, experiment: str, k: int) -> str | None:
        if not self.plots_index or not os.path.exists(self.plots_index):
            return None
        try:
            with open(self.plots_index, encoding="utf-8") as f:
                paths = json.load(f).get(experiment, {}).get("paths", [])
        except (OSError, ValueError, AttributeError):
            return None
        if not 0 <= k < len(paths) or not os.path.isfile(paths[k]):
            return None
        return paths[k]


def request_refusal(host_header: str, origin: str | None, method: str, content_type: str,
                    bound_host: str = "127.0.0.1") -> tuple[int, str] | None:
    """Why the monitor refuses a request that a browser sent for another site, or None.

    * DNS rebinding: a page of another site, its name turned to 127.0.0.1, reaches this server
      under that name: a Host that is a name, neither ``localhost`` nor the name it was bound
      to, is refused (an IP literal cannot be rebound);
    * cross-site requests: any page the operator has open may send a POST or open a WebSocket
      to 127.0.0.1; an ``Origin`` other than this server's own is refused, and a write must be
      ``application/json``, which a page of another origin cannot send without the CORS
      preflight this server never grants (a plain form's text/plain could have changed the
      parameter block)."""
    name = host_header.rsplit(":", 1)[0] if not host_header.endswith("]") else host_header
    name = name.strip("[]").lower()
    try:
        ipaddress.ip_address(name)
        literal = True
    except ValueError:
        literal = False
    if not literal and name not in ("localhost", bound_host.strip("[]").lower()):
        return 403, (f"host {host_header!r} is not this monitor's (open it as "
                     f"http://127.0.0.1:PORT/ or by its bound name)")
    if origin is not None and origin != "null" and urlsplit(origin).netloc.lower() != \
            host_header.lower():
        return 403, f"a request from another site ({origin}) is refused"
    if origin == "null":
        return 403, "a request from an opaque origin (a sandboxed page, a file) is refused"
    if method == "POST" and content_type != "application/json":
        return 415, f"a write must be application/json, not {content_type or 'untyped'}"
    return None


def make_app(mon: Monitor, bound_host: str = "127.0.0.1"):
    from aiohttp import WSMsgType, web

    @web.middleware
    async def same_site(request, handler):
        why = request_refusal(request.host, request.headers.get("Origin"), request.method,
                              request.content_type if request.body_exists else "",
                              bound_host)
        if why is not None:
            if request.method == "POST":
                mon.refused += 1
            return web.json_response({"error": why[1]}, status=why[0])
        return await handler(request)

    async def index(request):
        return web.FileResponse(STATIC / "index.html")

    async def info(request):
        return web.json_response(mon.info())

    async def state(request):
        return web.json_response(mon.state())

    async def params(request):
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            mon.refused += 1
            return web.json_response({"error": "the body is not JSON"}, status=400)
        code, reply = mon.write(body)
        return web.json_response(reply, status=code)

    async def plots(request):
        return web.json_response(mon.plots())

    async def plot(request):
        try:
            k = int(request.match_info["k"])
        except ValueError:
            raise web.HTTPNotFound() from None
        path = mon.plot_path(request.match_info["experiment"], k)
        if path is None:
            raise web.HTTPNotFound()
        return web.FileResponse(path)

    async def ws(request):
        sock = web.WebSocketResponse(heartbeat=10.0)
        await sock.prepare(request)
        await sock.send_json({"type": "hello", **mon.info()})
        n, _ = mon.view.samples(1 << 62)         # start from now
        names = [c.name for c in mon.channels]

        async def reader():
            async for msg in sock:
                if msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
        rd = asyncio.ensure_future(reader())
        try:
            while not sock.closed and not rd.done():
                await asyncio.sleep(1.0 / STREAM_HZ)
                n, rows = mon.view.samples(n)
                samples = {"t": [r[0] for r in rows]}
                for j, name in enumerate(names):
                    samples[name] = [round(r[1 + j], 3) for r in rows]
                try:
                    await asyncio.wait_for(sock.send_json(
                        {"type": "update", "samples": samples, "state": mon.state()}), 2.0)
                except (asyncio.TimeoutError, ConnectionError, RuntimeError):
                    break
        finally:
            rd.cancel()
            await sock.close()
        return sock

    app = web.Application(middlewares=[same_site])
    app.router.add_get("/", index)
    app.router.add_get("/api/info", info)
    app.router.add_get("/api/state", state)
    app.router.add_post("/api/params", params)
    app.router.add_get("/api/plots", plots)
    app.router.add_get("/plots/{experiment}/{k}", plot)
    app.router.add_get("/ws", ws)
    app.router.add_static("/static/", STATIC)
    return app


def serve_main(shm_name, writes, host, port, program, read_only, plots_index, ready, stop,
               errors, status):
    """The web process: serve until ``stop`` is set."""
    import logging

    from aiohttp import web

    from host.server_process import die_with_parent, listen_and_report
    die_with_parent()
    logging.getLogger("aiohttp").setLevel(logging.CRITICAL)
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        view = SharedView(shm, MAPS[program].n_hr)
        mon = Monitor(view, writes, program, read_only, plots_index)

        async def main():
            runner = web.AppRunner(make_app(mon, host), access_log=None)
            await runner.setup()
            async def listen():
                await web.TCPSite(runner, host, port).start()
            if not await listen_and_report(listen(), ready, status, errors):
                await runner.cleanup()
                return
            while not stop.is_set():
                await asyncio.sleep(0.05)
            await runner.cleanup()

        asyncio.run(main())
    finally:
        shm.close()
