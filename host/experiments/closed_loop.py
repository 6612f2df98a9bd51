"""The closed loop (issue 12): the synthetic camera renders what the sprayer's camera sees as the
vehicle drives, the vision pipeline extracts the guidance, the Kalman tracker filters it, the
GUIDANCE frames go over a python-can virtual bus to the boom program, the program drives the
actuator; the deviation is measured at the plants as in boom-tracking. Beside it, the same runs
with boom-tracking's statistical camera.

The world is boom-tracking's (host.experiments.boom: the sand-track layouts, the field rows, the
vehicle's steering wobble); what the camera sees is sim.camera's field at 30 cm: crop rows
0.6 m either side of the row line the boom follows (RowLayout's line is the guidance line
between two rows), weeds, light of the mid band, vibration. The camera's aiming point (the top
edge of its view) is l1 ahead of the nozzle. Frames come at 30 fps and are delivered 42 ms
after they were taken (the paper's time per frame), whatever the pipeline's own time: so the
runs are the same bit for bit on any machine. Frames are rendered at ``size`` (640x360 by
default: the rows of a 30 cm crop are 30 px wide there, and a run renders in seconds per
metre instead of tens).

The frames do not depend on the controller (the vehicle does not feel the boom), so each pass
renders and extracts once and both controllers run on the same guidance.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Callable

import numpy as np

from host.boom_session import run_tracking, tracking_metrics
from host.experiments import boom as B
from host.experiments.seeds import run_seeds
from host.vision import detect
from host.vision.pipelines import sequence_params
from host.vision.kalman import GuidanceTracker
from sim.camera import SceneSpec, SyntheticCamera

__all__ = ["VisionCamera", "closed_loop", "closed_loop_bars", "CLOSED_SPEEDS", "DEFAULT_PASSES",
           "check_run", "total_cells"]

CLOSED_SPEEDS = (0.5, 1.0, 1.5)
CONTROLLERS = ("paper", "improved")
# passes a cell by default: one pass of one cell scatters by more than the 0.5 cm bar (seed 13's
# S at 1 m/s: 1.60 cm in one pass, 0.95 over six, against 1.07 and 1.00 with the statistical
# camera; docs/results.md, "Closed loop"), three judge it
DEFAULT_PASSES = 3


class VisionCamera:
    """A camera for sim.boom_world.BoomBench that renders and sees: ``poll(now_ms)`` as
    GuidanceCamera's, the guidance from the pipeline through the Kalman tracker (None when the
    tracker has none). ``cache`` (a dict) shares the extracted guidance between runs over the
    same world: frame number -> (heading, offset)."""

    def __init__(self, rows, vehicle, rng, l1_mm: float, spec, pipeline: str = "ours",
                 scene: SceneSpec = SceneSpec(growth_cm=30.0, light="mid"),
                 size=(640, 360), cache: dict | None = None) -> None:
        self.rows, self.vehicle, self.l1_mm, self.spec = rows, vehicle, l1_mm, spec
        self.pipeline = pipeline
        self.cam = SyntheticCamera(rows.y_mm, scene, seed=int(rng.integers(2**31)), size=size)
        self.aim_m = self.cam.geometry.d_max_m
        self.period_ms = 1000.0 / spec.fps
        self.next_frame_ms = 0.0
        self.counter = 0
        self.frames = 0
        self.cache = cache if cache is not None else {}
        self.tracker = GuidanceTracker(spec.kalman_r, spec.kalman_q, spec.kalman_p0)
        self._pending: deque = deque()

    def _see(self, k: int) -> tuple[float | None, float | None]:
        hit = self.cache.get(k)
        if hit is not None:
            return hit
        v = self.vehicle
        # the camera on the vehicle's axis, its aiming point l1 ahead of the nozzle
        ahead = self.l1_mm - self.aim_m * 1000.0
        x = v.x_mm + ahead * math.cos(v.psi)
        y = v.y_mm + ahead * math.sin(v.psi)
        frame, _ = self.cam.render(x, y, v.psi, frame_seed=k)
        det = detect(frame, self.pipeline, geometry=self.cam.geometry,
                     **sequence_params(self.pipeline))
        # the offset at the camera's aiming point (the top edge of its view on the ground, l1
        # ahead of the nozzle), not at the top edge on the plane the pipeline localized on
        out = (det.heading_deg, det.offset_ahead(self.aim_m)) if det.valid else (None, None)
        self.cache[k] = out
        return out

    def poll(self, now_ms: float) -> list:
        while self.next_frame_ms <= now_ms:
            h, o = self._see(self.frames)
            f = self.tracker.update(h, o)
            if f.valid:
                item = (f.heading_deg, f.offset_cm, self.counter)
            else:
                item = (None, None, self.counter)
            self._pending.append((self.next_frame_ms + self.spec.latency_ms, item))
            self.counter = (self.counter + 1) & 0xFF
            self.frames += 1
            self.next_frame_ms += self.period_ms
        out = []
        while self._pending and self._pending[0][0] <= now_ms:
            out.append(self._pending.popleft()[1])
        return out


def _cells(field_runs: bool, layouts=B.LAYOUTS, speeds=CLOSED_SPEEDS):
    cells = []
    for layout in layouts:
        if layout not in B.LAYOUTS:
            raise ValueError(f"layout {layout!r} is not one of {', '.join(B.LAYOUTS)}")
        for v in speeds:
            cells.append((layout, v, B.sand_track(layout, v)))
    if field_runs:
        for nav, v, sc in B.FIELD_RUNS:
            if nav == "on":
                cells.append(("field", v, sc))
    return cells


def check_run(passes: int, jobs: int) -> None:
    """A ValueError naming the count when ``passes`` or ``jobs`` is out of its range."""
    if not 1 <= passes <= 50:
        raise ValueError(f"passes must be in 1..50, got {passes}")
    if not 1 <= jobs <= 64:
        raise ValueError(f"jobs must be in 1..64, got {jobs}")


def _cell(name: str, v: float, scenario, seq: np.random.SeedSequence, passes: int,
          pipeline: str, size, engine: str, want_track: bool) -> dict:
    """One layout at one speed: every pass with both controllers, on the rendering camera and
    on the statistical one; the first pass's nozzle track of each controller when asked. A
    module-level function of picklable arguments, so that a worker process can run it."""
    seeds = [int(s.generate_state(1)[0]) for s in seq.spawn(passes)]
    # each pass's guidance, extracted once for both controllers
    caches: dict = {s: {} for s in seeds}
    out: dict = {"vision": {}, "statistical": {}, "tracks": {}}
    for ctl in CONTROLLERS:
        dev_v, dev_s, both = [], [], 0
        for k, s in enumerate(seeds):
            def factory(rows, vehicle, rng, l1, spec, cache=caches[s]):
                return VisionCamera(rows, vehicle, rng, l1, spec, pipeline=pipeline,
                                    size=size, cache=cache)

            m, bench, _ = run_tracking(scenario, ctl, seed=s, engine=engine,
                                       camera_factory=factory)
            dev_v += bench.deviation_mm
            both += m["both_commanded"]
            if want_track and k == 0:
                out["tracks"][ctl] = list(bench.track)
            _, bench2, _ = run_tracking(scenario, ctl, seed=s, engine=engine)
            dev_s += bench2.deviation_mm
        cell_v = tracking_metrics(dev_v)
        cell_v["both_commanded"] = both
        out["vision"][ctl] = cell_v
        out["statistical"][ctl] = tracking_metrics(dev_s)
    return out


def _cell_job(work: tuple) -> dict:
    """``_cell`` of one work item (a module-level function, for a worker process)."""
    return _cell(*work)


def closed_loop(seed: int = B.DEFAULT_SEED, passes: int = DEFAULT_PASSES,
                pipeline: str = "ours", size=(640, 360), record_m: float | None = None,
                field_runs: bool = True, progress: Callable[[], None] | None = None,
                engine: str = "python", tracks: dict | None = None, layouts=B.LAYOUTS,
                speeds=CLOSED_SPEEDS, jobs: int = 1) -> dict:
    """Every sand-track layout at 0.5, 1.0 and 1.5 m/s and the field rows with navigation on,
    both controllers, on the rendering camera and on boom-tracking's statistical one, the same
    seeds. ``record_m`` shortens the recorded section, ``layouts`` and ``speeds`` choose the
    sand-track cells (tests). ``jobs`` > 1 runs the cells in that many worker processes; each
    cell draws from its own seed, so the result is the same bit for bit. ``tracks`` receives
    each cell's first-pass nozzle track, ``(name, speed, controller) -> [(x, row y, nozzle y
    mm), ...]``; ``progress()`` is called once a cell."""
    check_run(passes, jobs)
    root = np.random.SeedSequence(seed)
    work = []
    for (name, v, scenario), seq in zip(_cells(field_runs, layouts, speeds), root.spawn(64)):
        if record_m is not None:
            scenario = replace(scenario, record_m=record_m)
        work.append((name, v, scenario, seq, passes, pipeline, size, engine,
                     tracks is not None))
    # in order, in this process or in ``jobs`` workers, as a --seeds sweep runs its seeds
    results = run_seeds(_cell_job, work, jobs, progress)
    out: dict = {"vision": {}, "statistical": {}}
    for (name, v, *_), r in zip(work, results):
        key = f"{v:g}"
        for ctl in CONTROLLERS:
            out["vision"].setdefault(ctl, {}).setdefault(key, {})[name] = r["vision"][ctl]
            out["statistical"].setdefault(ctl, {}).setdefault(key, {})[name] = \
                r["statistical"][ctl]
            if tracks is not None and ctl in r["tracks"]:
                tracks[(name, v, ctl)] = r["tracks"][ctl]
    out.update(seed=seed, passes=passes, pipeline=pipeline, size=f"{size[0]}x{size[1]}")
    return out


def total_cells(field_runs: bool = True) -> int:
    return len(_cells(field_runs))


def closed_loop_bars(res: dict) -> list[str]:
    """Issue 12's bar: ours + the improved controller within 0.5 cm of the statistical
    camera's mean deviation (no worse) and 100 % within +-15 cm up to 1.5 m/s."""
    fails = []
    if res.get("pipeline") != "ours":
        return fails
    imp_v, imp_s = res["vision"]["improved"], res["statistical"]["improved"]
    for speed, cells in imp_v.items():
        for name, m in cells.items():
            ref = imp_s[speed][name]["mean_abs_cm"]
            if m["mean_abs_cm"] is None or ref is None:
                fails.append(f"improved on {name} at {speed} m/s: no deviation measured")
                continue
            if m["mean_abs_cm"] > ref + 0.5:
                fails.append(f"improved on {name} at {speed} m/s: {m['mean_abs_cm']:.2f} cm vs "
                             f"{ref:.2f} cm with the statistical camera (beyond +0.5)")
            if float(speed) <= 1.5 and m["within_15cm"] < 1.0:
                fails.append(f"improved on {name} at {speed} m/s: {m['within_15cm']:.4f} "
                             f"within +-15 cm")
    return fails
