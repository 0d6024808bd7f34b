"""``runner/pidfile.py``: the worker's pid file is written, refused while a live process
holds it, taken over from an ended one, left alone if it is not a pid file, and removed
only by the process it names."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from tactile_rl.runner.pidfile import PidfileError, holding, read_pid, take


def _ended_pid() -> int:
    """The id of a process that has ended (and been reaped)."""
    done = subprocess.Popen(["true"])
    done.wait()
    return done.pid


def test_the_file_holds_this_process_for_the_block_and_is_removed_after(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "worker.pid"
    with holding(path):
        assert path.read_text() == f"{os.getpid()}\n" and read_pid(path) == os.getpid()
    assert not path.exists()
    with holding(None):
        pass  # no --pidfile: nothing written


def test_a_live_holder_is_refused_and_its_file_kept(tmp_path: Path) -> None:
    path = tmp_path / "worker.pid"
    other = subprocess.Popen(["sleep", "30"])
    try:
        path.write_text(f"{other.pid}\n")
        with pytest.raises(PidfileError, match=f"belongs to a running worker \\(pid {other.pid}\\)"):
            take(path)
        assert read_pid(path) == other.pid
    finally:
        other.kill()
        other.wait()


def test_an_ended_holder_is_taken_over(tmp_path: Path) -> None:
    path = tmp_path / "worker.pid"
    path.write_text(f"{_ended_pid()}\n")
    take(path)
    assert read_pid(path) == os.getpid()


@pytest.mark.parametrize("text", ["", "results\n", "-4\n", "0\n"])
def test_a_file_that_is_not_a_pid_file_is_refused_and_left_as_it_is(tmp_path: Path, text: str) -> None:
    path = tmp_path / "notes.txt"
    path.write_text(text)
    with pytest.raises(PidfileError, match="does not hold a process id; remove it or give another --pidfile"):
        take(path)
    assert path.read_text() == text


def test_a_file_rewritten_by_another_process_is_not_removed(tmp_path: Path) -> None:
    path = tmp_path / "worker.pid"
    with holding(path):
        path.write_text("12345\n")  # another worker took it over
    assert path.read_text() == "12345\n"
