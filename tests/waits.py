"""Waiting on a condition instead of the clock: tests with servers, threads and subprocesses
wait for what they expect, generously (a loaded machine is slow, not wrong)."""

import time


def until(cond, seconds: float = 30.0, every: float = 0.05) -> bool:
    """True as soon as ``cond()`` is; False if it still is not after ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(every)
    return False


def command_delays(prog, arrived, flips: int = 6) -> list[float]:
    """Flip ``prog.open`` ``flips`` times, each somewhere in a link's pause between its polls,
    and time each until ``arrived()`` shows it: the delays in s, sorted."""
    took = []
    for k in range(flips):
        time.sleep(0.13 + 0.05 * k)
        t = time.monotonic()
        prog.open = not prog.open
        assert until(lambda: arrived() == prog.open, every=0.001)
        took.append(time.monotonic() - t)
    return sorted(took)
