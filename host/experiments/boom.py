"""The boom-tracking experiments (Zheng et al. 2023, sec. 2.4.4-2.4.5, 3.4-3.5): the sand-track
test (parallel, oblique and S-shaped rows at 0.5 m/s), the field test of Table 3 (navigation off
and on, three speeds each) and our improved controller at higher speeds.

Every run is the whole system: the simulated field and camera, guidance over a python-can
virtual bus, the boom program's OB1 in virtual time, the actuator. A cell pools the plant
deviations of ``passes`` runs (each with its own seed from the experiment's seed); the paper
measured one run a cell, so a cell's value is the mean over our passes.

What is the paper's and what is ours is listed with each scenario below; none of it depends on
the controller, and the same world serves both.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from host.boom_session import Scenario, run_tracking, tracking_metrics
from sim.boom_world import CameraSpec, WobbleSpec

__all__ = ["SAND_ROWS", "FIELD_RUNS", "PAPER_SAND_TRACK", "PAPER_TABLE3", "SWEEP_SPEEDS",
           "DEFAULT_SEED", "sand_track", "field_scenario", "tracking_experiment",
           "tracking_bars", "total_runs"]

DEFAULT_SEED = 20230691
LAYOUTS = ("parallel", "oblique", "s-shape")
CONTROLLERS = ("paper", "improved")
SWEEP_SPEEDS = (0.5, 1.0, 1.5)

# the paper's numbers (sec. 3.4 and Table 3)
PAPER_SAND_TRACK = {"parallel": 3.2, "oblique": 7.6, "s-shape": 5.0}
# (navigation, speed, visual mean cm, visual sd cm, row mean cm, row sd cm, within 15, within 30)
PAPER_TABLE3 = (("off", 0.27, 0.37, 2.78, 5.22, 5.08, 0.90, 1.0),
                ("off", 0.51, 0.14, 2.01, 7.92, 7.98, 0.90, 1.0),
                ("off", 0.67, 0.72, 5.84, 8.43, 8.75, 0.8666, 1.0),
                ("on", 0.32, 0.31, 1.06, 3.70, 3.08, 1.0, 1.0),
                ("on", 0.56, 0.46, 1.23, 4.36, 4.54, 1.0, 1.0),
                ("on", 0.71, 0.45, 3.60, 7.24, 7.64, 1.0, 1.0))

# -- the sand track (sec. 2.4.4) ------------------------------------------------------------------
# Ours, since the paper gives no dimensions: 8 m recorded after a 3 m run-in; plants every
# 25 cm set out by hand along the line (0.5 cm scatter); the parallel row 8 cm beside the path;
# the oblique row at 3.5 deg across +-18 cm (within the stroke and the +-20 cm guidance filter);
# the S one period of 8 m and 10 cm amplitude (at most 4.5 deg, within the 5 deg filter). The
# threshing ground is flat and the vehicle steered by the navigation system: a wobble of 8 mm
# sd over 10 m. The guidance line's deviation from the plants after the Kalman filter: 2.3 cm sd
# over 100 ms (the paper's only figure at 0.5 m/s on this ground is the 2.26 cm mean difference
# between raw and filtered offset, sec. 3.3; its field runs at 0.51-0.56 m/s have 1.2-2.0 cm).
SAND_RECORD_M, SAND_RUN_IN_M = 8.0, 3.0
SAND_ROWS = {"parallel": {"offset_mm": 80.0},
             "oblique": {"angle_deg": 3.5, "centre_mm": 7000.0, "half_span_mm": 180.0},
             "s-shape": {"amplitude_mm": 100.0, "wavelength_mm": 8000.0, "start_mm": 3000.0}}
SAND_WOBBLE = WobbleSpec(sd_mm=8.0, wavelength_mm=10000.0)
SAND_CAMERA = CameraSpec(visual_sd_cm=2.3, visual_ms=100.0)

# -- the field (sec. 2.4.5, Table 3) ------------------------------------------------------------
# A 20 m section after a 5 m run-in, maize sown by a seeder (1 cm scatter about a gently
# wandering row). The camera's visual deviation (mean, sd) is the paper's for each run (Table
# 3). Steering (ours): by hand (navigation off) the path wobbles by 20 mm + 70 mm per m/s of
# speed (sd) over 8 m, the paper's "adjustment angle range of the steering wheel was enlarged"
# with speed; on the navigation system's A-B line by 70 mm per m/s over 10 m on the field's ruts.
FIELD_RECORD_M, FIELD_RUN_IN_M = 20.0, 5.0
FIELD_ROWS = {"scatter_mm": 10.0}
# navigation: (sd at standstill mm, sd growth mm per m/s, wavelength mm)
WOBBLE = {"off": (20.0, 70.0, 8000.0), "on": (0.0, 70.0, 10000.0)}


def sand_track(layout: str, speed_m_s: float = 0.5) -> Scenario:
    return Scenario(layout, speed_m_s, SAND_RECORD_M, SAND_RUN_IN_M, SAND_WOBBLE, SAND_CAMERA,
                    SAND_ROWS[layout])


def field_scenario(navigation: str, speed_m_s: float, visual_mean_cm: float,
                   visual_sd_cm: float) -> Scenario:
    sd0, k, wl = WOBBLE[navigation]
    return Scenario("field", speed_m_s, FIELD_RECORD_M, FIELD_RUN_IN_M,
                    WobbleSpec(sd_mm=sd0 + k * speed_m_s, wavelength_mm=wl),
                    CameraSpec(visual_sd_cm=visual_sd_cm, visual_bias_cm=visual_mean_cm,
                               visual_ms=100.0), FIELD_ROWS)


FIELD_RUNS = tuple((nav, v, field_scenario(nav, v, vm, vs)) for nav, v, vm, vs, *_ in
                   PAPER_TABLE3)


def _pool(scenario: Scenario, controller: str, seeds: list[int],
          progress: Callable[[], None] | None, keep: list | None = None,
          engine: str = "python") -> dict:
    dev: list[float] = []
    both = 0
    for s in seeds:
        m, bench, _ = run_tracking(scenario, controller, seed=s, engine=engine)
        dev += bench.deviation_mm
        both += m["both_commanded"]
        if keep is not None and not keep:
            keep.append(bench)
        if progress:
            progress()
    out = tracking_metrics(dev)
    out["passes"] = len(seeds)
    out["both_commanded"] = both
    return out


def total_runs(passes: int = 12, field_passes: int = 6) -> int:
    return (len(LAYOUTS) * len(CONTROLLERS) * passes
            + len(FIELD_RUNS) * len(CONTROLLERS) * field_passes
            + len(LAYOUTS) * (len(SWEEP_SPEEDS) - 1) * passes)


def tracking_experiment(seed: int = DEFAULT_SEED, passes: int = 12, field_passes: int = 6,
                        progress: Callable[[], None] | None = None,
                        tracks: dict | None = None, engine: str = "python") -> dict:
    """The whole boom-tracking experiment as DESIGN.md sec. 6 gives its JSON. ``tracks``, when
    given, receives the first pass's bench of every sand-track cell (for the plots)."""
    if not 1 <= passes <= 200 or not 1 <= field_passes <= 200:
        raise ValueError(f"passes ({passes}) and field passes ({field_passes}) must be in 1..200")
    root = np.random.SeedSequence(seed)
    sand_seq, field_seq, sweep_seq = root.spawn(3)

    def seeds(seq, n):
        return [int(s.generate_state(1)[0]) for s in seq.spawn(n)]

    layouts: dict = {}
    for layout in LAYOUTS:
        cell_seeds = seeds(sand_seq, passes)     # the same passes for both controllers
        for ctl in CONTROLLERS:
            keep: list = []
            layouts.setdefault(layout, {})[ctl] = _pool(sand_track(layout), ctl, cell_seeds,
                                                        progress, keep, engine)
            if tracks is not None:
                tracks[(layout, ctl)] = keep[0]
    field = []
    for nav, v, scenario in FIELD_RUNS:
        cell_seeds = seeds(field_seq, field_passes)
        for ctl in CONTROLLERS:
            m = _pool(scenario, ctl, cell_seeds, progress, engine=engine)
            field.append({"navigation": nav, "speed_m_s": v, "controller": ctl, **m})
    sweep: dict = {}
    for v in SWEEP_SPEEDS:
        key = f"{v:g}"
        for layout in LAYOUTS:
            if v == 0.5:
                m = layouts[layout]["improved"]
            else:
                m = _pool(sand_track(layout, v), "improved", seeds(sweep_seq, passes), progress,
                          engine=engine)
            sweep.setdefault(key, {})[layout] = m
    return {"layouts": layouts, "field": field, "improved_speed_sweep": sweep,
            "seed": seed, "passes": passes, "field_passes": field_passes}


def tracking_bars(result: dict) -> list[str]:
    """Every way ``result`` misses the issue's bars (empty when all hold): ``paper`` within
    +-2 cm of 3.2 / 7.6 / 5.0 with oblique the worst, the Table 3 means within +-3 cm;
    ``improved`` <= 1.5 cm on every layout at 0.5 m/s, <= 3 cm at 1.0 m/s and 100 % within
    +-15 cm up to 1.5 m/s; never both directions at once."""
    fails = []
    lay = result["layouts"]
    for layout, paper in PAPER_SAND_TRACK.items():
        ours = lay[layout]["paper"]["mean_abs_cm"]
        if abs(ours - paper) > 2.0:
            fails.append(f"paper on {layout}: {ours:.2f} cm vs paper {paper} cm (beyond +-2)")
    worst = max(LAYOUTS, key=lambda k: lay[k]["paper"]["mean_abs_cm"])
    if worst != "oblique":
        fails.append(f"paper's worst layout is {worst}, not oblique")
    for row, paper in zip([r for r in result["field"] if r["controller"] == "paper"],
                          PAPER_TABLE3):
        if abs(row["mean_abs_cm"] - paper[4]) > 3.0:
            fails.append(f"paper, navigation {row['navigation']} at {row['speed_m_s']} m/s: "
                         f"{row['mean_abs_cm']:.2f} cm vs paper {paper[4]} cm (beyond +-3)")
    for speed, cells in result["improved_speed_sweep"].items():
        for layout, m in cells.items():
            need = {"0.5": 1.5, "1": 3.0}.get(speed)
            if need is not None and m["mean_abs_cm"] > need:
                fails.append(f"improved on {layout} at {speed} m/s: {m['mean_abs_cm']:.2f} cm "
                             f"> {need} cm")
            if m["within_15cm"] < 1.0:
                fails.append(f"improved on {layout} at {speed} m/s: {m['within_15cm']:.4f} "
                             f"within +-15 cm")
    both = sum(c["both_commanded"] for cells in lay.values() for c in cells.values())
    both += sum(r["both_commanded"] for r in result["field"])
    if both:
        fails.append(f"both directions commanded {both} times")
    return fails
