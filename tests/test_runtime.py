"""The scan runtime: phase order, virtual and real clocks, overruns, stop on signals."""

import os
import signal
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.runtime import Driver, RealClock, Runtime, VirtualClock, stop_on_signals
from plc.examples import BlinkCounter
from plc.iec import TON


class Recorder(Driver):
    def __init__(self, log, name):
        self.log, self.name = log, name

    def open(self, image):
        self.log.append((self.name, "open"))

    def read_inputs(self, image, now_ms):
        self.log.append((self.name, "read", now_ms))

    def write_outputs(self, image, now_ms):
        self.log.append((self.name, "write", now_ms))

    def close(self):
        self.log.append((self.name, "close"))


class LogProgram:
    def __init__(self, log):
        self.log = log

    def scan(self, image, now_ms):
        self.log.append(("program", "scan", now_ms))


def test_three_phases_never_mix_and_ticks_are_exact():
    log = []
    rt = Runtime(LogProgram(log), [Recorder(log, "a"), Recorder(log, "b")])
    rt.run(scans=3)
    assert log[0] == ("a", "open") and log[1] == ("b", "open")
    body = log[2:-2]
    for k in range(3):
        t = 10 * k
        assert body[5 * k:5 * k + 5] == [("a", "read", t), ("b", "read", t),
                                         ("program", "scan", t),
                                         ("a", "write", t), ("b", "write", t)]
    assert log[-2:] == [("a", "close"), ("b", "close")]


def test_timed_interrupts_run_in_time_order_and_hand_their_outputs_over_at_their_time():
    """A 4 ms interrupt in a 10 ms cycle: before each scan the interrupts due since the last
    one, each between its own read and its own write (a driver's immediate outputs, at the
    interrupt's time), then the scan's three phases."""
    log = []

    class P:
        interrupt_period_ms = 4

        def interrupt(self, image, t_ms):
            log.append(("int0", t_ms))
            image.Q[0] = t_ms & 0xFF

        def scan(self, image, now_ms):
            log.append(("scan", now_ms))

    class D(Recorder):
        def read_interrupt_inputs(self, image, t_ms):
            self.log.append((self.name, "int-read", t_ms))

        def write_interrupt_outputs(self, image, t_ms):
            self.log.append((self.name, "int-write", t_ms, image.Q[0]))

    rt = Runtime(P(), [D(log, "d"), Recorder(log, "plain")])
    rt.run(scans=3)
    body = [e for e in log if e[-1] not in ("open", "close")]
    ints = [e for e in body if e[0] == "int0"]
    assert [t for _, t in ints] == [0, 4, 8, 12, 16, 20]
    for _, t in ints:
        k = body.index(("int0", t))
        assert body[k - 1] == ("d", "int-read", t) and body[k + 1] == ("d", "int-write", t, t)
    assert not any(e[0] == "plain" and e[1].startswith("int") for e in body)
    k = body.index(("scan", 20))
    assert body[k - 11:k + 3] == [
        ("d", "int-read", 12), ("int0", 12), ("d", "int-write", 12, 12),
        ("d", "int-read", 16), ("int0", 16), ("d", "int-write", 16, 16),
        ("d", "int-read", 20), ("int0", 20), ("d", "int-write", 20, 20),
        ("d", "read", 20), ("plain", "read", 20), ("scan", 20),
        ("d", "write", 20), ("plain", "write", 20)]


def test_after_skipped_ticks_only_the_last_cycles_interrupts_run_in_their_phase():
    """A scan 30 ms late runs the interrupts of the last cycle only, on their 4 ms phase."""
    seen = []

    class P:
        interrupt_period_ms = 4

        def interrupt(self, image, t_ms):
            seen.append(t_ms)

        def scan(self, image, now_ms):
            pass

    rt = Runtime(P(), [])
    rt.scan_at(0)
    rt.scan_at(10)
    rt.scan_at(40)
    assert seen == [0, 4, 8, 32, 36, 40]


class _IntLog:
    """A program with a ``period`` ms interrupt, and a driver of its immediate outputs that
    notes the clock's time at each (the log: what ran, at which logical and clock time)."""

    def __init__(self, clock, period=2, costs_ms=()):
        self.clock, self.log = clock, []
        self.interrupt_period_ms = period
        self.costs = [c * 1_000_000 for c in costs_ms]
        outer = self

        class D(Driver):
            def write_interrupt_outputs(self, image, t_ms):
                outer.log.append(("int-write", t_ms, image.Q[0], outer.clock.now_ns()))

        self.driver = D()

    def interrupt(self, image, t_ms):
        image.Q[0] = t_ms & 0xFF

    def scan(self, image, now_ms):
        self.log.append(("scan", now_ms, None, self.clock.now_ns()))
        if self.costs and hasattr(self.clock, "costs"):
            self.clock.t += self.costs.pop(0)
        self.log.append(("scan-end", now_ms, None, self.clock.now_ns()))


def test_in_real_time_each_interrupt_runs_at_its_own_time_between_the_scans():
    """Real time: a 2 ms interrupt in the 10 ms cycle runs (and hands its immediate output
    over) at its own time, not with the next scan; the order of everything is virtual time's."""
    logs = {}
    for name, clock in (("virtual", VirtualClock()), ("real", RealClock())):
        p = _IntLog(clock)
        rt = Runtime(p, [p.driver], clock=clock)
        rt.realtime_priority = False
        rt.run(scans=12)
        logs[name] = p.log
        assert rt.stats.interrupts == 56          # 0, 2, ... 110
    strip = [e[:3] for e in logs["virtual"] if e[0] != "scan-end"]
    assert strip == [e[:3] for e in logs["real"] if e[0] != "scan-end"]
    assert [e[1] for e in strip if e[0] == "int-write"] == list(range(0, 112, 2))
    # the clock at each interrupt: 2 ms apart in real time (they ran together before)
    real = [e for e in logs["real"] if e[0] == "int-write"]
    t0 = real[0][3]
    late_ms = sorted((ns - t0) / 1e6 - t for _, t, _, ns in real)
    assert late_ms[len(late_ms) // 2] < 1.5       # median; with the scan it was 4 ms
    gaps = sorted((b[3] - a[3]) / 1e6 for a, b in zip(real, real[1:]))
    assert 1.0 < gaps[len(gaps) // 2] < 3.0


@given(st.lists(st.integers(0, 35), min_size=1, max_size=30),
       st.sampled_from([2, 3, 4, 7, 10, 20]))
@settings(max_examples=150, deadline=None)
def test_realtime_interrupts_wait_for_their_time_and_keep_their_phase(costs_ms, period):
    """Whatever the scans cost: each interrupt runs at or after its own time (exactly then
    when the scan before it had ended), before the scan at or after it; all those of the cycle
    before a scan ran, on the period's phase; an overrun loses the interrupts of the skipped
    ticks, as virtual time's replay does."""
    clock = FakeClock([])
    p = _IntLog(clock, period, costs_ms)
    rt = Runtime(p, [p.driver], clock=clock)
    rt.run(scans=len(costs_ms) + 1)
    log = p.log
    ints = [(t, ns) for kind, t, _, ns in log if kind == "int-write"]
    assert all(ns >= t * 1_000_000 for t, ns in ints)
    end = 0
    for kind, t, _, ns in log:
        if kind == "scan-end":
            end = ns
        elif kind == "int-write" and end <= t * 1_000_000:
            assert ns == t * 1_000_000
    assert all(t % period == 0 for t, _ in ints)
    assert [t for t, _ in ints] == sorted({t for t, _ in ints})
    scans = [t for kind, t, _, _ in log if kind == "scan"]
    for now in scans:
        i = next(k for k, e in enumerate(log) if e[:2] == ("scan", now))
        before = {e[1] for e in log[:i] if e[0] == "int-write"}
        assert {t for t in range(0, now + 1, period) if t > now - 10} <= before
        assert all(e[1] > now for e in log[i:] if e[0] == "int-write")
    assert rt.stats.interrupts == len(ints)


def test_first_scan_bit_only_on_first_scan():
    seen = []

    class P:
        def scan(self, image, now_ms):
            seen.append((image.read("SM0.0"), image.read("SM0.1")))

    Runtime(P()).run(scans=3)
    assert seen == [(True, True), (True, False), (True, False)]


def test_virtual_run_by_duration():
    rt = Runtime(BlinkCounter())
    rt.run(duration_ms=10_000)
    assert rt.stats.scans == 1000 and rt.now_ms == 10_000
    # 500 ms on + 500 ms off, plus one scan of restart latency per half period
    assert 9 <= rt.image.read("VW0") <= 10


def test_virtual_run_needs_an_end():
    with pytest.raises(ValueError, match="never end"):
        Runtime(BlinkCounter()).run()


@pytest.mark.parametrize("bad", [0, -10, 1.5, 5000, True])
def test_bad_cycle_is_refused(bad):
    with pytest.raises(ValueError, match="cycle_ms"):
        Runtime(BlinkCounter(), cycle_ms=bad)


class FakeClock:
    """A controllable 'real' clock: each scan costs `cost_ns[k]` of wall time."""

    realtime = True

    def __init__(self, costs_ns):
        self.t = 0
        self.costs = list(costs_ns)
        self.waits = []

    def now_ns(self):
        return self.t

    def wait_until(self, deadline, stop=None):
        self.waits.append(deadline)
        self.t = max(self.t, deadline)


class CostProgram:
    def __init__(self, clock):
        self.clock, self.times = clock, []

    def scan(self, image, now_ms):
        self.times.append(now_ms)
        self.clock.t += self.clock.costs.pop(0) if self.clock.costs else 0


def test_overrun_is_counted_and_missed_ticks_are_skipped():
    ms = 1_000_000
    clock = FakeClock([1 * ms, 25 * ms, 1 * ms, 1 * ms])
    prog = CostProgram(clock)
    rt = Runtime(prog, clock=clock)
    rt.run(scans=4)
    # scan 1 starts at 10 ms and ends at 35 ms: ticks 20 and 30 are skipped, next is 40
    assert prog.times == [0, 10, 40, 50]
    assert rt.stats.overruns == 1 and rt.stats.skipped_ticks == 2
    assert clock.waits == [0, 10 * ms, 40 * ms, 50 * ms]
    # the 25 ms went by on the (fake) clock while the scan thread hardly ran: an overrun with
    # the thread kept off the CPU, as when the host stops a virtual CPU
    assert rt.stats.overruns_off_cpu == 1
    (late, wall, cpu, gc_ms), = rt.stats.overrun_detail
    assert late == 0.0 and cpu < 5.0 and rt.stats.summary()["overruns_off_cpu"] == 1


def test_an_overrun_of_a_scan_busy_on_the_cpu_is_not_taken_for_the_machine():
    class Busy:
        def scan(self, image, now_ms):
            if now_ms == 10:                 # one scan computes for 30 ms
                t = time.thread_time_ns()
                while time.thread_time_ns() - t < 30_000_000:
                    pass

    rt = Runtime(Busy(), clock=RealClock())
    rt.realtime_priority = False
    rt.run(scans=4)
    assert rt.stats.overruns >= 1
    late, wall, cpu, gc_ms = rt.stats.overrun_detail[rt.stats.overrun_at_ms.index(10)]
    assert cpu >= 30.0 and wall >= cpu - 0.5     # (two clocks, read a few us apart)
    # off the CPU only if the machine stopped this thread for 15 ms of those 30 (it counts
    # the scans kept off, whatever else overran)
    assert rt.stats.overruns_off_cpu <= rt.stats.overruns - 1 or wall > 2 * cpu


@given(st.lists(st.integers(0, 35), min_size=1, max_size=60))
@settings(max_examples=200)
def test_realtime_schedule_properties(costs_ms):
    """Whatever the scan costs: logical times rise in whole cycles, each scan starts at or after
    its deadline, and skipped ticks account exactly for the gaps."""
    ms = 1_000_000
    clock = FakeClock([c * ms for c in costs_ms] + [0])
    prog = CostProgram(clock)
    rt = Runtime(prog, clock=clock)
    rt.run(scans=len(costs_ms) + 1)  # a last free scan shows the gap after the last overrun
    times = prog.times
    assert all(t % 10 == 0 for t in times)
    assert all(b > a for a, b in zip(times, times[1:]))
    gaps = sum((b - a) // 10 - 1 for a, b in zip(times, times[1:]))
    assert gaps == rt.stats.skipped_ticks
    assert all(lat >= 0 for lat in rt.stats.lateness_ns)
    assert rt.stats.overruns == sum(1 for c in costs_ms if c > 10)


@given(st.lists(st.integers(0, 45), min_size=1, max_size=40), st.integers(1, 400))
@settings(max_examples=200)
def test_a_timed_realtime_run_accounts_for_each_of_its_ticks(costs_ms, duration_ms):
    """A run of ``duration_ms``: every tick of it was scanned or skipped, none past its end
    (an overrun in the last scan does not count ticks the run never had)."""
    ms = 1_000_000
    clock = FakeClock([c * ms for c in costs_ms])
    prog = CostProgram(clock)
    rt = Runtime(prog, clock=clock)
    rt.run(duration_ms=duration_ms)
    ticks = -(-duration_ms // 10)
    assert rt.stats.scans + rt.stats.skipped_ticks == ticks
    assert all(t < duration_ms for t in prog.times)
    assert rt.tick == ticks


def test_virtual_and_real_time_give_the_same_outputs():
    def trace(clock):
        outs = []

        class P:
            def __init__(self):
                self.t = TON(PT=30)

            def scan(self, image, now_ms):
                self.t(IN=(now_ms // 70) % 2 == 0, now=now_ms)
                outs.append((now_ms, self.t.Q, self.t.ET))

        Runtime(P(), clock=clock).run(scans=20)
        return outs

    assert trace(VirtualClock()) == trace(RealClock())


def test_real_clock_keeps_the_period():
    rt = Runtime(BlinkCounter(), clock=RealClock())
    t0 = time.monotonic()
    rt.run(scans=30)
    wall = time.monotonic() - t0
    assert rt.stats.scans == 30
    assert wall >= 0.29  # 29 full cycles at least
    assert len(rt.stats.lateness_ns) == 30


def test_the_real_clocks_margin_learns_how_late_the_sleeps_wake():
    clock = RealClock(spin_us=200, floor_us=20, guard_us=20)
    assert clock.margin_ns == 200_000           # before any sleep: the safe end
    for _ in range(1000):                         # sleeps that wake 30 us late
        clock._learn(30_000)
    assert clock.margin_ns == 50_000              # 30 us + the 20 us guard
    # sleeps that wake 30 us late 98 times in a hundred and 120 us late twice: the margin
    # follows the 99th percentile, so it stays above the common case, below the rare one
    for i in range(20_000):
        clock._learn(120_000 if i % 50 == 0 else 30_000)
    assert 50_000 < clock.margin_ns < 140_000
    for _ in range(1000):                         # on a machine whose sleeps are exact
        clock._learn(0)
    assert clock.margin_ns == 20_000              # the floor


def test_a_sleep_that_wakes_past_its_deadline_widens_the_margin_at_once():
    clock = RealClock(spin_us=200, floor_us=20, guard_us=20)
    for _ in range(1000):
        clock._learn(10_000)
    assert clock.margin_ns == 30_000
    clock._learn(90_000)                          # 60 us past the deadline
    assert clock.margin_ns == 110_000             # the next sleep wakes in time for it
    clock._learn(5_000_000)                       # a stall: the margin never passes spin_us
    assert clock.margin_ns == 200_000


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 3_000_000), max_size=300), st.integers(0, 500),
       st.integers(0, 100))
def test_the_real_clocks_margin_stays_within_its_floor_and_spin(overs, spin_us, guard_us):
    floor_us = spin_us // 3
    clock = RealClock(spin_us=spin_us, floor_us=floor_us, guard_us=guard_us)
    for over in overs:
        clock._learn(over)
        assert floor_us * 1000 <= clock.margin_ns <= spin_us * 1000


def test_a_real_clock_floor_above_its_spin_is_refused():
    with pytest.raises(ValueError, match="floor_us"):
        RealClock(spin_us=50, floor_us=60)


def test_the_real_clock_never_wakes_before_its_deadline():
    clock = RealClock()
    for k in range(200):
        deadline = clock.now_ns() + (k % 7) * 300_000
        clock.wait_until(deadline)
        assert clock.now_ns() >= deadline


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="Linux only")
def test_a_realtime_run_sleeps_with_a_fine_timer_slack_and_restores_it():
    import ctypes
    libc = ctypes.CDLL(None)
    before = libc.prctl(30, 0, 0, 0, 0)          # PR_GET_TIMERSLACK
    seen = []

    class Look(BlinkCounter):
        def scan(self, image, now_ms):
            seen.append(libc.prctl(30, 0, 0, 0, 0))
            return super().scan(image, now_ms)
    rt = Runtime(Look(), clock=RealClock())
    rt.realtime_priority = False
    rt.run(scans=3)
    assert seen == [1, 1, 1]
    assert libc.prctl(30, 0, 0, 0, 0) == before


def test_sigterm_stops_the_loop_cleanly():
    log = []
    before = signal.getsignal(signal.SIGTERM)
    rt = Runtime(LogProgram(log), [Recorder(log, "d")], clock=RealClock())
    sent_at = []

    def kill_after_five_scans():
        deadline = time.monotonic() + 60
        while rt.stats.scans < 5 and time.monotonic() < deadline:
            time.sleep(0.005)
        sent_at.append(rt.stats.scans)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=kill_after_five_scans, daemon=True).start()
    with stop_on_signals(rt):
        rt.run()  # real time, no end: only the signal stops it
    assert rt.stop_requested
    assert log[-1] == ("d", "close")
    # it ran until the signal and stopped at the end of the scan it came in (or the next)
    assert sent_at and sent_at[0] >= 5 and sent_at[0] <= rt.stats.scans <= sent_at[0] + 2
    assert signal.getsignal(signal.SIGTERM) == before  # the handler is restored afterwards


def test_drivers_are_closed_even_when_the_program_fails():
    log = []

    class Boom:
        def scan(self, image, now_ms):
            raise RuntimeError("program fault")

    rt = Runtime(Boom(), [Recorder(log, "d")])
    with pytest.raises(RuntimeError, match="program fault"):
        rt.run(scans=5)
    assert log[-1] == ("d", "close")


def test_the_drivers_open_are_closed_when_a_later_one_cannot_open():
    # serve with the Modbus server up and the S7 port taken: the Modbus server's process and
    # its shared memory were left behind (the runtime closed nothing that had not all opened)
    log = []

    class Refuses(Driver):
        name = "refuses"

        def open(self, image):
            log.append(("r", "open"))
            raise RuntimeError("S7 server on 127.0.0.1:102 could not listen")

        def close(self):
            log.append(("r", "close"))

    rt = Runtime(BlinkCounter(), [Recorder(log, "a"), Recorder(log, "b"), Refuses(),
                                  Recorder(log, "c")])
    with pytest.raises(RuntimeError, match="could not listen"):
        rt.run(scans=5)
    assert log == [("a", "open"), ("b", "open"), ("r", "open"), ("b", "close"), ("a", "close")]
    rt.close()                                   # nothing is closed twice
    assert len(log) == 5


@given(st.integers(1, 6), st.data())
@settings(max_examples=60, deadline=None)
def test_whichever_driver_cannot_open_the_ones_before_it_close_last_first(n, data):
    fails = data.draw(st.integers(0, n - 1))
    log = []

    class D(Driver):
        def __init__(self, k):
            self.k = k

        def open(self, image):
            log.append(("open", self.k))
            if self.k == fails:
                raise OSError(f"driver {self.k} cannot open")

        def close(self):
            log.append(("close", self.k))

    rt = Runtime(BlinkCounter(), [D(k) for k in range(n)], clock=VirtualClock())
    with pytest.raises(OSError, match=f"driver {fails} cannot open"):
        rt.run(scans=3)
    assert log == ([("open", k) for k in range(fails + 1)] +
                   [("close", k) for k in reversed(range(fails))])
    assert rt.tick == 0                                 # no scan ran
