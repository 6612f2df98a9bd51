"""The experiments' shapes (DESIGN.md section 6) and the paper's qualitative findings."""

import json
import subprocess
import sys

import pytest

from host.experiments.calibration import (CalibrationError, fit, read_csv, simulate_readings)
from host.experiments.soybean import (PAPER_TABLE3, points_experiment, recognition_bars,
                                      recognition_experiment)


@pytest.mark.parametrize("seed", [1, 2023])
def test_table3_every_cell_within_one_of_the_paper(seed):
    res = points_experiment(seed=seed)["points"]
    assert set(res) == {"0.2", "0.3", "0.4", "0.5"}
    for speed, row in res.items():
        assert set(row) == {"3", "5", "8", "10"}
        for d, counts in row.items():
            assert len(counts) == 3
            mean = sum(counts) / 3
            assert abs(mean - PAPER_TABLE3[speed][d]) <= 1.0, (speed, d, counts)


@pytest.fixture(scope="module")
def recognition():
    return recognition_experiment()


def test_recognition_shape(recognition):
    r = recognition
    assert set(r["rates"]) == {"height", "diameter", "height+diameter", "paper-unoptimized",
                               "paper-optimized", "adaptive"}
    for model, row in r["rates"].items():
        for speed, rate in row.items():
            assert 0.0 <= rate <= 1.0 and float(speed) > 0
        assert set(r["weeds_as_plants"][model]) == set(row)
    assert set(r["rates"]["adaptive"]) >= {"0.2", "0.5", "0.8", "1"}


def test_paper_orderings_hold(recognition):
    r = recognition["rates"]
    # diameter collapses: below 40 % and at least 25 points below 0.3 m/s
    assert r["diameter"]["0.4"] < 0.4 and r["diameter"]["0.3"] - r["diameter"]["0.4"] > 0.25
    assert r["paper-optimized"]["0.4"] > 0.9                       # optimized holds
    assert r["paper-optimized"]["0.4"] > r["paper-unoptimized"]["0.4"] + 0.4
    assert r["height"]["0.4"] < r["height"]["0.3"]                 # height starts to fail
    for model in ("height", "diameter", "height+diameter"):
        assert r[model]["0.1"] == 1.0
    w = recognition["weeds_as_plants"]
    assert w["diameter"]["0.2"] > 0.2                 # diameter alone takes weeds
    assert w["height"]["0.1"] > w["paper-optimized"]["0.2"]


def test_adaptive_bars(recognition):
    fails = [f for f in recognition_bars(recognition) if f.startswith("adaptive")]
    assert fails == []


def test_calibration_recovers_formulas_1_and_2():
    for sensor, (slope, intercept) in {"laser": (0.0007239, 8.005),
                                       "ultrasonic": (0.00156, -3.648)}.items():
        for seed in (1, 2):
            res = fit(simulate_readings(sensor, seed), sensor)
            assert abs(res.slope_cm_per_count / slope - 1) < 0.01
            assert abs(res.intercept_cm / intercept - 1) < 0.01
            assert res.r2 > 0.999


def test_calibration_from_csv(tmp_path):
    p = tmp_path / "m.csv"
    rows = ["raw,distance_mm"] + [f"{(d / 10 - 8.0) / 0.000725:.1f},{d}" for d in range(120, 281, 10)]
    rows.append("32767,200")   # a wire break reading is dropped
    p.write_text("\n".join(rows) + "\n")
    res = fit(read_csv(str(p)), "laser")
    assert res.slope_cm_per_count == pytest.approx(0.000725, rel=1e-4)
    assert res.intercept_cm == pytest.approx(8.0, abs=1e-3)
    assert res.dropped == 1


@pytest.mark.parametrize("text", [
    # what a spreadsheet writes: Excel's "CSV UTF-8" (a byte-order mark, CRLF), a semicolon
    # and decimal commas (a European locale), tabs; comment and blank lines anywhere
    "\ufeffraw,distance_cm\r\n{a},12.0\r\n{b},16.0\r\n{c},20.0\r\n",
    "raw;distance_cm\n{a};12,0\n{b};16,0\n{c};20,0\n",
    "# bench of 18 December\nraw\tdistance_mm\n{a}\t120\n\n# moved the target\n{b}\t160\n"
    "{c}\t200\n",
])
def test_calibration_csv_as_spreadsheets_write_it(tmp_path, text):
    raws = {k: f"{(cm - 8.0) / 0.000725:.1f}" for k, cm in (("a", 12), ("b", 16), ("c", 20))}
    if ";" in text:
        raws = {k: v.replace(".", ",") for k, v in raws.items()}
    p = tmp_path / "m.csv"
    p.write_bytes(text.format(**raws).encode("utf-8"))
    res = fit(read_csv(str(p)), "laser")
    assert len(res.points) == 3
    assert res.slope_cm_per_count == pytest.approx(0.000725, rel=1e-4)
    assert res.intercept_cm == pytest.approx(8.0, abs=1e-3)


@pytest.mark.parametrize("content, words", [
    ("", "empty"),
    ("# only a comment\n\n", "empty"),
    ("a,b\n1,2\n", "header must name"),
    ("raw,distance_mm\n1,x\n", "line 2"),
    ("# a comment first\nraw,distance_mm\n1,x\n", "line 3"),
    ("raw,distance_cm\n100,12\n", "two distances"),
    ("raw,distance_cm\n32767,12\n200,14\n", "1 of 2 readings dropped: overflow"),
    ("raw,distance_mm\n6000,120\n1e30,150\n", "line 3: raw 1e30 is not a value the EM AE04"),
    ("raw,distance_mm\n6000,120\n-40000,150\n", "line 3: raw -40000 is not"),
    ("raw,distance_mm\n6000,120\n9000,-5\n", "line 3: distance -5 is not a distance"),
    ("raw,distance_mm\n6000,0\n9000,150\n", "line 2: distance 0 is not"),
])
def test_calibration_csv_errors(tmp_path, content, words):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    with pytest.raises(CalibrationError, match=words):
        fit(read_csv(str(p)))


def test_a_binary_file_is_not_taken_for_a_csv(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_bytes(b"\xff\xfe\x00\x01\x80")
    with pytest.raises(CalibrationError, match="not a text file"):
        read_csv(str(p))


def test_calibrate_missing_file_is_a_clear_error():
    p = subprocess.run([sys.executable, "-m", "host.cli", "calibrate", "--sensor", "laser",
                        "--csv", "/nonexistent.csv"], capture_output=True, text=True)
    assert p.returncode == 2
    assert "/nonexistent.csv: cannot be read (No such file" in p.stderr
    assert "Traceback" not in p.stderr


def test_cli_experiment_points_json(tmp_path):
    p = subprocess.run([sys.executable, "-m", "host.cli", "experiment", "soybean-points",
                        "--json", "--seed", "5"], capture_output=True, text=True, check=True)
    obj = json.loads(p.stdout)
    assert set(obj["points"]["0.2"]) == {"3", "5", "8", "10"}


def test_cli_calibrate_json(tmp_path):
    p = subprocess.run([sys.executable, "-m", "host.cli", "calibrate", "--sensor", "ultrasonic",
                        "--json", "--plot", str(tmp_path / "u.png")],
                       capture_output=True, text=True, check=True)
    obj = json.loads(p.stdout)
    assert set(obj) >= {"sensor", "slope_cm_per_count", "intercept_cm", "r2"}
    assert (tmp_path / "u.png").stat().st_size > 1000


def test_the_weed_bar_ends_at_0_8_m_s():
    rates = {"adaptive": {"0.8": 1.0, "1": 1.0}}
    res = {"rates": rates, "weeds_as_plants": {"adaptive": {"0.8": 0.03, "1": 0.2}}}
    assert recognition_bars(res) == []
    res["weeds_as_plants"]["adaptive"]["0.8"] = 0.031
    assert recognition_bars(res) == ["adaptive takes 0.0310 of weeds for plants at 0.8 m/s"]


def test_calibrate_prints_its_fit_when_the_plot_cannot_be_written(tmp_path):
    # the fit (the PLC's slope and intercept) was lost to a plot on a full disk, and --plot in
    # a folder that takes no file was found only after the fit
    import os
    os.symlink("/dev/full", tmp_path / "full.png")
    p = subprocess.run([sys.executable, "-m", "host.cli", "calibrate", "--sensor", "laser",
                        "--plot", str(tmp_path / "full.png"), "--json"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 1, p.stderr[-800:]
    res = json.loads(p.stdout)
    assert res["plot"] is None and res["plots_error"].endswith("No space left on device")
    assert abs(res["slope_cm_per_count"] - 0.0007239) < 2e-5 and res["r2"] > 0.999
    assert "error: figures not written" in p.stderr and "Traceback" not in p.stderr
    for bad, says in ((tmp_path, "a folder, not a file"), ("/proc/x.png", "cannot write to "
                                                                        "--plot /proc")):
        p = subprocess.run([sys.executable, "-m", "host.cli", "calibrate", "--sensor", "laser",
                            "--plot", str(bad), "--json"], capture_output=True, text=True,
                           timeout=120)
        assert p.returncode == 2 and says in p.stderr and p.stdout == ""


# -- plants the adaptive model lost on seeds it was not developed on (701-740, session 21) -------

def _plant(x, lean=0.0, leaves=(), ident=0, d=4.75, d_up=4.1, lateral=200.0, height=250.0):
    from sim.plants import Stem
    return Stem("plant", x, lateral, height, d, d_up, lean, leaves, ident, 0.0)


def _passes_losing_a_plant(row, speed, seeds=range(1, 21)):
    from host.experiments.soybean import run_pass
    lost = 0
    for seed in seeds:
        outs, *_ = run_pass(row, speed, "adaptive", seed)
        lost += any(o.kind == "plant" and not o.safe for o in outs)
    return lost


def test_a_leaning_stem_behind_its_low_leaf_passes_the_comb_open():
    """Seed 720's plant 26: a low leaf hangs across the lower beam from 15 mm ahead of the stem
    to 9 mm behind it, nearer the sensor than the stem, and the stem leans 2.8 deg forward.
    The lower beam sees only the leaf, so the plant is placed where the upper beam saw the stem,
    8.2 mm behind its foot: the comb stood 0.92-0.99 open at the foot on 8 of 20 passes. Its
    window now covers the leaf's run as well."""
    from sim.plants import Leaf
    row = [_plant(550.0, ident=1), _plant(650.0, ident=2),
           _plant(750.2, 0.0486, (Leaf(-15.1, 8.8, 69.4, 78.9, -20.0),), 3, 4.73, 4.22),
           _plant(850.0, ident=4)]
    assert _passes_losing_a_plant(row, 0.2) == 0


def test_a_leaf_split_by_the_stem_in_front_of_it_is_seen_as_one_leaf_at_speed():
    """Seed 727's plant 15 at 0.8 m/s: a 31 mm leaf 34 mm behind its stem. The stem's crossing
    left one record, so the lower beam saw the leaf as two runs either side of it, each just
    narrower than a leaf and at the leaf's depth, and neither matched the stem's upper run
    (3 of 20 passes lost). The two runs are now one leaf, placed at the upper detection."""
    from sim.plants import Leaf
    row = [_plant(343.5, ident=1), _plant(443.5, ident=2),
           _plant(543.5, 0.0127, (Leaf(-14.1, 17.3, 69.5, 81.4, 34.0),), 3, 4.72, 3.86),
           _plant(643.5, ident=4)]
    assert _passes_losing_a_plant(row, 0.8, range(1, 41)) == 0


def _weed(x, ident, height=220.0, d=2.4, d_up=1.6, lateral=200.0):
    from sim.plants import Stem
    return Stem("weed", x, lateral, height, d, d_up, 0.0, (), ident, 0.0)


def test_a_tall_weed_just_ahead_of_a_stem_is_withdrawn_before_its_window_opens():
    """At 0.8 m/s a tall weed (it reaches the upper beam; the widths cannot tell its stalk from
    a stem there) 15 mm ahead of a plant, on the spacing window of the plant before: it is
    taken for a plant first, and its window opens some 26 mm after its centre. The stem behind
    it, on the grid the weed is off, is judged as soon as its runs have ended (not m past its
    centre) in the timed interrupt, and withdraws the weed in time: the comb does not open for
    it. Until session 26 (a trial only under the same upper run as the plant of the same call,
    and the classifier and the comb command in the 10 ms scan) it was withdrawn too late on 14
    of these 20 passes."""
    from host.experiments.soybean import run_pass
    row = [_plant(150.0, ident=1), _plant(250.0, ident=2), _plant(350.0, ident=3),
           _weed(435.0, 1000), _plant(450.0, ident=4), _plant(550.0, ident=5)]
    taken = lost = 0
    for seed in range(1, 21):
        outs, *_ = run_pass(row, 0.8, "adaptive", seed)
        taken += any(o.kind == "weed" and o.recognised for o in outs)
        lost += any(o.kind == "plant" and not o.safe for o in outs)
    assert (taken, lost) == (0, 0)
