"""Soybean experiments on the simulated bench: Table 3 (points per object) and Tables 4-5
(recognition rates), each pass a full run of the PLC program in virtual time.

Protocol (sec. 3.1-3.3): Table 3 passes one rod of 3, 5, 8 or 10 mm at 0.2-0.5 m/s, three
repeats, and counts the records of the lower sensor. Tables 4-5 pick 8 of 30 plants and pass them
20 times at each speed (160 plants a speed); a plant counts when it passed the weeding mechanism
with the comb open (the paper counted the plants that passed). The same passes (same seeds) are
run for every model. Weeds are judged on separate passes with weeds in the gaps.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from host.runtime import Runtime, VirtualClock
from plc.soybean_params import MODEL_CODES, MODELS, SoybeanParams
from host.st.engine import make_program
from plc.soybean_program import SoybeanProgram
from sim.conveyor import TachoEncoder
from sim.plants import (PlantStats, WeedStats, draw_plant_population, draw_plants, lay_out_row,
                        rod)
from sim.soybean_bench import Outcome, SoybeanBench

__all__ = ["run_pass", "points_experiment", "points_bars", "recognition_experiment",
           "recognition_bars", "rate_within", "points_within", "adaptive_bar", "RATE_TOLERANCE",
           "POINTS_TOLERANCE", "PAPER_TABLE3", "PAPER_TABLE4", "PAPER_TABLE5", "DEFAULT_SEED",
           "DetectionTap", "check_repeats", "MAX_REPEATS"]

DEFAULT_SEED = 20231101

# the paper's numbers, for the side-by-side tables
PAPER_TABLE3 = {"0.2": {"3": 2, "5": 3, "8": 4, "10": 5}, "0.3": {"3": 1, "5": 2, "8": 3, "10": 4},
                "0.4": {"3": 1, "5": 2, "8": 2, "10": 3}, "0.5": {"3": 1, "5": 1, "8": 2, "10": 2}}
PAPER_TABLE4 = {"height": {"0.1": 1.0, "0.2": 1.0, "0.3": 1.0, "0.4": 0.925},
                "diameter": {"0.1": 1.0, "0.2": 0.975, "0.3": 0.875, "0.4": 0.1875},
                "height+diameter": {"0.1": 1.0, "0.2": 0.9875, "0.3": 0.875, "0.4": 0.20}}
PAPER_TABLE5 = {"paper-unoptimized": {"0.2": 1.0, "0.3": 0.8875, "0.4": 0.225},
                "paper-optimized": {"0.2": 1.0, "0.3": 0.9875, "0.4": 0.9375}}

PAPER_SPEEDS = (0.1, 0.2, 0.3, 0.4, 0.5)
ADAPTIVE_SPEEDS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)


class DetectionTap:
    """A driver that, after each scan, hands every new plant decision of the program to the
    bench (so that the bench can tell which object it fell on) and keeps the lower sensor's
    finished runs (record values c) when ``keep_runs``; ``on_scan(now_ms, program)`` is called
    after each scan (progress bars, live counts)."""

    name = "detection-tap"

    def __init__(self, program: SoybeanProgram, bench: SoybeanBench, on_scan=None,
                 keep_runs: bool = True) -> None:
        self.program = program
        self.bench = bench
        self.on_scan = on_scan
        self.keep_runs = keep_runs
        self.seen = 0
        self.withdrawn = 0
        self.retracted = 0
        self.lower_runs: list[tuple[int, int]] = []   # (run_c, centre count)

    def open(self, image) -> None:
        pass

    def read_inputs(self, image, now_ms) -> None:
        pass

    def write_outputs(self, image, now_ms) -> None:
        c = self.program.classifier
        hc = image.HC[0]
        while self.seen < c.plants:
            self.seen += 1
            self.bench.record_detection(c.recent_pos[self.seen & 7], hc, now_ms)
        # a withdrawn plant is forgotten only when its window was cancelled: a withdrawal that
        # came after the window opened leaves the comb opening for it (it was taken for a
        # plant: the bench keeps it among the withdrawn-late detections)
        s = self.program.scheduler
        cancelled = []
        while self.withdrawn < s.cancelled:
            self.withdrawn += 1
            cancelled.append(s.cancel_id[self.withdrawn & 3])
            self.bench.withdraw_detection(cancelled[-1], hc, now_ms)
        while self.retracted < c.retracted:
            self.retracted += 1
            pos = c.retract_pos[self.retracted & 3]
            if pos in cancelled:
                cancelled.remove(pos)
            else:
                self.bench.withdraw_detection(pos, hc, now_ms, late=True)
        lo = self.program.lower
        if self.keep_runs and lo.done:
            self.lower_runs.append((lo.run_c, lo.run_first))
        if self.on_scan is not None:
            self.on_scan(now_ms, self.program)

    def close(self) -> None:
        pass


def _speed_key(v: float) -> str:
    return f"{v:g}"


def run_pass(objects, speed_m_s: float, model: str, seed: int,
             params: dict | None = None, fault: Callable | None = None,
             attach: Callable | None = None, origin: int | None = None,
             ai_model: str = "instant", engine: str = "python"
             ) -> tuple[list[Outcome], SoybeanBench, SoybeanProgram, DetectionTap]:
    """One pass of ``objects`` at ``speed_m_s`` with the program running ``model``; the EM AE04
    converts as ``ai_model`` says (sim.ranging.AI_MODELS).

    The encoder origin is drawn from the seed (anywhere in the 32-bit range) unless given, so
    nothing may depend on it. ``fault(bench, now_ms)`` may break a sensor during the run;
    ``attach(program, drivers)`` may add drivers (traces, logs)."""
    rng = np.random.default_rng(seed)
    drawn = int(rng.integers(-2**31, 2**31))
    origin = drawn if origin is None else origin
    bench = SoybeanBench(objects, speed_m_s, rng, encoder=TachoEncoder(origin=origin),
                         ai_model=ai_model)
    p = SoybeanParams(model=MODEL_CODES[model], **(params or {}))
    program = make_program(SoybeanProgram(p), engine)
    tap = DetectionTap(program, bench)
    drivers = [bench, tap]
    if fault is not None:
        class _Fault:
            name = "fault-injector"

            def read_inputs(self, image, now_ms):
                fault(bench, now_ms)

            def write_outputs(self, image, now_ms):
                pass

            def open(self, image):
                pass

            def close(self):
                pass
        drivers.insert(0, _Fault())
    if attach is not None:
        attach(program, drivers)
    rt = Runtime(program, drivers, clock=VirtualClock(), keep_samples=False)
    rt.run(duration_ms=bench.end_ms())
    return bench.outcomes(), bench, program, tap


# -- Table 3 ---------------------------------------------------------------------------------------

MAX_REPEATS = 100   # soybean-points: passes of each rod at each speed


def check_repeats(repeats: int) -> None:
    """soybean-points' passes of each rod at each speed: a ValueError naming --repeats and its
    range outside 1..MAX_REPEATS (the command's check before a sweep starts its workers)."""
    if not 1 <= repeats <= MAX_REPEATS:
        raise ValueError(f"--repeats must be in 1..{MAX_REPEATS}, got {repeats}")


def points_experiment(seed: int = DEFAULT_SEED, repeats: int = 3,
                      speeds=(0.2, 0.3, 0.4, 0.5), diameters=(3, 5, 8, 10),
                      progress: Callable[[], None] | None = None,
                      ai_model: str = "instant", engine: str = "python") -> dict:
    check_repeats(repeats)
    ss = np.random.SeedSequence(seed)
    out: dict = {}
    for v in speeds:
        row: dict = {}
        for d in diameters:
            counts = []
            for r in range(repeats):
                child = ss.spawn(1)[0]
                s = int(child.generate_state(1)[0])
                x = 150.0 + float(np.random.default_rng(s).uniform(0.0, 10.0))
                _, bench, program, tap = run_pass([rod(float(d), x)], v, "paper-optimized", s,
                                                  ai_model=ai_model, engine=engine)
                counts.append(max((c for c, _ in tap.lower_runs), default=0))
                if progress:
                    progress()
            row[str(d)] = counts
        out[_speed_key(v)] = row
    return {"points": out}


# -- the bars ------------------------------------------------------------------------------

RATE_TOLERANCE = 0.15    # Tables 4 and 5: each paper cell within +-15 percentage points
POINTS_TOLERANCE = 1.0   # Table 3: each cell's mean count within +-1 of the compare row


def rate_within(ours: float, paper: float, tolerance: float = RATE_TOLERANCE) -> bool:
    """A Table 4/5 rate meets its paper cell (the one test recognition_bars and the seed sweep
    share)."""
    return not abs(ours - paper) > tolerance


def points_within(mean: float, paper: float, tolerance: float = POINTS_TOLERANCE) -> bool:
    """A Table 3 mean count meets the paper's compare row."""
    return not abs(mean - paper) > tolerance + 1e-9


def adaptive_bar(speed: str) -> float | None:
    """The adaptive model's lowest rate at ``speed``: 99 % to 0.5 m/s, 97 % to 0.8 m/s, none
    above."""
    v = float(speed)
    return 0.99 if v <= 0.5 else (0.97 if v <= 0.8 else None)


def points_bars(result: dict, tolerance: float = POINTS_TOLERANCE) -> list[str]:
    """Every Table 3 cell whose mean count is more than ``tolerance`` from the paper's compare
    row. Empty when all hold."""
    fails = []
    for speed, row in PAPER_TABLE3.items():
        for d, paper in row.items():
            counts = result["points"].get(speed, {}).get(d)
            if not counts:
                fails.append(f"{d} mm at {speed} m/s: not measured")
                continue
            mean = sum(counts) / len(counts)
            if not points_within(mean, paper, tolerance):
                fails.append(f"{d} mm at {speed} m/s: {mean:.2f} points vs paper {paper}")
    return fails


# -- Tables 4 and 5 --------------------------------------------------------------------------------

def recognition_experiment(seed: int = DEFAULT_SEED, passes: int = 20, n_plants: int = 8,
                           models=MODELS, paper_speeds=PAPER_SPEEDS,
                           adaptive_speeds=ADAPTIVE_SPEEDS,
                           plant_stats: PlantStats = PlantStats(),
                           weed_stats: WeedStats = WeedStats(),
                           progress: Callable[[], None] | None = None,
                           ai_model: str = "instant", engine: str = "python",
                           explain: bool = False, trace: bool = False) -> dict:
    """Recognition rate of every model at its speeds, and the share of weeds taken for plants.

    The 8 plants are drawn once from a population of 30; each pass lays them out anew (planting
    error) and has its own sensor and scan phases. Pass k uses the same layout and seed for every
    model and speed. ``explain``: the result's ``explain`` lists a record for every plant lost
    and every weed taken for a plant (host.experiments.explain), with ``trace`` the sensors'
    distances and the comb around each."""
    root = np.random.SeedSequence(seed)
    pop_seq, pass_seq, weed_seq = root.spawn(3)
    pop_rng = np.random.default_rng(pop_seq)
    plants = draw_plants(pop_rng, draw_plant_population(pop_rng, 30, plant_stats), n_plants)
    pass_seeds = [int(s.generate_state(1)[0]) for s in pass_seq.spawn(passes)]
    weed_seeds = [int(s.generate_state(1)[0]) for s in weed_seq.spawn(passes)]
    layouts = [lay_out_row(np.random.default_rng(s), plants, plant_stats=plant_stats)
               for s in pass_seeds]
    weedy = [lay_out_row(np.random.default_rng(s), plants, plant_stats=plant_stats,
                         weed_stats=weed_stats) for s in weed_seeds]
    rates: dict = {}
    rates_weeds: dict = {}
    recognised: dict = {}
    weeds_as_plants: dict = {}
    weeds_weeded: dict = {}
    records: list[dict] = []

    def one(objects, v, model, pass_seed, k, row):
        if not explain:
            outs, *_ = run_pass(objects, v, model, pass_seed, ai_model=ai_model, engine=engine)
            return outs
        from host.experiments.explain import explained_pass
        outs, recs = explained_pass(objects, v, model, pass_seed, {"seed": seed, "pass": k,
                                                                   "row": row},
                                    ai_model=ai_model, engine=engine, trace=trace)
        records.extend(recs)
        return outs
    for model in models:
        speeds = adaptive_speeds if model == "adaptive" else paper_speeds
        for v in speeds:
            key = _speed_key(v)
            safe = seen = 0
            rec = 0
            for k in range(passes):
                outs = one(layouts[k], v, model, pass_seeds[k], k, "plants")
                for o in outs:
                    seen += 1
                    safe += o.safe
                    rec += o.recognised
                if progress:
                    progress()
            w_total = w_taken = w_weeded = p_total = p_safe = 0
            for k in range(passes):
                outs = one(weedy[k], v, model, weed_seeds[k], k, "weeds")
                for o in outs:
                    if o.kind == "weed":
                        w_total += 1
                        w_taken += o.recognised
                        w_weeded += o.weeded
                    else:
                        p_total += 1
                        p_safe += o.safe
                if progress:
                    progress()
            rates.setdefault(model, {})[key] = round(safe / seen, 4)
            recognised.setdefault(model, {})[key] = round(rec / seen, 4)
            rates_weeds.setdefault(model, {})[key] = round(p_safe / max(p_total, 1), 4)
            weeds_as_plants.setdefault(model, {})[key] = round(w_taken / max(w_total, 1), 4)
            weeds_weeded.setdefault(model, {})[key] = round(w_weeded / max(w_total, 1), 4)
    extra = {"explain": records} if explain else {}
    return {"rates": rates, "weeds_as_plants": weeds_as_plants, **extra,
            "recognised": recognised, "rates_with_weeds": rates_weeds,
            "weeds_weeded": weeds_weeded,
            "plants": [{"ident": p.ident, "d_lower_mm": round(p.d_lower_mm, 2),
                        "d_upper_mm": round(p.d_upper_mm, 2), "height_mm": round(p.height_mm, 1),
                        "low_leaf": bool(p.leaves)} for p in plants],
            "passes": passes, "seed": seed, "ai_model": ai_model}


def total_passes(passes: int = 20, models=MODELS) -> int:
    n = 0
    for m in models:
        n += len(ADAPTIVE_SPEEDS if m == "adaptive" else PAPER_SPEEDS) * passes * 2
    return n


def recognition_bars(result: dict, tolerance: float = RATE_TOLERANCE) -> list[str]:
    """Every way ``result`` (of recognition_experiment) misses the bars: each paper cell within
    ``tolerance``, the paper's ordering (diameter collapses at 0.4 m/s, the optimized model stays
    above 90 % there), adaptive >= 99 % at 0.2-0.5 m/s and >= 97 % at 0.6-0.8 m/s, and at most
    3 % of weeds taken for plants by adaptive at every speed up to 0.8 m/s (none at 1 m/s,
    beyond the servo). Empty when all hold."""
    fails = []
    rates = result["rates"]
    for table in (PAPER_TABLE4, PAPER_TABLE5):
        for model, row in table.items():
            if model not in rates:
                continue        # not run (--models)
            for speed, paper in row.items():
                ours = rates[model].get(speed)
                if ours is None:
                    fails.append(f"{model} at {speed} m/s: not measured")
                elif not rate_within(ours, paper, tolerance):
                    fails.append(f"{model} at {speed} m/s: {ours:.4f} vs paper {paper:.4f}")
    r = rates
    if "diameter" in r and not (r["diameter"]["0.4"] < 0.4 and
                                r["diameter"]["0.3"] - r["diameter"]["0.4"] > 0.25):
        fails.append("diameter does not collapse at 0.4 m/s (below 40 %, 25 points under 0.3)")
    if "paper-optimized" in r and not r["paper-optimized"]["0.4"] > 0.9:
        fails.append(f"paper-optimized at 0.4 m/s is {r['paper-optimized']['0.4']} (<= 0.90)")
    if "paper-optimized" in r and "paper-unoptimized" in r and not (
            r["paper-optimized"]["0.4"] > r["paper-unoptimized"]["0.4"]):
        fails.append("paper-optimized is not above paper-unoptimized at 0.4 m/s")
    if "adaptive" in r:
        for speed, rate in r["adaptive"].items():
            need = adaptive_bar(speed)
            if need is not None and rate < need:
                fails.append(f"adaptive at {speed} m/s: {rate:.4f} < {need}")
        for speed, share in result["weeds_as_plants"]["adaptive"].items():
            if float(speed) <= 0.8 and share > 0.03:
                fails.append(f"adaptive takes {share:.4f} of weeds for plants at {speed} m/s")
    return fails
