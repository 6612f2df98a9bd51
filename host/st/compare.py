"""Both engines, scan by scan: ``fieldplc compare-engines``.

A soybean-recognition pass (a row of plants and weeds, every model at 0.2-0.5 m/s, INT0 for the
adaptive model) and a boom-tracking run (both controllers, the sand-track layouts) are run once
with the Python program and once with its generated ST, and after every scan everything the
program puts out is compared: the output byte Q0, the status words and the parameter block in V
memory. The figures say how many scans were compared and how many differed (the first
difference is named).
"""

from __future__ import annotations

import json
import sys

import numpy as np

from host.runtime import Driver

__all__ = ["Recorder", "soybean_pass", "boom_run", "compare_all", "add_parser", "run"]


class Recorder(Driver):
    """Keeps what the program put out after every scan (the last driver of the runtime)."""

    name = "output-recorder"

    def __init__(self, status_base: int, status_words: int, params_base: int,
                 params_words: int) -> None:
        self.spans = ((status_base, 2 * status_words), (params_base, 2 * params_words))
        self.rows: list[tuple] = []

    def write_outputs(self, image, now_ms: int) -> None:
        self.rows.append((now_ms, image.Q[0],
                          *(bytes(image.V[a:a + n]) for a, n in self.spans)))


def _diff(a: list, b: list) -> dict:
    first = None
    bad = 0
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            bad += 1
            if first is None:
                first = {"scan": i, "t_ms": x[0], "python": repr(x[1:])[:200],
                         "st": repr(y[1:])[:200]}
    if len(a) != len(b):
        bad += abs(len(a) - len(b))
    return {"scans": max(len(a), len(b)), "differing": bad, "first_difference": first}


def soybean_pass(model: str, speed_m_s: float, seed: int, ai_model: str = "instant") -> dict:
    """One recognition pass with weeds, both engines; the comparison of every scan."""
    from host.experiments.soybean import run_pass
    from plc.soybean_params import PARAM_BASE, PARAMS, STATUS_BASE, STATUS_WORDS
    from sim.plants import WeedStats, draw_plant_population, draw_plants, lay_out_row

    rng = np.random.default_rng(seed)
    plants = draw_plants(rng, draw_plant_population(rng, 30), 8)
    objects = lay_out_row(rng, plants, weed_stats=WeedStats())
    rows = {}
    for engine in ("python", "st"):
        rec = Recorder(STATUS_BASE, len(STATUS_WORDS), PARAM_BASE, len(PARAMS))
        run_pass(objects, speed_m_s, model, seed, ai_model=ai_model, engine=engine,
                 attach=lambda program, drivers, rec=rec: drivers.append(rec))
        rows[engine] = rec.rows
    return {"model": model, "speed_m_s": speed_m_s, **_diff(rows["python"], rows["st"])}


def boom_run(layout: str, controller: str, seed: int, speed_m_s: float = 0.5) -> dict:
    """One boom-tracking run, both engines; the comparison of every scan."""
    from host.boom_session import run_tracking
    from host.experiments.boom import sand_track
    from plc.boom_params import (BOOM_PARAM_BASE, BOOM_PARAMS, BOOM_STATUS_BASE,
                                 BOOM_STATUS_WORDS)

    rows = {}
    for engine in ("python", "st"):
        rec = Recorder(BOOM_STATUS_BASE, len(BOOM_STATUS_WORDS), BOOM_PARAM_BASE,
                       len(BOOM_PARAMS))
        run_tracking(sand_track(layout, speed_m_s), controller, seed=seed, engine=engine,
                     extra_drivers=[rec])
        rows[engine] = rec.rows
    return {"layout": layout, "controller": controller, "speed_m_s": speed_m_s,
            **_diff(rows["python"], rows["st"])}


def compare_all(seed: int, models=None, speeds=(0.2, 0.3, 0.4, 0.5),
                layouts=("parallel", "oblique", "s-shape"), controllers=("paper", "improved"),
                progress=None) -> dict:
    from plc.soybean_params import MODELS
    soy = []
    for model in (models or MODELS):
        for v in speeds:
            soy.append(soybean_pass(model, v, seed))
            if progress:
                progress()
    boom = []
    for layout in layouts:
        for ctl in controllers:
            boom.append(boom_run(layout, ctl, seed))
            if progress:
                progress()
    scans = sum(r["scans"] for r in soy + boom)
    bad = sum(r["differing"] for r in soy + boom)
    return {"seed": seed, "soybean": soy, "boom": boom, "scans": scans, "differing": bad,
            "identical": bad == 0}


def add_parser(sub) -> None:
    s = sub.add_parser("compare-engines", help="run the programs as Python and as their "
                                               "generated ST and compare every scan")
    s.add_argument("--seed", type=int, default=None, help="seed (default fixed)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run)


def run(args) -> int:
    from host.console import progress
    from plc.soybean_params import MODELS

    total = len(MODELS) * 4 + 3 * 2
    with progress(total, "runs", not args.quiet) as step:
        res = compare_all(args.seed, progress=step)
    if args.json:
        sys.stdout.write(json.dumps(res) + "\n")
    else:
        for r in res["soybean"]:
            print(f"soybean {r['model']:18s} {r['speed_m_s']:.1f} m/s: {r['scans']} scans, "
                  f"{r['differing']} differ")
        for r in res["boom"]:
            print(f"boom {r['layout']:9s} {r['controller']:9s}: {r['scans']} scans, "
                  f"{r['differing']} differ")
        print(f"{res['scans']} scans compared: "
              f"{'identical' if res['identical'] else str(res['differing']) + ' differ'}")
    return 0 if res["identical"] else 1
