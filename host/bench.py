"""``fieldplc bench``: speed and memory figures, measured in one run.

Each part is a function returning a fragment of the DESIGN.md section 6 JSON; ``run_bench``
merges the fragments of the parts asked for. Parts not built yet are simply not listed.
"""

from __future__ import annotations

import sys
import time
from typing import Callable

from host.runtime import Runtime, VirtualClock


class _Empty:
    def scan(self, image, now_ms):  # noqa: ARG002
        pass


def _scan_cost(program, drivers=(), scans: int = 20000) -> tuple[dict, float]:
    """Median / p99 scan cost (µs) and simulated seconds per wall second in virtual time."""
    rt = Runtime(program, drivers, clock=VirtualClock())
    t0 = time.perf_counter()
    rt.run(scans=scans)
    wall = time.perf_counter() - t0
    s = rt.stats.summary()["scan_us"]
    return {"median": s["median"], "p99": s["p99"]}, round(scans * rt.cycle_ms / 1000.0 / wall, 1)


def bench_runtime() -> dict:
    from plc.examples import BlinkCounter

    empty, empty_rtf = _scan_cost(_Empty())
    example, example_rtf = _scan_cost(BlinkCounter())
    return {"scan_us": {"runtime_overhead": empty, "example": example},
            "realtime_factor": {"runtime_overhead": empty_rtf, "example": example_rtf}}


PARTS: dict[str, Callable[[], dict]] = {
    "runtime": bench_runtime,
}


def _merge(into: dict, frag: dict) -> None:
    for k, v in frag.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        else:
            into[k] = v


def run_bench(only: list[str] | None = None) -> dict:
    names = list(PARTS) if not only else only
    unknown = [n for n in names if n not in PARTS]
    if unknown:
        raise ValueError(f"unknown bench part(s) {', '.join(unknown)}; "
                         f"known: {', '.join(PARTS)}")
    out: dict = {}
    for n in names:
        print(f"bench: {n} ...", file=sys.stderr, flush=True)
        _merge(out, PARTS[n]())
    return out
