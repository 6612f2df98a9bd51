"""Boom runs on the simulated field: the vision side sends guidance over a python-can virtual
bus, the PLC side receives it as a driver, the boom program tracks the row."""

from __future__ import annotations

import itertools

import numpy as np

from host.can_link import GuidanceReceiver, GuidanceSender, open_bus
from host.runtime import RealClock, Runtime, VirtualClock, stop_on_signals
from plc.boom_params import BoomParams
from plc.boom_program import BoomProgram
from sim.boom_world import (ActuatorSpec, BoomBench, GuidanceCamera, LinearActuator, RowLayout,
                            Vehicle)

__all__ = ["run_tracking", "tracking_metrics"]

_channels = itertools.count()


def tracking_metrics(deviation_mm: list[float]) -> dict:
    d = np.abs(np.asarray(deviation_mm, dtype=float)) / 10.0
    if d.size == 0:
        return {"mean_abs_cm": None, "std_cm": None, "within_15cm": None, "within_30cm": None}
    return {"mean_abs_cm": round(float(d.mean()), 3),
            "std_cm": round(float(np.std(np.asarray(deviation_mm) / 10.0)), 3),
            "within_15cm": round(float((d <= 15.0).mean()), 4),
            "within_30cm": round(float((d <= 30.0).mean()), 4)}


def run_tracking(layout: str, controller: str, speed_m_s: float, length_m: float, seed: int,
                 wobble_sd_mm: float = 0.0, realtime: bool = False, l1_mm: int = 1000,
                 extra_drivers=(), camera_off_ms: int | None = None
                 ) -> tuple[dict, BoomBench, BoomProgram]:
    """One run of ``length_m`` of ``layout`` at ``speed_m_s``; ``camera_off_ms`` silences the
    camera from that time on (a broken camera: the guidance times out)."""
    rng = np.random.default_rng(seed)
    rows = RowLayout(layout, np.random.default_rng(rng.integers(2**32)))
    vehicle = Vehicle(speed_m_s, np.random.default_rng(rng.integers(2**32)),
                      wobble_sd_mm=wobble_sd_mm)
    camera = GuidanceCamera(rows, vehicle, np.random.default_rng(rng.integers(2**32)),
                            l1_mm=l1_mm)
    actuator = LinearActuator(ActuatorSpec(), start_mm=float(rng.uniform(0.0, 500.0)))
    channel = f"boom-{next(_channels)}"
    tx, rx = open_bus("virtual", channel), open_bus("virtual", channel)
    sender = GuidanceSender(tx)

    def on_frame(heading, offset, counter):
        if camera_off_ms is not None and vehicle.x_mm / speed_m_s >= camera_off_ms:
            return
        h = max(-90.0, min(90.0, heading))
        o = max(-100.0, min(100.0, offset))
        sender.send(h, o, l1_mm / 10.0, valid=True)

    bench = BoomBench(rows, vehicle, camera, actuator, on_frame)
    program = BoomProgram(BoomParams(controller=controller, l1_mm=l1_mm))
    # receiver first: the guidance that arrived before a scan is in V memory for it
    rt = Runtime(program, [GuidanceReceiver(rx), bench, *extra_drivers],
                 clock=RealClock() if realtime else VirtualClock(), keep_samples=realtime)
    try:
        with stop_on_signals(rt):
            rt.run(duration_ms=int(length_m / speed_m_s * 1000))
    finally:
        tx.shutdown()
        rx.shutdown()
    m = tracking_metrics(bench.deviation_mm)
    m["both_commanded"] = actuator.both_commanded
    return m, bench, program
