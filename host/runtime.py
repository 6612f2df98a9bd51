"""The scan executor: read inputs -> program scan -> write outputs, every cycle.

One loop, two clocks. :class:`VirtualClock` jumps straight to each deadline, so a run goes as
fast as the CPU allows with exact 10 ms ticks; :class:`RealClock` waits on absolute monotonic
deadlines ``t0 + k * cycle``. In real time a scan that ends after the next deadline is an
*overrun*: it is counted and the ticks it missed are skipped (the logical time jumps with the
wall clock), never run back to back to catch up.

The program sees time only as ``now_ms``, the logical tick time ``k * cycle_ms`` handed to it
with the process image. It is the same integer in both clocks, so a virtual run and a real run
of the same inputs give the same outputs.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from array import array
from contextlib import contextmanager
from typing import Iterable, Iterator, Protocol

from plc.image import ProcessImage

__all__ = ["Driver", "Program", "Runtime", "ScanStats", "VirtualClock", "RealClock",
           "stop_on_signals", "percentile"]


class Program(Protocol):
    """What the runtime executes each cycle (the OB1 of an S7 program).

    A program may also have a timed interrupt (INT0 of an S7-200 SMART, SMB34): an attribute
    ``interrupt_period_ms`` (0 = off) and a method ``interrupt(image, t_ms)``. Every interrupt
    due at or before a scan's time runs before that scan's input phase, in time order; drivers
    with ``read_interrupt_inputs(image, t_ms)`` refresh the image for each of them, and drivers
    with ``write_interrupt_outputs(image, t_ms)`` take the outputs an interrupt wrote (its
    immediate outputs) at its time ``t_ms``. In virtual time the interrupts between two scans
    run with the later scan (their times are exact all the same); in real time each runs at
    its own time, between the scans (a driver of a real device, the servo link, gets an
    interrupt's output then, not at the next scan), and ``ScanStats`` counts how late.
    """

    def scan(self, image: ProcessImage, now_ms: int) -> None: ...


class Driver:
    """One I/O driver. The runtime calls :meth:`read_inputs` before every scan and
    :meth:`write_outputs` after it, in the order the drivers were given; both run between
    scans, never during one. Simulated devices, Modbus, CAN, the servo link and the data log
    all implement this same interface."""

    name = "driver"

    def open(self, image: ProcessImage) -> None:
        """Called once before the first scan."""

    def read_inputs(self, image: ProcessImage, now_ms: int) -> None:
        """Put this driver's inputs into the image for the scan at ``now_ms``."""

    def write_outputs(self, image: ProcessImage, now_ms: int) -> None:
        """Take this driver's outputs from the image after the scan at ``now_ms``."""

    # Optional: a driver that can tell its inputs at any instant also defines
    #   read_interrupt_inputs(image, t_ms)
    # which the runtime calls before each timed interrupt of the program, and one that takes
    # an interrupt's immediate outputs defines
    #   write_interrupt_outputs(image, t_ms)
    # which it calls after each (see Runtime).

    def close(self) -> None:
        """Release resources; called once after the last scan, also after an error and when a
        driver after this one cannot open (a driver whose own open fails releases what it
        took before it raises)."""


def percentile(sorted_values, q: float) -> float:
    """Nearest-rank percentile of an already sorted sequence (q in 0..100)."""
    n = len(sorted_values)
    if n == 0:
        return 0.0
    k = max(0, min(n - 1, int(round(q / 100.0 * (n - 1)))))
    return float(sorted_values[k])


class Histogram:
    """Counts of non-negative integers (ns) in log-linear buckets, in fixed memory: every value
    below 128 exactly, above it 64 buckets per power of two (a bucket is at most 1/64 = 1.6 %
    wide), the largest value exactly. What the scan statistics keep for days of scans."""

    SUB = 64
    SIZE = 128 + 57 * 64            # values up to 2**63

    __slots__ = ("counts", "n", "max")

    def __init__(self) -> None:
        self.counts = array("q", bytes(8 * self.SIZE))
        self.n = 0
        self.max = 0

    @classmethod
    def index(cls, v: int) -> int:
        if v < 128:
            return v
        e = v.bit_length() - 7
        return 128 + (e - 1) * cls.SUB + ((v >> e) - cls.SUB)

    @classmethod
    def low(cls, i: int) -> int:
        """The smallest value of bucket ``i``."""
        if i < 128:
            return i
        e, m = divmod(i - 128, cls.SUB)
        return (m + cls.SUB) << (e + 1)

    def add(self, v: int) -> None:
        v = 0 if v < 0 else int(v)
        self.counts[self.index(v)] += 1
        self.n += 1
        if v > self.max:
            self.max = v

    def percentile(self, q: float) -> float:
        """The nearest-rank percentile (as :func:`percentile` of the sorted values), to the
        bucket's lower edge; the maximum exactly."""
        if self.n == 0:
            return 0.0
        k = max(0, min(self.n - 1, int(round(q / 100.0 * (self.n - 1)))))
        if k == self.n - 1:
            return float(self.max)
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen > k:
                return float(min(self.low(i), self.max))
        return float(self.max)


class RecentSamples(array):
    """The latest samples (at least ``KEEP``) for live views; trimmed as it grows, so that its
    memory stays bounded (at most 2 x KEEP values)."""

    KEEP = 16384

    def __new__(cls, *a):
        return super().__new__(cls, "q", *a[1:]) if a and a[0] == "q" else \
            super().__new__(cls, "q", *a)

    def append(self, v: int) -> None:
        super().append(v)
        if len(self) > 2 * self.KEEP:
            del self[:len(self) - self.KEEP]


class ScanStats:
    """Scan duration and lateness (ns): histograms for the summary (fixed memory, however long
    the runtime runs), the latest samples for live views (``duration_ns``, ``lateness_ns``:
    bounded), and the overrun counters."""

    def __init__(self) -> None:
        self.scans = 0
        self.overruns = 0
        self.skipped_ticks = 0
        self.duration = Histogram()
        self.lateness = Histogram()
        self.duration_ns = RecentSamples("q")
        self.lateness_ns = RecentSamples("q")
        self.interrupts = 0                  # timed interrupts run
        self.interrupt_lateness = Histogram()   # real time: how late each ran (ns)
        self.overrun_at_ms: list[int] = []   # logical times of the scans that overran (first 100)
        # overruns in which the scan thread was on the CPU for less than half the time from its
        # deadline to the end of its scan: kept off it (the host preempting the virtual CPU,
        # another process or thread), not busy with a long scan
        self.overruns_off_cpu = 0
        # of the first 100 overruns: [lateness, scan wall time, the scan's CPU time, the
        # garbage collector's time meanwhile (any thread's)] in ms
        self.overrun_detail: list[list[float]] = []

    def add_duration(self, ns: int) -> None:
        self.duration.add(ns)
        self.duration_ns.append(ns)

    def add_lateness(self, ns: int) -> None:
        self.lateness.add(ns)
        self.lateness_ns.append(ns)

    def summary(self) -> dict:
        d, lat = self.duration, self.lateness
        return {
            "scans": self.scans,
            "scan_us": {"median": round(d.percentile(50) / 1000.0, 2),
                        "p99": round(d.percentile(99) / 1000.0, 2),
                        "max": round(d.max / 1000.0, 2)},
            "lateness_ms": {"p50": round(lat.percentile(50) / 1e6, 4),
                            "p99": round(lat.percentile(99) / 1e6, 4),
                            "max": round(lat.max / 1e6, 4)},
            "overruns": self.overruns,
            "overruns_off_cpu": self.overruns_off_cpu,
            "skipped_ticks": self.skipped_ticks,
            "interrupts": self.interrupts,
            "interrupt_lateness_ms": {
                "p50": round(self.interrupt_lateness.percentile(50) / 1e6, 4),
                "p99": round(self.interrupt_lateness.percentile(99) / 1e6, 4),
                "max": round(self.interrupt_lateness.max / 1e6, 4)},
        }


class VirtualClock:
    """Simulated time: waiting for a deadline sets the time to it."""

    realtime = False

    def __init__(self) -> None:
        self._now_ns = 0

    def now_ns(self) -> int:
        return self._now_ns

    def wait_until(self, deadline_ns: int, stop: threading.Event | None = None) -> None:
        if deadline_ns > self._now_ns:
            self._now_ns = deadline_ns


class RealClock:
    """``time.monotonic_ns``; sleeps to within a margin of a deadline, then spins the rest.

    The margin learns how late this machine's sleeps wake: it follows the 99th percentile of
    the observed oversleep (a streaming quantile, one step per sleep) plus ``guard_us``, kept
    within ``floor_us``..``spin_us``. It starts at ``spin_us``, the safe end, so the first
    cycles spin as long as a fixed margin would; once the sleeps have shown how late they wake
    (a few hundred of them, about a second of 2 ms interrupts) it spins only that long. A
    sleep that wakes past its deadline widens the margin at once, to that sleep's oversleep
    plus the guard (a stall of the whole machine: to ``spin_us``)."""

    realtime = True
    #: the quantile the margin follows, and its step per sleep below it (ns)
    QUANTILE = 0.99
    STEP_NS = 500

    def __init__(self, spin_us: int = 200, floor_us: int = 20, guard_us: int = 20) -> None:
        if not 0 <= floor_us <= spin_us:
            raise ValueError(f"floor_us must be within 0..spin_us ({spin_us}), got {floor_us}")
        self.spin_ns = spin_us * 1000
        self.floor_ns = floor_us * 1000
        self.guard_ns = guard_us * 1000
        #: the oversleep quantile's estimate (ns) and the margin it gives
        self.oversleep_ns = float(self.spin_ns)
        self.margin_ns = self.spin_ns

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def _learn(self, over_ns: int) -> None:
        q = self.oversleep_ns
        if over_ns > self.margin_ns:
            q = max(q, float(over_ns))            # woke past the deadline: at once
        elif over_ns > q:
            q = min(float(over_ns), q + self.STEP_NS * self.QUANTILE / (1.0 - self.QUANTILE))
        else:
            q -= self.STEP_NS
        self.oversleep_ns = q = max(0.0, min(q, float(self.spin_ns)))
        self.margin_ns = int(min(self.spin_ns, max(self.floor_ns, q + self.guard_ns)))

    def wait_until(self, deadline_ns: int, stop: threading.Event | None = None) -> None:
        while True:
            now = time.monotonic_ns()
            remaining = deadline_ns - now
            if remaining <= 0:
                return
            if remaining > self.margin_ns:
                # wake a little early; on long waits the stop event makes Ctrl-C prompt (a
                # 10 ms cycle sleeps as a bare loop does: the same wake-up path)
                t = remaining - self.margin_ns
                if stop is not None and t > 50_000_000:
                    if stop.wait(t / 1e9):
                        return
                else:
                    time.sleep(t / 1e9)
                    self._learn(time.monotonic_ns() - now - t)
            # else: spin the last few tens of microseconds


class Runtime:
    """Runs ``program`` with ``drivers`` on ``clock`` every ``cycle_ms``."""

    def __init__(self, program: Program, drivers: Iterable[Driver] = (), *,
                 cycle_ms: int = 10, clock: VirtualClock | RealClock | None = None,
                 image: ProcessImage | None = None, keep_samples: bool = True) -> None:
        if not isinstance(cycle_ms, int) or isinstance(cycle_ms, bool) or not 1 <= cycle_ms <= 1000:
            raise ValueError(f"cycle_ms must be an integer in 1..1000, got {cycle_ms!r}")
        self.program = program
        self.drivers = list(drivers)
        self.cycle_ms = cycle_ms
        self.clock = clock if clock is not None else VirtualClock()
        self.image = image if image is not None else ProcessImage()
        self.keep_samples = keep_samples
        self.switch_interval_s = 0.0001
        #: in real time, run the scan thread SCHED_FIFO when the OS allows it (as root)
        self.realtime_priority = True
        self.stats = ScanStats()
        self.tick = 0          # logical tick number k; now_ms = k * cycle_ms
        self._stop = threading.Event()
        self._opened = False
        self._next_interrupt_ms: int | None = None
        self._interrupt_drivers = [d for d in self.drivers
                                   if hasattr(d, "read_interrupt_inputs")]
        self._interrupt_out = [d for d in self.drivers
                               if hasattr(d, "write_interrupt_outputs")]

    @property
    def now_ms(self) -> int:
        return self.tick * self.cycle_ms

    def request_stop(self) -> None:
        """Ask the loop to stop after the current scan (safe from signal handlers/threads)."""
        self._stop.set()

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def _open(self) -> None:
        if not self._opened:
            opened = []
            for d in self.drivers:
                try:
                    d.open(self.image)
                except BaseException:
                    # the drivers already open are closed again, last first (a server that
                    # listens, its shared memory, a log file), as after any other error; the
                    # one that failed has released what it took. Then the error goes on
                    for o in reversed(opened):
                        try:
                            o.close()
                        except Exception:
                            pass
                    raise
                opened.append(d)
            self._opened = True

    def close(self) -> None:
        if self._opened:
            errors = []
            for d in self.drivers:
                try:
                    d.close()
                except Exception as exc:  # close every driver even if one fails
                    errors.append(f"{getattr(d, 'name', type(d).__name__)}: {exc}")
            self._opened = False
            if errors:
                raise RuntimeError("driver close failed: " + "; ".join(errors))

    def step(self) -> None:
        """One scan at the current tick, then advance one tick (no waiting): for tests."""
        self._open()
        self._scan(self.now_ms)
        self.tick += 1

    def scan_at(self, now_ms: int) -> None:
        """One scan at the logical time ``now_ms`` (not before the last one), no waiting: for
        replaying a log with its own scan times, skipped ticks included."""
        if not isinstance(now_ms, int) or now_ms < self.now_ms - self.cycle_ms:
            raise ValueError(f"scan time {now_ms!r} ms goes back before {self.now_ms} ms")
        self._open()
        self._scan(now_ms)
        self.tick = now_ms // self.cycle_ms + 1

    def _scan(self, now_ms: int) -> int:
        image = self.image
        t_start = time.perf_counter_ns()
        image.update_system_bits(self.stats.scans == 0, now_ms)
        period = getattr(self.program, "interrupt_period_ms", 0)
        if period:
            self._run_interrupts(period, now_ms)
        for d in self.drivers:
            d.read_inputs(image, now_ms)
        self.program.scan(image, now_ms)
        for d in self.drivers:
            d.write_outputs(image, now_ms)
        dur = time.perf_counter_ns() - t_start
        self.stats.scans += 1
        if self.keep_samples:
            self.stats.add_duration(dur)
        return dur

    def _first_due(self, t: int, now_ms: int, period: int) -> int:
        """The first interrupt time from ``t`` on that is due after the previous tick: a
        period that does not divide the cycle keeps its phase, and after skipped ticks only
        the last cycle's interrupts run."""
        earliest = now_ms - self.cycle_ms + 1
        if t < earliest:
            t += -(-(earliest - t) // period) * period
        return t

    def _run_interrupts(self, period: int, now_ms: int) -> None:
        t = self._next_interrupt_ms
        t = now_ms if t is None else self._first_due(t, now_ms, period)
        image, program = self.image, self.program
        while t <= now_ms:
            for d in self._interrupt_drivers:
                d.read_interrupt_inputs(image, t)
            program.interrupt(image, t)
            for d in self._interrupt_out:
                d.write_interrupt_outputs(image, t)
            self.stats.interrupts += 1
            t += period
        self._next_interrupt_ms = t

    def _interrupts_at_their_times(self, tick_ms: int, t0_ns: int) -> None:
        """Real time: the interrupts due before the scan at ``tick_ms`` (after the previous
        tick; after skipped ticks those of the last cycle only, as ``_run_interrupts``), each
        at its own time ``t0_ns + t``; the one at ``tick_ms`` itself runs with the scan."""
        period = getattr(self.program, "interrupt_period_ms", 0)
        t = self._next_interrupt_ms
        if not period or t is None:
            return
        t = self._next_interrupt_ms = self._first_due(t, tick_ms, period)
        clock = self.clock
        while t < tick_ms and not self._stop.is_set():
            due = t0_ns + t * 1_000_000
            clock.wait_until(due, self._stop)
            if self._stop.is_set():
                return
            if self.keep_samples:
                self.stats.interrupt_lateness.add(max(0, clock.now_ns() - due))
            self._run_interrupts(period, t)
            t = self._next_interrupt_ms

    def run(self, scans: int | None = None, duration_ms: int | None = None) -> ScanStats:
        """Run until ``scans`` scans were made, the logical time reached ``duration_ms``, or a
        stop was requested. Returns the statistics (also kept in ``self.stats``)."""
        if scans is None and duration_ms is None and not self.clock.realtime:
            raise ValueError("a virtual-time run needs scans= or duration_ms= (it would never end)")
        end_tick = None
        if duration_ms is not None:
            end_tick = self.tick + -(-duration_ms // self.cycle_ms)
        target_scans = None if scans is None else self.stats.scans + scans
        clock = self.clock
        cycle_ns = self.cycle_ms * 1_000_000
        stats = self.stats
        self._open()
        switch = sys.getswitchinterval()
        old_sched = old_slack = None
        if clock.realtime and self.realtime_priority:
            old_sched = _raise_priority()
        if clock.realtime:
            old_slack = _fine_timer_slack()
        gc_timer = None
        if clock.realtime:
            # what exists now stays out of the collector's way: no multi-ms full collections
            # of the simulator's and the server's long-lived objects in the middle of a cycle
            gc.collect()
            gc.freeze()
            gc_timer = _GcTimer()
            gc.callbacks.append(gc_timer)
            # other threads (a Modbus server) hold the GIL for at most this long before the
            # scan thread gets it back: the default 5 ms would be half a cycle of lateness
            sys.setswitchinterval(self.switch_interval_s)
        try:
            t0 = clock.now_ns() - self.tick * cycle_ns
            while not self._stop.is_set():
                if end_tick is not None and self.tick >= end_tick:
                    break
                if target_scans is not None and stats.scans >= target_scans:
                    break
                deadline = t0 + self.tick * cycle_ns
                if clock.realtime:
                    self._interrupts_at_their_times(self.now_ms, t0)
                clock.wait_until(deadline, self._stop)
                if self._stop.is_set():
                    break
                if clock.realtime:
                    late = clock.now_ns() - deadline
                    if self.keep_samples:
                        stats.add_lateness(late)
                    cpu0 = time.thread_time_ns()
                    gc0 = gc_timer.total_ns
                dur = self._scan(self.now_ms)
                self.tick += 1
                if clock.realtime:
                    end = clock.now_ns()
                    if end > t0 + self.tick * cycle_ns:
                        stats.overruns += 1
                        cpu = time.thread_time_ns() - cpu0
                        if 2 * cpu < end - deadline:
                            stats.overruns_off_cpu += 1
                        if len(stats.overrun_at_ms) < 100:
                            stats.overrun_at_ms.append((self.tick - 1) * self.cycle_ms)
                            stats.overrun_detail.append([
                                round(late / 1e6, 3), round(dur / 1e6, 3), round(cpu / 1e6, 3),
                                round((gc_timer.total_ns - gc0) / 1e6, 3)])
                        next_tick = (end - t0) // cycle_ns + 1
                        if end_tick is not None:     # the run ends at its last tick
                            next_tick = min(next_tick, end_tick)
                        stats.skipped_ticks += next_tick - self.tick
                        self.tick = next_tick
        finally:
            if gc_timer is not None:
                gc.callbacks.remove(gc_timer)
            sys.setswitchinterval(switch)
            if old_sched is not None:
                _restore_priority(old_sched)
            _restore_timer_slack(old_slack)
            self.close()
        return stats


class _GcTimer:
    """A ``gc.callbacks`` entry that adds up the collector's time (ns), whichever thread ran
    it (a collection holds the interpreter: the scan thread waits or runs it)."""

    __slots__ = ("total_ns", "_t")

    def __init__(self) -> None:
        self.total_ns = 0
        self._t = 0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t = time.perf_counter_ns()
        else:
            self.total_ns += time.perf_counter_ns() - self._t


def _raise_priority():
    """Make the calling thread SCHED_FIFO (priority 50) if permitted; returns what to restore,
    or None when the OS refused (not root, no such policy)."""
    if not hasattr(os, "sched_setscheduler"):
        return None
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        return old
    except (OSError, AttributeError):
        return None


#: prctl(2) options: the calling thread's timer slack (Linux)
_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30


def _fine_timer_slack():
    """Set the calling thread's timer slack to 1 ns (Linux; the default 50 us lets every sleep
    wake up to 50 us late, which the clock's margin would have to spin through); returns the
    old slack to restore, or None where there is no such call. A SCHED_FIFO thread has no
    slack anyway; this is for the runs that may not raise their priority."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        old = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if old <= 0 or libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) != 0:
            return None
        return old
    except (OSError, AttributeError):
        return None


def _restore_timer_slack(old) -> None:
    if old is not None:
        import ctypes
        ctypes.CDLL(None).prctl(_PR_SET_TIMERSLACK, old, 0, 0, 0)


def _restore_priority(old) -> None:
    try:
        os.sched_setscheduler(0, old[0], old[1])
    except OSError:
        pass


class _Signalled:
    """What ``stop_on_signals`` yields: ``signalled`` turns True when a signal asked to stop."""

    signalled = False


@contextmanager
def stop_on_signals(runtime: Runtime) -> Iterator[_Signalled]:
    """Within the block, SIGINT and SIGTERM ask ``runtime`` to stop cleanly after the current
    scan; the object yielded tells afterwards whether that happened (a caller running many
    runs, an experiment, stops there instead of going on with the next). Only possible in the
    main thread; elsewhere the block runs without handlers."""
    flag = _Signalled()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = {}

    def handler(signum, frame):  # noqa: ARG001
        flag.signalled = True
        runtime.request_stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    try:
        yield flag
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)
