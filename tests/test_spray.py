"""The spray deposition model (sim.spray) and the deposition test (host.experiments.spray):
mass balance, symmetry, what an offset and the wind do, the paper's arithmetic, refusals."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from host.cli import main
from host.experiments import spray as P
from sim.spray import (NOZZLE_40, NOZZLE_110, Nozzle, SprayConditions, deposit_strip, full_boom,
                       lateral_pattern, row_boom)

CALM = SprayConditions(wind_m_s=0.0)
X = np.arange(0.0, 0.30, 0.01)


def _mean_y(p):
    return float((p.density * p.y_m).sum() * p.dy_m)


# -- nozzle ---------------------------------------------------------------------------------------

def test_flow_follows_the_square_root_law():
    assert NOZZLE_110.flow_l_min(0.3) == pytest.approx(0.80)
    assert NOZZLE_110.flow_l_min(0.27) == pytest.approx(0.80 * math.sqrt(0.9))
    assert NOZZLE_40.flow_l_min(0.6) == pytest.approx(0.80 * math.sqrt(2.0))


def test_drops_get_finer_with_pressure():
    assert NOZZLE_110.vmd_um_at(0.3) == pytest.approx(200.0)
    assert NOZZLE_110.vmd_um_at(0.5) < 200.0 < NOZZLE_110.vmd_um_at(0.2)


# -- one nozzle's pattern -------------------------------------------------------------------------

@pytest.mark.parametrize("nozzle", [NOZZLE_110, NOZZLE_40])
@pytest.mark.parametrize("wind", [0.0, 1.5, -3.0])
def test_every_drop_lands_or_is_airborne(nozzle, wind):
    p = lateral_pattern(nozzle, replace(CALM, wind_m_s=wind))
    assert p.landed + p.airborne == pytest.approx(1.0, abs=1e-9)
    assert np.all(p.density >= 0.0)


def test_a_calm_pattern_is_symmetric_and_as_wide_as_its_fan():
    wide = lateral_pattern(NOZZLE_110, CALM)
    narrow = lateral_pattern(NOZZLE_40, CALM)
    for p in (wide, narrow):
        assert np.allclose(p.density, p.density[::-1], atol=1e-9 * p.density.max())
        assert _mean_y(p) == pytest.approx(0.0, abs=1e-9)
    # nothing lands beyond the fan's geometric edge at 1.2 m in still air without gusts
    still = replace(CALM, turbulence_m_s=0.0)
    for nozzle in (NOZZLE_110, NOZZLE_40):
        p, fan = lateral_pattern(nozzle, still), nozzle.fan_deg
        edge = CALM.height_m * math.tan(math.radians(fan / 2)) + 0.05
        assert p.density[np.abs(p.y_m) > edge].sum() == 0.0
    assert np.sqrt((wide.density * wide.y_m ** 2).sum() * wide.dy_m) > \
        2 * np.sqrt((narrow.density * narrow.y_m ** 2).sum() * narrow.dy_m)


def test_wind_carries_the_spray_downwind_and_fine_drops_further():
    right = lateral_pattern(NOZZLE_110, replace(CALM, wind_m_s=2.0))
    left = lateral_pattern(NOZZLE_110, replace(CALM, wind_m_s=-2.0))
    coarse = lateral_pattern(NOZZLE_40, replace(CALM, wind_m_s=2.0))
    assert _mean_y(right) > 0.05
    assert _mean_y(left) == pytest.approx(-_mean_y(right), rel=1e-6)
    assert _mean_y(coarse) < _mean_y(right)
    assert _mean_y(lateral_pattern(NOZZLE_110, replace(CALM, wind_m_s=1.0))) < _mean_y(right)


def test_a_boom_moving_sideways_throws_its_spray_that_way():
    moving = lateral_pattern(NOZZLE_40, CALM, sideways_m_s=0.25)
    assert _mean_y(moving) > 0.005
    assert _mean_y(lateral_pattern(NOZZLE_40, CALM, sideways_m_s=-0.25)) == \
        pytest.approx(-_mean_y(moving), rel=1e-6)


# -- a boom over a strip ----------------------------------------------------------------------

@pytest.mark.parametrize("boom", [full_boom(), row_boom()], ids=["full", "row"])
def test_mass_balance_emitted_is_landed_plus_drift(boom):
    # a wandering, moving boom in a strong wind on a narrow strip: much of it lands off the
    # strip or stays aloft, and every drop is accounted for
    cond = SprayConditions(wind_m_s=4.0, half_width_m=7.0, max_flight_s=3.0)
    x = np.arange(0.0, 2.0, 0.01)
    off = 0.2 * np.sin(2 * np.pi * x / 1.3)
    side = np.gradient(off, x) * cond.speed_m_s
    d = deposit_strip(boom, cond, x, off, side)
    assert d.outside_ml > 0.001 * d.emitted_ml
    assert d.landed_ml + d.airborne_ml + d.outside_ml == pytest.approx(d.emitted_ml, rel=1e-4)
    # the deposit itself integrates to what landed
    assert float(d.ml_m2.sum()) * 0.01 * 0.01 == pytest.approx(d.landed_ml, rel=1e-9)


def test_emission_is_flow_times_time_over_the_strip():
    cond = replace(CALM, speed_m_s=0.8)
    d = deposit_strip(full_boom(), cond, X, np.zeros_like(X))
    q = NOZZLE_110.flow_l_min(cond.pressure_mpa) / 60.0 * 1000.0      # mL/s a nozzle
    assert d.emitted_ml == pytest.approx(q * 22 * X.size * 0.01 / 0.8)
    # on the whole strip in still air everything lands: the mean deposit is flow / (spacing v)
    assert d.landed_ml == pytest.approx(d.emitted_ml, rel=1e-3)
    mid = d.ml_m2[:, np.abs(d.u_m) < 3.0].mean()
    assert mid == pytest.approx(q / (12.2 / 22) / 0.8, rel=0.01)


@pytest.mark.parametrize("boom", [full_boom(), row_boom()], ids=["full", "row"])
def test_a_centred_track_in_still_air_deposits_symmetrically(boom):
    d = deposit_strip(boom, CALM, X, np.zeros_like(X))
    row = d.ml_m2[10]
    assert np.allclose(row, row[::-1], rtol=1e-6, atol=1e-9)
    vals = {c: d.at(0.1, u) for c, u in P.COLUMN_U_M.items()}
    assert vals["A"] == pytest.approx(vals["E"], rel=1e-6)
    assert vals["B"] == pytest.approx(vals["D"], rel=1e-6)


def test_an_offset_track_moves_the_deposit_off_the_plant_band_monotonically():
    rows_u = np.asarray(row_boom().positions_m)
    bands = []
    for off in (0.0, 0.03, 0.06, 0.10, 0.15, 0.20, 0.25, 0.30):
        d = deposit_strip(row_boom(), CALM, X, np.full_like(X, off))
        bands.append(P._on_band(d, rows_u))
    assert all(b < a for a, b in zip(bands, bands[1:])), bands
    assert bands[0] > 0.55 and bands[-1] < 0.45


def test_the_full_boom_is_even_across_the_columns():
    d = deposit_strip(full_boom(), SprayConditions(), X, np.zeros_like(X))
    vals = [d.at(0.1, u) for u in P.COLUMN_U_M.values()]
    assert max(vals) / min(vals) < 1.03


# -- refusals ---------------------------------------------------------------------------------

@pytest.mark.parametrize("make, words", [
    (lambda: Nozzle("x", 0.0, 0.8), "fan angle"),
    (lambda: Nozzle("x", 110.0, -1.0), "rated flow"),
    (lambda: Nozzle("x", 110.0, 0.8, vmd_um=5.0), "VMD"),
    (lambda: NOZZLE_110.flow_l_min(0.9), "outside nozzle"),
    (lambda: SprayConditions(height_m=-1.0), "height_m"),
    (lambda: SprayConditions(wind_m_s=50.0), "wind_m_s"),
    (lambda: SprayConditions(speed_m_s=float("nan")), "speed_m_s"),
    (lambda: SprayConditions(height_m=0.2, breakup_m=0.25), "break-up"),
    (lambda: lateral_pattern(NOZZLE_40, CALM, sideways_m_s=5.0), "sideways"),
    (lambda: row_boom(row_spacing_m=0.0), "row spacing"),
    (lambda: full_boom(count=0), "needs nozzles"),
    (lambda: deposit_strip(row_boom(), CALM, np.array([0.0, 0.01, 0.03]), np.zeros(3)),
     "equally spaced"),
    (lambda: deposit_strip(row_boom(), CALM, X, np.full_like(X, np.nan)), "offsets"),
    (lambda: deposit_strip(row_boom(), CALM, X, np.zeros(3)), "one offset each"),
    (lambda: P.spray_experiment(passes=0), "passes"),
])
def test_bad_parameters_are_refused_by_name(make, words):
    with pytest.raises(ValueError, match=words):
        make()


# -- the paper's test -------------------------------------------------------------------------

def test_the_layout_has_the_papers_98_papers():
    ps = P.papers()
    assert len(ps) == 98
    counts = {c: sum(1 for p in ps if p[0] == c) for c in P.COLUMNS}
    assert counts == {"A": 20, "B": 19, "C": 20, "D": 19, "E": 20}


def test_the_papers_arithmetic_gives_its_savings_from_its_table4():
    # our reading of the layout (20/19/20/19/20 papers, 0.09 m^2 squares) turns the paper's
    # Table 4 into its savings exactly, and into its totals but for a factor of ten
    t = P.PAPER_TABLE4
    full = {c: [t["full"][c]] * (19 if c in "BD" else 20) for c in P.COLUMNS}
    row = {c: [t["row"][c]] * (19 if c in "BD" else 20) for c in P.COLUMNS}
    res = P.deposition_table(full, row)
    assert res["saving"]["overall"] == pytest.approx(0.114, abs=0.0015)
    assert res["saving"]["inter_row"] == pytest.approx(0.204, abs=0.0015)
    assert 10 * res["total_ml"]["full"] == pytest.approx(1039.0, abs=1.0)
    assert 10 * res["total_ml"]["row"] == pytest.approx(920.0, abs=1.0)
    assert 10 * res["inter_row_ml"]["full"] == pytest.approx(647.0, abs=1.0)
    assert 10 * res["inter_row_ml"]["row"] == pytest.approx(515.0, abs=1.0)


def test_leaf_shade_comes_from_the_papers_full_coverage_row():
    assert P.LEAF_SHADE == pytest.approx(0.045, abs=0.001)


class _Bench:
    def __init__(self, track):
        self.track = track


def test_row_track_gives_the_nozzles_error_and_sideways_speed():
    xs = np.arange(0, 10000, 10.0)
    bench = _Bench([(x, 50.0, 50.0 + 20.0 + 0.01 * x) for x in xs])
    err, side = P.row_track(bench, 1000.0, np.arange(0.0, 1.0, 0.01), 0.5)
    assert err[0] == pytest.approx(0.020 + 0.010)
    assert np.allclose(side, 0.01 * 0.5)
    with pytest.raises(ValueError, match="track covers"):
        P.row_track(bench, 9500.0, np.arange(0.0, 1.0, 0.01), 0.5)


def _result(full, row, by=None):
    res = P.deposition_table({c: [v] for c, v in full.items()}, {c: [v] for c, v in row.items()})
    res["by_controller"] = by or {}
    return res


def test_bars_name_what_is_missed():
    good = _result({"A": 46, "B": 44, "C": 46, "D": 44, "E": 46},
                   {"A": 36.8, "B": 46, "C": 36.8, "D": 46, "E": 36.8})
    good["saving"] = {"overall": 0.11, "inter_row": 0.20}
    assert P.spray_bars(good) == []
    uneven = dict(good, table4={"full": {"A": 40, "B": 46, "C": 46, "D": 46, "E": 46},
                                "row": good["table4"]["row"]})
    assert any("column A" in f for f in P.spray_bars(uneven))
    flat = dict(good, table4={"full": good["table4"]["full"],
                              "row": {"A": 45, "B": 46, "C": 45, "D": 46, "E": 45}})
    assert any("not 10-30 %" in f for f in P.spray_bars(flat))
    far = dict(good, saving={"overall": 0.05, "inter_row": 0.30})
    fails = P.spray_bars(far)
    assert any("overall saving" in f for f in fails)
    assert any("inter-row saving" in f for f in fails)

    def cell(o, i):
        return {"saving_overall": o, "saving_inter_row": i, "on_band": 0.5}
    by = {"paper": {"0.5": {"parallel": cell(0.10, 0.19)}, "1": {"parallel": cell(0.09, 0.17)}},
          "improved": {"0.5": {"parallel": cell(0.10, 0.195)},
                       "1": {"parallel": cell(0.0995, 0.18)}}}
    assert P.spray_bars(dict(good, by_controller=by)) == []
    by["improved"]["1"]["parallel"] = cell(0.08, 0.172)
    fails = P.spray_bars(dict(good, by_controller=by))
    assert any("ours saves 8.00 %" in f for f in fails)
    assert any("does not grow" in f for f in fails)


# -- the whole experiment -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def one_pass():
    keep: dict = {"row_track_from_mm": []}
    real = P.row_track

    def row_track(bench, x_from_mm, x_m, speed):
        keep["row_track_from_mm"].append(x_from_mm)
        return real(bench, x_from_mm, x_m, speed)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(P, "row_track", row_track)
        return P.spray_experiment(passes=1, keep=keep), keep


def test_the_field_rows_are_tested_along_the_whole_record():
    from host.experiments.boom import FIELD_RECORD_M, SAND_RECORD_M
    length = (P.PLANTS - 1) * P.PLANT_SPACING_M
    for layout in ("parallel", "oblique", "s-shape"):
        assert P.strip_starts(layout, SAND_RECORD_M) == [0.5]
    strips = P.strip_starts("field", FIELD_RECORD_M)
    assert len(strips) == 3 and strips[0] == 0.5
    assert all(b - a == pytest.approx(length + P.PLANT_SPACING_M)
               for a, b in zip(strips, strips[1:]))
    assert strips[-1] + length <= FIELD_RECORD_M
    assert P.strip_starts("field", 0.5 + length) == [0.5]       # one strip, if that is all
    assert len(P.strip_starts("field", 100.0)) == int((100.0 - 0.5 - length) //
                                                     (length + P.PLANT_SPACING_M)) + 1


def test_every_field_run_gives_every_strip_and_a_sand_run_one(one_pass):
    res, keep = one_pass
    calls = keep["row_track_from_mm"]
    n_field = len(P.strip_starts("field", 20.0))
    # Table 4's one pass, then one pass a cell: 3 sand layouts x 1 strip + the field x n
    # strips, per speed and controller
    assert len(calls) == 1 + len(P.SPEEDS) * len(P.CONTROLLERS) * (3 + n_field)
    assert len(set(calls)) >= n_field + 1


def test_the_experiment_gives_design_json(one_pass):
    res, keep = one_pass
    for m in ("full", "row"):
        assert set(res["table4"][m]) == set("ABCDE")
        assert res["total_ml"][m] > res["inter_row_ml"][m] > 0
    assert set(res["saving"]) == {"overall", "inter_row"}
    assert set(res["by_controller"]) == {"paper", "improved"}
    for ctl in res["by_controller"].values():
        assert set(ctl) == {"0.5", "1", "1.5"}
        for cells in ctl.values():
            assert set(cells) == set(P.LAYOUTS)
            for c in cells.values():
                assert 0.0 < c["on_band"] < 1.0
                assert {"saving_overall", "saving_inter_row", "on_band"} <= set(c)
    json.dumps(res)
    # row-oriented spraying puts more on the rows and less between them than full coverage
    row, full = res["table4"]["row"], res["table4"]["full"]
    assert min(row["B"], row["D"]) > max(row["A"], row["C"], row["E"])
    assert res["saving"]["inter_row"] > res["saving"]["overall"] > 0.0
    assert len(keep["full"]["A"]) == 20 and len(keep["row"]["B"]) == 19


def test_the_same_seed_gives_the_same_test_and_another_seed_another():
    a = P.table4_run(np.random.SeedSequence(5), SprayConditions())
    b = P.table4_run(np.random.SeedSequence(5), SprayConditions())
    c = P.table4_run(np.random.SeedSequence(6), SprayConditions())
    assert a == b
    assert a["table4"] != c["table4"]


def test_cli_prints_one_json_object_and_writes_the_figures(tmp_path, capsys):
    code = main(["experiment", "spray-deposition", "--passes", "1", "--seed", "3", "--json",
                 "--plots", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    res = json.loads(out)
    assert "bars_missed" in res and res["seed"] == 3
    for name in ("spray-heatmaps.png", "spray-ground.png", "spray-savings.png"):
        assert (tmp_path / name).stat().st_size > 5000


@pytest.mark.parametrize("argv, words", [
    (["--wind", "50"], "wind_m_s"),
    (["--nozzle-height", "0"], "height_m"),
    (["--passes", "0"], "--passes"),
])
def test_cli_refuses_bad_values_in_one_line(argv, words, capsys):
    code = main(["experiment", "spray-deposition", "--json", "--quiet", *argv])
    out, err = capsys.readouterr()
    assert code == 2
    assert words in err and "Traceback" not in err
    assert out == ""


def test_the_seed_sweep_gathers_every_seed(monkeypatch):
    from host.experiments import seeds as K

    def fake(seed, passes):
        res = _result({"A": 46, "B": 44, "C": 46, "D": 44, "E": 46},
                      {"A": 36 + seed, "B": 46, "C": 37, "D": 46, "E": 37})
        cell = {"saving_overall": 0.1 + seed / 100, "saving_inter_row": 0.2, "on_band": 0.5}
        res["by_controller"] = {"paper": {"0.5": {"parallel": cell}},
                                "improved": {"0.5": {"parallel": dict(cell, on_band=0.6)}}}
        res["gap_inter_row"] = P.controller_gap(res["by_controller"])
        return res
    monkeypatch.setattr(P, "spray_experiment", lambda seed, passes: fake(seed, passes))
    res = K.spray_sweep([1, 3], passes=2)
    assert res["seeds"] == [1, 3] and res["passes"] == 2
    assert res["rows_above"]["A"]["max"] == pytest.approx(46 / 37 - 1, abs=1e-4)
    assert res["rows_above"]["A"]["min"] == pytest.approx(46 / 39 - 1, abs=1e-4)
    assert res["by_controller"]["improved"]["0.5"]["parallel"]["on_band"]["mean"] == 0.6
    assert res["by_controller"]["paper"]["0.5"]["parallel"]["saving_overall"]["max"] == 0.13
    assert [p["seed"] for p in res["per_seed"]] == [1, 3]
    assert res["seeds_meeting_all_bars"] == sum(not p["bars_missed"] for p in res["per_seed"])


def test_seeds_is_refused_for_an_experiment_without_a_sweep(capsys):
    code = main(["experiment", "vision-kalman", "--seeds", "1-2", "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and "takes --seed N" in err and out == ""
