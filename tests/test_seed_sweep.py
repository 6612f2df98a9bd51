"""`fieldplc experiment NAME --seeds A-B`: one run per seed, every cell across the seeds."""

import json

import pytest

from host.cli import main
from host.experiments import seeds as K
from host.experiments.soybean import (points_bars, points_experiment, recognition_bars,
                                      recognition_experiment)


def test_parse_seeds():
    assert K.parse_seeds("1-4") == [1, 2, 3, 4]
    assert K.parse_seeds("7") == [7]
    assert K.parse_seeds("3, 1-2,3") == [3, 1, 2]
    for bad, word in (("1-x", "'1-x'"), ("5-2", "'5-2'"), ("", "empty"), ("1,,2", "empty"),
                      ("-3", "'-3'"), ("0-5000", "more than")):
        with pytest.raises(ValueError, match=word):
            K.parse_seeds(bad)


def test_points_sweep_is_each_seeds_own_run_whatever_the_workers():
    one = K.points_sweep([1, 2], repeats=1, jobs=1)
    two = K.points_sweep([1, 2], repeats=1, jobs=2)
    assert one == two
    for p, seed in zip(one["per_seed"], [1, 2]):
        r = points_experiment(seed=seed, repeats=1)
        assert p == {"seed": seed, "bars_missed": points_bars(r)}
    c = one["cells"]["0.3"]["5"]
    means = [points_experiment(seed=s, repeats=1)["points"]["0.3"]["5"][0] for s in (1, 2)]
    assert (c["min"], c["max"]) == (min(means), max(means))
    assert c["mean"] == pytest.approx(sum(means) / 2)
    assert 0 <= c["seeds_within_bar"] <= 2 and c["paper"] == 2


def test_recognition_sweep_summarises_the_seeds_runs():
    res = K.recognition_sweep([3, 4], passes=1, jobs=2)
    runs = [recognition_experiment(seed=s, passes=1) for s in (3, 4)]
    assert [p["bars_missed"] for p in res["per_seed"]] == [recognition_bars(r) for r in runs]
    assert res["seeds_meeting_all_bars"] == sum(not recognition_bars(r) for r in runs)
    for model, row in res["cells"].items():
        for speed, c in row.items():
            vals = [r["rates"][model][speed] for r in runs]
            assert c["min"] == min(vals) and c["max"] == max(vals)
            assert c["min"] <= c["mean"] <= c["max"]
            if c["paper"] is not None:
                # the sweep counts a seed within the bar exactly when recognition_bars does
                # not name that cell
                named = f"{model} at {speed} m/s:"
                assert c["seeds_within_bar"] == sum(
                    not any(b.startswith(named) for b in recognition_bars(r)) for r in runs)
                assert c["seeds_within_bar"] == sum(abs(v - c["paper"]) <= 0.15 for v in vals)
    assert res["cells"]["adaptive"]["0.2"]["bar"] == 0.99
    assert res["diameter_window"]["plants"] == 8


def test_diameter_window_from_the_bars():
    w = K.diameter_window()
    # P(0.4) = 0.75 P(0.3) - 0.25: >= 87.5 - 15 % at 0.3 and <= 18.75 + 15 % at 0.4
    assert w["p03_window"] == [0.725, 0.7833]
    assert w["window_width"] == pytest.approx(0.0583, abs=1e-4)
    assert w["binomial_sd"] == pytest.approx(0.034, abs=5e-4)
    # the same line through height+diameter (87.5 / 20) and paper-unoptimized (88.75 / 22.5):
    # all three hold only between 73.75 % (unoptimized at 0.3) and 78.33 % (diameter at 0.4)
    assert w["models"] == {"diameter": [0.725, 0.7833], "height+diameter": [0.725, 0.8],
                           "paper-unoptimized": [0.7375, 0.8333]}
    assert w["common"] == [0.7375, 0.7833] and w["common_middle"] == pytest.approx(0.7604,
                                                                                  abs=1e-4)


def test_cli_seeds_json_and_refusals(capsys):
    assert main(["experiment", "soybean-points", "--seeds", "1-2", "--repeats", "1",
                 "--jobs", "1", "--json", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    res = json.loads(out)
    assert res["seeds"] == [1, 2] and set(res["cells"]) == {"0.2", "0.3", "0.4", "0.5"}
    assert main(["experiment", "soybean-points", "--seeds", "1-2", "--seed", "5"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["experiment", "soybean-points", "--seeds", "a"]) == 2
    assert "'a' is not a seed" in capsys.readouterr().err
    assert main(["experiment", "soybean-points", "--seeds", "1", "--jobs", "0"]) == 2
    assert "--jobs" in capsys.readouterr().err


def test_boom_sweep_summarises_the_seeds_runs():
    from host.experiments.boom import tracking_bars, tracking_experiment
    res = K.boom_sweep([1, 2], passes=1, field_passes=1, jobs=2)
    runs = [tracking_experiment(seed=s, passes=1, field_passes=1) for s in (1, 2)]
    assert [p["bars_missed"] for p in res["per_seed"]] == [tracking_bars(r) for r in runs]
    for layout, ctls in res["layouts"].items():
        for ctl, c in ctls.items():
            vals = [r["layouts"][layout][ctl]["mean_abs_cm"] for r in runs]
            assert (c["mean_abs_cm"]["min"], c["mean_abs_cm"]["max"]) == (min(vals), max(vals))
    for i, row in enumerate(res["field"]):
        vals = [r["field"][i]["within_15cm"] for r in runs]
        assert row["controller"] == runs[0]["field"][i]["controller"]
        assert row["within_15cm"]["min"] == min(vals)
    assert set(res["improved_speed_sweep"]) == set(runs[0]["improved_speed_sweep"])


def test_a_sweep_to_a_file_shows_progress_as_plain_lines():
    """stderr piped (a sweep left running in the background): lines, not a bar that only
    shows at the end; stdout stays one JSON object."""
    import json
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "host.cli", "experiment", "soybean-points",
                        "--seeds", "1-2", "--repeats", "1", "--jobs", "2", "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["seeds"] == [1, 2]
    lines = p.stderr.strip().splitlines()
    assert lines[-1].startswith("soybean-points seeds: 2/2 (100 %), ")
    assert lines[0].startswith("soybean-points seeds: 1/2 (50 %), ")


def test_windows_of_consecutive_seeds():
    paper = {"diameter": {"0.3": 0.875}}
    per = [{"rates": {"diameter": {"0.3": v}}} for v in [0.7] * 16 + [0.8] * 4]
    w = K.windows(per, paper, size=16)
    c = w["diameter"]["0.3"]
    assert w["size"] == 16 and c["windows"] == 5
    assert c["min"] == 0.7 and c["max"] == pytest.approx(0.725)
    assert c["within_bar"] == 1          # only the last window reaches 0.875 - 0.15
    assert K.windows(per[:15], paper, size=16) == {}
