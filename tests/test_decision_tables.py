"""plc/ decides on the generated scenarios of tests/decision_tables.py exactly what was recorded
in tests/data/decision_tables.json: every plant made or withdrawn by the classifier, every edge
of the soybean and boom programs' outputs, fault, state and counter words, and the whole status
block in digests of 100 scans. After an intended change of the logic:
``python -m tests.decision_tables --update`` and read the diff (docs/testing.md)."""

import pytest

from tests import decision_tables as dt

RECORDED = dt.load()


def test_the_tables_hold_every_scenario_and_the_scenarios_decide_things():
    """A table with nothing in it pins nothing: every kind of decision occurs in it."""
    for table, n in dt.SCENARIOS.items():
        assert len(RECORDED[table]) == n, f"{table}: python -m tests.decision_tables --update"
    cls = RECORDED["classifier"]
    plants = [row["end"][1] for row in cls]
    rejected = [row["end"][2] for row in cls]
    assert sum(plants) > 200 and sum(rejected) > 200
    assert all(p > 0 for p in plants[:6])            # every model makes plants
    assert any(row["end"][3] > 0 for row in cls)     # the adaptive model withdraws some
    soy = RECORDED["soybean"]
    faults = {ch[4] for row in soy for ch in row["changes"]}
    assert {1, 2, 4, 8} <= {f & b for f in faults for b in (1, 2, 4, 8)}
    assert any(ch[8] for row in soy for ch in row["changes"])          # a refused block
    combs = [sum(1 for a, b in zip(row["changes"], row["changes"][1:]) if a[1] & 1 != b[1] & 1)
             for row in soy]
    assert sum(combs) > 200 and sorted(combs)[len(combs) // 2] > 10
    boom = RECORDED["boom"]
    states = {ch[2] for row in boom for ch in row["changes"]}
    assert len(states) >= 3
    assert {1, 2, 4} <= {ch[3] & b for row in boom for ch in row["changes"] for b in (1, 2, 4)}


@pytest.mark.parametrize("k", range(dt.SCENARIOS["classifier"]))
def test_the_classifier_decides_as_recorded(k):
    got = dt.compute("classifier", k)
    assert got == RECORDED["classifier"][k], dt.first_difference(RECORDED["classifier"][k], got)


@pytest.mark.parametrize("k", range(dt.SCENARIOS["soybean"]))
def test_the_soybean_program_decides_as_recorded(k):
    got = dt.compute("soybean", k)
    assert got == RECORDED["soybean"][k], dt.first_difference(RECORDED["soybean"][k], got)


@pytest.mark.parametrize("k", range(dt.SCENARIOS["boom"]))
def test_the_boom_program_decides_as_recorded(k):
    got = dt.compute("boom", k)
    assert got == RECORDED["boom"][k], dt.first_difference(RECORDED["boom"][k], got)


def test_a_changed_decision_is_reported_where_it_changed():
    row = RECORDED["classifier"][0]
    moved = {**row, "events": [list(e) for e in row["events"]]}
    moved["events"][1][1] = [p + 1 for p in moved["events"][1][1]]
    assert dt.first_difference(row, moved).startswith("events[1]: recorded [")
