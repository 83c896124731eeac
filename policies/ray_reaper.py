"""Watchdog that ends a local Ray session's processes once the driver that started it is gone.

``ray.init()`` on this machine starts a GCS server, a raylet, workers and agents (``DashboardAgent``,
``RuntimeEnvAgent``). A driver that exits normally shuts them down; one killed with SIGKILL cannot, and
some of them outlive it. :func:`start` launches this module as a detached process
(``python -m crowdgrid.policies.ray_reaper DRIVER_PID SESSION_DIR``) that polls the driver and, once it
has exited, SIGTERMs then SIGKILLs every process whose command line names the session directory (each
Ray process of a session carries it). Linux only (``/proc``); elsewhere it does nothing.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["session_processes", "start"]


def _start_time(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def session_processes(session_dir: str) -> list[int]:
    """PIDs (not this one) whose command line contains ``session_dir`` or its session name."""
    name = os.path.basename(session_dir.rstrip("/"))
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if name and name in cmd and "ray_reaper" not in cmd:
            out.append(int(entry.name))
    return out


def start(session_dir: str, driver_pid: int | None = None) -> subprocess.Popen | None:
    """Launch the watchdog for the session at ``session_dir`` (None where there is no ``/proc``)."""
    if not Path("/proc/self/stat").exists():
        return None
    pid = os.getpid() if driver_pid is None else driver_pid
    return subprocess.Popen(
        [sys.executable, "-m", "crowdgrid.policies.ray_reaper", str(pid), str(_start_time(pid)), session_dir],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # a signal to the driver's process group does not reach it
    )


def _reap(session_dir: str, grace_s: float = 3.0) -> None:
    pids = session_processes(session_dir)
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline and any(_start_time(p) for p in pids):
        time.sleep(0.1)
    for pid in session_processes(session_dir):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def main(argv: list[str]) -> int:
    driver, started, session_dir = int(argv[0]), argv[1], argv[2]
    while _start_time(driver) == started:  # the same process (a reused PID has another start time)
        time.sleep(0.5)
    _reap(session_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
