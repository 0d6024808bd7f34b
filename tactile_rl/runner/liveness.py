"""Whether the worker that holds a run is still there, where that can be known at once: a
worker named ``host:pid`` on this host is gone when no process has that id, or when the
process with that id started after the worker claimed the run (the id was given to another
program since). A worker on another host keeps its lease: only its heartbeat tells.
"""

from __future__ import annotations

import os
import socket
from datetime import UTC, datetime, timedelta
from pathlib import Path

from tactile_rl.runner.pidfile import alive

CLOCK_SLACK = timedelta(seconds=2)
"""How much later than the claim a process may seem to have started and still be the
claimer: the boot time /proc gives is rounded to the second."""


def local_pid(worker: str) -> int | None:
    """The process id of a worker named ``host:pid`` on this host; None for any other name
    (another host, a Ray task's ``host:pid/run``)."""
    host, _, pid = worker.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return None
    return int(pid)


def process_started(pid: int) -> datetime | None:
    """When process ``pid`` started (UTC, naive), from Linux's /proc; None where that cannot
    be read (another system, the process gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        boot = next(line for line in Path("/proc/stat").read_text().splitlines() if line.startswith("btime "))
    except (OSError, StopIteration):
        return None
    ticks = int(stat.rpartition(")")[2].split()[19])  # field 22, starttime, after the command name
    seconds = int(boot.split()[1]) + ticks / os.sysconf("SC_CLK_TCK")
    return datetime.fromtimestamp(seconds, UTC).replace(tzinfo=None)


def gone_reason(worker: str, claimed_at: datetime) -> str | None:
    """Why the worker that claimed a run at ``claimed_at`` is certainly gone, or None where it
    may still be working (it is alive, or it is not on this host, or it is this process)."""
    pid = local_pid(worker)
    if pid is None or pid == os.getpid():
        return None
    if not alive(pid):
        return f"its worker {worker} is no longer running on this host"
    started = process_started(pid)
    if started is not None and started > claimed_at + CLOCK_SLACK:
        return f"its worker {worker} is gone: pid {pid} is now another program, started after the claim"
    return None
