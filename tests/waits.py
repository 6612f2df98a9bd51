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
