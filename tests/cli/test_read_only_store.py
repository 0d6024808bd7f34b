"""Reading commands open a SQLite store read-only (issue 30 part 5): status, show, export and
the reports read a store they cannot write, and write nothing to it or beside it."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy.exc import OperationalError

from tactile_rl.cli import main
from tactile_rl.store import Store


def trl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir()}


def test_reading_commands_read_a_store_they_cannot_write(synthetic: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    store_dir = tmp_path / "store"
    store_dir.mkdir()
    db = store_dir / "results.db"
    url = f"sqlite:///{db}"
    # Made by a process that has ended, as a store handed over is: its WAL files are gone.
    made = subprocess.run([sys.executable, "-m", "tactile_rl.cli", "--db", url, "--runs-dir", str(tmp_path / "runs"),
                           "run", "S1", "--budget", "tiny"], capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stdout + made.stderr
    assert sorted(p.name for p in store_dir.iterdir()) == ["results.db"]
    before = _files(store_dir)
    db.chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
    store_dir.chmod(stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP | stat.S_IROTH | stat.S_IXOTH)
    try:
        code, out, err = trl(capsys, "--db", url, "status")
        assert code == 0 and "S1" in out and "done" in out, err
        code, out, err = trl(capsys, "--db", url, "show", "1")
        assert code == 0 and "run 1  S1/work/seed0/tiny  status done" in out, err
        code, out, err = trl(capsys, "--db", url, "export", "--out", str(tmp_path / "exported"))
        assert code == 0 and (tmp_path / "exported" / "runs.csv").exists(), err
        code, out, err = trl(capsys, "--db", url, "report", "tables", "--format", "csv")
        assert code == 0 and err == "", err
        # Nothing written to the store. (Where the folder can be written after all, as root's
        # always can, SQLite may add its empty WAL and index beside it, as any reader does.)
        after = _files(store_dir)
        assert after["results.db"] == before["results.db"]
        assert set(after) <= {"results.db", "results.db-wal", "results.db-shm"}
        assert after.get("results.db-wal", (0, 0))[0] == 0
    finally:
        store_dir.chmod(0o755)
        db.chmod(0o644)


def test_a_read_only_store_refuses_writes(synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    url = f"sqlite:///{tmp_path / 'results.db'}"
    assert trl(capsys, "--db", url, "queue", "S1", "--budget", "tiny")[0] == 0
    store = Store.open_existing(url, read_only=True)
    assert store is not None and [r.label for r in store.list_runs()] == ["S1/work/seed0/tiny"]
    with pytest.raises(OperationalError, match="readonly database|query_only"):
        store.hold([1])
    store.close()
    assert os.path.exists(tmp_path / "results.db")


def test_a_reading_command_migrates_an_older_store_it_can_write(synthetic: Path, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A store of the previous schema (a copy of a store a pinned worker still writes, say)
    is migrated by the first reading command where it can be written, and then read."""
    from sqlalchemy import text

    from tactile_rl.store.schema import SCHEMA_VERSION

    url = f"sqlite:///{tmp_path / 'results.db'}"
    assert trl(capsys, "--db", url, "run", "S1", "--budget", "tiny")[0] == 0
    store = Store.open(url)
    with store.engine.begin() as conn:  # every migration leaves what is there, so one repeats cleanly
        conn.execute(text("UPDATE schema_version SET version = :v"), {"v": SCHEMA_VERSION - 1})
    store.close()
    for command in (["status"], ["report", "tables", "--family", "synthetic", "--format", "json"]):
        code, out, err = trl(capsys, "--db", url, *command)
        assert code == 0 and err == "", err
        assert "S1" in out
    migrated = Store.open_existing(url, read_only=True)
    assert migrated is not None
    with migrated.engine.connect() as conn:
        assert max(conn.execute(text("SELECT version FROM schema_version")).scalars()) == SCHEMA_VERSION
    migrated.close()
