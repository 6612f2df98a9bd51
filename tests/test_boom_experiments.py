"""The boom-tracking experiment: DESIGN.md sec. 6 JSON, the issue's bars on two seeds, the
plots, bad options."""

import json

import pytest

from host.cli import main
from host.experiments.boom import LAYOUTS, PAPER_TABLE3, tracking_bars


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    import contextlib
    import io

    out = io.StringIO()
    plots = tmp_path_factory.mktemp("plots")
    with contextlib.redirect_stdout(out):
        # half the default passes (the bars hold at these counts on seeds 1-6 and the default
        # seed as at the defaults): the suite's longest fixture
        rc = main(["experiment", "boom-tracking", "--json", "--quiet", "--plots", str(plots),
                   "--passes", "6", "--field-passes", "3"])
    assert rc == 0
    return json.loads(out.getvalue())


def test_json_has_the_design_keys(default_run):
    r = default_run
    assert set(r["layouts"]) == set(LAYOUTS)
    for cells in r["layouts"].values():
        assert set(cells) == {"paper", "improved"}
        for m in cells.values():
            assert {"mean_abs_cm", "std_cm", "within_15cm"} <= set(m)
            assert 0.0 <= m["within_15cm"] <= 1.0 and m["points"] > 150   # 6 passes
    assert len(r["field"]) == 2 * len(PAPER_TABLE3)
    for row in r["field"]:
        assert {"navigation", "speed_m_s", "controller", "mean_abs_cm", "std_cm",
                "within_15cm", "within_30cm"} <= set(row)
        assert row["navigation"] in ("off", "on") and row["controller"] in ("paper", "improved")
    assert set(r["improved_speed_sweep"]) == {"0.5", "1", "1.5"}
    for cells in r["improved_speed_sweep"].values():
        assert set(cells) == set(LAYOUTS)
    assert len(r["plots"]) == 3


def test_the_issues_bars_hold_on_the_default_seed(default_run):
    assert default_run["bars_missed"] == []
    lay = default_run["layouts"]
    # oblique is the paper controller's worst layout; ours is better on every one
    assert max(LAYOUTS, key=lambda k: lay[k]["paper"]["mean_abs_cm"]) == "oblique"
    for cells in lay.values():
        assert cells["improved"]["mean_abs_cm"] < cells["paper"]["mean_abs_cm"]


def test_same_seed_same_run():
    from host.boom_session import run_tracking
    from host.experiments.boom import FIELD_RUNS

    nav, v, scenario = FIELD_RUNS[2]
    a = run_tracking(scenario, "paper", seed=9)
    b = run_tracking(scenario, "paper", seed=9)
    assert a[0] == b[0] and a[1].deviation_mm == b[1].deviation_mm
    # the field run without navigation at 0.67 m/s: the paper's Table 3 has 8.43 cm mean
    # deviation there; ours is within the bar's +-15 cm share and near that mean
    assert (nav, v) == ("off", 0.67)
    m = a[0]
    assert m["points"] > 50 and m["both_commanded"] == 0
    assert 3.0 < m["mean_abs_cm"] < 12.0 and m["within_15cm"] >= 0.8666


def test_bars_report_what_is_missed(default_run):
    r = json.loads(json.dumps(default_run))
    r["layouts"]["parallel"]["paper"]["mean_abs_cm"] = 20.0
    r["improved_speed_sweep"]["1"]["oblique"]["mean_abs_cm"] = 4.0
    fails = tracking_bars(r)
    assert any("paper on parallel" in f for f in fails)
    assert any("worst layout is parallel" in f for f in fails)
    assert any("improved on oblique at 1 m/s" in f for f in fails)


def test_bad_pass_counts_are_refused(capsys):
    assert main(["experiment", "boom-tracking", "--passes", "0", "--quiet"]) == 2
    assert "--passes (0)" in capsys.readouterr().err


def test_a_signal_stops_the_experiment_not_only_its_current_run():
    """Ctrl-C or SIGTERM during an experiment's run ends the experiment (KeyboardInterrupt,
    which the command line reports as interrupted), instead of going on with the next run."""
    import os
    import signal

    from host.boom_session import run_tracking

    class Kill:
        name = "kill"

        def __init__(self):
            self.scans = 0

        def open(self, image):
            pass

        def read_inputs(self, image, now_ms):
            self.scans += 1
            if self.scans == 50:
                os.kill(os.getpid(), signal.SIGTERM)

        def write_outputs(self, image, now_ms):
            pass

        def close(self):
            pass

    k = Kill()
    with pytest.raises(KeyboardInterrupt):
        run_tracking("parallel", "paper", length_m=2.0, extra_drivers=[k])
    assert 50 <= k.scans < 60
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
