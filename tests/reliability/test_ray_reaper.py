"""The watchdog ends a session's processes once their driver is killed (without Ray: stand-in processes
whose command line names a fake session directory, as every Ray process of a session does)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from crowdgrid.policies import ray_reaper

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs /proc")


def test_session_processes_die_with_the_driver():
    session = tempfile.mkdtemp(prefix="session_crowdgrid_test_")
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)", session])  # a raylet
    driver = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])
    reaper = ray_reaper.start(session, driver_pid=driver.pid)
    try:
        time.sleep(1.0)
        assert child.poll() is None, "the watchdog must not act while the driver lives"
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait()
        deadline = time.monotonic() + 30
        while child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert child.poll() is not None, "session process outlived the killed driver"
        reaper.wait(timeout=30)
        assert ray_reaper.session_processes(session) == []
    finally:
        for p in (child, driver):
            if p.poll() is None:
                p.kill()
        os.rmdir(session)
