"""A soybean session on the simulated bench: the main job of ``make run``.

Plants every 100 mm with weeds between them pass the sensors at a set belt speed while the
program runs in the scan runtime (real or virtual time); afterwards every plant and weed is
judged (passed safely / weeded) and the scan statistics are reported.
"""

from __future__ import annotations

import numpy as np

from host.experiments.soybean import DetectionTap
from host.runtime import RealClock, Runtime, VirtualClock, stop_on_signals
from plc.soybean_params import MODEL_CODES, SoybeanParams
from host.st.engine import make_program
from plc.soybean_program import SoybeanProgram
from sim.conveyor import ConveyorSpec, TachoEncoder
from sim.plants import WeedStats, draw_plant_population, lay_out_row
from sim.soybean_bench import SoybeanBench

__all__ = ["run_session", "soybean_world", "judged", "remote_session"]


def soybean_world(seconds: float | None, speed_m_s: float, seed: int,
                  row_seconds: float | None = None) -> SoybeanBench:
    """The session's simulated bench: plants every 100 mm with weeds between them, a row long
    enough for ``row_seconds`` (default ``seconds``) of belt; the same seed, the same row."""
    rng = np.random.default_rng(seed)
    length_mm = (row_seconds or seconds or 600.0) * speed_m_s * 1000.0
    n = max(1, int((length_mm - 300.0) / 100.0))
    plants = draw_plant_population(rng, n)
    objects = lay_out_row(rng, plants, weed_stats=WeedStats())
    return SoybeanBench(objects, speed_m_s, rng,
                        encoder=TachoEncoder(origin=int(rng.integers(-2**31, 2**31))))


def judged(bench: SoybeanBench, now_ms: float) -> dict:
    """The plants and weeds that have passed the comb by ``now_ms``: how many, and the shares
    passed safely, recognised, taken for plants, weeded."""
    outs = [o for o in bench.outcomes()
            if bench.conveyor.time_at_travel(o.x_mm + 130.0) <= now_ms]
    plants_o = [o for o in outs if o.kind == "plant"]
    weeds_o = [o for o in outs if o.kind == "weed"]
    return {
        "plants": len(plants_o),
        "plants_safe": round(sum(o.safe for o in plants_o) / max(len(plants_o), 1), 4),
        "plants_recognised": round(sum(o.recognised for o in plants_o) / max(len(plants_o), 1), 4),
        "weeds": len(weeds_o),
        "weeds_as_plants": round(sum(o.recognised for o in weeds_o) / max(len(weeds_o), 1), 4),
        "weeds_weeded": round(sum(o.weeded for o in weeds_o) / max(len(weeds_o), 1), 4),
    }, outs


def _run(program, drivers, seconds, realtime, on_start, log_prefix, taps=()):
    """The session's runtime: ``drivers``, then ``taps`` (they see the drivers' inputs), then
    the data log (last: it sees every input and output of the scan); run for ``seconds``
    (None: until stopped). Returns the runtime and the log (None without one)."""
    drivers = [*drivers[:1], *taps, *drivers[1:]]
    log = None
    if log_prefix:
        from host.datalog import make_log
        log = make_log(log_prefix, program)
        drivers.append(log)
    rt = Runtime(program, drivers, clock=RealClock() if realtime else VirtualClock())
    if on_start is not None:
        on_start(rt, program)
    with stop_on_signals(rt):
        rt.run(duration_ms=None if seconds is None else int(seconds * 1000))
    return rt, log


def _timing(rt, log) -> dict:
    s = rt.stats.summary()
    return {"scans": s["scans"], "scan_us": s["scan_us"], "lateness_ms": s["lateness_ms"],
            "overruns": s["overruns"], "overruns_off_cpu": s["overruns_off_cpu"],
            "skipped_ticks": s["skipped_ticks"], "interrupts": s["interrupts"],
            "interrupt_lateness_ms": s["interrupt_lateness_ms"],
            "stopped_early": rt.stop_requested,
            **(log.summary() if log is not None else {"log": []})}


def remote_session(program, io, seconds, realtime, extra_drivers, on_start, log_prefix,
                   meta) -> dict:
    """``program`` with its I/O on the remote modules of ``io`` (and ``extra_drivers``)."""
    rt, log = _run(program, [io, *extra_drivers], seconds, realtime, on_start, log_prefix)
    c = getattr(program, "classifier", None)
    counts = ({"decided_plants": c.plants, "decided_rejected": c.rejected,
               "objects": c.objects} if c is not None else {})
    return {**meta, "seconds": rt.now_ms / 1000.0, "realtime": realtime, **counts,
            "faults": getattr(program, "fault_events", 0), "io": io.summary(),
            **_timing(rt, log)}


def check_belt_speed(speed_m_s: float) -> None:
    """The belt speed a session may run at (the conveyor's range, sim.conveyor.ConveyorSpec);
    a ValueError naming --speed and the range otherwise."""
    spec = ConveyorSpec()
    if not spec.speed_min_m_s <= speed_m_s <= spec.speed_max_m_s:
        raise ValueError(f"--speed {speed_m_s:g} m/s is outside the conveyor's "
                         f"{spec.speed_min_m_s:g}-{spec.speed_max_m_s:g} m/s")


def check_model(model: str) -> None:
    """The soybean classifier variant a session may run (plc.soybean_params.MODELS); a
    ValueError naming --model and the variants otherwise."""
    if model not in MODEL_CODES:
        raise ValueError(f"--model {model!r} is not one of {', '.join(MODEL_CODES)}")


def run_session(seconds: float | None, speed_m_s: float, model: str, seed: int,
                realtime: bool, on_scan=None, extra_drivers=(), row_seconds: float | None = None,
                on_start=None, log_prefix: str | None = None, engine: str = "python",
                explain: bool = False, trace: bool = False, io=None) -> dict:
    """Run the bench for ``seconds`` (None: until a stop is requested, real time only) with a
    row long enough for ``row_seconds`` of belt (default: ``seconds``). ``explain``: the
    result's ``explain`` lists a record for every plant lost and every weed taken for a plant
    (host.experiments.explain; ``trace``: with the sensors and comb around each). ``io``: a
    host.remote_io.RemoteIO driver in place of the simulated bench (the program's I/O on
    Modbus modules); the result then has the program's own counts and the I/O's, and no
    judged plants (the world that knows them is elsewhere: ``fieldplc sim-io``)."""
    check_belt_speed(speed_m_s)
    check_model(model)
    program = make_program(SoybeanProgram(SoybeanParams(model=MODEL_CODES[model])), engine)
    if io is not None:
        return remote_session(program, io, seconds, realtime, extra_drivers, on_start,
                               log_prefix, {"model": model, "seed": seed, "engine": engine})
    bench = soybean_world(seconds, speed_m_s, seed, row_seconds)
    taps = [DetectionTap(program, bench, on_scan, keep_runs=False)]
    tap = None
    if explain:
        from host.experiments.explain import ExplainTap
        tap = ExplainTap(program, bench)
        taps.insert(0, tap)
    rt, log = _run(program, [bench, *extra_drivers], seconds, realtime, on_start, log_prefix,
                     taps)
    counts, outs = judged(bench, rt.now_ms)
    extra = {}
    if tap is not None:
        from host.experiments.explain import explain_pass
        extra["explain"] = explain_pass(outs, bench, tap, {
            "seed": seed, "pass": 0, "row": "session", "speed": f"{speed_m_s:g}",
            "model": model, "ai": "instant"}, trace=trace)
    return {
        "model": model, "speed_m_s": speed_m_s, "seconds": rt.now_ms / 1000.0,
        "realtime": realtime, "seed": seed, "engine": engine, **counts,
        "faults": program.fault_events, **_timing(rt, log), **extra,
    }
