"""Writes exactly once (issue 31, part 3): every store write that ``db_retry`` can repeat is
idempotent, so a write whose COMMIT went through but whose reply was lost with the
connection is stored once when it is retried.

The proof runs a real run (the synthetic family, inline) against PostgreSQL through a TCP
proxy (``tests/pg.py``: ``LostReply``) that forwards one COMMIT, lets the server answer it
and closes the connection instead of passing the answer on; the worker's ``db_retry`` then
repeats the write on a new connection. Before the idempotent writes (schema 4) the same test
stored the metric batch twice (10 rows doubled), recorded the checkpoint twice, left the run
``running`` after a lost claim reply and called the worker fenced after a lost finish reply.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import inspect, text

from tactile_rl.runner.events import Event, WorkerLog
from tactile_rl.runner.executor import InlineExecutor
from tactile_rl.runner.worker import WorkerConfig, db_retry
from tactile_rl.specs import load_registry
from tactile_rl.store import RunStatus, Store
from tests.pg import LostReply, PostgresServer


def _queue(store: Store, registry: Path, seed: int = 0) -> int:
    (run_id,) = store.enqueue(load_registry(registry).expand(["S1"], [seed], "tiny")).queued
    return run_id


def _rows(store: Store, run_id: int) -> list[tuple[int, str, float]]:
    frame = store.metrics_frame([run_id])
    return sorted(zip(frame["step"].tolist(), frame["key"].astype(str).tolist(), frame["value"].tolist(), strict=True))


@pytest.fixture
def reference(synthetic: Path, tmp_path: Path) -> tuple[list[tuple[int, str, float]], int]:
    """The run undisturbed (SQLite): its metric rows and how many artifacts it recorded."""
    store = Store.open(f"sqlite:///{tmp_path / 'reference.db'}")
    run_id = _queue(store, synthetic)
    InlineExecutor().execute(WorkerConfig(db_url=store.url, runs_root=str(tmp_path / "ref-runs")), [run_id],
                             lambda e: None)
    assert store.get_run(run_id).status == RunStatus.DONE
    rows, artifacts = _rows(store, run_id), len(store.artifacts_frame([run_id]))
    store.close()
    return rows, artifacts


@pytest.fixture
def proxy(pg_server: PostgresServer) -> Iterator[LostReply]:
    with LostReply(("127.0.0.1", pg_server.port)) as p:
        yield p


WRITES = {
    # each write a worker retries, by the statement of its transaction
    "metrics": rb"^\s*(COPY|INSERT INTO) metrics\b",
    "checkpoint": rb"^\s*INSERT INTO artifacts\b",
    "claim": rb"^\s*INSERT INTO attempts\b",
    "finish": rb"^\s*UPDATE attempts SET ended_at",
}


@pytest.mark.parametrize("write", list(WRITES))
def test_a_write_whose_commit_reply_is_lost_is_retried_and_stored_once(
        write: str, proxy: LostReply, pg_url: str, synthetic: Path, tmp_path: Path,
        reference: tuple[list[tuple[int, str, float]], int]) -> None:
    store = Store.open(pg_url)  # the test's own view, not through the proxy
    run_id = _queue(store, synthetic)
    proxy.arm(WRITES[write])
    events: list[Event] = []
    config = WorkerConfig(db_url=proxy.url(pg_url), runs_root=str(tmp_path / "runs"), db_retry_s=60)
    InlineExecutor().execute(config, [run_id], events.append)
    said = [e.text for e in events if isinstance(e, WorkerLog)]
    assert proxy.dropped.is_set(), f"no {write} COMMIT was seen: {said}"
    assert any("the store did not answer" in line for line in said), said  # the write was retried
    assert not any("lost the run" in line for line in said), said
    run = store.get_run(run_id)
    assert run.status == RunStatus.DONE, (run, said)
    assert [a.status for a in store.attempts_of(run_id)] == ["done"]
    rows, artifacts = reference
    assert _rows(store, run_id) == rows  # every row once: none lost, none doubled
    assert len(store.artifacts_frame([run_id])) == artifacts
    store.close()


def test_a_warning_whose_commit_reply_is_lost_is_added_once(proxy: LostReply, pg_url: str, synthetic: Path) -> None:
    store = Store.open(proxy.url(pg_url))
    run_id = _queue(store, synthetic)
    run = store.claim_next("w")
    proxy.arm(rb"^\s*UPDATE runs SET warning")
    said: list[Event] = []
    db_retry(lambda: store.add_warning(run.lease, "checkpoint 2 damaged; resumed from 1"), said.append, "w", 60)
    assert proxy.dropped.is_set() and said  # lost, and retried
    assert store.get_run(run_id).warning == "checkpoint 2 damaged; resumed from 1"
    # The same line later, its reply received: it happened again, and is said again.
    store.add_warning(run.lease, "checkpoint 2 damaged; resumed from 1")
    assert store.get_run(run_id).warning == "checkpoint 2 damaged; resumed from 1\ncheckpoint 2 damaged; resumed from 1"
    store.close()


@pytest.fixture
def store(db_url: str) -> Iterator[Store]:
    s = Store.open(db_url)
    yield s
    s.close()


def test_every_retried_write_is_idempotent_on_both_backends(store: Store, synthetic: Path) -> None:
    """The same writes again, as a retry makes them after a lost reply (no proxy: each is
    simply repeated after it committed)."""
    run_id = _queue(store, synthetic)
    run = store.claim_next("w")
    batch = [(0, "value", 1.0, 0.1), (0, "other", float("nan"), 0.1), (1, "value", 2.0, 0.2)]
    store.write_metrics(run.lease, batch)
    store.write_metrics(run.lease, batch)  # all stored already
    store.write_metrics(run.lease, [*batch, (2, "value", 3.0, 0.3)])  # one new row among them
    assert store.metric_count(run_id) == 4
    frame = store.metrics_frame([run_id])
    assert frame.set_index(["step", "key"])["value"].to_dict().get((2, "value")) == 3.0
    store.add_artifact(run.lease, "checkpoint", "/runs/checkpoint-1", 10, "a" * 64)
    store.add_artifact(run.lease, "checkpoint", "/runs/checkpoint-1", 10, "a" * 64)
    assert len(store.checkpoints(run_id)) == 1 and len(store.artifacts_frame([run_id])) == 1
    # The same path recorded again after rows were logged (a resume that fell back from it and
    # rewrote it): a new record, with its new mark.
    store.write_metrics(run.lease, [(3, "value", 4.0, 0.4)])
    store.add_artifact(run.lease, "checkpoint", "/runs/checkpoint-1", 10, "a" * 64)
    assert len(store.artifacts_frame([run_id])) == 2
    assert store.finish(run.lease, RunStatus.DONE)
    assert store.finish(run.lease, RunStatus.DONE)  # the same finish again: done, as it was
    assert not store.finish(run.lease, RunStatus.FAILED)  # another outcome: refused, nothing changed
    assert store.get_run(run_id).status == RunStatus.DONE
    assert [a.status for a in store.attempts_of(run_id)] == ["done"]


def _schema_4_with_duplicates(url: str, registry: Path) -> int:
    """A store as trl with schema 4 left it after writes repeated: 3 metric rows doubled."""
    store = Store.open(url)
    run_id = _queue(store, registry)
    run = store.claim_next("old-worker")
    store.write_metrics(run.lease, [(0, "value", 1.0, 0.1), (1, "value", 2.0, 0.2), (2, "value", 3.0, 0.3)])
    with store.engine.begin() as conn:  # back to schema 4: no unique key, no side table
        conn.execute(text("DROP TABLE metrics_duplicates"))
        conn.execute(text("DROP INDEX ix_metrics_run_key_step"))
        conn.execute(text("CREATE INDEX ix_metrics_run_key_step ON metrics (run_id, key, step)"))
        conn.execute(text("INSERT INTO metrics (run_id, step, key, value, wall_s) VALUES "
                          "(:r, 0, 'value', 1.0, 0.1), (:r, 1, 'value', 2.0, 0.2), (:r, 1, 'value', 2.0, 0.2)"),
                     {"r": run_id})
        conn.execute(text("UPDATE schema_version SET version = 4"))
    store.close()
    return run_id


def test_a_schema_4_store_with_duplicate_metric_rows_is_migrated_and_they_are_reported(
        db_url: str, synthetic: Path, caplog: pytest.LogCaptureFixture) -> None:
    run_id = _schema_4_with_duplicates(db_url, synthetic)
    with caplog.at_level(logging.WARNING, logger="tactile_rl.store"):
        store = Store.open(db_url)
    (notice,) = store.notices
    assert notice.startswith("schema 5: 3 duplicate metric row(s) (the same run, key and step as an earlier row")
    assert [r.getMessage() for r in caplog.records] == [f"warning: --db {db_url}: {notice}"]
    # The first of each stays; the later ones are in metrics_duplicates, as they were.
    assert _rows(store, run_id) == [(0, "value", 1.0), (1, "value", 2.0), (2, "value", 3.0)]
    with store.engine.connect() as conn:
        moved = conn.execute(text("SELECT run_id, step, key, value FROM metrics_duplicates ORDER BY id")).all()
        first_kept = int(conn.execute(text("SELECT min(id) FROM metrics")).scalar_one())
        assert int(conn.execute(text("SELECT min(id) FROM metrics_duplicates")).scalar_one()) > first_kept
    assert [tuple(r) for r in moved] == [(run_id, 0, "value", 1.0), (run_id, 1, "value", 2.0), (run_id, 1, "value", 2.0)]
    (index,) = [ix for ix in inspect(store.engine).get_indexes("metrics") if ix["name"] == "ix_metrics_run_key_step"]
    assert index["unique"]
    store.close()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="tactile_rl.store"):
        Store.open(db_url).close()  # said once, by the open that migrated
    assert not caplog.records


def test_trl_status_on_a_schema_4_store_with_duplicates_says_so_in_one_line(synthetic: Path, tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'old.db'}"
    _schema_4_with_duplicates(url, synthetic)
    result = subprocess.run([sys.executable, "-m", "tactile_rl.cli", "--db", url, "status"], capture_output=True,
                            text=True, timeout=120, env={**os.environ, "COLUMNS": "200"})
    assert result.returncode == 0, result.stderr
    assert result.stderr == (f"warning: --db {url}: schema 5: 3 duplicate metric row(s) (the same run, key and step as "
                             "an earlier row, e.g. a write repeated after its reply was lost) moved to the table "
                             "metrics_duplicates; the first of each stays in metrics (see docs/cluster.md, "
                             "Writes exactly once)\n")
