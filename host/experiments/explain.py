"""``--explain``: why a plant was lost or a weed was taken for a plant, one record each.

During a pass an :class:`ExplainTap` keeps every record the program ran its record counters on
(HC0, AIW16, AIW18: one per scan for the paper's models, one per timed interrupt for the
adaptive model) and every decision of the classifier (its decision word ``dec_why`` with the
WHY_* bits, the position it placed the object at, c and the run widths). After the pass
:func:`explain_pass` takes each plant that did not pass the comb safely and each weed that a
plant decision fell on, and reports

* the object: kind, id, position, stem diameters at both beams, height, lean, leaves in a beam;
* the runs of both sensors around it (c, where they began and ended, their width, the nearest
  distance), found by the program's own :class:`~plc.soybean.RecordCounter` run again over the
  records the program saw (the same FB on the same inputs: the same runs);
* the classifier's decisions on it, each condition held or failed;
* a verdict: not seen by a beam, rejected (which of the model's conditions failed), recognised
  but the comb was not fully open (late, early, or the decision withdrawn), or for a weed the
  decision that opened the comb for it and what held;
* with ``trace`` the two sensors' distances and the comb opening around it, for the plots;
* for a weed, in :func:`explained_pass` (the experiments, which can replay a pass), what a right
  decision would have changed: the comb where it would have passed in the same pass without
  it (``comb_without_it``, ``spared_anyway``) and the nearest plant (``nearest_plant_mm``).

Nothing here decides anything: every condition is the PLC's own decision word.
"""

from __future__ import annotations

from collections import Counter

from plc.soybean import DEC_RING, WHY_BITS, RecordCounter
from plc.soybean_program import record_mm, record_ok
from sim.plants import LOWER_BEAM_MM, UPPER_BEAM_MM

__all__ = ["ExplainTap", "explain_pass", "explained_pass", "summarise", "REQUIRED", "conditions",
           "add_arguments", "finish", "print_records"]

#: the conditions each model needs (names of WHY_BITS; "-leaf" etc.: must not hold)
REQUIRED = {
    "height": ("height",),
    "diameter": ("diameter",),
    "height+diameter": ("height", "diameter"),
    "paper-unoptimized": ("height", "spacing", "diameter"),
    "paper-optimized": ("height", "spacing", "-leaf"),
    "adaptive": ("height", "-thin", "-upper_thin", "spacing"),
}
#: how far around an object its runs and decisions are looked for (mm beyond its stem)
NEAR_MM = 15.0
#: the trace kept around an object for its plot (mm either side)
WINDOW_MM = 60.0


def conditions(why: int) -> dict:
    """A decision word as {name: bool} for every WHY bit."""
    return {name: bool(why & bit) for bit, name in WHY_BITS}


class ExplainTap:
    """A driver that keeps the records and decisions of one pass (put it after the bench)."""

    name = "explain-tap"

    def __init__(self, program, bench) -> None:
        self.program = program
        self.bench = bench
        self.records: list[tuple[float, int, int, int]] = []   # (t_ms, hc, raw_lo, raw_up)
        self.decisions: list[dict] = []
        self._seen = 0

    def open(self, image) -> None:
        pass

    def read_interrupt_inputs(self, image, t_ms: int) -> None:
        if self.program.interrupt_period_ms:
            self.records.append((t_ms, image.HC[0], image.AIW[8], image.AIW[9]))

    def read_inputs(self, image, now_ms: int) -> None:
        if not self.program.interrupt_period_ms:
            self.records.append((now_ms, image.HC[0], image.AIW[8], image.AIW[9]))

    def write_interrupt_outputs(self, image, t_ms: int) -> None:
        """The adaptive model decides in INT0: its decisions at the interrupt's time."""
        self.write_outputs(image, t_ms)

    def write_outputs(self, image, now_ms: int) -> None:
        c = self.program.classifier
        hc = image.HC[0]
        while self._seen < c.objects:
            self._seen += 1
            k = self._seen % DEC_RING
            why = c.dec_why[k]
            self.decisions.append({
                "at_mm": round(self.bench.belt_mm_of_count(c.dec_pos[k], hc, now_ms), 2),
                "decided_ms": now_ms, "why": why, "c": c.dec_c[k],
                "width_mm": round(c.dec_width[k] / self.program.counts_per_mm, 2),
                "upper_width_mm": (None if c.dec_up_width[k] < 0 else
                                   round(c.dec_up_width[k] / self.program.counts_per_mm, 2)),
                "conditions": conditions(why)})

    def close(self) -> None:
        pass

    # -- after the pass -------------------------------------------------------------------------
    def runs(self) -> tuple[list[dict], list[dict]]:
        """The finished runs of both sensors, from the program's own record counter run over
        the records it saw, positions in belt mm."""
        p = self.program
        out: tuple[list[dict], list[dict]] = ([], [])
        if not self.records:
            return out
        t_end, hc_end = self.records[-1][0], self.records[-1][1]
        for which, col in ((0, 2), (1, 3)):
            rc = RecordCounter(p.lower.d_min, p.lower.d_max, p.lower.n, p.lower.settle)
            for rec in self.records:
                raw = rec[col]
                rc(record_mm(raw, p.slope, p.intercept), record_ok(raw, p.wire_break_raw),
                   rec[1])
                if rc.done:
                    out[which].append(self._run(rc, hc_end, t_end))
        return out

    def _run(self, rc: RecordCounter, hc_end: int, t_end: float) -> dict:
        first = self.bench.belt_mm_of_count(rc.run_first, hc_end, t_end)
        last = self.bench.belt_mm_of_count(rc.run_last, hc_end, t_end)
        return {"c": rc.run_c, "from_mm": round(first, 2), "to_mm": round(last, 2),
                "width_mm": round(last - first, 2),
                "d_mm": round(rc.run_d_mm, 2) if rc.run_d_ok else None}

    def distance_trace(self, x0: float, x1: float) -> dict:
        """Both sensors' distances (mm; None out of range) at belt positions x0..x1."""
        p = self.program
        if not self.records:
            return {"x_mm": [], "lower_mm": [], "upper_mm": []}
        t_end, hc_end = self.records[-1][0], self.records[-1][1]
        xs, lo, up = [], [], []
        for t, hc, raw_lo, raw_up in self.records:
            x = self.bench.belt_mm_of_count(hc, hc_end, t_end)
            if x0 <= x <= x1:
                xs.append(round(x, 2))
                for raw, dst in ((raw_lo, lo), (raw_up, up)):
                    d = record_mm(raw, p.slope, p.intercept)
                    ok = record_ok(raw, p.wire_break_raw) and p.lower.d_min <= d <= p.lower.d_max
                    dst.append(round(d, 2) if ok else None)
        return {"x_mm": xs, "lower_mm": lo, "upper_mm": up}


def _near(runs: list[dict], lo: float, hi: float) -> list[dict]:
    return [r for r in runs if r["to_mm"] >= lo - NEAR_MM and r["from_mm"] <= hi + NEAR_MM]


def _stem(o) -> dict:
    return {"kind": o.kind, "id": o.ident, "x_mm": round(o.x_mm, 2),
            "lateral_mm": round(o.lateral_mm, 2), "height_mm": round(o.height_mm, 1),
            "d_lower_mm": round(o.diameter_at(LOWER_BEAM_MM), 2),
            "d_upper_mm": round(o.diameter_at(UPPER_BEAM_MM), 2),
            "lower_centre_mm": round(o.centre_at(LOWER_BEAM_MM), 2),
            "upper_centre_mm": round(o.centre_at(UPPER_BEAM_MM), 2),
            "leaves": [{"from_mm": round(o.x_mm + lf.x_lo_mm, 2),
                        "to_mm": round(o.x_mm + lf.x_hi_mm, 2),
                        "height_mm": [round(lf.h_lo_mm, 1), round(lf.h_hi_mm, 1)],
                        "in_lower_beam": lf.h_lo_mm <= LOWER_BEAM_MM <= lf.h_hi_mm,
                        "in_upper_beam": lf.h_lo_mm <= UPPER_BEAM_MM <= lf.h_hi_mm}
                       for lf in o.leaves]}


def _failed(model: str, cond: dict) -> list[str]:
    """The conditions of ``model`` that the decision word says failed."""
    out = []
    for need in REQUIRED[model]:
        if need.startswith("-"):
            if cond[need[1:]]:
                out.append(need[1:])
        elif not cond[need]:
            if need == "spacing" and model == "adaptive" and (cond["too_close"] or
                                                              cond["off_grid"]):
                out.append("too_close" if cond["too_close"] else "off_grid")
                if cond["thinner"]:
                    out.append("thinner")
                if cond["borrowed"]:
                    out.append("borrowed")
            else:
                out.append(need)
    return out


def _verdict(kind: str, model: str, outcome, decisions: list[dict], lower: list[dict],
             upper: list[dict], withdrawn: bool) -> tuple[str, list[str]]:
    plants = [d for d in decisions if d["conditions"]["plant"]]
    if kind == "weed":
        d = min(plants, key=lambda d: abs(d["at_mm"] - outcome.x_mm)) if plants else None
        if d is None:
            return "taken for a plant by a decision placed off it", []
        held = [n for n, v in d["conditions"].items() if v and n != "plant"]
        if withdrawn:
            return ("taken for a plant (" + ", ".join(held) + "), withdrawn by a later "
                    "decision after its comb window had opened", ["withdrawn_late"])
        return "taken for a plant: " + ", ".join(held), []
    if not lower:
        return "not seen by the lower beam", ["lower_beam"]
    if not plants:
        if not decisions:
            return "no decision on it (its runs were judged with another object)", ["merged"]
        parts, failed = [], []
        for d in decisions:
            f = _failed(model, d["conditions"])
            if not upper:
                f = ["height (no upper run)" if x == "height" else x for x in f]
            failed += [x for x in f if x not in failed]
            parts.append(f"{', '.join(f) or 'nothing failed'}"
                         + (f" (c={d['c']} at {d['at_mm']:.1f} mm)" if len(decisions) > 1
                            else ""))
        return "rejected: " + "; ".join(parts), failed
    if withdrawn:
        return "recognised, then withdrawn by a later decision", ["withdrawn"]
    if not outcome.recognised:
        return "a plant decision placed too far from the stem", ["placement"]
    return (f"recognised, but the comb was only {outcome.min_opening:.2f} open while the stem "
            f"was in the comb zone", ["comb_timing"])


def explain_pass(outcomes, bench, tap: ExplainTap, meta: dict, trace: bool = False
                 ) -> list[dict]:
    """One record for every lost plant and every weed taken for a plant of a pass."""
    bad = [o for o in outcomes if (o.kind == "plant" and not o.safe) or
           (o.kind == "weed" and o.recognised)]
    if not bad:
        return []
    lower_runs, upper_runs = tap.runs()
    by_id = {o.ident: o for o in bench.objects}
    withdrawn_mm = set()
    # a decision with the retract bit withdrew the plant placed before it
    plants_seq = [d for d in tap.decisions if d["conditions"]["plant"]]
    for i, d in enumerate(plants_seq):
        if d["conditions"]["retract"] and i > 0:
            withdrawn_mm.add(plants_seq[i - 1]["at_mm"])
    out = []
    model = meta["model"]
    for oc in bad:
        o = by_id[oc.ident]
        stem = _stem(o)
        r = o.diameter_at(LOWER_BEAM_MM) / 2
        lo_x, hi_x = o.centre_at(LOWER_BEAM_MM) - r, o.centre_at(LOWER_BEAM_MM) + r
        for lf in o.leaves:
            if lf.h_lo_mm <= LOWER_BEAM_MM <= lf.h_hi_mm:
                lo_x, hi_x = min(lo_x, o.x_mm + lf.x_lo_mm), max(hi_x, o.x_mm + lf.x_hi_mm)
        ru = o.diameter_at(UPPER_BEAM_MM) / 2
        near_lower = _near(lower_runs, lo_x, hi_x)
        near_upper = _near(upper_runs, o.centre_at(UPPER_BEAM_MM) - ru,
                           o.centre_at(UPPER_BEAM_MM) + ru)
        decisions = [d for d in tap.decisions
                     if lo_x - NEAR_MM <= d["at_mm"] <= hi_x + NEAR_MM]
        withdrawn = any(d["conditions"]["plant"] and d["at_mm"] in withdrawn_mm
                        for d in decisions)
        verdict, failed = _verdict(o.kind, model, oc, decisions, near_lower, near_upper,
                                   withdrawn)
        rec = {**meta, "outcome": "lost" if o.kind == "plant" else "weed_as_plant",
               "object": stem, "min_opening": round(oc.min_opening, 3),
               "lower_runs": near_lower, "upper_runs": near_upper,
               "decisions": [dict(d) for d in decisions],
               "failed": failed, "verdict": verdict}
        if trace:
            x0, x1 = lo_x - WINDOW_MM, hi_x + WINDOW_MM
            tr = tap.distance_trace(x0, x1)
            spec = bench.comb.spec
            conv = bench.conveyor
            # the comb as the object sees it: its opening when belt position x is at the comb
            tr["comb_open"] = [round(bench.comb.position(
                conv.time_at_travel(x + spec.sensor_to_comb_mm)), 3) for x in tr["x_mm"]]
            tr["zone_mm"] = spec.zone_half_mm
            rec["trace"] = tr
        out.append(rec)
    return out


def explained_pass(objects, speed_m_s: float, model: str, seed: int, meta: dict | None = None,
                   ai_model: str = "instant", engine: str = "python", trace: bool = False,
                   params: dict | None = None) -> tuple[list, list[dict]]:
    """:func:`host.experiments.soybean.run_pass` with an :class:`ExplainTap`: the outcomes and
    the explain records of the pass (``meta`` goes into every record, with the speed, model
    and module)."""
    from host.experiments.soybean import _speed_key, run_pass
    taps: list[ExplainTap] = []

    def attach(program, drivers):
        taps.append(ExplainTap(program, drivers[0]))
        drivers.insert(1, taps[0])
    outs, bench, *_ = run_pass(objects, speed_m_s, model, seed, params=params,
                               ai_model=ai_model, engine=engine, attach=attach)
    info = {"seed": seed, "pass": 0, "row": "plants", **(meta or {}),
            "speed": _speed_key(speed_m_s), "model": model, "ai": ai_model}
    recs = explain_pass(outs, bench, taps[0], info, trace=trace)
    for rec in recs:
        if rec["outcome"] == "weed_as_plant":
            rec.update(_without(objects, rec["object"]["id"], speed_m_s, model, seed, params,
                                ai_model, engine))
    return outs, recs


def _without(objects, ident: int, speed_m_s, model, seed, params, ai_model, engine) -> dict:
    """What a right decision on weed ``ident`` would have changed: the same pass (same seed,
    sensor noise and encoder) again without that weed, and the comb's opening when the weed
    would have reached the comb line. Above half open the comb stands open there for the
    plants around it anyway (at speed it must open early for a plant right behind): the weed
    is spared whatever the classifier decides on it (``spared_anyway``); at most half open a
    right decision would have weeded it. ``nearest_plant_mm``: the nearest plant's stem, belt
    mm after the weed's (negative: before it)."""
    from host.experiments.soybean import run_pass
    weed = next(o for o in objects if o.ident == ident)
    rest = [o for o in objects if o.ident != ident]
    _, bench, *_ = run_pass(rest, speed_m_s, model, seed, params=params, ai_model=ai_model,
                            engine=engine)
    spec, conv = bench.comb.spec, bench.conveyor
    opening = bench.comb.position(conv.time_at_travel(weed.x_mm + spec.sensor_to_comb_mm))
    plants = [o.x_mm - weed.x_mm for o in objects if o.kind == "plant"]
    return {"comb_without_it": round(opening, 3), "spared_anyway": opening > 0.5,
            "nearest_plant_mm": round(min(plants, key=abs), 1) if plants else None}


def summarise(records: list[dict]) -> dict:
    """What the records have in common: counts by model, speed and cause."""
    lost = [r for r in records if r["outcome"] == "lost"]
    weeds = [r for r in records if r["outcome"] == "weed_as_plant"]
    causes = Counter((r["model"], r["speed"], c) for r in lost for c in (r["failed"] or ["?"]))
    weed_causes = Counter((r["model"], r["speed"], r["verdict"]) for r in weeds)
    spared = Counter((r["model"], r["speed"]) for r in weeds if r.get("spared_anyway"))
    return {"lost": len(lost), "weeds_as_plants": len(weeds),
            # of those weeds, the ones the comb would have spared had they been rejected (it
            # stood open there for a plant beside them, ``spared_anyway``)
            "weeds_spared_anyway": [{"model": m, "speed": s, "count": n}
                                    for (m, s), n in sorted(spared.items())],
            "lost_by_cause": [{"model": m, "speed": s, "cause": c, "count": n}
                              for (m, s, c), n in sorted(causes.items())],
            "weeds_by_decision": [{"model": m, "speed": s, "decision": v, "count": n}
                                  for (m, s, v), n in sorted(weed_causes.items())]}


# -- the command line -----------------------------------------------------------------------------

def add_arguments(parser) -> None:
    parser.add_argument("--explain", action="store_true",
                        help="soybean-recognition, run: one record for every plant lost and "
                             "every weed taken for a plant (why), in the JSON as 'explain'; "
                             "with --plots DIR a plot of each")


def finish(res: dict, plots_dir: str | None) -> list[str]:
    """Write the records' plots (when asked), drop their traces from ``res`` and add the
    summary; returns the plots written."""
    records = res.get("explain", [])
    paths: list[str] = []
    if plots_dir:
        from host.experiments.explain_plots import write_plots
        from host.plots_index import figures
        # (a figure that cannot be written is said after the records, not their end)
        paths = figures(None, res, lambda: write_plots(records, plots_dir),
                        key="explain_plots")
    for r in records:
        r.pop("trace", None)
    res["explain_summary"] = summarise(records)
    return paths


def print_records(res: dict) -> None:
    """The records as a table, then what they have in common."""
    from host.console import table
    records = res.get("explain", [])
    if not records:
        print("explain: no plant lost and no weed taken for a plant")
        return
    rows = []
    for r in records:
        o = r["object"]
        lo = "/".join(str(x["c"]) for x in r["lower_runs"]) or "-"
        up = "/".join(str(x["c"]) for x in r["upper_runs"]) or "-"
        rows.append([r["seed"], f"{r['row']} {r['pass']}", r["speed"], r["model"],
                     f"{o['kind']} {o['id']}", f"{o['d_lower_mm']}/{o['d_upper_mm']}",
                     f"{o['height_mm']:.0f}", lo, up, r["verdict"]])
    table("explain: plants lost and weeds taken for plants",
          ["seed", "pass", "m/s", "model", "object", "Ø lower/upper mm", "height", "c lower",
           "c upper", "why"], rows)
    s = res["explain_summary"]
    for c in s["lost_by_cause"]:
        print(f"lost: {c['model']} at {c['speed']} m/s: {c['cause']} x{c['count']}")
    for c in s["weeds_by_decision"]:
        print(f"weed: {c['model']} at {c['speed']} m/s: {c['decision']} x{c['count']}")
    for c in s["weeds_spared_anyway"]:
        print(f"weed: {c['model']} at {c['speed']} m/s: spared anyway (the comb stood open "
              f"there for a plant beside it) x{c['count']}")
    for p in res.get("explain_plots", []):
        print(f"plot: {p}")
