"""The servo RTU link against the simulated drive on loopback."""

import pytest

from host.runtime import RealClock, Runtime
from host.servo_link import LINK_STATUS_BASE, ServoLink, parse_socket_url
from sim.servo_drive import SimServoDrive
from tests.waits import command_delays
from tests.waits import until as _until


from host.net import free_loopback_port as free_port


class Toggle:
    """Opens the comb for 200 ms every 500 ms (Q0.0)."""

    def scan(self, image, now_ms):
        image.set_bit("Q", 0, 0, (now_ms % 500) < 200)


class Command:
    """Holds Q0.0 at ``open``, as the test sets it."""

    def __init__(self):
        self.open = False

    def scan(self, image, now_ms):
        image.set_bit("Q", 0, 0, self.open)


def _start(program, drivers, seconds=20.0):
    import threading

    rt = Runtime(program, drivers, clock=RealClock())
    th = threading.Thread(target=rt.run, kwargs={"duration_ms": int(seconds * 1000)},
                          daemon=True)
    th.start()
    return rt, th


def test_commands_reach_the_drive_and_status_comes_back():
    port = free_port()
    drive = SimServoDrive(port).start()
    # a generous reply timeout: "no timeouts" below says that the drive answers every request,
    # not that a loaded CI machine answers within the default 50 ms
    link = ServoLink(f"socket://127.0.0.1:{port}", timeout_s=0.5)
    prog = Command()
    rt, th = _start(prog, [link])
    state_word = LINK_STATUS_BASE
    try:
        # closed at start; open: the drive reports opening, then open (2), and the image too
        assert _until(lambda: link.state == 0 and rt.image.get_word("V", state_word) == 0)
        prog.open = True
        assert _until(lambda: link.state == 2 and rt.image.get_word("V", state_word) == 2)
        assert drive.comb.command and link.opening == 1000
        prog.open = False
        assert _until(lambda: link.state == 0 and rt.image.get_word("V", state_word) == 0)
        assert not drive.comb.command and link.opening == 0
        assert _until(lambda: rt.image.get_word("V", LINK_STATUS_BASE + 8) == link.sent == 3)
    finally:
        rt.request_stop()
        th.join(10)
        drive.stop()
    assert drive.commands == 3          # closed (the first scan), open, closed
    assert link.timeouts == 0 and link.exceptions == 0
    assert not rt.image.get_bit("M", 0, 0)


def test_a_command_goes_out_at_once_not_after_the_status_polls_pause():
    """Q0.0 changed by the scan reaches the drive without waiting for the link's next status
    poll (500 ms apart here: until the link was woken, a command waited for the pause to end,
    250 ms on the median)."""
    port = free_port()
    drive = SimServoDrive(port).start()
    link = ServoLink(f"socket://127.0.0.1:{port}", timeout_s=0.5, poll_ms=500)
    prog = Command()
    rt, th = _start(prog, [link])
    try:
        assert _until(lambda: link.state == 0)
        took = command_delays(prog, lambda: drive.comb.command)
    finally:
        rt.request_stop()
        th.join(10)
        drive.stop()
    assert took[3] < 0.1, took                    # the scan's 10 ms and one request


def test_a_drive_that_stops_answering_sets_the_fault_and_the_link_recovers():
    port = free_port()
    drive = SimServoDrive(port, watchdog_ms=300).start()
    link = ServoLink(f"socket://127.0.0.1:{port}")
    rt, th = _start(Toggle(), [link], seconds=60.0)
    try:
        assert _until(lambda: link.sent >= 2)
        drive.answering = False
        scans = rt.stats.scans
        assert _until(lambda: link.fault and link.timeouts >= 2)
        assert _until(lambda: rt.image.get_bit("M", 0, 0))
        # the drive's watchdog opens the comb while nobody talks to it
        assert _until(lambda: drive.watchdog_tripped)
        scans_silent = rt.stats.scans - scans
        sent = link.sent
        drive.answering = True
        assert _until(lambda: not link.fault and link.sent > sent)
        assert _until(lambda: not rt.image.get_bit("M", 0, 0))
    finally:
        rt.request_stop()
        th.join(10)
        drive.stop()
    # the scan never waited for the link: it went on scanning while the drive was silent
    assert scans_silent > 10


def test_no_drive_at_all_counts_timeouts_without_blocking():
    link = ServoLink(f"socket://127.0.0.1:{free_port()}")
    rt, th = _start(Toggle(), [link])
    try:
        assert _until(lambda: link.fault and link.timeouts >= 1 and rt.image.get_bit("M", 0, 0))
        scans = rt.stats.scans
        assert _until(lambda: rt.stats.scans > scans + 10)   # the scan does not wait for it
    finally:
        rt.request_stop()
        th.join(10)
    # the image took the count at its last scan; the link may have counted on since
    assert link.sent == 0 and 1 <= rt.image.get_word("V", LINK_STATUS_BASE + 4) <= link.timeouts


def test_exception_replies_are_counted():
    port = free_port()
    drive = SimServoDrive(port).start()
    link = ServoLink(f"socket://127.0.0.1:{port}", device_id=1)
    link._commands.append(7)  # not a valid command: the drive answers exception 03
    rt, th = _start(Command(), [link])
    try:
        assert _until(lambda: link.exceptions == 1 and
                      rt.image.get_word("V", LINK_STATUS_BASE + 6) == 1)
        assert _until(lambda: link.sent == 1)     # the refused one is dropped, the next sent
    finally:
        rt.request_stop()
        th.join(10)
        drive.stop()


@pytest.mark.parametrize("bad", ["127.0.0.1:5000", "socket://", "socket://host:", "socket://h:0",
                                 "socket://h:99999", "tcp://h:1"])
def test_bad_link_url_is_named(bad):
    with pytest.raises(ValueError, match="socket://HOST:PORT"):
        parse_socket_url(bad)
