"""The two PROGRAMs run as their generated ST (--engine st) give the Python's outputs: every
decision-table scenario, a recognition pass and a boom run scan by scan, a replayed log, a run's
report."""

from __future__ import annotations

import json

import pytest

from host.cli import main
from tests import decision_tables as dt

# -- the two PROGRAMs: whole scenarios, Python engine against ST engine -------------------------

_RECORDED = dt.load()


@pytest.mark.parametrize("k", range(dt.SCENARIOS["soybean"]))
def test_the_soybean_program_as_st_decides_as_recorded(k):
    """Every scenario of the soybean decision table (every model, INT0 for the adaptive one,
    faults, parameter writes good and bad, encoder origins near the wrap) run on the generated
    PROGRAM Soybean: every output edge, every status word digest and the parameter block equal
    the Python's recorded ones."""
    got = dt.run_soybean(dt.soybean_scenario(k), engine="st")
    assert got == _RECORDED["soybean"][k], dt.first_difference(_RECORDED["soybean"][k], got)


@pytest.mark.parametrize("k", range(dt.SCENARIOS["boom"]))
def test_the_boom_program_as_st_decides_as_recorded(k):
    got = dt.run_boom(dt.boom_scenario(k), engine="st")
    assert got == _RECORDED["boom"][k], dt.first_difference(_RECORDED["boom"][k], got)


# -- the engines on the bench: a whole pass, a boom run, a replayed log ----------------------------

def test_a_recognition_pass_and_a_boom_run_are_identical_scan_by_scan_on_either_engine():
    from host.st.compare import boom_run, soybean_pass
    for model, v in (("adaptive", 0.5), ("paper-unoptimized", 0.3)):
        r = soybean_pass(model, v, seed=11)
        assert r["scans"] > 200 and r["differing"] == 0, r
    r = boom_run("s-shape", "improved", seed=5)
    assert r["scans"] > 2000 and r["differing"] == 0, r


def test_replay_on_the_st_engine_matches_a_log_recorded_with_python(tmp_path, capsys):
    prefix = str(tmp_path / "log")
    assert main(["run", "--seconds", "6", "--model", "adaptive", "--log", prefix, "--json",
                 "--quiet"]) == 0
    capsys.readouterr()
    logs = sorted(str(p) for p in tmp_path.glob("log-*.csv"))
    assert main(["replay", "--engine", "st", *logs, "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["scans"] == 600 and rep["mismatches"] == 0


def test_run_on_the_st_engine_reports_what_the_python_does(capsys):
    out = {}
    for engine in ("python", "st"):
        assert main(["run", "--seconds", "4", "--model", "paper-optimized", "--json", "--quiet",
                     "--engine", engine]) == 0
        out[engine] = json.loads(capsys.readouterr().out)
    keys = ("plants", "plants_safe", "plants_recognised", "weeds", "weeds_as_plants",
            "weeds_weeded", "faults", "scans")
    assert {k: out["st"][k] for k in keys} == {k: out["python"][k] for k in keys}
    assert out["st"]["engine"] == "st"




@pytest.mark.parametrize("half", [500, 120])
def test_the_example_program_blinks_alike_on_either_engine(half):
    from host.runtime import Runtime, VirtualClock
    from host.st.engine import make_program
    from plc.examples import BlinkCounter

    seen = {}
    for engine in ("python", "st"):
        rt = Runtime(make_program(BlinkCounter(half), engine), clock=VirtualClock())
        rows = []
        for k in range(700):
            if k in (333, 334, 600):
                rt.image.I[0] |= 1          # I0.0: reset the counter on its rising edge
            else:
                rt.image.I[0] &= 0xFE
            rt.scan_at(10 * k)
            rows.append((rt.image.Q[0], rt.image.read("VW0")))
        seen[engine] = rows
    assert seen["st"] == seen["python"]
    assert max(w for _, w in seen["python"]) >= 3 and any(q & 1 for q, _ in seen["python"])
