"""CAN guidance link on python-can's virtual interface."""

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.can_link import (GUIDANCE_BASE, FrameError, Guidance, GuidanceReceiver,
                           GuidanceSender, decode_guidance, encode_guidance, load_dbc, open_bus,
                           record, replay_log)
from plc.image import ProcessImage


def _bus(channel):
    return open_bus("virtual", channel)


@given(st.floats(-90, 90), st.floats(-100, 100), st.floats(0, 1000), st.integers(0, 255),
       st.booleans(), st.integers(0, 100))
@settings(max_examples=300)
def test_every_message_round_trips_within_half_a_scale_step(h, o, a, k, valid, q):
    g = decode_guidance(encode_guidance(Guidance(h, o, a, k, valid, q)))
    assert abs(g.heading_deg - h) <= 0.005 + 1e-9
    assert abs(g.offset_cm - o) <= 0.005 + 1e-9
    assert abs(g.aim_distance_cm - a) <= 0.05 + 1e-9
    assert (g.frame_counter, g.valid, g.quality_pct) == (k, valid, q)


def test_out_of_range_values_cannot_be_sent():
    with pytest.raises(FrameError, match="heading_deg"):
        encode_guidance(Guidance(95.0, 0.0, 100.0, 0))


@pytest.mark.parametrize("frame, words", [
    (can.Message(arbitration_id=0x102, data=bytes(8), is_extended_id=False), "unknown CAN ID"),
    (can.Message(arbitration_id=0x101, data=bytes(5), is_extended_id=False), "DLC 5"),
    (can.Message(arbitration_id=0x101, data=bytes.fromhex("ff7f000000000000"),
                 is_extended_id=False), "heading_deg = 327.67 outside"),
    (can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=True), "unknown CAN ID"),
])
def test_bad_frames_are_rejected_with_a_reason(frame, words):
    with pytest.raises(FrameError, match=words):
        decode_guidance(frame)


def test_receiver_takes_the_newest_valid_frame_and_counts_bad_ones():
    tx, rx = _bus("t1"), _bus("t1")
    try:
        s = GuidanceSender(tx)
        s.send(1.0, 2.0, 150.0)
        tx.send(can.Message(arbitration_id=0x101, data=bytes(3), is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False))
        s.send(-3.25, 12.5, 150.0)
        r = GuidanceReceiver(rx)
        img = ProcessImage()
        r.read_inputs(img, 0)
        # (0x7FF is another ECU's frame: counted apart, not refused)
        assert r.received == 2 and r.bad_frames == 1 and r.other_frames == 1
        assert img.read(f"VW{GUIDANCE_BASE}", signed=True) == -325
        assert img.read(f"VW{GUIDANCE_BASE + 2}", signed=True) == 1250
        assert img.read(f"VB{GUIDANCE_BASE + 6}") == 1
        assert img.read(f"VB{GUIDANCE_BASE + 7}") == 3        # valid, new
        r.read_inputs(img, 10)                                 # nothing new
        assert img.read(f"VB{GUIDANCE_BASE + 7}") == 1
        assert img.read(f"VW{GUIDANCE_BASE + 10}") == 1                # the refused frame
    finally:
        tx.shutdown()
        rx.shutdown()


def test_udp_multicast_is_refused():
    with pytest.raises(ValueError, match="udp_multicast"):
        open_bus("udp_multicast", "x")


@pytest.mark.parametrize("ext", ["asc", "blf"])
def test_traffic_records_and_replays(tmp_path, ext):
    tx, mon, rx = _bus("t2"), _bus("t2"), _bus("t2")
    try:
        s = GuidanceSender(tx)
        for k in range(5):
            s.send(0.5 * k, -1.0 * k, 120.0)
        path = str(tmp_path / f"g.{ext}")
        assert record(mon, path, 30.0, max_frames=5) == 5     # the five, however slow
        while rx.recv(timeout=0.0) is not None:
            pass
        assert replay_log(path, tx) == 5
        got = [decode_guidance(rx.recv(timeout=1.0)) for _ in range(5)]
        assert [g.frame_counter for g in got] == [0, 1, 2, 3, 4]
        assert got[4].heading_deg == pytest.approx(2.0)
    finally:
        for b in (tx, mon, rx):
            b.shutdown()


def test_dbc_is_the_single_source_of_layouts():
    db = load_dbc()
    assert {m.name for m in db.messages} == {"GUIDANCE", "BOOM_STATUS"}
    assert db.get_message_by_name("GUIDANCE").frame_id == 0x101


@pytest.mark.parametrize("threaded", [False, True])
def test_other_ecus_traffic_on_a_shared_bus_is_neither_an_error_nor_a_delay(threaded):
    # a tractor's bus carries other ECUs' frames: each was counted a refused frame (VW1210
    # climbing, "unknown CAN ID" as the last error), and with 64 frames taken a scan a busy
    # bus queued the guidance behind them, ever later
    import time as _t
    tx, other, rx = _bus("shared"), _bus("shared"), _bus("shared")
    try:
        s = GuidanceSender(tx)
        r = GuidanceReceiver(rx, threaded=threaded)
        img = ProcessImage()
        r.open(img)
        for k in range(1000):                   # 1000 frames of others, then our guidance
            other.send(can.Message(arbitration_id=0x18FEF100 + (k & 7), data=bytes(8),
                                   is_extended_id=True))
            if k % 250 == 0:
                other.send(can.Message(arbitration_id=0x0C0 + (k & 3), data=bytes(8),
                                       is_extended_id=False))
        s.send(2.5, -7.0, 150.0)
        if threaded:
            _t.sleep(0.3)                       # python-can's thread takes the bus
        r.read_inputs(img, 0)
        assert r.received == 1 and r.bad_frames == 0 and r.last_error == ""
        assert img.read(f"VW{GUIDANCE_BASE}", signed=True) == 250     # this scan, not later
        assert img.read(f"VW{GUIDANCE_BASE + 10}") == 0
        if not threaded:
            assert r.other_frames == 1004
        r.close()
    finally:
        for b in (tx, other, rx):
            b.shutdown()
