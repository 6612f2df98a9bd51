"""The boom-tracking experiment's bars on a seed other than the default (a file of its own so
that the suite's two workers each take one of the two whole experiments)."""

from host.experiments.boom import tracking_bars, tracking_experiment


def test_the_same_conclusions_on_another_seed():
    # half the default passes (6 a sand-track cell, 3 a field cell): the bars hold on seeds 1-6
    # at these counts as at the defaults
    r = tracking_experiment(seed=1, passes=6, field_passes=3)
    assert r["passes"] == 6 and r["field_passes"] == 3
    assert tracking_bars(r) == []
