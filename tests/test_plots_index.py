"""The experiments' figures index that the web monitor's page lists (host.plots_index)."""

import json

from host import plots_index


def test_record_keeps_every_experiments_last_figures(tmp_path, monkeypatch):
    index = tmp_path / "sub" / "index.json"
    monkeypatch.setenv("FIELDPLC_PLOTS_INDEX", str(index))
    plots_index.record("boom-tracking", ["a.png", "b.png"])
    plots_index.record("spray-deposition", [str(tmp_path / "c.png")])
    plots_index.record("boom-tracking", ["d.png"])
    plots_index.record("nothing", [])
    got = json.loads(index.read_text())
    assert set(got) == {"boom-tracking", "spray-deposition"}
    assert [p.rsplit("/", 1)[-1] for p in got["boom-tracking"]["paths"]] == ["d.png"]
    assert all(p.startswith("/") for e in got.values() for p in e["paths"])


def test_a_broken_index_is_replaced(tmp_path, monkeypatch):
    index = tmp_path / "index.json"
    index.write_text("{not json")
    monkeypatch.setenv("FIELDPLC_PLOTS_INDEX", str(index))
    plots_index.record("run", ["session.png"])
    assert list(json.loads(index.read_text())) == ["run"]


def test_an_experiment_with_plots_records_them(tmp_path, monkeypatch, capsys):
    from host.cli import main
    index = tmp_path / "index.json"
    monkeypatch.setenv("FIELDPLC_PLOTS_INDEX", str(index))
    assert main(["experiment", "vision-kalman", "--frames", "6", "--plots", str(tmp_path),
                 "--json", "--quiet"]) == 0
    capsys.readouterr()
    got = json.loads(index.read_text())
    assert got["vision-kalman"]["paths"] == [str(tmp_path / "vision-kalman.png")]
