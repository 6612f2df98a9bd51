"""The servo RTU link against the simulated drive on loopback."""

import time

import pytest

from host.runtime import RealClock, Runtime
from host.servo_link import LINK_STATUS_BASE, ServoLink, parse_socket_url
from sim.servo_drive import SimServoDrive


from host.net import free_loopback_port as free_port


class Toggle:
    """Opens the comb for 200 ms every 500 ms (Q0.0)."""

    def scan(self, image, now_ms):
        image.set_bit("Q", 0, 0, (now_ms % 500) < 200)


def _until(cond, seconds=5.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_commands_reach_the_drive_and_status_comes_back():
    port = free_port()
    drive = SimServoDrive(port).start()
    link = ServoLink(f"socket://127.0.0.1:{port}")
    rt = Runtime(Toggle(), [link], clock=RealClock())
    try:
        rt.run(duration_ms=2000)
    finally:
        drive.stop()
    assert drive.commands >= 6 and link.sent >= 6
    assert link.timeouts == 0 and link.exceptions == 0
    assert link.state in (0, 1, 2, 3)
    assert rt.image.get_word("V", LINK_STATUS_BASE + 8) == link.sent
    assert not rt.image.get_bit("M", 0, 0)
    assert rt.stats.overruns == 0


def test_a_drive_that_stops_answering_sets_the_fault_and_the_link_recovers():
    port = free_port()
    drive = SimServoDrive(port, watchdog_ms=300).start()
    link = ServoLink(f"socket://127.0.0.1:{port}")
    rt = Runtime(Toggle(), [link], clock=RealClock())
    import threading
    th = threading.Thread(target=rt.run, kwargs={"duration_ms": 4000})
    th.start()
    try:
        assert _until(lambda: link.sent >= 2)
        drive.answering = False
        assert _until(lambda: link.fault and link.timeouts >= 2, 3.0)
        assert _until(lambda: rt.image.get_bit("M", 0, 0), 1.0)
        # the drive's watchdog opens the comb while nobody talks to it
        assert _until(lambda: drive.watchdog_tripped, 2.0)
        sent = link.sent
        drive.answering = True
        assert _until(lambda: not link.fault and link.sent > sent, 3.0)
    finally:
        th.join(10)
        drive.stop()
    # the scan never waited for the link
    assert rt.stats.overruns == 0
    assert max(rt.stats.duration_ns) < 5_000_000


def test_no_drive_at_all_counts_timeouts_without_blocking():
    link = ServoLink(f"socket://127.0.0.1:{free_port()}")
    rt = Runtime(Toggle(), [link], clock=RealClock())
    rt.run(duration_ms=600)
    assert link.fault and link.timeouts >= 1
    assert rt.stats.overruns == 0


def test_exception_replies_are_counted():
    port = free_port()
    drive = SimServoDrive(port).start()
    link = ServoLink(f"socket://127.0.0.1:{port}", device_id=1)
    link._commands.append(7)  # not a valid command: the drive answers exception 03
    rt = Runtime(Toggle(), [link], clock=RealClock())
    try:
        rt.run(duration_ms=300)
    finally:
        drive.stop()
    assert link.exceptions >= 1


@pytest.mark.parametrize("bad", ["127.0.0.1:5000", "socket://", "socket://host:", "socket://h:0",
                                 "socket://h:99999", "tcp://h:1"])
def test_bad_link_url_is_named(bad):
    with pytest.raises(ValueError, match="socket://HOST:PORT"):
        parse_socket_url(bad)
