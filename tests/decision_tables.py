"""Decision tables: what plc/ decides on a fixed set of generated scenarios, recorded once and
compared on every test run (tests/test_decision_tables.py).

The behaviour tests each pin one rule; these tables pin all of them together, at the
boundaries the rules share: the scenarios are drawn on a coarse grid (positions, widths,
distances in whole counts and millimetres, steps that divide the thresholds), so a threshold
is met exactly far more often than on the bench, and a `<` that became `<=` shows. Each
scenario is generated here from its own seed (``random.Random("classifier-17")``: the same on
every platform and Python version) and takes nothing from sim/'s models (only its DINT wrap),
so a change of the simulator never moves a table; only a change of plc/ does.

    python -m tests.decision_tables --check     # compare (what the test does), print the diff
    python -m tests.decision_tables --update    # record again after an intended change

An intended change of the logic (a new rule, a fixed bug) changes some rows: record again and
read the diff of tests/data/decision_tables.json before committing it; every changed row is a
decision that changed. Three tables:

* ``classifier``: SoybeanClassifier fed by two RecordCounters (all six models, the adaptive one
  with settling points and a sensor period of travel q), through sensor faults (enable FALSE):
  every plant made (its position), every plant withdrawn, and the counters at the end;
* ``soybean``: SoybeanProgram on a process image (INT0 at 2 ms for the adaptive model) through
  wire breaks, overflows, stuck sensors, parameter writes good and bad, and the belt speeding
  up and slowing down: every change of Q0.0 / Q0.1 and of the fault, plant and queue words,
  and a digest of the whole status block every 100 scans;
* ``boom``: BoomProgram (both controllers) closing the loop through a simple actuator (240 mm/s,
  end switches at 0 and the stroke) on guidance frames at 30 frames/s with invalid, distorted,
  repeated and missing frames, speeds on both sides of formula (7)'s boundary, an HC2 origin
  near the DINT wrap and parameter writes: every change of Q0.0/Q0.2/Q0.3, of the state and
  fault words, and a digest of the status block every 100 scans.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import random
import sys
from pathlib import Path

from plc.boom_params import BOOM_PARAM_BASE, BOOM_STATUS_BASE, BOOM_STATUS_WORDS, BoomParams
from plc.boom_program import GUIDANCE_BASE, BoomProgram, put_guidance
from plc.image import ProcessImage
from plc.soybean import M_ADAPTIVE, RecordCounter, SoybeanClassifier, dint_diff
from plc.soybean_params import PARAM_BASE, PARAMS, STATUS_BASE, STATUS_WORDS, SoybeanParams
from plc.soybean_program import SoybeanProgram
from sim.conveyor import wrap_dint
from tests.feeds import raw_for_mm

TABLES = Path(__file__).resolve().parent / "data" / "decision_tables.json"
SCENARIOS = {"classifier": 72, "soybean": 24, "boom": 16}

OUT = 300.0            # a distance beyond d_max: nothing in range


def _pick(rng: random.Random, seq):
    return seq[int(rng.random() * len(seq))]


def _int(rng: random.Random, lo: int, hi: int) -> int:
    """lo..hi inclusive from random() alone (stable across Python versions)."""
    return lo + int(rng.random() * (hi - lo + 1))


# -- the field: objects along the row -------------------------------------------------------------

def field_objects(rng: random.Random, length: int, leaves: bool = True) -> list[tuple]:
    """(lower first, lower last, lower d, upper first, upper last, upper d) in counts and mm
    (upper None for an object the upper beam misses): stems about every 100 mm with missed
    ones, leaves in the lower beam, weeds short and tall, stray points."""
    objs = []
    x = _int(rng, 30, 80) * 10
    while x < length:
        if rng.random() < 0.08 and objs:
            # a stem-like weed just ahead of a plant (the adaptive model withdraws it)
            xi = x - _pick(rng, (250, 300, 350))
            objs.append((xi - 20, xi + 20, 200.0, xi - 15, xi + 15, 200.0))
        kind = rng.random()
        d = float(_int(rng, 150, 250)) + _pick(rng, (0.0, 0.0, 0.5))
        if kind < 0.55:                                  # a stem
            w = _int(rng, 2, 7) * 10 + _pick(rng, (0, 0, 5, 3))
            lo = (x - w // 2, x + w // 2, d)
            wu = _int(rng, 2, 6) * 10 + _pick(rng, (0, 0, 5))
            off = _pick(rng, (0, 0, 0, 10, -10, 30, -30, 60, -60, 90, -90, 95, 120, -130))
            du = d + _pick(rng, (0.0, 0.0, 1.0, -2.0, 5.0, 9.0, -9.0, 9.5, 12.0, -15.0))
            up = (x + off - wu // 2, x + off + wu // 2, du)
        elif kind < 0.67 and leaves:                     # a leaf in the lower beam, stem above
            w = _int(rng, 10, 30) * 10 + _pick(rng, (0, 0, 5))
            lo = (x - w // 2, x + w // 2, d)
            wu = _int(rng, 3, 5) * 10
            off = _int(rng, -w // 20, w // 20) * 10
            up = (x + off - wu // 2, x + off + wu // 2, d + _pick(rng, (0.0, 4.0, -20.0)))
        elif kind < 0.85:                                # a short weed
            w = _int(rng, 0, 3) * 10
            lo = (x - w // 2, x + w // 2, d)
            up = None
        elif kind < 0.95:                                # a tall weed: thin at both beams
            w = _int(rng, 1, 3) * 10
            lo = (x - w // 2, x + w // 2, d)
            wu = _int(rng, 0, 3) * 10
            up = (x - wu // 2, x + wu // 2, d + _pick(rng, (0.0, 3.0)))
        else:                                            # a stray point
            lo = (x, x, d)
            up = None
        objs.append(lo + (up if up is not None else (None, None, None)))
        x += _pick(rng, (1000, 1000, 1000, 950, 1050, 700, 1300, 690, 1310, 400, 2000, 3000,
                         2300, 600, 5000, 250))
    return objs


def distance_at(objs: list[tuple], pos: int, beam: int) -> float:
    """The nearest object in the beam (0 lower, 1 upper) at travel ``pos``, else OUT."""
    best = OUT
    k = 3 * beam
    for o in objs:
        a, b, d = o[k], o[k + 1], o[k + 2]
        if a is not None and a <= pos <= b and d < best:
            best = d
    return best


# -- table 1: the classifier ---------------------------------------------------------------------

def classifier_scenario(k: int) -> dict:
    rng = random.Random(f"classifier-{k}")
    model = k % 6
    step = _pick(rng, (5, 7, 10, 10, 13, 20, 27, 30, 40))
    kw = dict(model=model, m_cnt=_pick(rng, (90, 90, 60, 120)), skips=_pick(rng, (2, 2, 1, 0)),
              c_min=_pick(rng, (2, 2, 3)), c_leaf=_pick(rng, (4, 4, 5)),
              stem_min_cnt=_pick(rng, (39, 39, 30)), leaf_max_cnt=_pick(rng, (130, 130, 100)))
    origin = _pick(rng, (0, 0x7FFFFFFF - 4000, -0x80000000 + 700, _int(rng, -10 ** 9, 10 ** 9)))
    length = _pick(rng, (15000, 25000, 40000))
    objs = field_objects(rng, length)
    noise = [rng.random() for _ in range(length // step + 2)]
    faults = []
    if rng.random() < 0.3:
        f0 = _int(rng, 0, length // step)
        faults = [(f0, f0 + _int(rng, 1, 30))]
    return dict(kw=kw, step=step, origin=origin, length=length, objs=objs, noise=noise,
                faults=faults, q=step if model == M_ADAPTIVE else _pick(rng, (0, step)))


def run_classifier(sc: dict, watch=None) -> dict:
    kw = sc["kw"]
    c = SoybeanClassifier(**kw)
    settle = kw["model"] == M_ADAPTIVE
    lo, up = RecordCounter(settle=settle), RecordCounter(settle=settle)
    origin, step = sc["origin"], sc["step"]
    events = []
    n_calls = sc["length"] // step + 1
    for i in range(n_calls):
        rel = i * step
        pos = wrap_dint(origin + rel)
        d_lo = distance_at(sc["objs"], rel, 0)
        d_up = distance_at(sc["objs"], rel, 1)
        r = sc["noise"][i]
        if r < 0.015:                        # a stray point of the lower sensor
            d_lo = 130.0 + int(r * 10000)
        elif r > 0.99:
            d_up = 140.0 + int((r - 0.99) * 10000)
        enable = not any(a <= i < b for a, b in sc["faults"])
        lo(d_lo, enable, pos)
        up(d_up, enable, pos)
        n = c(pos, lo, up, enable, sc["q"])
        if watch is not None:
            watch(i, c, lo, up)
        if n or c.n_retract:
            events.append([i, [dint_diff(p, origin) for p in c.new_pos[:n]],
                           dint_diff(c.retract_pos[c.retracted & 3], origin)
                           if c.n_retract else None])
    return {"events": events, "end": [c.objects, c.plants, c.rejected, c.retracted,
                                      c.pend_n, int(c.has_ref)]}


# -- table 2: the soybean program --------------------------------------------------------------

def _raw(d_mm: float) -> int:
    """The EM AE04 raw value the program's default calibration reads as ``d_mm`` (a value
    beyond the sensor's range reads as the 'out of range' output, 20 mA)."""
    return 27648 if d_mm >= OUT else raw_for_mm(d_mm)


def _digest(values) -> str:
    return hashlib.sha256(json.dumps(values, separators=(",", ":")).encode()).hexdigest()[:16]


def _digests(rows: list) -> list[str]:
    """One digest per 100 scans' rows (the last chunk may be shorter)."""
    return [_digest(rows[i:i + 100]) for i in range(0, len(rows), 100)]


def soybean_scenario(k: int) -> dict:
    rng = random.Random(f"soybean-{k}")
    model = ("height", "diameter", "height+diameter", "paper-unoptimized", "paper-optimized",
             "adaptive")[k % 6]
    scans = _pick(rng, (1500, 2000, 2500))
    speeds = []                                  # counts (0.1 mm) per scan, per scan
    v = _pick(rng, (10, 20, 30, 40, 50, 80))
    for i in range(scans):
        if rng.random() < 0.004:
            v = _pick(rng, (0, 5, 10, 20, 30, 40, 50, 60, 80))
        speeds.append(v)
    length = sum(speeds) + 10
    objs = field_objects(rng, length)
    events = []                                  # (scan, what, arg)
    for _ in range(_int(rng, 0, 6)):
        what = _pick(rng, ("break_lo", "break_up", "overflow_lo", "overflow_up", "stuck_lo",
                           "stuck_up", "param", "param", "bad_param", "at_break_lo",
                           "at_break_up", "below_break_up", "spacing"))
        s0 = _int(rng, 50, scans - 100)
        if what == "param":
            i = _int(rng, 0, len(PARAMS) - 1)
            events.append((s0, what, (i, _int(rng, PARAMS[i].lo, PARAMS[i].hi))))
        elif what == "spacing":                  # a window whose a + b is odd
            events.append((s0, what, (_int(rng, 55, 75), _int(rng, 110, 150))))
        else:
            events.append((s0, what, _pick(rng, (1, 2, 5, 20, 60, 120))))
    return dict(model=model, speeds=speeds, objs=objs, events=sorted(events),
                origin=_pick(rng, (0, 0x7FFFFFFF - 20000, _int(rng, -10 ** 9, 10 ** 9))),
                scan_ms=10, isr_ms=2)


def run_soybean(sc: dict, watch=None, engine: str = "python") -> dict:
    from host.st.engine import make_program
    prog = make_program(SoybeanProgram(SoybeanParams(model=sc["model"])), engine)
    img = ProcessImage()
    origin = sc["origin"]
    rel = 0
    now = 0
    changes = []
    last = None
    rows = []
    params_n = len(PARAMS)

    def raws(rel_pos: int, scan: int) -> tuple[int, int]:
        d_lo = distance_at(sc["objs"], rel_pos, 0)
        d_up = distance_at(sc["objs"], rel_pos, 1)
        r_lo, r_up = _raw(d_lo), _raw(d_up)
        for s0, what, dur in sc["events"]:
            if what in ("param", "bad_param", "spacing") or not s0 <= scan < s0 + dur:
                continue
            if what == "break_lo":
                r_lo = 0
            elif what == "break_up":
                r_up = 0
            elif what == "overflow_lo":
                r_lo = 32767
            elif what == "overflow_up":
                r_up = 32767
            elif what == "at_break_lo":          # exactly the wire-break threshold: healthy
                r_lo = prog.wire_break_raw
            elif what == "at_break_up":
                r_up = prog.wire_break_raw
            elif what == "below_break_up":
                r_up = prog.wire_break_raw - 1
            elif what == "stuck_lo":
                r_lo = _raw(200.0)
            elif what == "stuck_up":
                r_up = _raw(210.0)
        return r_lo, r_up

    for i, v in enumerate(sc["speeds"]):
        for s0, what, arg in sc["events"]:
            if s0 != i:
                continue
            if what == "param":
                img.set_word("V", PARAM_BASE + 2 * arg[0], arg[1] & 0xFFFF)
            elif what == "bad_param":
                j = arg % params_n
                img.set_word("V", PARAM_BASE + 2 * j, (PARAMS[j].hi + 1) & 0xFFFF)
            elif what == "spacing":
                for name, value in zip(("spacing_a_mm", "spacing_b_mm"), arg):
                    img.set_word("V", SoybeanParams.address_of(name), value)
        period = prog.interrupt_period_ms
        if period:
            t = period
            while t <= sc["scan_ms"]:
                sub = rel + v * t // sc["scan_ms"]
                img.HC[0] = wrap_dint(origin + sub)
                img.AIW[8], img.AIW[9] = raws(sub, i)
                prog.interrupt(img, now + t)
                t += period
        rel += v
        img.HC[0] = wrap_dint(origin + rel)
        img.AIW[8], img.AIW[9] = raws(rel, i)
        img.update_system_bits(i == 0, now)
        prog.scan(img, now)
        if watch is not None:
            watch(i, prog, prog.lower, prog.upper, prog.classifier, prog.speed, prog.scheduler)
        now += sc["scan_ms"]
        status = [img.get_word("V", STATUS_BASE + 2 * j) for j in range(len(STATUS_WORDS))]
        key = [img.Q[0] & 3, status[0], status[1], status[2], status[3], status[4], status[10],
               prog.param_errors]
        if key != last:
            changes.append([i] + key)
            last = key
        rows.append(status + [img.Q[0]])
    return {"changes": changes, "digests": _digests(rows),
            "params": _digest(list(img.V[PARAM_BASE:PARAM_BASE + 2 * params_n]))}


# -- table 3: the boom program -----------------------------------------------------------------

def boom_scenario(k: int) -> dict:
    rng = random.Random(f"boom-{k}")
    controller = k % 2
    scans = _pick(rng, (1500, 2000, 3000))
    speeds = []
    v = float(_pick(rng, (270, 500, 670, 900, 950, 1200, 1500)))
    for i in range(scans):
        if rng.random() < 0.003:
            v = float(_pick(rng, (0, 100, 270, 500, 900, 940, 960, 1500, 2500)))
        speeds.append(v)
    frames = []                    # per scan: None or (heading, offset, counter, valid)
    counter = 0
    offset = _int(rng, -150, 150) / 10.0
    heading = 0.0
    gap_until = -1
    for i in range(scans):
        if i < gap_until or i % 3 != 0:
            frames.append(None)
            continue
        r = rng.random()
        if r < 0.004:
            gap_until = i + _pick(rng, (20, 40, 100, 250))        # hold, lost
        offset += _pick(rng, (0.0, 0.1, -0.1, 0.3, -0.3, 1.0, -1.0))
        offset = max(-19.0, min(19.0, offset))
        heading = max(-4.9, min(4.9, heading + _pick(rng, (0.0, 0.05, -0.05, 0.5))))
        counter = (counter + 1) & 0xFF
        if r > 0.98:
            frames.append((heading, offset + _pick(rng, (25.0, -30.0)), counter, True))
        elif r > 0.96:
            frames.append((_pick(rng, (6.0, -7.5)), offset, counter, True))
        elif r > 0.94:
            frames.append((heading, offset, counter, False))
        elif r > 0.93:
            frames.append((heading, offset, (counter - 1) & 0xFF, True))       # repeated
        else:
            frames.append((heading, offset, counter, True))
    edits = []                     # (scan, parameter, value): in range or just below it
    table = BoomParams.TABLE
    for _ in range(_int(rng, 0, 4)):
        i = _int(rng, 0, len(table) - 1)
        value = (_int(rng, table[i].lo, table[i].hi) if rng.random() < 0.6 else table[i].lo - 1)
        edits.append((_int(rng, 100, scans - 100), i, value))
    glitches = [(_int(rng, 100, scans - 10), _pick(rng, (0x10, 0x20)))
                for _ in range(_int(rng, 0, 2))]
    return dict(controller=controller, speeds=speeds, frames=frames, edits=sorted(edits),
                glitches=glitches, start_mm=float(_int(rng, 0, 500)),
                origin=_pick(rng, (0, 0x7FFFFFFF - 3000, _int(rng, -10 ** 9, 10 ** 9))))


def run_boom(sc: dict, watch=None, engine: str = "python") -> dict:
    from host.st.engine import make_program
    params = BoomParams(controller=sc["controller"])
    prog = make_program(BoomProgram(params), engine)
    img = ProcessImage()
    stroke = float(params.stroke_mm)
    pos = sc["start_mm"]
    travel = 0.0
    now = 0
    changes, rows = [], []
    last = None
    n_status = len(BOOM_STATUS_WORDS)
    for i, v in enumerate(sc["speeds"]):
        for s0, which, value in sc["edits"]:
            if s0 == i:
                img.set_word("V", BOOM_PARAM_BASE + 2 * which, value & 0xFFFF)
        travel += v * 0.01
        img.HC[1] = int(pos * 4) if pos >= 0 else -int(-pos * 4)
        img.HC[2] = wrap_dint(sc["origin"] + int(travel))
        sw = (0x10 if pos <= 0.0 else 0) | (0x20 if pos >= stroke else 0)
        for g0, bit in sc["glitches"]:
            if g0 <= i < g0 + 3:
                sw |= bit
        img.I[0] = sw
        fr = sc["frames"][i]
        if fr is None:
            img.V[GUIDANCE_BASE + 7] &= 0xFD
        else:
            put_guidance(img, fr[0], fr[1], fr[2], fr[3])
        img.update_system_bits(i == 0, now)
        prog.scan(img, now)
        if watch is not None:
            watch(i, prog, prog.filter, prog.cycle, prog.window, prog.loop, prog.speed)
        now += 10
        q = img.Q[0]
        left, right = q & 0x04 != 0, q & 0x08 != 0
        if q & 0x01 and left != right:
            pos += (2.4 if right else -2.4)
            pos = min(max(pos, 0.0), stroke)
        status = [img.get_word("V", BOOM_STATUS_BASE + 2 * j, signed=True)
                  for j in range(n_status)]
        key = [q & 0x0D, status[2], status[3], prog.param_errors]
        if key != last:
            changes.append([i] + key)
            last = key
        rows.append(status + [q])
    return {"changes": changes, "digests": _digests(rows), "end_mm": round(pos, 3)}


RUNNERS = {"classifier": (classifier_scenario, run_classifier),
           "soybean": (soybean_scenario, run_soybean),
           "boom": (boom_scenario, run_boom)}


def compute(table: str, k: int) -> dict:
    make, run = RUNNERS[table]
    return run(make(k))


def compute_all() -> dict:
    return {t: [compute(t, k) for k in range(n)] for t, n in SCENARIOS.items()}


def load() -> dict:
    if not TABLES.exists():
        raise SystemExit(f"{TABLES} is missing: python -m tests.decision_tables --update")
    with TABLES.open() as f:
        return json.load(f)


def first_difference(want: dict, got: dict) -> str:
    """Where a recomputed row departs from the recorded one, in words."""
    for key in want:
        w, g = want[key], got.get(key)
        if w == g:
            continue
        if isinstance(w, list) and isinstance(g, list):
            for j, (a, b) in enumerate(zip(w, g)):
                if a != b:
                    return f"{key}[{j}]: recorded {a}, now {b}"
            return f"{key}: recorded {len(w)} entries, now {len(g)}"
        return f"{key}: recorded {w}, now {g}"
    return "no difference"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.decision_tables", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--check", action="store_true", help="compare with the recorded tables")
    g.add_argument("--update", action="store_true", help="record the tables again")
    args = ap.parse_args(argv)
    if args.update:
        TABLES.parent.mkdir(parents=True, exist_ok=True)
        data = compute_all()
        with TABLES.open("w") as f:
            json.dump(data, f, separators=(",", ":"))
            f.write("\n")
        print(f"wrote {TABLES} ({TABLES.stat().st_size} bytes)", file=sys.stderr)
        return 0
    want = load()
    bad = 0
    for t, n in SCENARIOS.items():
        for k in range(n):
            got = compute(t, k)
            if got != want[t][k]:
                bad += 1
                print(f"{t} scenario {k}: {first_difference(want[t][k], got)}")
    print(f"{bad} row(s) differ" if bad else "all rows as recorded", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
