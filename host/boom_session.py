"""Boom runs on the simulated field: the vision side sends guidance over a python-can virtual
bus, the PLC side receives it as a driver, the boom program tracks the row."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from host.can_link import GuidanceReceiver, GuidanceSender, open_bus
from host.runtime import RealClock, Runtime, VirtualClock, stop_on_signals
from plc.boom_params import BoomParams
from host.st.engine import make_program
from plc.boom_program import BoomProgram
from sim.boom_world import (VEHICLE_SPEED_M_S, ActuatorSpec, BoomBench, CameraSpec,
                            GuidanceCamera, LinearActuator, RowLayout, Vehicle, WobbleSpec)

__all__ = ["Scenario", "run_tracking", "tracking_metrics", "check_vehicle_speed"]

_channels = itertools.count()


@dataclass(frozen=True)
class Scenario:
    """One tracking run's world: the row layout (and its RowLayout options), the vehicle's
    steering wobble, the camera, the run-in before the recorded section and its length."""

    layout: str = "parallel"
    speed_m_s: float = 0.5
    record_m: float = 10.0
    run_in_m: float = 3.0
    wobble: WobbleSpec = WobbleSpec()
    camera: CameraSpec = CameraSpec()
    rows: dict = field(default_factory=dict)


def check_vehicle_speed(speed_m_s: float) -> None:
    """The speed a vehicle may drive at (sim.boom_world.VEHICLE_SPEED_M_S); a ValueError naming
    --speed and the range otherwise (the commands' check before anything starts)."""
    lo, hi = VEHICLE_SPEED_M_S
    if not lo <= speed_m_s <= hi:
        raise ValueError(f"--speed {speed_m_s:g} m/s is outside the vehicle's {lo:g}-{hi:g} m/s")


def tracking_metrics(deviation_mm: list[float]) -> dict:
    d = np.abs(np.asarray(deviation_mm, dtype=float)) / 10.0
    if d.size == 0:
        return {"mean_abs_cm": None, "std_cm": None, "within_15cm": None, "within_30cm": None,
                "max_abs_cm": None, "points": 0}
    return {"mean_abs_cm": round(float(d.mean()), 3),
            "std_cm": round(float(np.std(np.asarray(deviation_mm) / 10.0)), 3),
            "within_15cm": round(float((d <= 15.0).mean()), 4),
            "within_30cm": round(float((d <= 30.0).mean()), 4),
            "max_abs_cm": round(float(d.max()), 3), "points": int(d.size)}


def run_tracking(scenario: Scenario | str, controller: str, speed_m_s: float | None = None,
                 length_m: float | None = None, seed: int = 1, realtime: bool = False,
                 l1_mm: int | None = None, extra_drivers=(), camera_off_ms: int | None = None,
                 params: dict | None = None, wrap=None, duration_ms: int | None = None,
                 engine: str = "python", camera_factory=None, on_start=None,
                 guidance_bus=None, log_prefix: str | None = None
                 ) -> tuple[dict, BoomBench, BoomProgram]:
    """One run of ``scenario`` (or a layout name with ``speed_m_s`` and ``length_m`` recorded)
    with ``controller``; ``camera_off_ms`` silences the camera from that time on (a broken
    camera: the guidance times out); ``wrap(program)`` may wrap the program for the runtime
    (timing); ``duration_ms`` runs that long instead of to the end of the recorded section;
    ``camera_factory(rows, vehicle, rng, l1_mm, spec)`` builds the camera instead of the
    statistical GuidanceCamera (the closed loop's rendering camera; its ``poll`` may give None
    for heading and offset: a frame without guidance, sent with valid = 0); ``on_start(runtime,
    program)`` is called once the runtime is built (the web monitor shows its statistics);
    ``log_prefix``: the data log (host.datalog.LocatedLog) in PREFIX-NNNN.csv, its files in
    the metrics' ``log``.
    Returns the metrics, the bench and the program."""
    if isinstance(scenario, str):
        scenario = Scenario(layout=scenario)
    if speed_m_s is not None:
        scenario = replace(scenario, speed_m_s=speed_m_s)
    if length_m is not None:
        scenario = replace(scenario, record_m=length_m)
    sc = scenario
    p = BoomParams(controller=controller, **({"l1_mm": l1_mm} if l1_mm else {}),
                   **(params or {}))
    rng = np.random.default_rng(seed)
    rec0 = sc.run_in_m * 1000.0
    rec1 = rec0 + sc.record_m * 1000.0
    rows = RowLayout(sc.layout, np.random.default_rng(rng.integers(2**32)),
                     length_mm=rec1 + 3000.0 + p.l1_mm, **sc.rows)
    vehicle = Vehicle(sc.speed_m_s, np.random.default_rng(rng.integers(2**32)),
                      wobble=sc.wobble)
    make_camera = camera_factory or (lambda r, v, g, l1, spec: GuidanceCamera(
        r, v, g, l1_mm=l1, spec=spec))
    camera = make_camera(rows, vehicle, np.random.default_rng(rng.integers(2**32)),
                         float(p.l1_mm), sc.camera)
    actuator = LinearActuator(ActuatorSpec(), start_mm=float(rng.uniform(0.0, 500.0)))
    channel = f"boom-{next(_channels)}"
    tx, rx = open_bus("virtual", channel), open_bus("virtual", channel)
    sender = GuidanceSender(tx)
    receiver = (GuidanceReceiver(guidance_bus, threaded=True) if guidance_bus is not None
                else GuidanceReceiver(rx))

    def on_frame(heading, offset, counter):
        if guidance_bus is not None:
            return              # the guidance comes from the real bus
        if camera_off_ms is not None and vehicle.x_mm / sc.speed_m_s >= camera_off_ms:
            return
        if heading is None or offset is None:
            sender.send(0.0, 0.0, p.l1_mm / 10.0, valid=False, quality_pct=0)
            return
        h = max(-90.0, min(90.0, heading))
        o = max(-100.0, min(100.0, offset))
        sender.send(h, o, p.l1_mm / 10.0, valid=True)

    bench = BoomBench(rows, vehicle, camera, actuator, on_frame, record_from_mm=rec0,
                      record_to_mm=rec1)
    program = make_program(BoomProgram(p), engine)
    # receiver first: the guidance that arrived before a scan is in V memory for it
    log = None
    if log_prefix:
        from host.datalog import make_log
        log = make_log(log_prefix, program)     # last: it sees every input and output
    rt = Runtime(wrap(program) if wrap else program,
                 [receiver, bench, *extra_drivers, *([log] if log else [])],
                 clock=RealClock() if realtime else VirtualClock(), keep_samples=realtime)
    if on_start is not None:
        on_start(rt, program)
    try:
        with stop_on_signals(rt) as stop:
            rt.run(duration_ms=duration_ms if duration_ms is not None
                   else int((rec1 + 200.0) / sc.speed_m_s))
    finally:
        tx.shutdown()
        rx.shutdown()
    if stop.signalled and not realtime:
        # an experiment's run stopped by Ctrl-C / SIGTERM: the experiment stops with it
        raise KeyboardInterrupt
    m = tracking_metrics(bench.deviation_mm) if guidance_bus is None else {}
    if guidance_bus is not None:
        m["can"] = receiver.summary()
    m["both_commanded"] = actuator.both_commanded
    m["simulated_s"] = rt.now_ms / 1000.0
    if log is not None:
        m.update(log.summary())
    return m, bench, program
