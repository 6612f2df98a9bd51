"""host.loop_thread.LoopThread: the servo link's and the remote-I/O poller's thread stops when
closed, whenever close() comes."""

import threading
import time

from host.loop_thread import LoopThread


class _Link(LoopThread):
    thread_name = "test-link"

    def __init__(self, start_delay_s: float = 0.0) -> None:
        self.start_delay_s = start_delay_s
        self.rounds = 0

    def _thread_main(self) -> None:
        time.sleep(self.start_delay_s)          # a loop that is slow to start
        super()._thread_main()

    async def _run(self) -> None:
        while not self._stop.is_set():
            self.rounds += 1
            await self._sleep(0.01)


def test_close_before_the_loop_has_started_stops_the_thread():
    link = _Link(start_delay_s=0.05)
    link.open(None)
    thread = link._thread
    link.close()                                # before the loop exists
    assert not thread.is_alive()
    assert link._thread is None


def test_open_close_at_once_many_times_leaves_no_thread_behind():
    before = {t for t in threading.enumerate() if t.name == "test-link"}
    for _ in range(30):
        link = _Link()
        link.open(None)
        link.close()
    left = [t for t in threading.enumerate() if t.name == "test-link" and t not in before]
    assert left == []


def test_a_running_link_runs_until_closed():
    link = _Link()
    link.open(None)
    deadline = time.monotonic() + 5.0
    while link.rounds < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert link.rounds >= 3
    thread = link._thread
    link.close()
    assert not thread.is_alive()
    link.close()                                # closing twice is harmless


def test_close_without_open_is_harmless():
    _Link().close()
