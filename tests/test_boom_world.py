"""The boom's simulated world: actuator, rows, vehicle, camera."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.boom_world import (ActuatorSpec, CameraSpec, GuidanceCamera, LinearActuator,
                            RowLayout, Vehicle, WobbleSpec, kalman_gain)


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
    ob = RowLayout("oblique", angle_deg=2.0, centre_mm=5000, half_span_mm=1000)
    assert ob.y_mm(8000) == pytest.approx(3000 * math.tan(math.radians(2)))
    assert ob.heading_deg(5500) == pytest.approx(2.0, abs=1e-6)
    short = RowLayout("oblique", angle_deg=3.5, centre_mm=7000, half_span_mm=180)
    assert short.y_mm(0) == -180 and short.y_mm(20000) == 180   # straight lead-in and out
    s = RowLayout("s-shape", amplitude_mm=120, wavelength_mm=8000, start_mm=0)
    assert s.y_mm(2000) == pytest.approx(120.0)
    with pytest.raises(ValueError, match="not one of"):
        RowLayout("zigzag")
    with pytest.raises(ValueError, match="spacing"):
        RowLayout("parallel", spacing_mm=0)


def test_plants_stand_along_the_row_with_their_scatter():
    rows = RowLayout("s-shape", np.random.default_rng(5), scatter_mm=10.0, length_mm=50000)
    xs = np.array([p[0] for p in rows.plants])
    e = np.array([p[1] - rows.y_mm(p[0]) for p in rows.plants])
    assert len(rows.plants) == 201 and np.all(np.diff(xs) > 0)
    assert abs(float(e.mean())) < 2.0 and 8.0 < float(e.std()) < 12.0
    again = RowLayout("s-shape", np.random.default_rng(5), scatter_mm=10.0, length_mm=50000)
    assert again.plants == rows.plants


def test_vehicle_wobble_statistics_kinematics_and_determinism():
    ys = []
    for seed in (1, 1):
        v = Vehicle(0.5, np.random.default_rng(seed), WobbleSpec(sd_mm=50.0, wavelength_mm=5000))
        track = []
        for _ in range(40000):
            x0, y0 = v.x_mm, v.y_mm
            v.step(10)
            track.append(v.y_mm)
            # the heading is the path's slope
            assert abs((v.y_mm - y0) / (v.x_mm - x0) - v.psi) < 0.05
        ys.append(track)
    assert ys[0] == ys[1]
    assert 30.0 < float(np.std(ys[0])) < 70.0
    assert v.x_mm == pytest.approx(200000.0)
    still = Vehicle(0.5, np.random.default_rng(1))
    still.step(10)
    assert still.y_mm == 0.0 and still.psi == 0.0
    with pytest.raises(ValueError, match="outside"):
        Vehicle(5.0, np.random.default_rng(1))
    with pytest.raises(ValueError, match="wobble"):
        Vehicle(0.5, np.random.default_rng(1), WobbleSpec(sd_mm=-1))


def test_kalman_gain_of_the_papers_constants():
    k = kalman_gain(0.1, 0.001)
    assert k == pytest.approx(0.095, abs=0.001)
    assert (1 - k) / k * 1000 / 30 + 42 == pytest.approx(358, abs=2)   # vision_lag_ms default


def test_camera_frame_rate_latency_filter_and_noise():
    rows = RowLayout("parallel", offset_mm=80.0)
    veh = Vehicle(0.5, np.random.default_rng(3))
    cam = GuidanceCamera(rows, veh, np.random.default_rng(4),
                         spec=CameraSpec(distorted_share=0.0, visual_sd_cm=0.0))
    got = []
    for k in range(3000):
        now = 10 * k
        veh.step(10)
        got += [(now, f) for f in cam.poll(now)]
    assert 880 <= len(got) <= 910                       # 30 fps over 30 s
    offs = np.array([f[1] for _, f in got[60:]])
    # the Kalman filter leaves about 0.22 of the extractor's 1.4 cm
    assert abs(offs.mean() - 8.0) < 0.2 and 0.15 < offs.std() < 0.5
    assert [f[2] for _, f in got[:5]] == [0, 1, 2, 3, 4]
    assert got[0][0] >= 42                               # delivered after the latency
    noisy = GuidanceCamera(rows, veh, np.random.default_rng(4),
                           spec=CameraSpec(visual_sd_cm=2.0, visual_bias_cm=0.5))
    o = np.array([noisy._frame()[1] for _ in range(6000)])
    assert abs(o.mean() - 8.5) < 0.3 and 1.7 < o.std() < 2.4


def test_camera_sees_the_vehicle_yaw():
    rows = RowLayout("parallel", offset_mm=0.0)
    veh = Vehicle(0.5, np.random.default_rng(3))
    veh.psi = math.radians(1.0)
    cam = GuidanceCamera(rows, veh, np.random.default_rng(4), l1_mm=2000.0)
    head, off = cam.true_guidance()
    assert head == pytest.approx(-1.0, abs=1e-6)
    a = math.radians(1.0)
    assert off == pytest.approx(-2000.0 * math.sin(a) * math.cos(a) / 10.0, rel=1e-9)
