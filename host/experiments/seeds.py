"""Seed sweeps: one experiment run for many seeds, every cell summarised across them.

DESIGN.md sec. 6: a different seed must give the same conclusions. ``fieldplc experiment NAME
--seeds 1-24`` runs the experiment once per seed (in worker processes, ``--jobs``) and reports,
for every cell, the lowest, mean and highest value over the seeds and on how many seeds it meets
its bar, plus each seed's ``bars_missed``. Each seed's run is exactly the run ``--seed N`` gives,
whatever the number of workers.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from typing import Callable

__all__ = ["parse_seeds", "run_seeds", "recognition_sweep", "points_sweep", "boom_sweep",
           "diameter_window", "windows", "MAX_SEEDS", "WINDOW"]

MAX_SEEDS = 1000


def parse_seeds(text: str) -> list[int]:
    """``"1-24"``, ``"3,7,11"`` or ``"1-4,10"`` -> the seeds, in order, without repeats.

    Raises ValueError naming the part that is not a seed or a range of seeds."""
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            raise ValueError(f"--seeds {text!r}: an empty item")
        lo_s, sep, hi_s = part.partition("-")
        try:
            lo = int(lo_s)
            hi = int(hi_s) if sep else lo
        except ValueError:
            raise ValueError(f"--seeds {text!r}: {part!r} is not a seed N or a range A-B "
                             f"of non-negative integers") from None
        if lo < 0 or hi < lo or hi >= 2**63:
            raise ValueError(f"--seeds {text!r}: range {part!r} must satisfy 0 <= A <= B < 2^63")
        if hi - lo + 1 > MAX_SEEDS:
            raise ValueError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
        for s in range(lo, hi + 1):
            if s not in seeds:
                seeds.append(s)
        if len(seeds) > MAX_SEEDS:
            raise ValueError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
    return seeds


def run_seeds(fn: Callable[[int], dict], seeds: list[int], jobs: int = 1,
              progress: Callable[..., None] | None = None) -> list[dict]:
    """``fn(seed)`` for every seed, results in the order of ``seeds``. ``fn`` must be a
    module-level function or a ``partial`` of one (it is sent to worker processes when
    ``jobs`` > 1)."""
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    if jobs == 1 or len(seeds) == 1:
        out = []
        for s in seeds:
            out.append(fn(s))
            if progress:
                progress()
        return out
    with ProcessPoolExecutor(max_workers=min(jobs, len(seeds))) as pool:
        futures = [pool.submit(fn, s) for s in seeds]
        out = []
        for f in futures:
            out.append(f.result())
            if progress:
                progress()
        return out


def default_jobs() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def _stats(values: list[float]) -> dict:
    return {"min": min(values), "mean": round(sum(values) / len(values), 4),
            "max": max(values)}


# -- soybean recognition (Tables 4 and 5) ---------------------------------------------------------

def _recognition_job(seed: int, passes: int, ai_model: str, engine: str = "python",
                     models: tuple[str, ...] | None = None, explain: bool = False) -> dict:
    from host.experiments import soybean as S
    r = S.recognition_experiment(seed=seed, passes=passes, ai_model=ai_model, engine=engine,
                                 explain=explain, **({"models": models} if models else {}))
    return {"seed": seed, "rates": r["rates"], "weeds_as_plants": r["weeds_as_plants"],
            "bars_missed": S.recognition_bars(r), "explain": r.get("explain", [])}


def diameter_window(plants: int = 160, tolerance: float | None = None) -> dict:
    """What the diameter condition's bars at 0.3 and 0.4 m/s leave for the expected 0.3 m/s
    rate (``p03_window`` for the diameter model, ``models`` for each of the three that use the
    condition, ``common`` for all three), when a stem seen over a travel w gives c >= 2 with probability w / (10 v) - 1 (a random
    phase between stem and 10 ms record; v in mm per ms): then P(0.4) = 0.75 P(0.3) - 0.25 for
    every stem in the linear range, so the bars P(0.3) >= p3 - tol and P(0.4) <= p4 + tol leave
    P(0.3) in [p3 - tol, (p4 + tol + 0.25) / 0.75], and ``plants`` plants scatter a rate near
    the window by the binomial standard deviation."""
    from host.experiments import soybean as S
    if tolerance is None:
        tolerance = S.RATE_TOLERANCE
    paper = {**S.PAPER_TABLE4, **S.PAPER_TABLE5}
    models = {}
    for model in ("diameter", "height+diameter", "paper-unoptimized"):
        lo = paper[model]["0.3"] - tolerance
        hi = (paper[model]["0.4"] + tolerance + 0.25) / 0.75
        models[model] = [round(lo, 4), round(hi, 4)]
    lo = max(w[0] for w in models.values())
    hi = min(w[1] for w in models.values())
    mid = (lo + hi) / 2
    return {"p03_window": models["diameter"],
            "window_width": round(models["diameter"][1] - models["diameter"][0], 4),
            "models": models, "common": [round(lo, 4), round(hi, 4)],
            "common_middle": round(mid, 4),
            "plants": plants,
            "binomial_sd": round(math.sqrt(mid * (1 - mid) / plants), 4)}


WINDOW = 16


def windows(per: list[dict], paper: dict, size: int = WINDOW) -> dict:
    """Every paper cell's mean over each run of ``size`` consecutive seeds (in the order run):
    the lowest and highest of those means and how many windows lie within the cell's bar.
    Empty with fewer seeds than ``size``."""
    from host.experiments import soybean as S
    if len(per) < size:
        return {}
    out: dict = {"size": size}
    for model, row in paper.items():
        if model not in per[0]["rates"]:
            continue
        for speed, want in row.items():
            vals = [p["rates"][model][speed] for p in per]
            means = [sum(vals[i:i + size]) / size for i in range(len(vals) - size + 1)]
            out.setdefault(model, {})[speed] = {
                "paper": want, "min": round(min(means), 4), "max": round(max(means), 4),
                "windows": len(means),
                "within_bar": sum(S.rate_within(m, want) for m in means)}
    return out


def recognition_sweep(seeds: list[int], passes: int = 20, jobs: int = 1,
                      progress: Callable[..., None] | None = None,
                      ai_model: str = "instant", engine: str = "python",
                      models: tuple[str, ...] | None = None, explain: bool = False) -> dict:
    """Tables 4-5 on every seed; ``explain``: every seed's explain records, in seed order,
    as ``explain``."""
    from host.experiments import soybean as S
    per = run_seeds(partial(_recognition_job, passes=passes, ai_model=ai_model, engine=engine,
                            models=models, explain=explain),
                    seeds, jobs, progress)
    paper = {**S.PAPER_TABLE4, **S.PAPER_TABLE5}
    cells: dict = {}
    weeds: dict = {}
    for model, row in per[0]["rates"].items():
        for speed in row:
            vals = [p["rates"][model][speed] for p in per]
            cell = {"paper": paper.get(model, {}).get(speed), **_stats(vals)}
            if cell["paper"] is not None:
                cell["seeds_within_bar"] = sum(S.rate_within(v, cell["paper"]) for v in vals)
            elif model == "adaptive":
                need = S.adaptive_bar(speed)
                if need is not None:
                    cell["bar"] = need
                    cell["seeds_within_bar"] = sum(v >= need for v in vals)
            cells.setdefault(model, {})[speed] = cell
            w = [p["weeds_as_plants"][model][speed] for p in per]
            weeds.setdefault(model, {})[speed] = _stats(w)
    return {"seeds": seeds, "passes": passes, "ai_model": ai_model, "cells": cells,
            "weeds_as_plants": weeds,
            "seeds_meeting_all_bars": sum(not p["bars_missed"] for p in per),
            "diameter_window": diameter_window(plants=8 * passes),
            "windows": windows(per, paper),
            "per_seed": [{"seed": p["seed"], "bars_missed": p["bars_missed"],
                          "rates": p["rates"], "weeds_as_plants": p["weeds_as_plants"]}
                         for p in per],
            **({"explain": [r for p in per for r in p["explain"]]} if explain else {})}


# -- soybean points (Table 3) ---------------------------------------------------------------------

def _points_job(seed: int, repeats: int, ai_model: str, engine: str = "python") -> dict:
    from host.experiments import soybean as S
    r = S.points_experiment(seed=seed, repeats=repeats, ai_model=ai_model, engine=engine)
    return {"seed": seed, "points": r["points"], "bars_missed": S.points_bars(r)}


def points_sweep(seeds: list[int], repeats: int = 3, jobs: int = 1,
                 progress: Callable[..., None] | None = None,
                 ai_model: str = "instant", engine: str = "python") -> dict:
    from host.experiments import soybean as S
    per = run_seeds(partial(_points_job, repeats=repeats, ai_model=ai_model, engine=engine),
                    seeds, jobs, progress)
    cells: dict = {}
    for speed, row in per[0]["points"].items():
        for d in row:
            means = [sum(p["points"][speed][d]) / len(p["points"][speed][d]) for p in per]
            paper = S.PAPER_TABLE3[speed][d]
            cells.setdefault(speed, {})[d] = {
                "paper": paper, **{k: round(v, 4) for k, v in _stats(means).items()},
                "seeds_within_bar": sum(S.points_within(m, paper) for m in means)}
    return {"seeds": seeds, "repeats": repeats, "ai_model": ai_model, "cells": cells,
            "seeds_meeting_all_bars": sum(not p["bars_missed"] for p in per),
            "per_seed": [{"seed": p["seed"], "bars_missed": p["bars_missed"]} for p in per]}


# -- boom tracking --------------------------------------------------------------------------------

def _boom_job(seed: int, passes: int, field_passes: int, engine: str = "python") -> dict:
    from host.experiments import boom as B
    r = B.tracking_experiment(seed=seed, passes=passes, field_passes=field_passes, engine=engine)
    return {"seed": seed, "layouts": r["layouts"], "field": r["field"],
            "improved_speed_sweep": r["improved_speed_sweep"],
            "bars_missed": B.tracking_bars(r)}


def boom_sweep(seeds: list[int], passes: int = 12, field_passes: int = 6, jobs: int = 1,
               progress: Callable[..., None] | None = None, engine: str = "python") -> dict:
    per = run_seeds(partial(_boom_job, passes=passes, field_passes=field_passes, engine=engine),
                    seeds, jobs, progress)
    keys = ("mean_abs_cm", "within_15cm")

    def across(key: str) -> dict:
        """{A: {B: {k: stats}}} of the two-level table ``key`` of every seed's result."""
        return {a: {b: {k: _stats([p[key][a][b][k] for p in per]) for k in keys} for b in row}
                for a, row in per[0][key].items()}
    field = [{"navigation": row["navigation"], "speed_m_s": row["speed_m_s"],
              "controller": row["controller"],
              **{k: _stats([p["field"][i][k] for p in per]) for k in keys}}
             for i, row in enumerate(per[0]["field"])]
    layouts, sweep = across("layouts"), across("improved_speed_sweep")
    return {"seeds": seeds, "passes": passes, "field_passes": field_passes,
            "layouts": layouts, "field": field, "improved_speed_sweep": sweep,
            "seeds_meeting_all_bars": sum(not p["bars_missed"] for p in per),
            "per_seed": [{"seed": p["seed"], "bars_missed": p["bars_missed"]} for p in per]}


# -- spray deposition -----------------------------------------------------------------------------

def _spray_job(seed: int, passes: int) -> dict:
    from host.experiments import spray as P
    r = P.spray_experiment(seed=seed, passes=passes)
    row = r["table4"]["row"]
    on = (row["B"] + row["D"]) / 2
    return {"seed": seed, "table4": r["table4"], "saving": r["saving"],
            "rows_above": {c: round(on / row[c] - 1.0, 4) for c in ("A", "C", "E")},
            "by_controller": r["by_controller"], "gap_inter_row": r["gap_inter_row"],
            "bars_missed": P.spray_bars(r)}


def spray_sweep(seeds: list[int], passes: int = 12, jobs: int = 1,
                progress: Callable[..., None] | None = None) -> dict:
    """The spray deposition test once per seed: the savings, the rows' excess over the
    inter-row columns, every controller cell and the controllers' gap across the seeds."""
    per = run_seeds(partial(_spray_job, passes=passes), seeds, jobs, progress)
    keys = ("saving_overall", "saving_inter_row", "on_band")
    by = {ctl: {v: {lay: {k: _stats([p["by_controller"][ctl][v][lay][k] for p in per])
                          for k in keys} for lay in cells}
                for v, cells in speeds.items()}
          for ctl, speeds in per[0]["by_controller"].items()}
    return {"seeds": seeds, "passes": passes,
            "saving": {k: _stats([p["saving"][k] for p in per]) for k in ("overall",
                                                                         "inter_row")},
            "rows_above": {c: _stats([p["rows_above"][c] for p in per]) for c in "ACE"},
            "full_spread": _stats([max(abs(v / (sum(p["table4"]["full"].values()) / 5) - 1)
                                       for v in p["table4"]["full"].values()) for p in per]),
            "gap_inter_row": {v: _stats([p["gap_inter_row"][v] for p in per])
                              for v in per[0]["gap_inter_row"]},
            "by_controller": by,
            "seeds_meeting_all_bars": sum(not p["bars_missed"] for p in per),
            "per_seed": [{"seed": p["seed"], "saving": p["saving"],
                          "rows_above": p["rows_above"], "gap_inter_row": p["gap_inter_row"],
                          "bars_missed": p["bars_missed"]} for p in per]}
