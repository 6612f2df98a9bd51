"""The droplet deposition test (Zheng et al. 2023, sec. 2.4.6 and 3.6, Table 4, Figure 20) on
the spray model of ``sim.spray``, with the row-oriented nozzles riding the boom's real track.

The paper's test: two rows of 20 maize plants, 98 round filter papers of 9 cm between rows and
plants, each the centre of a 30 x 30 cm sampling square; columns A-E across the rows with B and
D on them; 0.5 m/s. Ours, since the paper's Figure 14 gives no more: the plants 30 cm apart
(the squares' size), the 20 papers of A, C and E beside the plants, the 19 of B and D in the
gaps between them (20 + 19 + 20 + 19 + 20 = 98). A square's deposit is its paper's reading
(mL/m^2) times 0.09 m^2, as the paper computes it. Full coverage: the fixed boom, driven
between the two rows. Row-oriented: the sliding boom's nozzles ride the track that the boom
program made on a boom-tracking run (``host.boom_session.run_tracking``), so the controller's
alignment error moves the spray off the rows.

Every paper's reading carries the test's own error, a collection and tracer-analysis error of
``PAPER_CV`` (8 %, ours: the paper gives none) drawn from the seed; both methods' and both
controllers' cells that are compared with each other use the same draws, so a difference
between them is the spray's, not the noise's.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from sim.spray import (NOZZLE_110, NOZZLE_40, ROW_SPACING_M, SprayConditions, StripDeposit,
                       deposit_strip, full_boom, row_boom)

__all__ = ["PAPER_TABLE4", "PAPER_TOTALS_ML", "PAPER_SAVING", "COLUMNS", "papers",
           "sample_papers", "deposition_table", "spray_experiment", "spray_bars",
           "SPEEDS", "LAYOUTS", "CONTROLLERS", "DEFAULT_SEED", "PAPER_CV", "PLANT_BAND_M",
           "row_track", "total_runs", "table4_run", "LEAF_SHADE", "strip_starts",
           "controller_gap"]

DEFAULT_SEED = 20230691
COLUMNS = ("A", "B", "C", "D", "E")
INTER_ROW = ("A", "C", "E")
# Table 4 (mL/m^2) and the totals of sec. 3.6
PAPER_TABLE4 = {"full": {"A": 11.49, "B": 11.43, "C": 12.31, "D": 11.46, "E": 12.15},
                "row": {"A": 9.67, "B": 12.11, "C": 9.60, "D": 11.54, "E": 9.34}}
PAPER_TOTALS_ML = {"total": {"full": 1039.0, "row": 920.0},
                   "inter_row": {"full": 647.0, "row": 515.0}}
PAPER_SAVING = {"overall": 0.114, "inter_row": 0.204}

PLANTS = 20
PLANT_SPACING_M = 0.30
SQUARE_M2 = 0.30 * 0.30
PAPER_DIAMETER_M = 0.09
# the lateral place of each column, from the midline between the two rows (B and D on them)
COLUMN_U_M = {"A": -2 * 0.3, "B": -0.3, "C": 0.0, "D": 0.3, "E": 0.6}
PAPER_CV = 0.08
# The leaves of the plants either side of a gap shade part of the B and D papers. The paper's
# own full-coverage row shows it: that spray is even across the boom, yet B and D read
# 11.43 and 11.46 against A, C, E's 11.49, 12.31, 12.15 mL/m^2 (Table 4), 4.5 % less.
LEAF_SHADE = 1.0 - (11.43 + 11.46) / 2 / ((11.49 + 12.31 + 12.15) / 3)
# the plant band: within 15 cm of a row (the B and D squares' width)
PLANT_BAND_M = 0.15
TIE = 0.001        # 0.1 point of saving
CELL_M = 0.01

SPEEDS = (0.5, 1.0, 1.5)
LAYOUTS = ("parallel", "oblique", "s-shape", "field")
CONTROLLERS = ("paper", "improved")


def papers() -> list[tuple[str, float, float]]:
    """The 98 filter papers: (column, travel x m, lateral u m from the midline)."""
    out = []
    for col in COLUMNS:
        gap = col in ("B", "D")
        n = PLANTS - 1 if gap else PLANTS
        for k in range(n):
            x = k * PLANT_SPACING_M + (PLANT_SPACING_M / 2 if gap else 0.0)
            out.append((col, x, COLUMN_U_M[col]))
    return out


def _disc_mask(cell: float) -> tuple[np.ndarray, np.ndarray]:
    r = PAPER_DIAMETER_M / 2
    k = int(np.ceil(r / cell))
    di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
    inside = (di * cell) ** 2 + (dj * cell) ** 2 <= r * r + 1e-12
    return di[inside], dj[inside]


def sample_papers(dep: StripDeposit, x0_m: float, noise: np.ndarray | None = None
                  ) -> dict[str, list[float]]:
    """Every paper's reading (mL/m^2, the mean over its 9 cm disc, less the leaves' shade on B
    and D) by column; the papers' first plant stands at travel ``x0_m`` of ``dep``; ``noise``
    multiplies the readings (98, in ``papers()`` order)."""
    di, dj = _disc_mask(CELL_M)
    out: dict[str, list[float]] = {c: [] for c in COLUMNS}
    for n, (col, x, u) in enumerate(papers()):
        i = int(round((x0_m + x - dep.x_m[0]) / CELL_M))
        j = int(round((u - dep.u_m[0]) / CELL_M))
        ii, jj = i + di, j + dj
        if ii.min() < 0 or ii.max() >= dep.x_m.size or jj.min() < 0 or jj.max() >= dep.u_m.size:
            raise ValueError(f"paper {col}{n} at x {x:.2f} m, u {u:.2f} m lies outside the "
                             f"computed strip")
        v = float(dep.ml_m2[ii, jj].mean()) * (1.0 - LEAF_SHADE if col in ("B", "D") else 1.0)
        out[col].append(v * (1.0 if noise is None else float(noise[n])))
    return out


def deposition_table(full: dict[str, list[float]], row: dict[str, list[float]]) -> dict:
    """Table 4 and the totals from both methods' readings (the paper's arithmetic)."""
    def total(r, cols):
        return sum(sum(r[c]) for c in cols) * SQUARE_M2

    t = {"full": total(full, COLUMNS), "row": total(row, COLUMNS)}
    ir = {"full": total(full, INTER_ROW), "row": total(row, INTER_ROW)}
    return {"table4": {m: {c: round(float(np.mean(r[c])), 3) for c in COLUMNS}
                       for m, r in (("full", full), ("row", row))},
            "total_ml": {k: round(float(v), 2) for k, v in t.items()},
            "inter_row_ml": {k: round(float(v), 2) for k, v in ir.items()},
            "saving": {"overall": round(float(1.0 - t["row"] / t["full"]), 4),
                       "inter_row": round(float(1.0 - ir["row"] / ir["full"]), 4)}}


def _strip(length_m: float) -> np.ndarray:
    # the papers' discs reach 4.5 cm before the first and after the last plant
    return np.arange(-0.10, length_m + 0.10 + CELL_M / 2, CELL_M)


def row_track(bench, x_from_mm: float, x_m: np.ndarray, speed_m_s: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """From a boom-tracking bench's track: the nozzle's error beside its row (m) and its sideways
    speed over the ground (m/s) at ``x_m`` (m after ``x_from_mm``)."""
    tr = np.asarray(bench.track, dtype=float)
    if tr.shape[0] < 2:
        raise ValueError("the boom run left no track")
    xs = x_from_mm + x_m * 1000.0
    if xs[0] < tr[0, 0] or xs[-1] > tr[-1, 0]:
        raise ValueError(f"the track covers {tr[0, 0] / 1000:.2f}..{tr[-1, 0] / 1000:.2f} m, "
                         f"the test needs {xs[0] / 1000:.2f}..{xs[-1] / 1000:.2f} m")
    err = np.interp(xs, tr[:, 0], (tr[:, 2] - tr[:, 1])) / 1000.0
    noz = np.interp(xs, tr[:, 0], tr[:, 2]) / 1000.0
    side = np.gradient(noz, x_m) * speed_m_s
    return err, side


def _on_band(dep: StripDeposit, rows_u: np.ndarray) -> float:
    """The share of what the boom emitted that landed within the plant band of a row."""
    near = np.min(np.abs(dep.u_m[:, None] - rows_u[None, :]), axis=1) <= PLANT_BAND_M
    band = float(dep.ml_m2[:, near].sum()) * CELL_M * CELL_M
    return band / dep.emitted_ml


def _full(cond: SprayConditions, x: np.ndarray, u_range) -> StripDeposit:
    # the fixed boom's centre on the vehicle, between the rows: its deposit is even to a few
    # per cent wherever it stands, so the vehicle's small wobble is left out
    return deposit_strip(full_boom(NOZZLE_110), cond, x, np.zeros_like(x), None, u_range)


def _row(cond: SprayConditions, x: np.ndarray, err: np.ndarray, side: np.ndarray,
         u_range) -> StripDeposit:
    # the tracked row is B (u = -0.3 m); the boom's nozzles are over every row, the boom's
    # centre midway between two of them, so its offset is the tracked nozzle's error
    return deposit_strip(row_boom(NOZZLE_40), cond, x, err, side, u_range)


def _both_ways(make: Callable[[SprayConditions], StripDeposit], cond: SprayConditions
               ) -> StripDeposit:
    """A field is sprayed up and down: the crosswind blows from the right on one pass and from
    the left on the next. The mean of the two deposits."""
    a = make(cond)
    if cond.wind_m_s == 0.0:
        return a
    b = make(replace(cond, wind_m_s=-cond.wind_m_s))
    return StripDeposit(a.x_m, a.u_m, 0.5 * (a.ml_m2 + b.ml_m2),
                        0.5 * (a.emitted_ml + b.emitted_ml), 0.5 * (a.landed_ml + b.landed_ml),
                        0.5 * (a.airborne_ml + b.airborne_ml),
                        0.5 * (a.outside_ml + b.outside_ml))


def _scenario(layout: str, speed: float):
    from host.experiments import boom as B
    return _field_scenario(speed) if layout == "field" else B.sand_track(layout, speed)


def _tracking(layout: str, controller: str, speed: float, seed: int):
    from host.boom_session import run_tracking
    sc = _scenario(layout, speed)
    m, bench, _ = run_tracking(sc, controller, seed=seed)
    return m, bench, sc


def _field_scenario(speed: float):
    """The field rows with navigation on, the camera's visual deviation that of the Table 3 run
    nearest in speed (the paper measured none above 0.71 m/s)."""
    from host.experiments import boom as B
    on = [r for r in B.PAPER_TABLE3 if r[0] == "on"]
    nav, v, vm, vs, *_ = min(on, key=lambda r: abs(r[1] - speed))
    return B.field_scenario("on", speed, vm, vs)


def strip_starts(layout: str, record_m: float) -> list[float]:
    """Where the test strip lies on a run's record (m after the run-in). A sand-track layout
    has its one feature (the step, the crossing, the S) at a fixed place: one strip, 0.5 m in.
    The field rows wander alike everywhere: the strip is laid end to end along the whole
    record, a plant spacing apart, as many times as it fits (each a test of its own, with fresh
    papers), so that one field run weighs as much of its track as it has."""
    length = (PLANTS - 1) * PLANT_SPACING_M
    if layout != "field":
        return [0.5]
    step = length + PLANT_SPACING_M
    n = max(1, int((record_m - 0.5 - length) // step) + 1)
    return [0.5 + k * step for k in range(n)]


def _draw(seq: np.random.SeedSequence) -> np.ndarray:
    """The 98 papers' reading errors: log-normal, mean 1, ``PAPER_CV``."""
    g = np.random.default_rng(seq)
    return np.exp(g.normal(0.0, PAPER_CV, 98) - PAPER_CV ** 2 / 2)


def table4_run(seq: np.random.SeedSequence, cond: SprayConditions, passes: int = 1,
               x: np.ndarray | None = None, keep: dict | None = None,
               progress: Callable[[], None] | None = None) -> dict:
    """The paper's test: its controller on straight rows at 0.5 m/s, both methods; each pass a
    boom run of its own and fresh papers, driven up and down the test strip in turn (the
    crosswind from the other side on every second pass); the readings are the passes' mean."""
    x = _strip((PLANTS - 1) * PLANT_SPACING_M) if x is None else x
    u_test = (-0.8, 0.8)
    c05 = replace(cond, speed_m_s=0.5)
    full_r = {c: [] for c in COLUMNS}
    row_r = {c: [] for c in COLUMNS}
    err_cm = []
    for k, ps in enumerate(seq.spawn(passes)):
        t_seed, n_full, n_row = (int(s.generate_state(1)[0]) for s in ps.spawn(3))
        ck = c05 if k % 2 == 0 else replace(c05, wind_m_s=-c05.wind_m_s)
        m, bench, sc = _tracking("parallel", "paper", 0.5, t_seed)
        err, side = row_track(bench, sc.run_in_m * 1000.0 + 500.0, x, 0.5)
        full_dep = _full(ck, x, u_test)
        row_dep = _row(ck, x, err, side, u_test)
        fr = sample_papers(full_dep, 0.0, _draw(np.random.SeedSequence(n_full)))
        rr = sample_papers(row_dep, 0.0, _draw(np.random.SeedSequence(n_row)))
        for c in COLUMNS:
            full_r[c].append(fr[c])
            row_r[c].append(rr[c])
        err_cm.append(m["mean_abs_cm"])
        if progress:
            progress()
        if keep is not None and k == 0:
            keep.update(full_dep=full_dep, row_dep=row_dep)
    full_m = {c: list(np.mean(full_r[c], axis=0)) for c in COLUMNS}
    row_m = {c: list(np.mean(row_r[c], axis=0)) for c in COLUMNS}
    res = deposition_table(full_m, row_m)
    res["test_run"] = {"controller": "paper", "layout": "parallel", "speed_m_s": 0.5,
                       "passes": passes, "mean_abs_cm": round(float(np.mean(err_cm)), 3)}
    if keep is not None:
        keep.update(full=full_m, row=row_m)
    return res


def total_runs(passes: int) -> int:
    return passes + len(CONTROLLERS) * len(SPEEDS) * len(LAYOUTS) * passes


def spray_experiment(seed: int = DEFAULT_SEED, passes: int = 12,
                     cond: SprayConditions | None = None,
                     progress: Callable[[], None] | None = None, keep: dict | None = None
                     ) -> dict:
    """The whole experiment as DESIGN.md sec. 6 gives its JSON. ``keep``, when given, receives
    the Table 4 run's readings and deposit strips (for the plots)."""
    if not 1 <= passes <= 50:
        raise ValueError(f"passes ({passes}) must be in 1..50")
    cond = cond or SprayConditions()
    root = np.random.SeedSequence(seed)
    test_seq, cells_seq = root.spawn(2)
    x = _strip((PLANTS - 1) * PLANT_SPACING_M)
    rows_u = np.asarray(row_boom(NOZZLE_40).positions_m)

    res = table4_run(test_seq, cond, passes, x, keep, progress)

    # -- by controller, speed and layout ----------------------------------------------------------
    by: dict = {}
    cell_seqs = iter(cells_seq.spawn(len(SPEEDS) * len(LAYOUTS)))
    for v in SPEEDS:
        cv = replace(cond, speed_m_s=v)
        full_all = _both_ways(lambda c: _full(c, x, None), cv)
        full_band = _on_band(full_all, rows_u)
        for layout in LAYOUTS:
            seq = next(cell_seqs)
            run_seeds = [int(s.generate_state(1)[0]) for s in seq.spawn(passes)]
            strips = strip_starts(layout, _scenario(layout, v).record_m)
            # each strip of a run its own papers: the first strip's draws are the first two
            # children of the run's seed, the others' the next ones
            noises = [[(_draw(ch[2 * k]), _draw(ch[2 * k + 1])) for k in range(len(strips))]
                      for ch in (np.random.SeedSequence(s).spawn(2 * len(strips))
                                 for s in run_seeds)]
            for ctl in CONTROLLERS:
                acc = {"saving_overall": [], "saving_inter_row": [], "on_band": [],
                       "mean_abs_cm": []}
                for s, draws in zip(run_seeds, noises):
                    m, bench, sc = _tracking(layout, ctl, v, s)
                    for at_m, (nf, nr) in zip(strips, draws):
                        x_from = (sc.run_in_m + at_m) * 1000.0
                        err, side = row_track(bench, x_from, x, v)
                        row_all = _both_ways(lambda c: _row(c, x, err, side, None), cv)
                        tab = deposition_table(sample_papers(full_all, 0.0, nf),
                                               sample_papers(row_all, 0.0, nr))
                        acc["saving_overall"].append(tab["saving"]["overall"])
                        acc["saving_inter_row"].append(tab["saving"]["inter_row"])
                        acc["on_band"].append(_on_band(row_all, rows_u))
                        acc["mean_abs_cm"].append(float(np.mean(np.abs(err))) * 100.0)
                    if progress:
                        progress()
                cell = {k: round(float(np.mean(vals)), 4) for k, vals in acc.items()}
                cell["on_band_full"] = round(full_band, 4)
                by.setdefault(ctl, {}).setdefault(f"{v:g}", {})[layout] = cell
    res["by_controller"] = by
    res["gap_inter_row"] = controller_gap(by)
    res["conditions"] = {"pressure_mpa": cond.pressure_mpa, "height_m": cond.height_m,
                         "wind_m_s": cond.wind_m_s, "row_spacing_m": ROW_SPACING_M,
                         "full_nozzle": NOZZLE_110.name, "row_nozzle": NOZZLE_40.name,
                         "full_flow_l_min": round(NOZZLE_110.flow_l_min(cond.pressure_mpa), 4),
                         "row_flow_l_min": round(NOZZLE_40.flow_l_min(cond.pressure_mpa), 4),
                         "full_spacing_m": round(full_boom().positions_m[1]
                                                 - full_boom().positions_m[0], 4)}
    res["seed"], res["passes"] = seed, passes
    res["paper"] = {"table4": PAPER_TABLE4, "totals_ml": PAPER_TOTALS_ML,
                    "saving": PAPER_SAVING}
    return res


def spray_bars(res: dict) -> list[str]:
    """Every way ``res`` misses the issue's bars (empty when all hold)."""
    fails = []
    full = res["table4"]["full"]
    mean = sum(full.values()) / len(full)
    for c, v in full.items():
        if abs(v / mean - 1.0) > 0.08:
            fails.append(f"full coverage column {c}: {v:.2f} is {100 * (v / mean - 1):+.1f} % "
                         f"of the mean (beyond +-8 %)")
    row = res["table4"]["row"]
    on = (row["B"] + row["D"]) / 2
    for c in INTER_ROW:
        up = on / row[c] - 1.0
        if not 0.10 <= up <= 0.30:
            fails.append(f"row-oriented B/D above {c} by {100 * up:.1f} % (not 10-30 %)")
    s = res["saving"]
    if abs(s["overall"] - PAPER_SAVING["overall"]) > 0.03:
        fails.append(f"overall saving {100 * s['overall']:.1f} % vs paper 11.4 % (beyond +-3)")
    if abs(s["inter_row"] - PAPER_SAVING["inter_row"]) > 0.05:
        fails.append(f"inter-row saving {100 * s['inter_row']:.1f} % vs paper 20.4 % "
                     f"(beyond +-5)")
    by = res["by_controller"]
    # a tie within TIE counts as "as much": at 1-2 cm of error the savings differ by less than
    # that, and which controller is ahead is the track's chance
    for v in by.get("improved", {}):
        for layout, imp in by["improved"][v].items():
            pap = by["paper"][v][layout]
            for key in ("saving_overall", "saving_inter_row"):
                if imp[key] < pap[key] - TIE:
                    fails.append(f"{layout} at {v} m/s: ours saves {100 * imp[key]:.2f} % "
                                 f"({key[7:].replace('_', '-')}), the paper's controller "
                                 f"{100 * pap[key]:.2f} %")
    gap = controller_gap(by)
    speeds = sorted(gap, key=float)
    if any(gap[b] < gap[a] for a, b in zip(speeds, speeds[1:])):
        fails.append("the gap between the controllers' inter-row saving (mean over the "
                     "layouts) does not grow with speed: " +
                     ", ".join(f"{v} m/s {100 * gap[v]:.2f} pt" for v in speeds))
    return fails


def controller_gap(by: dict) -> dict[str, float]:
    """Ours minus the paper's controller: the inter-row saving's mean over the layouts, by
    speed."""
    out = {}
    for v, cells in by.get("improved", {}).items():
        d = [cells[k]["saving_inter_row"] - by["paper"][v][k]["saving_inter_row"] for k in cells]
        out[v] = round(float(np.mean(d)), 4)
    return out
