"""``trl worker --pidfile FILE``: the worker's process id in a file while it runs, so a worker
started in the background can be stopped by ``kill $(cat FILE)`` (SIGTERM: its running runs
are marked interrupted and resume from their checkpoints).

The file is created exclusively. One that names a live process is refused, so two workers
never share a file; one that names a process that has ended (a worker killed with SIGKILL,
a machine restarted) is taken over; one that holds anything but a process id is refused and
left as it is. The worker removes the file when it stops, if the file still names it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tactile_rl.errors import TrlError


class PidfileError(TrlError, ValueError):
    """The pid file cannot be taken: another live process holds it, or it is not a pid file."""


def read_pid(path: Path) -> int | None:
    """The process id written in ``path``; None if there is no such file. ``PidfileError`` if
    it holds anything else."""
    try:
        text = path.read_text().strip()
    except FileNotFoundError:
        return None
    if not text.isdigit() or int(text) <= 0:
        raise PidfileError(f"{path} exists and does not hold a process id; remove it or give another --pidfile")
    return int(text)


def alive(pid: int) -> bool:
    """Whether a process with this id exists (one of another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _create(path: Path) -> bool:
    """Write this process's id into ``path`` if no file is there; False if one is."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as handle:
        handle.write(f"{os.getpid()}\n")
    return True


def take(path: Path) -> None:
    """Write this process's id into ``path``, taking over a file whose process has ended;
    ``PidfileError`` naming the holder if a live process holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        if _create(path):
            return
        held = read_pid(path)
        if held is not None and held != os.getpid() and alive(held):
            raise PidfileError(f"{path} belongs to a running worker (pid {held}); stop it with `kill {held}` "
                               "or give another --pidfile")
        path.unlink(missing_ok=True)  # its process has ended, or it is this one's
    raise PidfileError(f"{path} was taken by another process while this worker started; give another --pidfile")


@contextmanager
def holding(path: Path | None) -> Iterator[None]:
    """:func:`take` ``path`` for the block (nothing if None), then remove it if it still
    names this process."""
    if path is None:
        yield
        return
    take(path)
    try:
        yield
    finally:
        try:
            if read_pid(path) == os.getpid():
                path.unlink()
        except (PidfileError, OSError):
            pass
