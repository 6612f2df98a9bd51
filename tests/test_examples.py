"""plc/examples.py: the blinker and blink counter, scan by scan."""

from hypothesis import given, settings
from hypothesis import strategies as st

from plc.examples import BlinkCounter
from plc.image import ProcessImage


def _run(prog, scans, reset_at=(), half=500):
    img = ProcessImage()
    lamp, count = [], []
    for k in range(scans):
        img.update_system_bits(k == 0, 10 * k)
        img.I[0] = 1 if k in reset_at else 0
        prog.scan(img, 10 * k)
        lamp.append(img.get_bit("Q", 0, 0))
        count.append(img.read("VW0"))
    return lamp, count


def test_q0_0_blinks_500_ms_on_500_ms_off_and_vw0_counts_the_blinks():
    lamp, count = _run(BlinkCounter(), 400)
    # TON semantics: IN rises at scan 0, Q at scan 50 (500 ms); the off timer then runs
    # 500 ms too, and the on timer restarts one scan after it resets: a period of 102 scans
    ons = [k for k in range(1, 400) if lamp[k] and not lamp[k - 1]]
    offs = [k for k in range(1, 400) if lamp[k - 1] and not lamp[k]]
    assert ons == [50, 152, 254, 356]
    assert offs == [101, 203, 305]
    assert count[49] == 0 and count[50] == 1 and count[151] == 1 and count[152] == 2
    assert count[-1] == 4


@given(st.integers(1, 300))
@settings(max_examples=30)
def test_a_rising_i0_0_resets_the_count(k):
    lamp, count = _run(BlinkCounter(), 400, reset_at=(k,))
    assert count[k] == 0
    rising_after = sum(1 for j in range(k + 1, 400) if lamp[j] and not lamp[j - 1])
    assert count[-1] == rising_after


def test_the_first_scan_resets_the_count_and_the_half_period_is_a_parameter():
    prog = BlinkCounter(half_period_ms=100)
    img = ProcessImage()
    prog.blinks.CV = 7                     # left from before a restart
    img.update_system_bits(True, 0)
    prog.scan(img, 0)
    assert img.read("VW0") == 0
    lamp, _ = _run(BlinkCounter(half_period_ms=100), 60)
    assert [k for k in range(1, 60) if lamp[k] and not lamp[k - 1]] == [10, 32, 54]
