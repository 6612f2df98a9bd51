"""The live web monitor as a runtime driver: the soft-PLC's page in a browser (``serve --http``).

Like the Modbus server (host.modbus_server), the web server runs in a process of its own and
meets the scan only through shared memory, so that no browser, however slow or many, holds the
scan's interpreter lock:

* every scan (``write_outputs``) appends one trace sample (the program's trace channels, read
  from the image) to a ring in shared memory; every ``SNAPSHOT_MS`` it publishes the process
  image (I, Q, AIW, the holding-register words: parameter block and status words) and the
  scan statistics under a sequence lock;
* the web process (host.web.app, aiohttp) streams what is new to every WebSocket client at
  ``STREAM_HZ`` and answers the HTTP API from the latest complete snapshot;
* a parameter write is validated in the web process exactly as a Modbus write is (the
  program's parameter block, ranges and cross checks; read-only refuses all), queued, and
  applied to V memory before the next scan (``read_inputs``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from multiprocessing import shared_memory

from host.modbus_map import INPUT_REGISTERS, MAPS
from host.server_process import (SharedImageDriver, begin_write, consistent, end_write,
                                 load_word, load_words, store_word)
from plc.image import ProcessImage

__all__ = ["Channel", "CHANNELS", "WebMonitorDriver", "SharedView", "RING", "SNAPSHOT_MS",
           "STREAM_HZ"]

RING = 8192              # trace samples kept (82 s of 10 ms scans)
SNAPSHOT_MS = 50         # the image and statistics, twenty times a second
STREAM_HZ = 10           # messages a second to each browser: what it can draw
STATS_MS = 500           # lateness and scan cost percentiles over the last 500 scans


@dataclass(frozen=True)
class Channel:
    """A trace channel: a word of the image (``area`` "V" at ``byte``, or "Q"/"I" bit
    ``byte.bit`` as ``bit``, or the high-speed counter "HC" number ``byte``), signed or not,
    divided by ``scale``."""

    name: str
    unit: str
    area: str
    byte: int
    signed: bool = False
    scale: float = 1.0
    bit: int = -1

    def read(self, image: ProcessImage) -> float:
        if self.area == "HC":
            return image.HC[self.byte] / self.scale
        if self.bit >= 0:
            return float(image.get_bit(self.area, self.byte, self.bit))
        return image.get_word(self.area, self.byte, self.signed) / self.scale


_SOY = MAPS["soybean"].status_base
_BOOM = MAPS["boom"].status_base
#: what each program's page draws, scan by scan
CHANNELS: dict[str, tuple[Channel, ...]] = {
    "soybean": (
        Channel("lower_mm", "mm", "V", _SOY + 16, scale=10.0),
        Channel("upper_mm", "mm", "V", _SOY + 18, scale=10.0),
        Channel("comb", "", "Q", 0, bit=0),
        Channel("plants", "", "V", _SOY + 0),
        Channel("rejected", "", "V", _SOY + 4),
        Channel("faults", "bits", "V", _SOY + 6),
    ),
    "boom": (
        Channel("heading_deg", "deg", "V", 1200, signed=True, scale=100.0),
        Channel("offset_cm", "cm", "V", 1202, signed=True, scale=100.0),
        Channel("position_mm", "mm", "V", _BOOM + 0, scale=10.0),
        Channel("target_mm", "mm", "V", _BOOM + 2, scale=10.0),
        Channel("state", "", "V", _BOOM + 4),
        Channel("faults", "bits", "V", _BOOM + 6),
        Channel("travel_counts", "counts", "HC", 2),     # the vehicle's wheel encoder
    ),
}
N_CH = 7

# header: seq, applied writes, trace samples written, scans, overruns (u64 each)
_HDR = struct.Struct("<5Q")
# stats: now_ms, lateness p50/p99/max (us), scan cost p50/p99 (us) as doubles
_STATS = struct.Struct("<6d")
_SAMPLE = struct.Struct(f"<q{N_CH}f")


def _snap_struct(n_hr: int) -> struct.Struct:
    return struct.Struct(f"<32s32s{INPUT_REGISTERS}h{n_hr}H")


class SharedView:
    """The shared block as both sides see it: header, stats, image snapshot, trace ring."""

    def __init__(self, shm: shared_memory.SharedMemory, n_hr: int) -> None:
        self.shm, self.buf = shm, shm.buf
        self.snap = _snap_struct(n_hr)
        self.n_hr = n_hr
        self.off_stats = _HDR.size
        self.off_snap = self.off_stats + _STATS.size
        self.off_ring = self.off_snap + self.snap.size

    @staticmethod
    def size(n_hr: int) -> int:
        return _HDR.size + _STATS.size + _snap_struct(n_hr).size + RING * _SAMPLE.size

    def header(self) -> tuple[int, ...]:
        return load_words(self.buf, 5)

    # -- the scan's side (the only writer) ---------------------------------------------------
    def push(self, n: int, t_ms: int, values) -> None:
        _SAMPLE.pack_into(self.buf, self.off_ring + (n % RING) * _SAMPLE.size, t_ms, *values)
        store_word(self.buf, 2, n + 1)

    def publish(self, applied: int, scans: int, overruns: int, stats, q, i, aiw, hr) -> None:
        seq = begin_write(self.buf, applied)
        store_word(self.buf, 3, scans)
        store_word(self.buf, 4, overruns)
        _STATS.pack_into(self.buf, self.off_stats, *stats)
        self.snap.pack_into(self.buf, self.off_snap, q, i, *aiw, *hr)
        end_write(self.buf, seq)

    # -- the web process's side ---------------------------------------------------------------
    def snapshot(self) -> dict:
        """One complete snapshot: applied writes, scans, overruns, stats, Q, I, AIW, HR."""
        buf = self.buf
        hdr, stats, snap = consistent(buf, lambda: (load_words(buf, 5),
                                                    _STATS.unpack_from(buf, self.off_stats),
                                                    self.snap.unpack_from(buf, self.off_snap)))
        q, i = snap[0], snap[1]
        aiw = list(snap[2:2 + INPUT_REGISTERS])
        hr = list(snap[2 + INPUT_REGISTERS:])
        return {"applied": hdr[1], "scans": hdr[3], "overruns": hdr[4], "stats": stats,
                "Q": q, "I": i, "AIW": aiw, "HR": hr}

    def samples(self, since: int) -> tuple[int, list[tuple]]:
        """The trace samples from number ``since`` on (at most RING back), and the next."""
        n = load_word(self.buf, 2)
        first = max(since, n - RING + 64)      # keep clear of the slot being overwritten
        out = []
        for k in range(max(first, 0), n):
            out.append(_SAMPLE.unpack_from(self.buf, self.off_ring + (k % RING) * _SAMPLE.size))
        return n, out


class WebMonitorDriver(SharedImageDriver):
    """A runtime driver that serves the live page on ``host:port`` (127.0.0.1 by default).
    ``attach(runtime)`` gives it the runtime whose scan statistics it shows; ``plots_index``
    names the JSON file that lists the experiments' figures (host.plots_index)."""

    name = "web-monitor"

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, program: str = "soybean",
                 read_only: bool = False, plots_index: str | None = None) -> None:
        if program not in MAPS:
            raise ValueError(f"no web monitor for program {program!r}; known: {', '.join(MAPS)}")
        if not 0 < port < 65536:
            raise ValueError(f"--http port must be in 1..65535, got {port}")
        self.host, self.port, self.program, self.read_only = host, port, program, read_only
        self.plots_index = plots_index
        self.hmap = MAPS[program]
        self.channels = CHANNELS[program]
        self._applied = 0
        self._n = 0
        self._last_snap = -SNAPSHOT_MS
        self._last_stats = -STATS_MS
        self._stats = (0.0,) * 6
        self.runtime = None
        self.url = f"http://{host}:{port}/"

    def attach(self, runtime) -> None:
        self.runtime = runtime

    def open(self, image: ProcessImage) -> None:
        from host.web.app import serve_main

        self._start_server(SharedView.size(self.hmap.n_hr),
                           lambda shm: SharedView(shm, self.hmap.n_hr),
                           lambda: self._publish(image, 0), serve_main, "web-monitor",
                           f"web monitor on {self.host}:{self.port}",
                           (self.host, self.port, self.program, self.read_only, self.plots_index))

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        values = [ch.read(image) for ch in self.channels]
        self._view.push(self._n, now_ms, values + [0.0] * (N_CH - len(values)))
        self._n += 1
        if now_ms - self._last_snap >= SNAPSHOT_MS:
            self._last_snap = now_ms
            if now_ms - self._last_stats >= STATS_MS:
                self._last_stats = now_ms
                self._stats = self._scan_stats(now_ms)
            self._publish(image, now_ms)

    def _scan_stats(self, now_ms: int) -> tuple:
        rt = self.runtime
        if rt is None:
            return (float(now_ms), 0.0, 0.0, 0.0, 0.0, 0.0)
        lat = sorted(rt.stats.lateness_ns[-500:])
        dur = sorted(rt.stats.duration_ns[-500:])

        def pct(v, q):
            return v[int(q * (len(v) - 1))] / 1000.0 if v else 0.0
        return (float(now_ms), pct(lat, 0.5), pct(lat, 0.99), (lat[-1] / 1000.0 if lat else 0.0),
                pct(dur, 0.5), pct(dur, 0.99))

    def _publish(self, image: ProcessImage, now_ms: int) -> None:
        hr = self._holding_registers(image)
        rt = self.runtime
        scans = rt.stats.scans if rt is not None else 0
        overruns = rt.stats.overruns if rt is not None else 0
        stats = (float(now_ms),) + tuple(self._stats[1:])
        self._view.publish(self._applied, scans, overruns, stats, bytes(image.Q), bytes(image.I),
                           image.AIW, hr)

