"""The boom's simulated world: actuator, rows, vehicle, camera."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.boom_world import (ActuatorSpec, CameraSpec, GuidanceCamera, LinearActuator,
                            RowLayout, Vehicle)


@given(st.lists(st.tuples(st.booleans(), st.booleans(), st.integers(0, 100)), max_size=300),
       st.floats(0, 500))
@settings(max_examples=200)
def test_actuator_stays_in_its_stroke(cmds, start):
    a = LinearActuator(start_mm=start)
    for left, right, duty in cmds:
        a.step(left, right, duty, 10)
        assert 0.0 <= a.pos_mm <= 500.0
        assert a.limit_left == (a.pos_mm <= 0.0) and a.limit_right == (a.pos_mm >= 500.0)


def test_actuator_speed_encoder_and_both_ways_fault():
    a = LinearActuator(start_mm=100.0)
    for _ in range(100):
        a.step(False, True, 100, 10)          # 1 s at full PWM
    assert a.pos_mm == pytest.approx(340.0)
    assert abs(a.counts - 340.0 * ActuatorSpec().counts_per_mm) <= 1   # floor of the float sum
    a.step(True, True, 100, 10)
    assert a.both_commanded == 1
    with pytest.raises(ValueError, match="outside the stroke"):
        LinearActuator(start_mm=600.0)


def test_row_layouts():
    assert RowLayout("parallel", offset_mm=50).y_mm(12345) == 50
    ob = RowLayout("oblique", angle_deg=2.0)
    assert ob.y_mm(10000) == pytest.approx(10000 * math.tan(math.radians(2)))
    assert ob.heading_deg(500) == pytest.approx(2.0, abs=1e-6)
    s = RowLayout("s-shape", amplitude_mm=120, wavelength_mm=8000)
    assert s.y_mm(2000) == pytest.approx(120.0)
    with pytest.raises(ValueError, match="not one of"):
        RowLayout("zigzag")


def test_vehicle_wobble_statistics_and_determinism():
    ys = []
    for seed in (1, 1):
        v = Vehicle(0.5, np.random.default_rng(seed), wobble_sd_mm=50.0, wobble_len_mm=2000.0)
        track = []
        for _ in range(20000):
            v.step(10)
            track.append(v.y_mm)
        ys.append(track)
    assert ys[0] == ys[1]
    assert 30.0 < float(np.std(ys[0])) < 70.0
    assert v.x_mm == pytest.approx(100000.0)


def test_camera_frame_rate_latency_and_noise():
    rows = RowLayout("parallel", offset_mm=80.0)
    veh = Vehicle(0.5, np.random.default_rng(3))
    cam = GuidanceCamera(rows, veh, np.random.default_rng(4),
                         spec=CameraSpec(distorted_share=0.0))
    got = []
    for k in range(3000):
        now = 10 * k
        veh.step(10)
        got += [(now, f) for f in cam.poll(now)]
    assert 880 <= len(got) <= 910                       # 30 fps over 30 s
    offs = np.array([f[1] for _, f in got])
    assert abs(offs.mean() - 8.0) < 0.2 and 0.9 < offs.std() < 1.3
    assert [f[2] for _, f in got[:5]] == [0, 1, 2, 3, 4]
    assert got[0][0] >= 42                               # delivered after the latency
