"""No crash leaves a run ``running`` (issue 30 part 2): names longer than the store holds are
refused at load, a run folder's name is safe at any length, a store that cannot be written
stops the worker in one line, a failed open leaves no empty store file, and a needed run's
missing checkpoint fails its dependant naming the file and the fix."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.runner.executor import InlineExecutor
from tactile_rl.runner.worker import NAME_MAX, WorkerConfig, run_directory
from tactile_rl.specs import NAME_LIMITS, RunKey, load_registry
from tactile_rl.store import RunStatus, Store
from tests.conftest import SYNTHETIC_REGISTRY

TRL = [sys.executable, "-m", "tactile_rl.cli"]


def trl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def env_of(tmp_path: Path) -> dict[str, str]:
    """The environment the ``synthetic`` fixture set, for a ``trl`` subprocess."""
    return {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}


# ----------------------------------------------------------------- names at load
@pytest.mark.parametrize(("where", "name", "column"), [
    ("id", "x" * 10_000, "runs.experiment"),
    ("task", "t" * 65, "runs.task"),
    ("budget", "b" * 17, "runs.budget"),
])
def test_a_name_longer_than_the_store_holds_is_refused_at_load_in_one_line(
        synthetic: Path, capsys: pytest.CaptureFixture[str], where: str, name: str, column: str) -> None:
    text = SYNTHETIC_REGISTRY
    if where == "id":
        text += f'\n[[experiments]]\nid = "{name}"\nfamily = "synthetic"\ntasks = ["work"]\n'
    elif where == "task":  # a family with no fixed tasks takes any name, so the limit is what refuses it
        text += f'\n[[experiments]]\nid = "LONGTASK"\nfamily = "synthetic"\ntasks = ["{name}"]\n'
    else:
        text = text.replace("schema = 1", f'schema = 1\nbudgets = ["tiny", "small", "paper", "{name}"]')
    synthetic.write_text(text)
    code, out, err = trl(capsys, "list")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    limit = NAME_LIMITS[where][1]
    assert f"is {len(name):,} characters long; the store holds {where}s of at most {limit} ({column})" in err
    assert len(err) < 400  # the name is shown by its head, not whole
    assert not (synthetic.parent / "results.db").exists()


def test_the_name_limits_are_the_store_columns_lengths() -> None:
    from tactile_rl.store.models import Run

    for column, limit in NAME_LIMITS.values():
        table, name = column.split(".")
        assert table == Run.__tablename__
        assert Run.__table__.c[name].type.length == limit  # type: ignore[attr-defined]


def test_a_run_folder_name_is_safe_at_any_length(synthetic: Path, tmp_path: Path) -> None:
    # Stored past the registry (which refuses such ids): the worker still makes a folder of it.
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    good = load_registry(synthetic).expand(["S1"], [0], "tiny")[0]
    long_a, long_b = "a" * 300, "a" * 299 + "b"
    keys = [RunKey(e, good.family, good.task, 0, "tiny", good.settings) for e in (long_a, long_b)]
    ids = store.enqueue(keys).queued
    InlineExecutor().execute(WorkerConfig(db_url=store.url, runs_root=str(tmp_path / "runs")), ids, lambda e: None)
    assert [r.status for r in store.list_runs(ids)] == [RunStatus.DONE, RunStatus.DONE]
    folders = [run_directory(tmp_path / "runs", r) for r in store.list_runs(ids)]
    assert folders[0] != folders[1]  # same head, different digests
    for folder in folders:
        assert folder.is_dir()
        assert len(folder.parent.parent.name) == NAME_MAX
        assert folder.parent.parent.name.startswith("a" * 200)
    assert folders[0] == run_directory(tmp_path / "runs", store.list_runs(ids)[0])  # the same on every attempt


# ------------------------------------------------------- a store that cannot be written
# The store's disk "fills up" once the run has started: each SQLite connection may grow the
# database by a few pages only (PRAGMA max_page_count), so the run's first metric batch gets
# SQLite's own "database or disk is full", as on a full disk.
FULL_DISK = """
import sys
from sqlalchemy import event
from sqlalchemy.engine import Engine

@event.listens_for(Engine, "connect")
def _little_room(dbapi_conn, _record):
    pages = dbapi_conn.execute("PRAGMA page_count").fetchone()[0]
    dbapi_conn.execute(f"PRAGMA max_page_count = {pages + 8}")

if __name__ == "__main__":  # the pool's workers import this file too (spawn), and get the hook
    from tactile_rl.cli import main
    sys.exit(main(sys.argv[1:]))
"""
BIG = SYNTHETIC_REGISTRY + """
[[experiments]]
id = "BIG"
family = "synthetic"
tasks = ["work"]
settings = { steps = 4000, checkpoint_every = 0 }
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_a_store_whose_disk_fills_mid_run_stops_the_worker_in_one_line(synthetic: Path, tmp_path: Path,
                                                                       workers: int) -> None:
    synthetic.write_text(BIG)
    env = env_of(tmp_path)
    queued = subprocess.run([*TRL, "queue", "BIG", "--budget", "tiny"], cwd=tmp_path, env=env, capture_output=True,
                            text=True, timeout=300)
    assert queued.returncode == 0, queued.stderr
    script = tmp_path / "full_disk.py"
    script.write_text(FULL_DISK)
    full = subprocess.run([sys.executable, str(script), "run", "BIG", "--budget", "tiny", "--workers", str(workers)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert full.returncode == 2, full.stdout + full.stderr
    assert "Traceback" not in full.stderr and "sqlalchemy" not in full.stderr
    line = full.stderr.strip().splitlines()[-1]
    assert line.startswith("error: --db sqlite:///")
    assert "the store cannot be written (database or disk is full)" in line
    assert "stopped; make room, then repeat the command" in line
    # Nothing could be recorded: the run is still running, under the pid of a worker now gone.
    store = Store.open(env["TRL_DB"])
    (run,) = store.list_runs()
    assert run.status == RunStatus.RUNNING
    host, pid = (run.worker or "").rsplit(":", 1)
    assert host == socket.gethostname() and int(pid) > 0
    status = subprocess.run([*TRL, "status"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert (f"gone: run {run.id} BIG/work/seed0/tiny: its worker {run.worker} is no longer running on this host; the "
            f"next `trl run` or `trl worker` here requeues it at once (`trl requeue {run.id}`: now)") in status.stdout
    # trl status (which only reads) says so; the next command on this host knows that worker
    # is gone too: it requeues the run at once
    # (not after the 60 s lease), says so, and runs it to its end.
    again = subprocess.run([*TRL, "run", "BIG", "--budget", "tiny"], cwd=tmp_path, env=env, capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    assert (f"requeued: run {run.id} BIG/work/seed0/tiny: its worker {run.worker} is no longer running on this host; "
            "requeued now, without waiting out its lease") in again.stdout
    assert store.list_runs([run.id])[0].status == RunStatus.DONE


def _no_room_for_files() -> None:
    """A full disk, for this process: no file may grow past 0 bytes (and the signal that would
    kill it for trying is ignored, so the write fails as on a full disk)."""
    import resource
    import signal

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, resource.RLIM_INFINITY))


def test_a_store_that_cannot_be_created_leaves_no_empty_file(synthetic: Path, tmp_path: Path) -> None:
    proc = subprocess.run([*TRL, "queue", "S1", "--budget", "tiny"], cwd=tmp_path, env=env_of(tmp_path),
                          capture_output=True, text=True, timeout=300, preexec_fn=_no_room_for_files)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.startswith("error: --db sqlite:///") and "cannot open the store" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("results.db*"))


# -------------------------------------------------- a needed run's missing checkpoint
NEEDS = SYNTHETIC_REGISTRY + """
[[experiments]]
id = "B"
family = "synthetic"
tasks = ["work"]
needs = "S1"
"""


def test_a_needed_run_s_deleted_checkpoint_names_the_file_and_the_fix(synthetic: Path, tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    synthetic.write_text(NEEDS)
    assert trl(capsys, "run", "S1", "--budget", "tiny")[0] == 0
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    (s1,) = store.list_runs()
    checkpoints = store.checkpoints(s1.id)
    assert checkpoints
    for ref in checkpoints:
        Path(ref.path).unlink()
    code, out, _ = trl(capsys, "run", "B", "--budget", "tiny")
    assert code == 1
    b = next(r for r in store.list_runs() if r.experiment == "B")
    assert b.status == RunStatus.FAILED and b.error is not None
    fix = "`trl run S1 --force --task work --seed 0 --budget tiny`"
    assert f"needs run {s1.id} (S1/work/seed0/tiny), whose checkpoint " in b.error
    assert checkpoints[0].path in b.error and fix in b.error
    assert "\n" not in b.error  # one line, no traceback
    assert "trl run S1 --force --task work --seed 0 --budget tiny" in out  # the summary shows the fix
    assert "B/work/seed0/tiny: failed in" in out  # the progress line names the run
    code, out, _ = trl(capsys, "show", str(s1.id))
    assert f"artifact checkpoint: {checkpoints[0].path} — MISSING: no file there" in out
    # The fix, as it says: S1 again, then the same command.
    assert trl(capsys, "run", "S1", "--force", "--task", "work", "--seed", "0", "--budget", "tiny")[0] == 0
    assert trl(capsys, "run", "B", "--budget", "tiny")[0] == 0
    assert next(r for r in store.list_runs() if r.experiment == "B").status == RunStatus.DONE


def test_trl_show_tells_a_pruned_checkpoint_from_a_missing_one(synthetic: Path, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    synthetic.write_text(SYNTHETIC_REGISTRY + '\n[[experiments]]\nid = "LONG"\nfamily = "synthetic"\n'
                         'tasks = ["work"]\nsettings = { steps = 20 }\n')
    assert trl(capsys, "run", "LONG", "--budget", "tiny")[0] == 0
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    (run,) = store.list_runs()
    paths = [ref.path for ref in reversed(store.checkpoints(run.id))]  # checkpoint-5, -10, -15
    assert [Path(p).name for p in paths] == ["checkpoint-5.json", "checkpoint-10.json", "checkpoint-15.json"]
    # The family's loop prunes a checkpoint older than the newest two (its files are named so
    # that checkpoint_index reads them; the synthetic family's are not): as it would have.
    Path(paths[0]).unlink()
    Path(paths[2]).unlink()  # the newest: deleted by hand
    out = trl(capsys, "show", str(run.id))[1]
    assert f"artifact checkpoint: {paths[0]} (pruned: only the newest 2 checkpoints are kept)" in out
    assert f"artifact checkpoint: {paths[1]}\n" in out
    assert f"artifact checkpoint: {paths[2]} — MISSING: no file there" in out
