"""host.server_process: a server process's scheduling (``serve_promptly``), the same for the
soft-PLC's Modbus server and the bench's stock server."""

import os
import subprocess
import sys

import pytest

from host.server_process import SERVER_PRIORITY

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"),
                                reason="needs POSIX scheduling")

_PROBE = ("import os; from host.server_process import serve_promptly; ok = serve_promptly(); "
          "print(ok, os.sched_getscheduler(0) == os.SCHED_FIFO, os.sched_getparam(0).sched_priority)")


def test_serve_promptly_runs_the_process_fifo_below_the_scan_or_leaves_it_as_it_was():
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    granted, fifo, prio = out[0] == "True", out[1] == "True", int(out[2])
    if granted:                      # root (CI): FIFO at the servers' priority, under the scan's 50
        assert fifo and prio == SERVER_PRIORITY < 50
    else:                            # refused: the process keeps its ordinary scheduling
        assert not fifo and prio == 0
