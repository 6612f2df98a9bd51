"""--explain: every plant lost and every weed taken for a plant gets one record that says why,
from the classifier's own decision word (plc.soybean WHY_* bits)."""

import json
import subprocess
import sys

import pytest

from host.experiments.explain import conditions, explained_pass, summarise
from plc.soybean import (M_DIAMETER, WHY_DIAMETER, WHY_FIRST, WHY_HEIGHT, WHY_PLANT,
                         WHY_SPACING, RecordCounter, SoybeanClassifier)
from plc.soybean_params import STATUS_BASE, STATUS_WORDS
from sim.plants import Stem

STATUS = {name: STATUS_BASE + 2 * i for i, (name, _, _) in enumerate(STATUS_WORDS)}


def plant(x, d=4.8, d_up=4.2, height=250.0, ident=0):
    return Stem("plant", x, 200.0, height, d, d_up, 0.0, (), ident)


def weed(x, d=2.0, d_up=1.4, height=200.0, ident=1000):
    return Stem("weed", x, 200.0, height, d, d_up, 0.0, (), ident)


def test_a_short_plant_is_lost_on_the_height_condition_and_said_so():
    # plant 2 stops below the upper beam (170 mm): the height condition cannot hold
    row = [plant(150.0, ident=1), plant(250.0, height=150.0, ident=2), plant(350.0, ident=3)]
    outs, recs = explained_pass(row, 0.2, "height", seed=5)
    lost = [o.ident for o in outs if o.kind == "plant" and not o.safe]
    assert lost == [2]
    assert len(recs) == 1
    r = recs[0]
    assert r["outcome"] == "lost" and r["object"]["id"] == 2 and r["model"] == "height"
    assert r["failed"] == ["height (no upper run)"]
    assert r["verdict"].startswith("rejected: height")
    assert r["upper_runs"] == [] and r["lower_runs"] and r["lower_runs"][0]["c"] >= 2
    (d,) = r["decisions"]
    assert not d["conditions"]["height"] and not d["conditions"]["plant"]
    assert d["conditions"]["diameter"] and d["c"] == r["lower_runs"][0]["c"]


def test_a_thin_plant_is_lost_on_the_diameter_condition_at_speed():
    # a 2 mm stem at 0.3 m/s is in the beam for 8 ms, less than one 10 ms record: c <= 1
    # (the 10 mm rod before it gives c >= 3 on every phase)
    causes = []
    for seed in range(1, 9):
        row = [plant(150.0, d=10.0, d_up=9.0, ident=1), plant(250.0, d=2.0, d_up=1.8, ident=2)]
        outs, recs = explained_pass(row, 0.3, "diameter", seed=seed)
        assert [o.ident for o in outs if not o.safe] == [2]
        (r,) = recs
        if r["lower_runs"]:
            assert r["failed"] == ["diameter"] and r["decisions"][0]["c"] == 1
        else:       # the one record fell beside the stem
            assert r["failed"] == ["lower_beam"] and r["decisions"] == []
        causes += r["failed"]
    assert "diameter" in causes


def test_a_tall_weed_taken_by_the_height_model_names_the_decision():
    # 2.8 mm at both beams: 16 ms in each beam at 0.2 m/s, seen by at least one record
    row = [plant(150.0, ident=1), weed(200.0, d=2.8, d_up=2.8, ident=1000),
           plant(250.0, ident=2)]
    outs, recs = explained_pass(row, 0.2, "height", seed=9)
    (r,) = recs
    assert r["outcome"] == "weed_as_plant" and r["object"]["kind"] == "weed"
    assert r["verdict"].startswith("taken for a plant: height")
    assert r["failed"] == []


def test_a_weed_taken_for_a_plant_says_whether_a_right_decision_would_have_weeded_it():
    """The pass again without the weed: in the middle of a gap the comb is shut where it would
    have passed (a right decision weeds it); 12 mm before a plant the comb already stands open
    for that plant (spared whatever the classifier decides on it)."""
    mid = [plant(150.0, ident=1), weed(200.0, d=2.8, d_up=2.8, ident=1000),
           plant(250.0, ident=2)]
    _, (r,) = explained_pass(mid, 0.2, "height", seed=9)
    assert r["outcome"] == "weed_as_plant"
    assert r["spared_anyway"] is False and r["comb_without_it"] <= 0.5
    assert abs(r["nearest_plant_mm"]) == 50.0
    close = [plant(150.0, ident=1), weed(238.0, d=2.8, d_up=2.8, ident=1000),
             plant(250.0, ident=2)]
    _, (r,) = explained_pass(close, 0.2, "height", seed=9)
    assert r["outcome"] == "weed_as_plant"
    assert r["spared_anyway"] is True and r["comb_without_it"] > 0.5
    assert r["nearest_plant_mm"] == 12.0
    s = summarise([r])
    assert s["weeds_spared_anyway"] == [{"model": "height", "speed": "0.2", "count": 1}]


def test_a_run_with_nothing_lost_reports_nothing():
    row = [plant(150.0 + 100.0 * i, ident=i) for i in range(6)]
    outs, recs = explained_pass(row, 0.2, "paper-optimized", seed=11)
    assert all(o.safe for o in outs) and recs == []
    assert summarise(recs) == {"lost": 0, "weeds_as_plants": 0, "lost_by_cause": [],
                               "weeds_by_decision": [], "weeds_spared_anyway": []}


def test_records_are_the_same_with_the_generated_st():
    row = [plant(150.0, ident=1), plant(250.0, height=150.0, ident=2),
           weed(300.0, d=4.0, d_up=4.0)]
    _, a = explained_pass(row, 0.3, "height", seed=4)
    _, b = explained_pass(row, 0.3, "height", seed=4, engine="st")
    assert a == b and len(a) == 2


def test_the_trace_covers_the_object_and_the_comb():
    row = [plant(150.0, ident=1), plant(250.0, height=150.0, ident=2)]
    _, (r,) = explained_pass(row, 0.2, "height", seed=5, trace=True)
    t = r["trace"]
    assert len(t["x_mm"]) == len(t["lower_mm"]) == len(t["upper_mm"]) == len(t["comb_open"])
    assert min(t["x_mm"]) < 250.0 < max(t["x_mm"])
    assert any(v is not None for v in t["lower_mm"])      # the stem on the lower beam
    assert all(v is None for v in t["upper_mm"])           # nothing on the upper one
    assert max(t["comb_open"]) < 1.0                       # the comb stayed shut on it


def test_the_decision_word_names_what_held():
    lo, up = RecordCounter(), RecordCounter()
    c = SoybeanClassifier(model=M_DIAMETER)
    pos = 0
    for d in [300.0] * 3 + [200.0] * 3 + [300.0] * 20:     # one run of c = 3 on the lower beam
        lo(d, True, pos)
        up(300.0, True, pos)
        c(pos, lo, up)
        pos += 30
    assert c.objects == 1 and c.plants == 1
    why = c.dec_why[1]
    assert why == c.last_why == WHY_DIAMETER | WHY_SPACING | WHY_FIRST | WHY_PLANT
    assert not why & WHY_HEIGHT and c.dec_c[1] == 3 and c.dec_up_width[1] == -1
    assert conditions(why)["diameter"] and not conditions(why)["height"]


def test_the_status_block_shows_the_last_decision():
    from host.experiments.soybean import run_pass
    row = [plant(150.0, ident=1), plant(250.0, height=150.0, ident=2)]
    _, _, program, _ = run_pass(row, 0.2, "height", seed=5)
    assert program.status[12] == program.classifier.last_why
    assert not program.status[12] & WHY_PLANT          # the last one, plant 2, was rejected
    assert list(STATUS)[12] == "last_decision"


def _cli(*args):
    p = subprocess.run([sys.executable, "-m", "host.cli", *args], capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return p


def test_cli_recognition_explain_json_and_plots(tmp_path):
    p = _cli("experiment", "soybean-recognition", "--models", "diameter", "--passes", "1",
             "--seed", "3", "--explain", "--plots", str(tmp_path), "--json", "--quiet")
    res = json.loads(p.stdout)
    assert set(res["rates"]) == {"diameter"}
    recs = res["explain"]
    lost = round((1 - res["rates"]["diameter"]["0.4"]) * 8)
    assert lost > 0      # the diameter condition collapses at 0.4 m/s (Table 4)
    assert sum(r["outcome"] == "lost" and r["speed"] == "0.4" and r["row"] == "plants"
               for r in recs) == lost
    assert all("trace" not in r for r in recs)
    assert res["explain_summary"]["lost"] == sum(r["outcome"] == "lost" for r in recs)
    assert len(res["explain_plots"]) == len(recs) and all(
        (tmp_path / f.split("/")[-1]).stat().st_size > 10000 for f in res["explain_plots"])


def test_cli_refuses_an_unknown_model():
    p = subprocess.run([sys.executable, "-m", "host.cli", "experiment", "soybean-recognition",
                        "--models", "adaptive,tall", "--json"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode != 0 and "tall" in p.stderr and "Traceback" not in p.stderr


def test_cli_run_explain(tmp_path):
    p = _cli("run", "--seconds", "6", "--speed", "0.4", "--model", "diameter", "--explain",
             "--json", "--quiet")
    res = json.loads(p.stdout)
    assert res["explain_summary"]["lost"] == sum(r["outcome"] == "lost" for r in res["explain"])
    lost = res["plants"] - round(res["plants_safe"] * res["plants"])
    assert res["explain_summary"]["lost"] == lost > 0
    p = _cli("run", "--seconds", "6", "--speed", "0.4", "--model", "diameter", "--explain",
             "--quiet")
    assert "explain: plants lost and weeds taken for plants" in p.stdout
