"""The laser sensor's 4-20 mA output and the EM AE04's two conversion models."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plc.analog import ma_to_raw
from sim.plants import rod
from sim.ranging import AI_MODELS, AnalogChannel, LaserSpec, RangingSensor

SPEED = 0.3   # mm per ms (0.3 m/s)
ROD_X = 100.0


def sensor(seed=1, diameter=4.0):
    rng = np.random.default_rng(seed)
    return RangingSensor(LaserSpec(), 70.0, [rod(diameter, ROD_X)], lambda t: SPEED * t, rng), rng


def stem_ma(s):
    return s.ma_for_distance(200.0 - 2.0)     # nearest point of a 4 mm rod at 200 mm


def test_instant_model_samples_the_output_at_each_conversion():
    s, rng = sensor()
    ch = AnalogChannel.for_model("instant", s, rng)
    assert (ch.period_ms, ch.integration_ms) == (2.5, 0.0)
    for t in np.arange(300.0, 400.0, 0.7):
        k = np.floor((t - ch.phase_ms) / 2.5)
        assert ch.raw(float(t)) == ma_to_raw(s.output_ma(ch.phase_ms + k * 2.5))


@settings(max_examples=60, deadline=None)
@given(t=st.floats(min_value=250.0, max_value=450.0), seed=st.integers(0, 2**32 - 1))
def test_integrating_conversion_is_the_mean_over_its_window(t, seed):
    s, rng = sensor(seed)
    ch = AnalogChannel.for_model("integrating", s, rng)
    assert (ch.period_ms, ch.integration_ms) == (0.625, 2.5)
    fine = np.linspace(t - 2.5, t, 2001)[:-1] + 2.5 / 4000
    samples = [s.output_ma(float(x)) for x in fine]
    got = ch.mean_ma(t)
    assert got == pytest.approx(float(np.mean(samples)), abs=0.02)
    assert min(samples) - 1e-9 <= got <= max(samples) + 1e-9


def test_integrating_conversions_mix_the_stem_into_its_edges():
    """A conversion that straddles an edge reads between the stem and the out-of-range current
    (a distance formula (3)'s n-test rejects); the instant model never does."""
    for model, want_mixed in (("instant", False), ("integrating", True)):
        s, rng = sensor(3)
        ch = AnalogChannel.for_model(model, s, rng)
        lo, hi = stem_ma(s) + 0.5, LaserSpec().out_of_range_ma - 0.1
        mixed = [t for t in np.arange(300.0, 400.0, 0.125) if lo < ch.mean_ma(float(t)) < hi]
        assert bool(mixed) == want_mixed, model


def test_a_50_hz_integration_smears_a_stem_away():
    """Sec. 3.1: with the default 50 Hz rejection (20 ms integration) the laser could not show a
    stem's diameter: at 0.3 m/s no conversion reads within n = 9 mm of the stem any more."""
    s, rng = sensor(5)
    ch = AnalogChannel(s, rng, period_ms=5.0, integration_ms=20.0)
    d_stem = 198.0
    slope, intercept = 0.007239, 80.05         # formula (1) in mm per count, mm
    near = []
    for t in np.arange(280.0, 420.0, 0.5):
        raw = ma_to_raw(ch.mean_ma(float(t)))
        if abs(slope * raw + intercept - d_stem) <= 9.0:
            near.append(t)
    assert not near
    s2, rng2 = sensor(5)
    ch400 = AnalogChannel.for_model("integrating", s2, rng2)
    assert any(abs(slope * ma_to_raw(ch400.mean_ma(float(t))) + intercept - d_stem) <= 9.0
               for t in np.arange(280.0, 420.0, 0.5))


def test_bad_models_and_periods_are_refused():
    s, rng = sensor()
    with pytest.raises(ValueError, match="'fast'.*instant, integrating"):
        AnalogChannel.for_model("fast", s, rng)
    with pytest.raises(ValueError, match="period_ms"):
        AnalogChannel(s, rng, period_ms=0.0)
    assert AI_MODELS == ("instant", "integrating")


def test_integrating_experiment_is_deterministic():
    from host.experiments.soybean import run_pass
    a = run_pass([rod(5.0, 150.0)], 0.3, "paper-optimized", 11, ai_model="integrating")[3]
    b = run_pass([rod(5.0, 150.0)], 0.3, "paper-optimized", 11, ai_model="integrating")[3]
    assert a.lower_runs == b.lower_runs and a.lower_runs


def test_a_leaf_exactly_as_wide_as_its_stem_and_at_its_distance_is_still_seen():
    """Footprints that tie on place and distance: a stem and a leaf of the same width at the
    same depth (hypothesis found it: sorting them compared the leaf's missing centre)."""
    from sim.plants import Leaf, Stem
    stem = Stem("plant", ROD_X, 200.0, 300.0, 4.0, 3.0, 0.0,
                (Leaf(-2.0, 2.0, 60.0, 80.0, 0.0),), 0)
    s = RangingSensor(LaserSpec(), 70.0, [stem], lambda t: SPEED * t, np.random.default_rng(1))
    assert s.distance_at_travel(ROD_X) == pytest.approx(198.0, abs=0.01)   # the stem's front
    assert s.distance_at_travel(ROD_X + 10.0) is None
