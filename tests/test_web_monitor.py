"""The live web monitor (``serve --http``): its HTTP API and WebSocket stream with a real
client, writes validated as Modbus writes are, the experiments' figures, and the page itself
in a real headless browser (Debian's chromium, installed by .ci/run)."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from host.net import free_loopback_port as free_port
from host.runtime import RealClock, Runtime
from host.web.monitor import WebMonitorDriver
from plc.soybean_params import SoybeanParams
from plc.soybean_program import SoybeanProgram
from sim.plants import WeedStats, draw_plant_population, lay_out_row
from sim.soybean_bench import SoybeanBench
from tests import web_browser
from tests.waits import until


class Bench:
    """The soybean program on the simulated bench with the web monitor, in real time, in a
    thread of its own; stops by itself after ``seconds``."""

    def __init__(self, seconds=60.0, read_only=False, plots_index=None):
        rng = np.random.default_rng(4)
        objs = lay_out_row(rng, draw_plant_population(rng, 400), weed_stats=WeedStats())
        self.port = free_port()
        self.prog = SoybeanProgram()
        self.web = WebMonitorDriver("127.0.0.1", self.port, read_only=read_only,
                                    plots_index=plots_index)
        self.rt = Runtime(self.prog, [SoybeanBench(objs, 0.3, rng), self.web],
                          clock=RealClock())
        self.web.attach(self.rt)
        self.thread = threading.Thread(target=self.rt.run,
                                       kwargs={"duration_ms": int(seconds * 1000)}, daemon=True)
        self.thread.start()
        assert until(lambda: self.rt.stats.scans >= 5, 20)
        self.url = f"http://127.0.0.1:{self.port}"

    def get(self, path):
        with urllib.request.urlopen(self.url + path, timeout=5) as r:
            return r.status, r.read()

    def get_json(self, path):
        code, body = self.get(path)
        return code, json.loads(body)

    def post(self, path, body: bytes):
        req = urllib.request.Request(self.url + path, data=body, method="POST",
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=5) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    def stop(self):
        self.rt.request_stop()
        self.thread.join(10)


@pytest.fixture(scope="module")
def plots(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    png = d / "figure.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 64)
    index = d / "plots-index.json"
    index.write_text(json.dumps({"boom-tracking": {"when": "now", "paths": [str(png)]}}))
    return index, png


@pytest.fixture(scope="module")
def bench(plots):
    b = Bench(plots_index=str(plots[0]))
    yield b
    b.stop()


def test_info_lists_the_programs_parameter_block_and_channels(bench):
    code, info = bench.get_json("/api/info")
    assert code == 200 and info["program"] == "soybean" and info["read_only"] is False
    assert [p["name"] for p in info["params"]] == [p.name for p in SoybeanParams.TABLE]
    c_leaf = next(p for p in info["params"] if p["name"] == "c_leaf")
    assert (c_leaf["lo"], c_leaf["hi"], c_leaf["address"]) == (
        SoybeanParams._param("c_leaf").lo, SoybeanParams._param("c_leaf").hi,
        f"VW{SoybeanParams.address_of('c_leaf')}")
    assert {c["name"] for c in info["channels"]} >= {"lower_mm", "upper_mm", "comb"}


def test_state_follows_the_scan(bench):
    _, a = bench.get_json("/api/state")
    assert until(lambda: bench.get_json("/api/state")[1]["now_ms"] > a["now_ms"] + 200, 10)
    _, b = bench.get_json("/api/state")
    assert b["scans"] > a["scans"]
    assert b["AIW"][8] == bench.rt.image.AIW[8] or b["scans"] > 0   # AIW16 is there
    assert b["status"]["speed_mm_s"] == 300
    assert set(b["lateness_ms"]) == {"p50", "p99", "max"}


def test_a_valid_write_reaches_v_memory_and_a_bad_one_changes_nothing(bench):
    addr = SoybeanParams.address_of("c_leaf")
    code, reply = bench.post("/api/params", b'{"c_leaf": 6}')
    assert code == 200 and reply == {"ok": True, "written": {"c_leaf": 6}}
    assert until(lambda: bench.rt.image.get_word("V", addr) == 6, 5)
    for body, words in ((b'{"c_leaf": 500}', "out of range"),
                        (b'{"no_such": 1}', "unknown soybean parameter"),
                        (b'{"c_leaf": "many"}', "must be an integer"),
                        (b'{"c_min": 7}', "c_min"),           # c_min must stay below c_leaf
                        (b'not json', "not JSON"), (b'{}', "JSON object")):
        code, reply = bench.post("/api/params", body)
        assert code == 400 and words in reply["error"], (body, reply)
    time.sleep(0.1)
    assert bench.rt.image.get_word("V", addr) == 6
    assert until(lambda: bench.get_json("/api/state")[1]["params"]["c_leaf"] == 6, 5)
    _, st = bench.get_json("/api/state")
    assert st["writes_refused"] >= 6
    # a parameter that takes a name takes it here too, as the block's own code
    code, reply = bench.post("/api/params", b'{"model": "adaptive"}')
    assert code == 200 and reply["written"] == {"model": SoybeanParams.CHOICES["model"].index(
        "adaptive")}


def _raw(bench, method, path, body=None, headers=()):
    """A request with the headers a browser on another site would send: (status, reply)."""
    import http.client
    c = http.client.HTTPConnection("127.0.0.1", bench.port, timeout=5)
    try:
        h = dict(headers)
        c.putrequest(method, path, skip_host="Host" in h)
        for k, v in h.items():
            c.putheader(k, v)
        if body is not None:
            c.putheader("Content-Length", str(len(body)))
        c.endheaders(body)
        r = c.getresponse()
        return r.status, json.loads(r.read() or b"null")
    finally:
        c.close()


def test_a_page_of_another_site_can_neither_write_nor_read(bench):
    # any page the operator had open could POST text/plain JSON to 127.0.0.1 (a "simple"
    # cross-site request, no preflight) and change the parameter block; a rebound DNS name
    # could read the process image
    addr = SoybeanParams.address_of("c_leaf")
    code, _ = bench.post("/api/params", b'{"c_leaf": 7}')
    assert code == 200 and until(lambda: bench.rt.image.get_word("V", addr) == 7, 5)
    own = f"127.0.0.1:{bench.port}"
    for headers, status, says in (
            ({"Content-Type": "text/plain"}, 415, "must be application/json, not text/plain"),
            ({"Content-Type": "application/json", "Origin": "http://evil.example"}, 403,
             "from another site (http://evil.example)"),
            ({"Content-Type": "application/json", "Origin": "null"}, 403, "opaque origin"),
            ({"Content-Type": "application/json", "Host": f"evil.example:{bench.port}"}, 403,
             "is not this monitor's")):
        code, reply = _raw(bench, "POST", "/api/params", b'{"c_leaf": 5}', headers)
        assert (code, says in reply["error"]) == (status, True), (headers, reply)
    code, reply = _raw(bench, "GET", "/api/state", headers={"Host": f"evil.example:{bench.port}"})
    assert code == 403 and "is not this monitor's" in reply["error"]
    time.sleep(0.1)
    assert bench.rt.image.get_word("V", addr) == 7                   # nothing written
    # the page's own requests, by address or by localhost
    for host in (own, f"localhost:{bench.port}"):
        code, reply = _raw(bench, "POST", "/api/params", b'{"c_leaf": 8}',
                           {"Host": host, "Origin": f"http://{host}",
                            "Content-Type": "application/json"})
        assert code == 200, reply
    assert until(lambda: bench.rt.image.get_word("V", addr) == 8, 5)


def test_the_stream_refuses_a_page_of_another_site(bench):
    import aiohttp

    async def handshake(origin):
        async with aiohttp.ClientSession() as s:
            try:
                async with s.ws_connect(bench.url.replace("http", "ws") + "/ws",
                                        origin=origin) as ws:
                    return (await ws.receive_json(timeout=5))["type"]
            except aiohttp.WSServerHandshakeError as exc:
                return exc.status
    assert asyncio.run(handshake("http://evil.example")) == 403
    assert asyncio.run(handshake(bench.url)) == "hello"


def test_the_refusal_rule_itself():
    from host.web.app import request_refusal as r
    assert r("127.0.0.1:8080", None, "GET", "") is None
    assert r("[::1]:8080", "http://[::1]:8080", "POST", "application/json") is None
    assert r("10.0.0.5:8080", None, "GET", "", "0.0.0.0") is None     # an address: no rebinding
    assert r("plc.local:8080", None, "GET", "", "plc.local") is None   # the name it was bound to
    assert r("plc.local:8080", None, "GET", "")[0] == 403
    assert r("127.0.0.1:8080", "http://127.0.0.1:8081", "GET", "")[0] == 403
    assert r("127.0.0.1:8080", None, "POST", "")[0] == 415


def test_read_only_refuses_every_write():
    b = Bench(seconds=20, read_only=True)
    try:
        addr = SoybeanParams.address_of("c_leaf")
        before = b.rt.image.get_word("V", addr)
        code, reply = b.post("/api/params", b'{"c_leaf": 5}')
        assert code == 403 and "read-only" in reply["error"]
        time.sleep(0.1)
        assert b.rt.image.get_word("V", addr) == before
        assert b.get_json("/api/info")[1]["read_only"] is True
    finally:
        b.stop()


def _ws_messages(url: str, n: int, seconds: float = 15.0, clients: int = 1) -> list[list[dict]]:
    import aiohttp

    async def one():
        out = []
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(url, timeout=aiohttp.ClientWSTimeout(ws_close=5)) as ws:
                t_end = time.monotonic() + seconds
                while len(out) < n and time.monotonic() < t_end:
                    msg = await ws.receive(timeout=5)
                    out.append(json.loads(msg.data))
        return out

    async def all_():
        return await asyncio.gather(*(one() for _ in range(clients)))
    return asyncio.run(all_())


def test_the_websocket_streams_batches_at_a_drawable_rate(bench):
    t0 = time.monotonic()
    [msgs] = _ws_messages(bench.url.replace("http", "ws") + "/ws", 12)
    dt = time.monotonic() - t0
    assert msgs[0]["type"] == "hello" and msgs[0]["program"] == "soybean"
    ups = msgs[1:]
    assert len(ups) == 11 and all(m["type"] == "update" for m in ups)
    # about ten messages a second, each a batch of the scans since the last (not one a scan)
    assert dt > 0.8
    ts = [t for m in ups for t in m["samples"]["t"]]
    assert len(ts) > 40 and ts == sorted(ts) and len(set(ts)) == len(ts)
    # every scan is there: a step longer than the 10 ms cycle only where the runtime itself
    # skipped ticks after an overrun (a loaded machine)
    assert all(t % 10 == 0 for t in ts)
    missing = sum((b - a) // 10 - 1 for a, b in zip(ts, ts[1:]))
    assert missing <= bench.rt.stats.skipped_ticks
    assert max(len(m["samples"]["t"]) for m in ups) > 3
    assert len(ups[-1]["samples"]["lower_mm"]) == len(ups[-1]["samples"]["t"])
    assert ups[-1]["state"]["scans"] > ups[0]["state"]["scans"]


def test_five_clients_are_all_served_and_the_scan_goes_on(bench):
    scans = bench.rt.stats.scans
    per_client = _ws_messages(bench.url.replace("http", "ws") + "/ws", 8, clients=5)
    assert len(per_client) == 5
    for msgs in per_client:
        assert len(msgs) == 8 and sum(len(m["samples"]["t"]) for m in msgs[1:]) > 20
    assert bench.rt.stats.scans > scans + 50


def test_the_experiments_figures_are_listed_and_served(bench, plots):
    code, listed = bench.get_json("/api/plots")
    assert code == 200 and listed["boom-tracking"]["files"] == ["figure.png"]
    code, body = bench.get("/plots/boom-tracking/0")
    assert code == 200 and body == plots[1].read_bytes()
    for path in ("/plots/boom-tracking/1", "/plots/nothing/0", "/plots/boom-tracking/x",
                 "/static/../app.py"):
        with pytest.raises(urllib.error.HTTPError) as e:
            bench.get(path)
        assert e.value.code in (403, 404)


def test_the_page_and_its_assets_are_served_from_the_package(bench):
    code, html = bench.get("/")
    assert code == 200 and b"/static/monitor.js" in html
    for asset in ("/static/monitor.js", "/static/monitor.css"):
        assert bench.get(asset)[0] == 200
    # everything the page loads comes from the soft-PLC itself: no other host is named
    assert b"http" not in html.replace(b"http-equiv", b"")


def test_serve_http_for_the_boom_program():
    port, mport = free_port(), free_port()
    p = subprocess.Popen([sys.executable, "-m", "host.cli", "serve", "--program", "boom",
                          "--port", str(mport), "--http", str(port), "--seconds", "20",
                          "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = f"http://127.0.0.1:{port}"

        def info():
            try:
                with urllib.request.urlopen(url + "/api/info", timeout=2) as r:
                    return json.loads(r.read())
            except OSError:
                return None
        assert until(lambda: info() is not None, 30), p.stderr.read() if p.poll() else ""
        assert info()["program"] == "boom"
        assert {c["name"] for c in info()["channels"]} >= {"heading_deg", "offset_cm",
                                                           "position_mm", "target_mm"}
        [msgs] = _ws_messages(url.replace("http", "ws") + "/ws", 6)
        assert msgs[-1]["state"]["status"]["speed_mm_s"] == 300     # serve's default 0.3 m/s
    finally:
        p.terminate()
        p.communicate(timeout=30)


def test_serve_refuses_a_bad_http_port():
    p = subprocess.run([sys.executable, "-m", "host.cli", "serve", "--http", "70000",
                        "--seconds", "1"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--http" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.skipif(not web_browser.available(),
                    reason="Debian's chromium and chromium-driver are not installed")
def test_the_page_in_a_real_browser(bench):
    from selenium.webdriver.common.by import By

    b = web_browser.browser()
    try:
        b.get(bench.url + "/")
        assert until(lambda: b.find_element(By.ID, "conn").text == "live", 20)

        def received():
            return int(b.find_element(By.ID, "samples").text)
        n0 = received()
        assert until(lambda: received() > n0 + 100, 20)          # the traces move
        # the distance chart has been drawn: some pixels are not the background
        drawn = b.execute_script(
            "const c = document.getElementById('trace-a');"
            "const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
            "let n = 0; for (let i = 0; i < d.length; i += 4) if (d[i] < 200) n++; return n;")
        assert drawn > 500
        assert until(lambda: b.find_element(By.ID, "pv-c_leaf").text.strip() not in ("", "-"),
                     10)
        box = b.find_element(By.ID, "pi-c_leaf")
        box.clear()
        box.send_keys("5")
        b.find_element(By.ID, "pw-c_leaf").click()
        msg = b.find_element(By.ID, "param-msg")
        assert until(lambda: "written: c_leaf = 5" in msg.text, 10), msg.text
        assert until(lambda: b.find_element(By.ID, "pv-c_leaf").text == "5", 10)
        assert until(lambda: bench.rt.image.get_word("V", SoybeanParams.address_of("c_leaf"))
                     == 5, 5)
        box = b.find_element(By.ID, "pi-c_leaf")
        box.clear()
        box.send_keys("500")
        b.find_element(By.ID, "pw-c_leaf").click()
        assert until(lambda: "refused" in msg.text and "out of range" in msg.text, 10), msg.text
        assert b.find_element(By.ID, "pv-c_leaf").text == "5"
        assert "boom-tracking" in b.find_element(By.ID, "plots").text
    finally:
        b.quit()
