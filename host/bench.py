"""``fieldplc bench``: speed and memory figures, measured in one run.

Each part is a function returning a fragment of the DESIGN.md section 6 JSON; ``run_bench``
merges the fragments of the parts asked for. Parts not built yet are simply not listed.
"""

from __future__ import annotations

import statistics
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


class _Timed:
    """Wraps a program and times its OB1 and interrupt routines, scan by scan."""

    def __init__(self, program) -> None:
        self.program = program
        self.samples: list[int] = []
        self._acc = 0

    @property
    def interrupt_period_ms(self) -> int:
        return self.program.interrupt_period_ms

    def interrupt(self, image, t_ms) -> None:
        t0 = time.perf_counter_ns()
        self.program.interrupt(image, t_ms)
        self._acc += time.perf_counter_ns() - t0

    def scan(self, image, now_ms) -> None:
        t0 = time.perf_counter_ns()
        self.program.scan(image, now_ms)
        self.samples.append(self._acc + time.perf_counter_ns() - t0)
        self._acc = 0

    def summary_us(self) -> dict:
        """Median and p99 of the timed scans, in µs."""
        from host.runtime import percentile

        d = sorted(self.samples)
        return {"median": round(percentile(d, 50) / 1000.0, 2),
                "p99": round(percentile(d, 99) / 1000.0, 2)}


def _soybean_run(model: str, seconds: float = 60.0, seed: int = 1,
                 engine: str = "python") -> tuple[dict, float]:
    """The soybean program on the simulated bench with plants and weeds for ``seconds`` of
    belt time at 0.3 m/s; returns the program's scan cost and the bench's real-time factor."""
    import numpy as np

    from plc.soybean_params import MODEL_CODES, SoybeanParams
    from plc.soybean_program import SoybeanProgram
    from sim.plants import WeedStats, draw_plant_population, lay_out_row
    from sim.soybean_bench import SoybeanBench

    speed = 0.3
    rng = np.random.default_rng(seed)
    n_plants = int(seconds * speed * 1000 / 100) + 2
    plants = draw_plant_population(rng, n_plants)
    objects = lay_out_row(rng, plants, weed_stats=WeedStats())
    params = SoybeanParams(model=MODEL_CODES[model])
    # the real-time factor: the bench as it runs (no timing wrapper)
    from host.st.engine import make_program
    rt = Runtime(make_program(SoybeanProgram(params), engine),
                 [SoybeanBench(objects, speed, rng)], clock=VirtualClock(), keep_samples=False)
    t0 = time.perf_counter()
    rt.run(duration_ms=int(seconds * 1000))
    wall = time.perf_counter() - t0
    # the program's own cost, scan by scan, on the same row
    program = _Timed(make_program(SoybeanProgram(params), engine))
    Runtime(program, [SoybeanBench(objects, speed, np.random.default_rng(seed))],
            clock=VirtualClock(), keep_samples=False).run(duration_ms=int(seconds * 1000))
    return program.summary_us(), round(seconds / wall, 1)


def bench_soybean() -> dict:
    cost, rtf = _soybean_run("paper-optimized")
    cost_a, rtf_a = _soybean_run("adaptive")
    return {"scan_us": {"soybean": cost, "soybean_adaptive": cost_a},
            "realtime_factor": {"soybean": rtf, "soybean_adaptive": rtf_a}}


def bench_boom(engine: str = "python", suffix: str = "") -> dict:
    """The boom program's scan cost (paper and improved controllers) while tracking the S-shaped
    sand track with guidance over the virtual CAN bus, and the tracking experiment's speed in
    virtual time (simulated seconds per wall second, the whole run: field, camera, CAN, OB1)."""
    from host.experiments.boom import FIELD_RUNS, sand_track
    from host.boom_session import run_tracking

    out: dict = {"scan_us": {}, "realtime_factor": {}}
    for ctl, key in (("paper", "boom" + suffix), ("improved", "boom_improved" + suffix)):
        timed: list = []

        def wrap(program):
            timed.append(_Timed(program))
            return timed[-1]

        run_tracking(sand_track("s-shape"), ctl, seed=1, wrap=wrap, engine=engine)
        out["scan_us"][key] = timed[0].summary_us()
        sim = wall = 0.0
        for scenario in (sand_track("oblique"), FIELD_RUNS[4][2]):
            t0 = time.perf_counter()
            m, _, _ = run_tracking(scenario, ctl, seed=2, engine=engine)
            wall += time.perf_counter() - t0
            sim += m["simulated_s"]
        out["realtime_factor"][key] = round(sim / wall, 1)
    return out


def _wait_serving(rt, seconds: float = 60.0) -> None:
    """Until the runtime has opened its drivers (its server listens) and scanned for a second:
    a loaded machine spawns the server process slowly, and a load sent before it listens
    would measure nothing."""
    end = time.monotonic() + seconds
    while rt.stats.scans < 100 and time.monotonic() < end:
        time.sleep(0.05)
    if rt.stats.scans < 100:
        raise RuntimeError("the soft-PLC did not start scanning within a minute")


def _pooled(runs: list) -> dict:
    """Segments of one paced load: requests/s summed over time (their mean), p99 the median of
    the segments' p99s (each segment's own tail; the median keeps one slow phase of the
    machine from deciding the figure)."""
    rps = [r["requests_per_s"] for r in runs if r.get("requests_per_s") is not None]
    p99s = [r["p99_ms"] for r in runs if r.get("p99_ms") is not None]
    return {"requests_per_s": round(sum(rps) / len(rps), 1) if rps else 0.0,
            "p99_ms": round(statistics.median(p99s), 3) if p99s else None,
            "segments": len(runs), "segments_p99_ms": [round(x, 3) for x in p99s]}


SLICE_S = 0.5      # the turns of the comparison with the stock server (host.modbus_load)


def steal_ms(stat_text: str | None = None) -> float | None:
    """The time the hypervisor has kept this machine's virtual CPUs from running, all CPUs
    together, in ms since boot (``/proc/stat``'s ``steal``), or None where it is not counted:
    the difference over a phase says how much of it the host took, beside that phase's
    overruns."""
    import os
    try:
        if stat_text is None:
            with open("/proc/stat") as f:
                stat_text = f.read()
        fields = next(ln for ln in stat_text.splitlines() if ln.startswith("cpu ")).split()
        return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, StopIteration, IndexError, ValueError):
        return None


def _steal_between(a: float | None, b: float | None) -> float | None:
    return round(b - a, 1) if a is not None and b is not None else None


def bench_modbus(seconds: float = 60.0, clients: int = 8, rate: float = 4000.0,
                 saturate_s: float = 10.0, idle_s: float = 60.0, flood_n: int = 1000) -> dict:
    """The soybean program in real time on the simulated bench with the Modbus server, loaded
    from a second process by ``clients`` concurrent clients (their schedules staggered over
    the period: host.modbus_load):

    * ours alone for ``seconds`` at ``rate`` requests/s in all (above the 3000/s target), in
      segments (up to 6, of 10 s or more): the 10 ms loop's lateness and overruns meanwhile,
      beside a bare 10 ms loop in another process (``bare_p99_ms``, ``lateness_ratio`` = ours
      / bare at p99, each side's cycles of all segments pooled; ``lateness_p99_ms`` against
      the 0.5 ms target) and a second one (``realtime.control``: the second over the first,
      what two copies of the same loop give under the load), and ours' figures (``alone``);
    * idle for ``idle_s`` (turns of 10 s or more, up to six, pooled in the same way: a p99
      over 1000 scans is its ten largest samples, and the ratio of two such, or the median of
      a few, is which of the machine's stalls each loop met); then the control, two bare
      loops side by side in the same turns (``idle.control``): the ratio two copies of the
      same loop give on this run's machine; and the bare loop's cycles woken after the next
      deadline (``bare_missed_cycles``), the machine's own stalls beside ours' ``overruns``;
    * the comparison with a stock pymodbus server (plain datastore, its own process, scheduled
      as ours is: host.server_process.serve_promptly, SCHED_FIFO where permitted): one load
      generator holds connections to both and loads them in turns of ``SLICE_S`` (ours, stock,
      ours, ...), the soft-PLC scanning throughout; ``seconds`` of the paced load (half on
      each: ``requests_per_s``, ``p99_ms``, ``stock``, ``p99_ratio``) and ``2 x saturate_s``
      back to back (``max_*``, ``throughput_ratio``). Until session 15 the two were loaded
      in alternate segments of 10 s (saturated: 10 s each, a minute apart); on this virtual
      machine the speed moves by a fifth within seconds and a segment's p99 fell in one of
      two bands by the phase it met, so one run's ratio said which phases each met;
    * ``flood_n`` connections opened at once (all but the server's limit closed at once): the
      loop's lateness meanwhile (``flood``)."""
    import json
    import subprocess
    import threading

    import numpy as np

    from host.bench_baselines import flood as _flood
    from host.bench_baselines import stock_server_main
    from host.modbus_server import ModbusTcpDriver
    from host.net import free_loopback_port
    from host.runtime import RealClock, percentile
    from host.server_process import ServerProcess
    from plc.soybean_program import SoybeanProgram
    from sim.plants import WeedStats, draw_plant_population, lay_out_row
    from sim.soybean_bench import SoybeanBench

    port = free_loopback_port()
    # idle and its control (2 x idle_s), ours alone and the turns with the stock server (2 x
    # seconds), the saturation in turns (2 x saturate_s), the flood, and the interpreters'
    # start-ups: the soft-PLC runs until it is stopped, this long at most
    total = 2 * seconds + 2 * saturate_s + 2 * idle_s + 60.0
    rng = np.random.default_rng(1)
    objs = lay_out_row(rng, draw_plant_population(rng, int(total * 3) + 20),
                       weed_stats=WeedStats())
    modbus = ModbusTcpDriver("127.0.0.1", port)
    rt = Runtime(SoybeanProgram(), [SoybeanBench(objs, 0.3, rng), modbus], clock=RealClock())
    th = threading.Thread(target=rt.run, kwargs={"duration_ms": int((total + 5) * 1000)})
    th.start()
    _wait_serving(rt)

    def startup(secs):
        """How long a window of ``secs`` leaves out at its start, while the interpreters of the
        load generator and the bare loop start beside the soft-PLC (a second of one core)."""
        return min(1.5, secs / 4.0)

    def stock_server():
        """A stock pymodbus server in a process of its own, started: (process, port)."""
        to = free_loopback_port()
        srv = ServerProcess(f"stock pymodbus server on 127.0.0.1:{to}")
        srv.start(stock_server_main, "stock-modbus", ("127.0.0.1", to))
        return srv, to

    def generator(args, secs, started=None):
        """host.modbus_load with ``args`` for ``secs``: its JSON, or None (and why on stderr:
        a figure left null says so where the user sees it)."""
        p = subprocess.Popen([sys.executable, "-m", "host.modbus_load", "--clients",
                              str(clients), "--seconds", str(secs), *args],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if started is not None:
            time.sleep(startup(secs))
            started()
        try:
            out, err = p.communicate(timeout=secs + 60)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            sys.stderr.write(f"bench: the Modbus load generator did not end in {secs + 60:.0f} "
                             "s; its figures are left null\n")
            return None
        if p.returncode != 0:
            last = (err.strip().splitlines() or ["no message"])[-1]
            sys.stderr.write(f"bench: the Modbus load generator failed ({last}); its figures "
                             "are left null\n")
            return None
        res = json.loads(out)
        if res.get("errors"):
            kinds = ", ".join(f"{k}: {n}" for k, n in res.get("error_kinds", {}).items())
            sys.stderr.write(f"bench: {res['errors']} failures in the Modbus load ({kinds}; "
                             f"ours on port {port}); a client whose connection fails stops, "
                             "the rest go on\n")
        return res

    none = {"requests_per_s": 0.0, "p99_ms": None}

    def load(secs, r, to_port=None, started=None):
        """The paced or saturating load on one server for ``secs``; ``started()`` is called
        once its interpreter has started (its start-up is no part of what is measured)."""
        res = generator(["--port", str(to_port or port), "--rate", str(r)], secs, started)
        return res if res is not None else dict(none)

    def in_turns(secs, r, to_port):
        """One load generator for ``secs`` on ours and the stock server in turns of
        ``SLICE_S`` (ours first): (ours' figures, the stock server's)."""
        res = generator(["--ports", f"{port},{to_port}", "--slice", str(SLICE_S), "--rate",
                         str(r)], secs)
        if res is None:
            return dict(none), dict(none)
        a, b = res["ports"]
        return a, b

    def bare(secs, skip=0.0):
        """A bare 10 ms loop in a process of its own, started now, for ``secs`` (its first
        ``skip`` seconds not counted)."""
        return subprocess.Popen([sys.executable, "-m", "host.bench_baselines", "--bare-loop",
                                 str(secs), "--skip", str(skip), "--samples"],
                                stdout=subprocess.PIPE, text=True)

    bare_missed = []        # the bare loop's cycles woken after the next deadline, by turn

    def bare_samples(proc, count_missed=True):
        """The bare loop's lateness samples (ns), [] if it failed; its missed cycles counted
        in ``bare_missed`` (not a control's)."""
        out, _ = proc.communicate(timeout=120)
        try:
            res = json.loads(out)
            if count_missed:
                bare_missed.append(res["missed_cycles"])
            return res["lateness_ns"]
        except (ValueError, KeyError):
            return []

    def p99_or_none(samples):
        return p99(samples) if samples else None

    def window():
        """Lateness and durations of what follows only (the latest samples keep at least
        RecentSamples.KEEP: 160 s of scans)."""
        rt.stats.lateness_ns = type(rt.stats.lateness_ns)("q")
        rt.stats.duration_ns = type(rt.stats.duration_ns)("q")

    def p99(samples):
        return round(percentile(sorted(samples), 99) / 1e6, 4)

    def ratio(a, b):
        return round(a / b, 3) if a is not None and b else None

    def median(xs):
        xs = [x for x in xs if x is not None]
        return round(statistics.median(xs), 5) if xs else None

    # idle: the soft-PLC alone, beside a bare 10 ms loop (both without the bare loop's own
    # start-up, as under load below), in turns of 10 s or more (up to six); each side's p99
    # pools all its turns' cycles. The two run at the same time, so the machine's slow phases
    # fall on both; what differs between two loops is which of its stalls each one meets, and
    # that evens out over many cycles, not over a median of turns (session 16, two bare loops
    # side by side for 60 s, three times: pooled p99 ratios 0.98, 0.98, 1.03; the median of
    # their 10 s turns' p99s 0.69, 1.23, 1.32; of single 10 s turns 0.41-2.01)
    turns = max(1, min(6, int(idle_s // 10)))
    idle_lat, idle_ours, idle_bare, idle_bare_turns = [], [], [], []
    idle_steal0 = steal_ms()
    for _ in range(turns):
        turn = idle_s / turns
        skip = startup(turn)
        b = bare(turn, skip)
        time.sleep(skip)
        window()
        time.sleep(turn - skip)
        idle_ours.append(p99(rt.stats.lateness_ns))
        idle_lat += list(rt.stats.lateness_ns)
        got = bare_samples(b)
        idle_bare += got
        idle_bare_turns.append(p99_or_none(got))
    idle_p99 = p99(idle_lat)
    idle_steal = _steal_between(idle_steal0, steal_ms())
    idle_missed, idle_overruns = sum(bare_missed), rt.stats.overruns
    idle_off_cpu, idle_detail = rt.stats.overruns_off_cpu, list(rt.stats.overrun_detail)
    # the control: two bare loops side by side in the same turns, the same code on both, the
    # soft-PLC idle beside them, pooled as above: how far this run's machine alone moves a
    # ratio of p99s
    ctl_a, ctl_b = [], []
    for _ in range(turns):
        turn = idle_s / turns
        skip = startup(turn)
        a, b = bare(turn, skip), bare(turn, skip)
        ctl_a += bare_samples(a)
        ctl_b += bare_samples(b)
    ctl_a_p99, ctl_b_p99 = p99_or_none(ctl_a), p99_or_none(ctl_b)
    bare_missed.clear()
    # the paced load on ours alone, in segments, a bare 10 ms loop beside it: the loop's
    # lateness and overruns under the load; then the paced load and the saturating one on ours
    # and on a stock pymodbus server (plain datastore, its own process) in turns of SLICE_S
    # from one load generator: the machine's slow and fast phases fall on both alike
    stock_srv = None
    try:
        stock_srv, stock_port = stock_server()
        rounds = max(1, min(6, int(seconds // 10)))
        seg = seconds / rounds
        ours_runs, bares, bares2, bare_segs, lat, lat_segs = [], [], [], [], [], []
        overruns = off_cpu = 0
        overrun_at: list = []
        overrun_detail: list = []
        worst_scan = 0
        loaded_steal0 = steal_ms()
        for _ in range(rounds):
            overruns0, off0 = rt.stats.overruns, rt.stats.overruns_off_cpu
            # the loops' lateness from when the load generator runs, not while two
            # interpreters start beside them (ours and the bare loop leave the same first
            # seconds out)
            b, b2 = bare(seg, startup(seg)), bare(seg, startup(seg))
            ours_runs.append(load(seg, rate, started=window))
            got = bare_samples(b)
            bares += got
            bares2 += bare_samples(b2, count_missed=False)
            bare_segs.append(p99_or_none(got))
            lat_segs.append(p99(rt.stats.lateness_ns))
            lat += list(rt.stats.lateness_ns)
            overruns += rt.stats.overruns - overruns0
            overrun_at += list(rt.stats.overrun_at_ms[overruns0:])
            overrun_detail += list(rt.stats.overrun_detail[overruns0:])
            off_cpu += rt.stats.overruns_off_cpu - off0
            worst_scan = max(worst_scan, max(rt.stats.duration_ns, default=0))
        loaded_steal = _steal_between(loaded_steal0, steal_ms())
        lat.sort()
        alone = _pooled(ours_runs)
        bare_loaded, bare2_loaded = p99_or_none(bares), p99_or_none(bares2)
        # the comparison, the soft-PLC scanning throughout: `seconds` of the paced load in
        # turns (half of it on each server), then 2 x saturate_s back to back in turns
        paced, stock = in_turns(seconds, rate, stock_port)
        sat, stock_sat, lat_sat = {"requests_per_s": None, "p99_ms": None}, \
            {"requests_per_s": None}, []
        if saturate_s > 0:
            window()
            sat, stock_sat = in_turns(2 * saturate_s, 0.0, stock_port)
            lat_sat = list(rt.stats.lateness_ns)
        lat_sat.sort()
        if not th.is_alive():
            raise RuntimeError("bench: the soft-PLC's run ended before the Modbus bench did; "
                               "its figures would be a stopped server's")
        # the stock server is not left beside ours while ours is flooded
        stock_srv.stop()
        # a flood of connections: all but max_clients closed at once
        window()
        fl = _flood("127.0.0.1", port, flood_n, min(5.0, idle_s))
        fl["lateness_p99_ms"] = p99(rt.stats.lateness_ns)
        fl["refused"] = modbus.connections["refused"]
        if not th.is_alive():
            raise RuntimeError("bench: the soft-PLC's run ended during the connection flood")
        rt.request_stop()
        th.join(30)
    finally:
        if th.is_alive():
            rt.request_stop()
            th.join(30)
        if stock_srv is not None:
            stock_srv.stop()
    lat_p99 = round(percentile(lat, 99) / 1e6, 4)
    return {"modbus": {"clients": clients, "requests_per_s": paced["requests_per_s"],
                       "p99_ms": paced["p99_ms"], "offered_per_s": rate,
                       "turns": {"slice_s": SLICE_S, "seconds": seconds,
                                 "saturated_seconds": 2 * saturate_s},
                       "max_requests_per_s": sat["requests_per_s"],
                       "max_p99_ms": sat["p99_ms"],
                       "stock": {"requests_per_s": stock["requests_per_s"],
                                 "p99_ms": stock["p99_ms"],
                                 "max_requests_per_s": stock_sat["requests_per_s"]},
                       # latency at the paced load; throughput at saturation (paced, both
                       # answer what is offered); ours and the stock server in turns
                       "p99_ratio": ratio(paced["p99_ms"], stock["p99_ms"]),
                       "throughput_ratio": ratio(sat["requests_per_s"],
                                                 stock_sat["requests_per_s"]),
                       # ours alone, the segments the loop's lateness is measured in
                       "alone": {"requests_per_s": alone["requests_per_s"],
                                 "p99_ms": alone["p99_ms"], "segments": alone["segments"],
                                 "segments_p99_ms": alone["segments_p99_ms"]}},
            "realtime": {"seconds": seconds,
                         "lateness_p50_ms": round(percentile(lat, 50) / 1e6, 4),
                         "lateness_p99_ms": lat_p99,
                         "overruns": overruns, "overrun_at_ms": overrun_at,
                         # of them, the scans kept off the CPU (host.runtime.ScanStats), and
                         # each one's [lateness, scan wall, scan CPU, GC meanwhile] in ms
                         "overruns_off_cpu": off_cpu, "overrun_detail": overrun_detail,
                         # the bare loop's cycles woken after the next deadline in the same
                         # segments: the machine's own stalls (an overrun of ours with none
                         # here is ours)
                         "bare_missed_cycles": sum(bare_missed),
                         # the time the hypervisor took from the virtual CPUs meanwhile
                         # (/proc/stat steal, both CPUs, ms; null where not counted)
                         "steal_ms": loaded_steal,
                         "max_scan_ms": round(worst_scan / 1e6, 3),
                         "saturated_lateness_p99_ms": round(percentile(lat_sat, 99) / 1e6, 4),
                         # the ratios: each side's p99 over all its segments' cycles pooled
                         # (lateness_p99_ms, bare_p99_ms); the medians of the segments' p99s
                         # beside them, for the spread between segments
                         "segments_p99_ms": median(lat_segs),
                         "bare_segments_p99_ms": median(bare_segs),
                         "bare_p99_ms": bare_loaded,
                         "lateness_ratio": ratio(lat_p99, bare_loaded),
                         # a second bare loop in the same segments: the ratio two copies of
                         # the same loop give under the load on this run's machine
                         "control": {"a_p99_ms": bare_loaded, "b_p99_ms": bare2_loaded,
                                     "ratio": ratio(bare2_loaded, bare_loaded)},
                         "idle": {"seconds": idle_s, "turns": turns,
                                  "lateness_p99_ms": idle_p99,
                                  "turns_p99_ms": median(idle_ours),
                                  "bare_turns_p99_ms": median(idle_bare_turns),
                                  "bare_p99_ms": p99_or_none(idle_bare),
                                  "overruns": idle_overruns,
                                  "overruns_off_cpu": idle_off_cpu,
                                  "overrun_detail": idle_detail,
                                  "control": {"a_p99_ms": ctl_a_p99, "b_p99_ms": ctl_b_p99,
                                              "ratio": ratio(ctl_a_p99, ctl_b_p99)},
                                  "bare_missed_cycles": idle_missed,
                                  "steal_ms": idle_steal,
                                  "lateness_ratio": ratio(idle_p99, p99_or_none(idle_bare))},
                         "flood": fl}}


def bench_web(seconds: float = 30.0, clients: int = 5, idle_s: float = 10.0) -> dict:
    """The soybean program in real time with the live web monitor: the 10 ms loop's lateness
    for ``idle_s`` with no browser, then for ``seconds`` with ``clients`` WebSocket clients
    reading the stream from a second process (python -m host.web.load)."""
    import json
    import subprocess
    import threading

    import numpy as np

    from host.net import free_loopback_port
    from host.runtime import RealClock, percentile
    from host.web.monitor import WebMonitorDriver
    from plc.soybean_program import SoybeanProgram
    from sim.plants import WeedStats, draw_plant_population, lay_out_row
    from sim.soybean_bench import SoybeanBench

    port = free_loopback_port()
    total = seconds + idle_s
    rng = np.random.default_rng(1)
    objs = lay_out_row(rng, draw_plant_population(rng, int(total * 3) + 20),
                       weed_stats=WeedStats())
    web = WebMonitorDriver("127.0.0.1", port)
    rt = Runtime(SoybeanProgram(), [SoybeanBench(objs, 0.3, rng), web], clock=RealClock())
    web.attach(rt)
    th = threading.Thread(target=rt.run, kwargs={"duration_ms": int((total + 8) * 1000)})
    th.start()
    _wait_serving(rt)

    def window(secs, fn):
        rt.stats.lateness_ns = type(rt.stats.lateness_ns)("q")
        o0 = rt.stats.overruns
        out = fn(secs)
        return sorted(rt.stats.lateness_ns), rt.stats.overruns - o0, out

    lat_idle, over_idle, _ = window(idle_s, time.sleep)

    def load(secs):
        p = subprocess.run([sys.executable, "-m", "host.web.load", "--port", str(port),
                            "--clients", str(clients), "--seconds", str(secs)],
                           capture_output=True, text=True, timeout=secs + 60)
        return json.loads(p.stdout) if p.returncode == 0 else {}
    lat, over, got = window(seconds, load)
    rt.request_stop()
    th.join(30)
    return {"web": {"clients": clients, "seconds": seconds,
                    "messages_per_s": got.get("messages_per_s"),
                    "samples_per_s": got.get("samples_per_s"),
                    "lateness_p50_ms": round(percentile(lat, 50) / 1e6, 4),
                    "lateness_p99_ms": round(percentile(lat, 99) / 1e6, 4),
                    "overruns": over,
                    "idle": {"seconds": idle_s,
                             "lateness_p99_ms": round(percentile(lat_idle, 99) / 1e6, 4),
                             "overruns": over_idle}}}


def bench_st() -> dict:
    """Both programs run as their generated ST (``--engine st``): scan cost and virtual-time
    factor on the same benches as the soybean and boom parts, beside the Python engine's
    measured in the same run (``st.ratio``: ST median scan cost / Python's)."""
    from host.st.engine import st_program
    st_program()                       # parse (or load the compiled cache) before timing
    out: dict = {"scan_us": {}, "realtime_factor": {}, "st": {"ratio": {}}}
    for model, key in (("paper-optimized", "soybean"), ("adaptive", "soybean_adaptive")):
        for engine in ("python", "st"):
            cost, rtf = _soybean_run(model, engine=engine)
            k = key + ("_st" if engine == "st" else "")
            out["scan_us"][k] = cost
            out["realtime_factor"][k] = rtf
        out["st"]["ratio"][key] = round(out["scan_us"][key + "_st"]["median"] /
                                        out["scan_us"][key]["median"], 2)
    for engine, suffix in (("python", ""), ("st", "_st")):
        _merge(out, bench_boom(engine, suffix))
    for key in ("boom", "boom_improved"):
        out["st"]["ratio"][key] = round(out["scan_us"][key + "_st"]["median"] /
                                        out["scan_us"][key]["median"], 2)
    return out


def bench_vision(frames: int = 12, repeats: int = 3) -> dict:
    """``vision_ms``: milliseconds per frame of both pipelines and of the classic baseline
    (host.vision.baseline) on the same synthetic frames (the vision-accuracy experiment's
    field), at 1920x1080 and downscaled to 640x360; each frame timed ``repeats`` times after a
    warm-up. ``baseline_ratio``: baseline median / ours at 1920x1080."""
    import cv2
    import numpy as np

    from host.experiments.vision import DEFAULT_SEED, draw_frame
    from host.vision import detect
    from host.vision.baseline import detect_baseline
    from host.runtime import percentile

    rng = np.random.default_rng(DEFAULT_SEED)
    full = [draw_frame(rng) for _ in range(frames)]
    sets = {"1920x1080": [(f, cam.geometry) for f, _, cam in full],
            "640x360": [(cv2.resize(f, (640, 360), interpolation=cv2.INTER_AREA),
                         cam.geometry.scaled(640, 360)) for f, _, cam in full]}
    runs = {"ours": lambda f, g: detect(f, "ours", geometry=g),
            "paper": lambda f, g: detect(f, "paper", geometry=g),
            "baseline": lambda f, g: detect_baseline(f, g)}
    out: dict = {}
    for name, fn in runs.items():
        for size, frs in sets.items():
            fn(*frs[0])                                  # warm-up
            ms = []
            for _ in range(repeats):
                for f, g in frs:
                    t0 = time.perf_counter()
                    fn(f, g)
                    ms.append((time.perf_counter() - t0) * 1000.0)
            ms.sort()
            out.setdefault(name, {})[size] = {"median": round(percentile(ms, 50), 2),
                                              "p95": round(percentile(ms, 95), 2)}
    out["baseline_ratio"] = round(out["baseline"]["1920x1080"]["median"] /
                                  out["ours"]["1920x1080"]["median"], 2)
    return {"vision_ms": out}


def bench_links(toggles: int = 40, interrupt_s: float = 3.0) -> dict:
    """The bench's device links in real time (loopback only): how long a comb command takes
    from the scan (or INT0) that wrote Q0.0 to the simulated servo drive over the RTU link
    (``servo_command_ms``), beside one bare write request of a plain pymodbus client to the
    same drive in the same run (``servo_request_ms``: what the line itself costs; their ratio
    ``servo_command_ratio``), and how late the adaptive model's 2 ms INT0 runs between the
    scans of a real-time run of the simulated bench (``interrupt_lateness_ms``)."""
    import asyncio

    import numpy as np

    from host.net import free_loopback_port
    from host.runtime import RealClock, percentile
    from host.servo_link import ServoLink
    from plc.soybean_params import SoybeanParams
    from plc.soybean_program import SoybeanProgram
    from sim.plants import WeedStats, draw_plant_population, lay_out_row
    from sim.servo_drive import REG_COMMAND, SimServoDrive
    from sim.soybean_bench import SoybeanBench

    port = free_loopback_port()
    drive = SimServoDrive(port).start()
    arrived: list[int] = []
    set_command = drive.comb.set_command

    def noted(open_, t_ms):                       # the drive thread: the command's arrival
        if open_ != drive.comb.command:
            arrived.append(time.monotonic_ns())
        set_command(open_, t_ms)

    drive.comb.set_command = noted

    class Toggle:
        """Q0.0 flipped every 7-13 scans (a fixed sequence); the wall time of each flip."""

        def __init__(self) -> None:
            self.q = False
            self.flips: list[int] = []
            self.gaps = [int(g) for g in np.random.default_rng(7).integers(7, 14, toggles)]
            self.left = 20                        # the link connects first

        def scan(self, image, now_ms) -> None:
            self.left -= 1
            if self.left <= 0 and len(self.flips) < toggles:
                self.q = not self.q
                self.flips.append(time.monotonic_ns())
                self.left = self.gaps[len(self.flips) - 1]
            image.set_bit("Q", 0, 0, self.q)

    prog = Toggle()
    link = ServoLink(f"socket://127.0.0.1:{port}", timeout_s=0.5)
    rt = Runtime(prog, [link], clock=RealClock())
    rt.realtime_priority = False
    try:
        rt.run(duration_ms=(20 + 14 * toggles) * 10 + 500)
        # the same drive, one bare request at a time from a plain client (the line's cost)
        from host.link_url import modbus_client, parse_link_url

        async def bare(n: int = 40) -> list[float]:
            c = modbus_client(parse_link_url(f"socket://127.0.0.1:{port}"), 0.5)
            await c.connect()
            out = []
            for k in range(n):
                t = time.perf_counter_ns()
                await c.write_register(REG_COMMAND, k & 1, device_id=1)
                out.append((time.perf_counter_ns() - t) / 1e6)
            c.close()
            return out

        req = sorted(asyncio.run(bare()))
    finally:
        drive.stop()
    # each flip's first arrival after it (a flip the drive never saw is left out: counted)
    lat, j = [], 0
    for t in prog.flips:
        while j < len(arrived) and arrived[j] < t:
            j += 1
        if j < len(arrived):
            lat.append((arrived[j] - t) / 1e6)
            j += 1
    lat.sort()
    out = {"servo_command_ms": {"median": round(percentile(lat, 50), 2) if lat else None,
                                "p95": round(percentile(lat, 95), 2) if lat else None,
                                "commands": len(prog.flips), "arrived": len(lat)},
           "servo_request_ms": {"median": round(percentile(req, 50), 3)}}
    out["servo_command_ratio"] = (round(out["servo_command_ms"]["median"] /
                                        out["servo_request_ms"]["median"], 2) if lat else None)
    # INT0 in real time: the adaptive model on the simulated bench
    rng = np.random.default_rng(1)
    objs = lay_out_row(rng, draw_plant_population(rng, int(interrupt_s * 8) + 10),
                       weed_stats=WeedStats())
    rt = Runtime(SoybeanProgram(SoybeanParams(model="adaptive")),
                 [SoybeanBench(objs, 0.8, rng)], clock=RealClock())
    rt.realtime_priority = False
    rt.run(duration_ms=int(interrupt_s * 1000))
    s = rt.stats.summary()
    out["interrupts"] = s["interrupts"]
    out["interrupt_lateness_ms"] = s["interrupt_lateness_ms"]
    out["scan_lateness_ms"] = s["lateness_ms"]
    return {"links": out}


PARTS: dict[str, Callable[[], dict]] = {
    "runtime": bench_runtime,
    "soybean": bench_soybean,
    "boom": bench_boom,
    "modbus": bench_modbus,
    "st": bench_st,
    "vision": bench_vision,
    "web": bench_web,
    "links": bench_links,
}


def _merge(into: dict, frag: dict) -> None:
    for k, v in frag.items():
        if isinstance(v, dict) and isinstance(into.get(k), dict):
            _merge(into[k], v)
        else:
            into[k] = v


def run_bench(only: list[str] | None = None, seconds: float | None = None) -> dict:
    names = list(PARTS) if not only else only
    unknown = [n for n in names if n not in PARTS]
    if unknown:
        raise ValueError(f"unknown bench part(s) {', '.join(unknown)}; "
                         f"known: {', '.join(PARTS)}")
    out: dict = {}
    for n in names:
        print(f"bench: {n} ...", file=sys.stderr, flush=True)
        if n == "modbus" and seconds is not None:
            _merge(out, bench_modbus(seconds=seconds, saturate_s=min(10.0, seconds),
                                     idle_s=min(60.0, seconds)))
        else:
            _merge(out, PARTS[n]())
    return out
