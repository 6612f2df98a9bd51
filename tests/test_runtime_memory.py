"""Days, not minutes: the scan statistics in fixed memory (histograms and a bounded window of
the latest samples), the same figures as from every sample; a soft-PLC with all its drivers
for 10**6 scans in virtual time grows by less than 5 MB."""

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.runtime import Histogram, RecentSamples, Runtime, ScanStats, VirtualClock, percentile
from tests.budget import examples


@given(st.lists(st.integers(0, 10**12), min_size=1, max_size=400),
       st.sampled_from([0, 1, 25, 50, 90, 99, 99.9, 100]))
@settings(max_examples=examples(300), deadline=None)
def test_the_histograms_percentile_is_the_exact_ones_to_its_bucket(values, q):
    h = Histogram()
    for v in values:
        h.add(v)
    exact = percentile(sorted(values), q)
    got = h.percentile(q)
    assert got <= exact
    assert exact - got <= max(1.0, exact / 64.0)       # at most one bucket (1/64) below
    assert h.n == len(values) and h.max == max(values)
    if exact < 128:
        assert got == exact                             # small values are exact


def test_bucket_edges():
    for v in (0, 1, 127, 128, 129, 255, 256, 1000, 10**6, 2**40 + 5, 2**62):
        i = Histogram.index(v)
        assert Histogram.low(i) <= v < Histogram.low(i + 1)
        assert 0 <= i < Histogram.SIZE


def test_the_latest_samples_stay_bounded():
    r = RecentSamples("q")
    for i in range(5 * RecentSamples.KEEP):
        r.append(i)
    assert RecentSamples.KEEP <= len(r) <= 2 * RecentSamples.KEEP
    assert r[-1] == 5 * RecentSamples.KEEP - 1 and list(r[-3:]) == [r[-1] - 2, r[-1] - 1, r[-1]]


def test_the_summary_reads_the_histograms():
    s = ScanStats()
    for v in range(1000):
        s.add_duration(v * 1000)
        s.add_lateness(v * 100)
    m = s.summary()
    assert m["scan_us"]["max"] == 999.0 and 495 <= m["scan_us"]["median"] <= 500
    assert m["lateness_ms"]["max"] == 0.0999


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc")
def test_a_million_scans_with_every_driver_grow_the_process_by_less_than_5_mb(tmp_path):
    from host.modbus_server import ModbusTcpDriver
    from host.net import free_loopback_port as free_port
    from host.remote_io import RemoteIO, load_io_config
    from host.s7_server import S7Driver
    from host.servo_link import ServoLink
    from host.web.monitor import WebMonitorDriver
    from plc.examples import BlinkCounter

    io = tmp_path / "io.toml"
    io.write_text(f"[modules.a]\nurl = 'tcp://127.0.0.1:{free_port()}'\n"
                  "[[inputs]]\npoint = 'AIW16'\nmodule = 'a'\ntable = 'input'\naddress = 0\n"
                  "[[outputs]]\npoint = 'Q0.0'\nmodule = 'a'\ntable = 'coil'\naddress = 0\n")
    drivers = [ModbusTcpDriver("127.0.0.1", free_port()), S7Driver("127.0.0.1", free_port()),
               WebMonitorDriver("127.0.0.1", free_port()),
               ServoLink(f"socket://127.0.0.1:{free_port()}"),   # no drive: it keeps retrying
               RemoteIO(load_io_config(str(io)))]                # no module: stale, retrying
    rt = Runtime(BlinkCounter(), drivers, clock=VirtualClock())
    rt.run(scans=20000)          # warm: every server up, every buffer at its size
    before = _rss_mb()
    rt.run(scans=10**6)
    grown = _rss_mb() - before
    assert rt.stats.scans == 20000 + 10**6
    assert grown < 5.0, f"grew {grown:.1f} MB in 10**6 scans"
