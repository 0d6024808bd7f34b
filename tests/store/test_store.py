"""The store on SQLite and on PostgreSQL: schema, run keys, atomic claims, leases, NaN, bad URLs.

Every test that takes ``store`` runs once per backend (``db_url`` in tests/conftest.py).
"""

from __future__ import annotations

import importlib.util
import math
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import inspect, text

from tactile_rl.specs import RunKey, load_registry, parse_overrides
from tactile_rl.store import (
    SCHEMA_VERSION,
    AttemptStatus,
    Lease,
    RunLost,
    RunStatus,
    Store,
    StoreError,
)
from tests.conftest import Clock


@pytest.fixture
def store(db_url: str) -> Iterator[Store]:
    s = Store.open(db_url)
    yield s
    s.close()


@pytest.fixture
def timed(db_url: str, clock: Clock) -> Iterator[Store]:
    """The store on a clock the test advances (leases run out without waiting)."""
    s = Store.open(db_url, clock=clock)
    yield s
    s.close()


def keys(registry_path: Path, n: int = 3, budget: str = "tiny") -> list[RunKey]:
    return load_registry(registry_path).expand(["S1"], list(range(n)), budget)


def test_sqlite_store_is_in_wal_mode(tmp_path: Path) -> None:
    Store.open(f"sqlite:///{tmp_path / 'results.db'}").close()
    con = sqlite3.connect(tmp_path / "results.db")
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_schema_version_and_indexes(store: Store) -> None:
    with store.engine.connect() as conn:
        assert conn.execute(text("SELECT version FROM schema_version")).scalars().all() == [SCHEMA_VERSION]
    indexes = {ix["name"] for table in ("runs", "metrics") for ix in inspect(store.engine).get_indexes(table)}
    assert {"ix_metrics_run_key_step", "ix_runs_status"} <= indexes
    assert store.engine.dialect.name in ("sqlite", "postgresql")


def test_enqueue_is_idempotent_and_force_redoes(store: Store, synthetic: Path) -> None:
    first = store.enqueue(keys(synthetic))
    assert len(first.queued) == 3
    again = store.enqueue(keys(synthetic))
    assert again.queued == [] and sorted(again.skipped_active) == first.queued
    run = store.claim_next("w")
    store.write_metrics(run.lease, [(0, "x", 1.0, 0.0)])
    assert store.finish(run.lease, RunStatus.DONE)
    third = store.enqueue(keys(synthetic))
    assert third.skipped_done == [run.id]
    forced = store.enqueue(keys(synthetic), force=True)
    assert run.id in forced.queued
    assert store.metric_count(run.id) == 0  # a forced redo starts clean
    assert store.attempts_of(run.id) == []
    assert store.get_run(run.id).status == "queued"


def test_claim_marks_running_and_counts_attempts(store: Store, synthetic: Path) -> None:
    ids = store.enqueue(keys(synthetic, 2)).queued
    a = store.claim_next("w1")
    b = store.claim_next("w2")
    assert (a.id, b.id) == tuple(ids)
    assert a.status == "running" and a.attempts == 1 and a.worker == "w1"
    assert store.claim_next("w3") is None
    assert store.claim_next("w3", run_ids=[ids[0]]) is None


def test_stale_runs_are_requeued_then_failed_after_max_attempts(timed: Store, clock: Clock, synthetic: Path) -> None:
    store = timed
    (run_id,) = store.enqueue(keys(synthetic, 1)).queued
    store.claim_next("dead-worker")
    clock.advance(61)
    assert store.requeue_stale(lease_s=3600, max_attempts=2) == ([], [])
    assert store.requeue_stale(lease_s=60, max_attempts=2) == ([run_id], [])
    assert store.get_run(run_id).status == "queued"
    store.claim_next("dead-again")
    clock.advance(61)
    assert store.requeue_stale(lease_s=60, max_attempts=2) == ([], [run_id])
    info = store.get_run(run_id)
    assert info.status == "failed" and "stopped heartbeating" in str(info.error)


def test_heartbeat_only_for_the_owner(store: Store, synthetic: Path) -> None:
    store.enqueue(keys(synthetic, 1))
    run = store.claim_next("owner")
    assert store.heartbeat(run.lease)
    assert not store.heartbeat(Lease(run.id, "someone-else", run.lease.attempt_id))
    assert not store.heartbeat(Lease(run.id, "owner", run.lease.attempt_id + 1))


def test_metrics_round_trip_with_nan_and_key_patterns(store: Store, synthetic: Path) -> None:
    store.enqueue(keys(synthetic, 1))
    run = store.claim_next("w")
    store.write_metrics(run.lease, [(0, "test/success", 0.5, 0.1), (1, "test/success", math.nan, 0.2), (0, "train/loss", 2.0, 0.1)])
    frame = store.metrics_frame([run.id], keys=["test/*"])
    assert frame["key"].tolist() == ["test/success", "test/success"]
    assert frame["value"].iloc[0] == 0.5 and math.isnan(frame["value"].iloc[1])
    assert store.metrics_frame([run.id], keys=["train/loss"])["value"].tolist() == [2.0]
    assert len(store.metrics_frame([run.id])) == 3
    assert store.last_metrics(run.id)["train/loss"] == (0, 2.0)


def test_bad_urls_are_one_line_store_errors(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match="not a database"):
        Store.open(f"sqlite:///{garbage}")
    assert garbage.read_bytes() == b"this is not sqlite" * 100  # untouched
    with pytest.raises(StoreError, match="does not exist"):
        Store.open(f"sqlite:///{tmp_path / 'missing-dir' / 'x.db'}")
    with pytest.raises(StoreError, match="not a database URL"):
        Store.open("not a url at all")
    with pytest.raises(StoreError, match="cannot open the store"):
        Store.open("postgresql+psycopg://nobody@127.0.0.1:1/none")


def test_a_sqlite_url_with_a_tilde_opens_the_file_in_home(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "stores").mkdir()
    Store.open("sqlite:///~/stores/results.db").close()
    assert (tmp_path / "stores" / "results.db").is_file()
    assert not (tmp_path / "~").exists()


def test_a_missing_postgresql_driver_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "psycopg", None)  # as on an install without the extra
    with pytest.raises(StoreError, match=r"psycopg is not installed; pip install 'tactile-rl\[cluster\]'"):
        Store.open("postgresql+psycopg://nobody@127.0.0.1:1/none")
    with pytest.raises(StoreError, match=r"psycopg is not installed"):
        Store.open("postgresql://nobody@127.0.0.1:1/none")  # SQLAlchemy's default driver is psycopg 3
    if importlib.util.find_spec("psycopg2") is None:
        with pytest.raises(StoreError, match=r"asks for the driver 'psycopg2'.*use postgresql\+psycopg://"):
            Store.open("postgresql+psycopg2://nobody@127.0.0.1:1/none")


OPEN_AND_CLAIM = """
import os, sys, time, traceback
from pathlib import Path
from tactile_rl.specs import RunKey, load_registry
from tactile_rl.store import Store
url, registry, folder, n = sys.argv[1], sys.argv[2], Path(sys.argv[3]), int(sys.argv[4])
keys = load_registry(registry).expand(["S1"], list(range(6)), "tiny")
# Imported once, then forked: n processes, each opening the store on its own, at once.
children = []
for i in range(n):
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            (folder / f"ready{i}").touch()
            while not (folder / "go").exists():
                time.sleep(0.002)
            store = Store.open(url)
            store.enqueue(keys)
            claimed = []
            while (run := store.claim_next(f"ready{i}")) is not None:
                claimed.append(run.id)
            (folder / f"claimed{i}").write_text(" ".join(map(str, claimed)))
            code = 0
        except BaseException:
            traceback.print_exc()
        finally:
            sys.stderr.flush()
            os._exit(code)
    children.append(pid)
codes = [os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for pid in children]
print(" ".join(map(str, codes)))
"""


def test_twelve_processes_opening_a_new_store_at_once_all_succeed(db_url: str, synthetic: Path, tmp_path: Path) -> None:
    """Fault 3: concurrent first opens created the tables, then one process read the version
    before another had written it ("store schema version None"). The twelve are forked from
    one process that imported everything once (twelve imports of the package cost a loaded
    2-core machine tens of seconds), each opening the store on its own."""
    n = 12
    parent = subprocess.Popen([sys.executable, "-c", OPEN_AND_CLAIM, db_url, str(synthetic), str(tmp_path), str(n)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not all((tmp_path / f"ready{i}").exists() for i in range(n)) and time.monotonic() < deadline:
        time.sleep(0.01)
    (tmp_path / "go").touch()  # every process is waiting: they now open the store within milliseconds
    out, err = parent.communicate(timeout=120)
    assert parent.returncode == 0 and out.split() == ["0"] * n, err
    claimed = [int(i) for k in range(n) for i in (tmp_path / f"claimed{k}").read_text().split()]
    store = Store.open(db_url)
    runs = store.list_runs()
    assert len(runs) == 6  # one run per key although twelve processes enqueued them
    assert sorted(claimed) == sorted(r.id for r in runs)  # each claimed exactly once
    assert all(r.status == "running" and r.attempts == 1 for r in runs)
    with store.engine.connect() as conn:
        assert conn.execute(text("SELECT version FROM schema_version")).scalars().all() == [SCHEMA_VERSION]
    store.close()


def test_fencing_refuses_every_write_of_an_attempt_that_lost_its_run(store: Store, synthetic: Path) -> None:
    """Fault 4: a paused worker whose run was requeued and claimed again must write nothing."""
    (run_id,) = store.enqueue(keys(synthetic, 1)).queued
    old = store.claim_next("paused-worker")
    store.write_metrics(old.lease, [(0, "value", 1.0, 0.0)])
    assert store.requeue([run_id]) == [run_id]  # e.g. `trl requeue`, or its lease ran out
    new = store.claim_next("other-worker")
    assert new.id == run_id and new.lease != old.lease
    with pytest.raises(RunLost, match="no longer held"):
        store.write_metrics(old.lease, [(1, "value", 2.0, 0.1)])
    with pytest.raises(RunLost):
        store.add_artifact(old.lease, "checkpoint", "/tmp/stale-checkpoint")
    with pytest.raises(RunLost):
        store.rewind_metrics(old.lease, None)
    assert not store.heartbeat(old.lease)
    assert not store.finish(old.lease, RunStatus.DONE)
    # The run is untouched by the old attempt: still running under the new one, one metric row.
    info = store.get_run(run_id)
    assert info.status == RunStatus.RUNNING and info.worker == "other-worker"
    assert store.metric_count(run_id) == 1 and store.last_checkpoint(run_id) is None
    # The same worker name with a new attempt is a different lease too (a worker that reclaims).
    store.write_metrics(new.lease, [(1, "value", 2.0, 0.1)])
    assert store.finish(new.lease, RunStatus.DONE)
    with pytest.raises(RunLost):  # a finished run takes no more writes
        store.write_metrics(new.lease, [(2, "value", 3.0, 0.2)])
    assert store.metric_count(run_id) == 2


def test_a_run_is_stale_only_past_its_own_workers_lease(timed: Store, clock: Clock, synthetic: Path) -> None:
    """A worker with a short lease does not take a run from one that heartbeats at a long
    lease's pace; ``trl status`` (held_runs) and the requeue tell the same time."""
    store = timed
    slow, fast = store.enqueue(keys(synthetic, 2)).queued
    store.claim_next("patient", [slow], lease_s=3600.0)
    store.claim_next("hasty", [fast], lease_s=0.01)
    clock.advance(0.005)  # inside the short lease: nothing is stale yet
    assert store.requeue_stale(lease_s=0.01, max_attempts=3) == ([], [])
    clock.advance(0.045)
    assert store.requeue_stale(lease_s=0.01, max_attempts=3) == ([fast], [])
    assert store.get_run(slow).status == RunStatus.RUNNING and store.get_run(fast).status == RunStatus.QUEUED
    assert store.held_runs(default_lease_s=0.01) == []  # 0.05 s of silence is not half an hour


def test_attempts_are_counted_and_timed_over_the_runs_whole_life(timed: Store, clock: Clock, synthetic: Path) -> None:
    """Fault 7: after a resume, tries shows every attempt and the time adds up over them."""
    store = timed
    (run_id,) = store.enqueue(keys(synthetic, 1)).queued
    first = store.claim_next("w1", lease_s=30.0)
    assert store.finish(first.lease, RunStatus.INTERRUPTED)
    assert store.enqueue(keys(synthetic, 1)).queued == [run_id]  # the same command again
    second = store.claim_next("w2")
    assert second.attempts == 1  # the retry counter restarts with each command …
    clock.advance(61)
    store.requeue_stale(lease_s=60, max_attempts=3)  # … w2 goes silent and loses the run
    third = store.claim_next("w3")
    assert store.finish(third.lease, RunStatus.DONE)
    attempts = store.attempts_of(run_id)
    assert [(a.number, a.worker, a.status) for a in attempts] == [
        (1, "w1", AttemptStatus.INTERRUPTED), (2, "w2", AttemptStatus.LOST), (3, "w3", AttemptStatus.DONE)]
    assert all(a.ended_at is not None and a.ended_at >= a.started_at for a in attempts)
    tries, seconds = store.attempt_totals([run_id])[run_id]
    assert tries == 3  # … but every attempt is kept
    assert seconds == pytest.approx(sum(a.seconds(now=a.started_at) for a in attempts))  # all ended


def test_requeue_takes_running_runs_and_requeues_failed_ones(store: Store, synthetic: Path) -> None:
    ids = store.enqueue(keys(synthetic, 4)).queued
    running = store.claim_next("w")
    failed = store.claim_next("w")
    assert store.finish(failed.lease, RunStatus.FAILED, "boom")
    done = store.claim_next("w")
    assert store.finish(done.lease, RunStatus.DONE)
    assert store.requeue(ids) == [running.id, failed.id]  # the done and the queued one stay
    statuses = {r.id: r.status for r in store.list_runs(ids)}
    assert statuses == {running.id: "queued", failed.id: "queued", done.id: "done", ids[3]: "queued"}
    assert "taken from worker w" in str(store.get_run(running.id).error)
    assert store.attempts_of(running.id)[-1].status == AttemptStatus.REQUEUED


def test_held_runs_wait_unclaimed_until_requeued_or_queued_again(store: Store, synthetic: Path) -> None:
    ids = store.enqueue(keys(synthetic, 4)).queued
    running = store.claim_next("w")
    assert store.hold(ids) == ids[1:]  # the running run is left to its worker
    assert {r.id: r.status for r in store.list_runs(ids)} == {
        running.id: "running", ids[1]: "interrupted", ids[2]: "interrupted", ids[3]: "interrupted"}
    assert store.get_run(ids[2]).error == f"held by hand (trl hold); `trl requeue {ids[2]}` releases it"
    assert store.claim_next("w") is None
    assert store.requeue([ids[3]]) == [ids[3]]
    assert store.claim_next("w").id == ids[3]
    assert store.hold(ids) == []  # nothing queued is left to hold
    assert sorted(store.enqueue(keys(synthetic, 4)).queued) == ids[1:3]  # queuing the keys again releases them
    assert store.claim_next("w").id == ids[1]


def test_held_runs_are_those_whose_worker_is_silent_but_inside_its_lease(timed: Store, clock: Clock,
                                                                          synthetic: Path) -> None:
    store = timed
    store.enqueue(keys(synthetic, 2))
    quiet = store.claim_next("quiet-worker", lease_s=60.0)
    busy = store.claim_next("busy-worker", lease_s=60.0)
    clock.advance(40)  # the quiet worker's last beat was 40 s ago …
    store.heartbeat(busy.lease)  # … the busy one's is now
    (held,) = store.held_runs()
    assert held.run_id == quiet.id and held.worker == "quiet-worker"
    assert (held.requeue_at - held.heartbeat_at).total_seconds() == pytest.approx(60.0)
    text_ = held.describe(held.heartbeat_at + (held.requeue_at - held.heartbeat_at) / 2)
    assert "held by worker quiet-worker, silent for 30 s" in text_ and "(in 30 s)" in text_
    assert f"trl requeue {quiet.id}" in text_
    assert store.held_runs(run_ids=[busy.id]) == []
    assert store.requeue_stale(lease_s=60, max_attempts=3) == ([], [])  # inside the lease: kept
    late = held.describe(held.requeue_at + timedelta(seconds=1))
    assert "lease ran out at" in late and "the next worker or command requeues it" in late


def test_a_schema_1_store_is_upgraded_in_place(db_url: str, synthetic: Path) -> None:
    store = Store.open(db_url)
    (run_id, other) = store.enqueue(keys(synthetic, 2)).queued
    run = store.claim_next("old-worker")
    store.write_metrics(run.lease, [(0, "value", 1.0, 0.0)])
    assert store.finish(run.lease, RunStatus.DONE)
    with store.engine.begin() as conn:  # back to what trl with schema 1 wrote
        conn.execute(text("DROP TABLE attempts"))
        conn.execute(text("DROP TABLE run_needs"))
        conn.execute(text("ALTER TABLE runs DROP COLUMN attempt_id"))
        conn.execute(text("ALTER TABLE runs DROP COLUMN warning"))
        conn.execute(text("ALTER TABLE runs DROP COLUMN stop_at"))
        conn.execute(text("ALTER TABLE runs DROP COLUMN overrides"))
        conn.execute(text("ALTER TABLE artifacts DROP COLUMN size"))
        conn.execute(text("ALTER TABLE artifacts DROP COLUMN sha256"))
        conn.execute(text("UPDATE schema_version SET version = 1"))
    store.close()
    store = Store.open(db_url)
    assert store.get_run(run_id).status == "done" and store.metric_count(run_id) == 1
    assert store.needs_of(run_id) == [] and store.get_run(run_id).warning is None
    (attempt,) = store.attempts_of(run_id)
    assert (attempt.number, attempt.worker, attempt.status) == (1, "old-worker", "done")
    assert store.attempts_of(other) == []
    assert store.claim_next("new-worker").id == other  # and it works as a new store
    with store.engine.connect() as conn:
        # One migration after the other, each recorded: 1 → 2 (attempts) → 3 (digests, warnings)
        # → 4 (stop points) → 5 (metrics unique per run, key and step) → 6 (the marks of --set).
        assert sorted(conn.execute(text("SELECT version FROM schema_version")).scalars()) == [1, 2, 3, 4, 5, SCHEMA_VERSION]
    store.close()


def test_a_schema_2_store_gains_digests_and_trusts_its_old_checkpoints(db_url: str, synthetic: Path) -> None:
    store = Store.open(db_url)
    (run_id,) = store.enqueue(keys(synthetic, 1)).queued
    run = store.claim_next("old-worker")
    store.write_metrics(run.lease, [(0, "value", 1.0, 0.0)])
    store.add_artifact(run.lease, "checkpoint", "/runs/checkpoint-00000001")
    with store.engine.begin() as conn:  # back to what trl with schema 2 wrote
        conn.execute(text("ALTER TABLE runs DROP COLUMN warning"))
        conn.execute(text("ALTER TABLE runs DROP COLUMN stop_at"))
        conn.execute(text("ALTER TABLE runs DROP COLUMN overrides"))
        conn.execute(text("ALTER TABLE artifacts DROP COLUMN size"))
        conn.execute(text("ALTER TABLE artifacts DROP COLUMN sha256"))
        conn.execute(text("UPDATE schema_version SET version = 2"))
    store.close()
    store = Store.open(db_url)
    (ref,) = store.checkpoints(run_id)
    assert (ref.path, ref.size, ref.sha256, ref.metric_mark) == ("/runs/checkpoint-00000001", None, None, 1)
    store.add_warning(run.lease, "fell back")
    assert store.get_run(run_id).warning == "fell back"
    with store.engine.connect() as conn:
        assert sorted(conn.execute(text("SELECT version FROM schema_version")).scalars()) == [2, 3, 4, 5, SCHEMA_VERSION]
    store.close()


def test_a_schema_3_store_gains_stop_points_and_its_runs_go_to_their_end(db_url: str, synthetic: Path) -> None:
    store = Store.open(db_url)
    (run_id,) = store.enqueue(keys(synthetic, 1)).queued
    with store.engine.begin() as conn:  # back to what trl with schema 3 wrote
        conn.execute(text("ALTER TABLE runs DROP COLUMN stop_at"))
        conn.execute(text("ALTER TABLE runs DROP COLUMN overrides"))
        conn.execute(text("UPDATE schema_version SET version = 3"))
    store.close()
    store = Store.open(db_url)
    assert store.get_run(run_id).stop_at is None and store.get_run(run_id).status == "queued"
    assert store.enqueue(keys(synthetic, 1), stop_at=7).skipped_active == [run_id]
    assert store.get_run(run_id).stop_at == 7
    with store.engine.connect() as conn:
        assert sorted(conn.execute(text("SELECT version FROM schema_version")).scalars()) == [3, 4, 5, SCHEMA_VERSION]
    store.close()


def test_a_schema_5_store_gains_the_marks_of_set_and_its_runs_have_none(db_url: str, synthetic: Path) -> None:
    store = Store.open(db_url)
    (run_id,) = store.enqueue(keys(synthetic, 1)).queued
    with store.engine.begin() as conn:  # back to what trl with schema 5 wrote
        conn.execute(text("ALTER TABLE runs DROP COLUMN overrides"))
        conn.execute(text("UPDATE schema_version SET version = 5"))
    store.close()
    store = Store.open(db_url)
    assert store.get_run(run_id).overrides is None  # every setting of a run from before is the registry's
    (key,) = load_registry(synthetic).expand(["S1"], [0], "tiny", overrides=parse_overrides(["steps=3"]))
    (new_id,) = store.enqueue([key]).queued
    assert (store.get_run(new_id).overrides, store.get_run(new_id).settings["steps"]) == (["steps"], 3)
    with store.engine.connect() as conn:
        assert sorted(conn.execute(text("SELECT version FROM schema_version")).scalars()) == [5, SCHEMA_VERSION]
    store.close()


def test_a_stopped_run_waits_for_a_later_stop_point_or_none(db_url: str, synthetic: Path) -> None:
    store = Store.open(db_url)
    (run_id,) = store.enqueue(keys(synthetic, 1), stop_at=5).queued
    run = store.claim_next("w")
    assert run.stop_at == 5 and store.finish(run.lease, RunStatus.STOPPED)
    # at that point, or an earlier one: left as it is
    assert store.enqueue(keys(synthetic, 1), stop_at=5).skipped_stopped == [run_id]
    assert store.enqueue(keys(synthetic, 1), stop_at=3).skipped_stopped == [run_id]
    assert store.get_run(run_id).status == RunStatus.STOPPED
    # a later one: queued again to go on to it
    assert store.enqueue(keys(synthetic, 1), stop_at=9).queued == [run_id]
    assert (store.get_run(run_id).status, store.get_run(run_id).stop_at) == (RunStatus.QUEUED, 9)
    # none: to its end
    assert store.enqueue(keys(synthetic, 1)).skipped_active == [run_id]
    assert store.get_run(run_id).stop_at is None
    store.close()
