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
from pathlib import Path

import pytest
from sqlalchemy import inspect, text

from tactile_rl.specs import RunKey, load_registry
from tactile_rl.store import SCHEMA_VERSION, RunStatus, Store, StoreError


@pytest.fixture
def store(db_url: str) -> Iterator[Store]:
    s = Store.open(db_url)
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
    store.write_metrics(run.id, [(0, "x", 1.0, 0.0)])
    store.finish(run.id, "w", RunStatus.DONE)
    third = store.enqueue(keys(synthetic))
    assert third.skipped_done == [run.id]
    forced = store.enqueue(keys(synthetic), force=True)
    assert run.id in forced.queued
    assert store.metric_count(run.id) == 0  # a forced redo starts clean
    assert store.get_run(run.id).status == "queued"


def test_claim_marks_running_and_counts_attempts(store: Store, synthetic: Path) -> None:
    ids = store.enqueue(keys(synthetic, 2)).queued
    a = store.claim_next("w1")
    b = store.claim_next("w2")
    assert (a.id, b.id) == tuple(ids)
    assert a.status == "running" and a.attempts == 1 and a.worker == "w1"
    assert store.claim_next("w3") is None
    assert store.claim_next("w3", run_ids=[ids[0]]) is None


def test_stale_runs_are_requeued_then_failed_after_max_attempts(store: Store, synthetic: Path) -> None:
    (run_id,) = store.enqueue(keys(synthetic, 1)).queued
    store.claim_next("dead-worker")
    assert store.requeue_stale(lease_s=3600, max_attempts=2) == ([], [])
    assert store.requeue_stale(lease_s=0, max_attempts=2) == ([run_id], [])
    assert store.get_run(run_id).status == "queued"
    store.claim_next("dead-again")
    assert store.requeue_stale(lease_s=0, max_attempts=2) == ([], [run_id])
    info = store.get_run(run_id)
    assert info.status == "failed" and "stopped heartbeating" in str(info.error)


def test_heartbeat_only_for_the_owner(store: Store, synthetic: Path) -> None:
    store.enqueue(keys(synthetic, 1))
    run = store.claim_next("owner")
    assert store.heartbeat(run.id, "owner")
    assert not store.heartbeat(run.id, "someone-else")


def test_metrics_round_trip_with_nan_and_key_patterns(store: Store, synthetic: Path) -> None:
    store.enqueue(keys(synthetic, 1))
    run = store.claim_next("w")
    store.write_metrics(run.id, [(0, "test/success", 0.5, 0.1), (1, "test/success", math.nan, 0.2), (0, "train/loss", 2.0, 0.1)])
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
import sys, time
from pathlib import Path
from tactile_rl.specs import RunKey, load_registry
from tactile_rl.store import Store
url, registry, ready, go = sys.argv[1], sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4])
keys = load_registry(registry).expand(["S1"], list(range(6)), "tiny")
ready.touch()
while not go.exists():
    time.sleep(0.002)
store = Store.open(url)
store.enqueue(keys)
claimed = []
while (run := store.claim_next(ready.name)) is not None:
    claimed.append(run.id)
print(" ".join(map(str, claimed)))
"""


def test_twelve_processes_opening_a_new_store_at_once_all_succeed(db_url: str, synthetic: Path, tmp_path: Path) -> None:
    """Fault 3: concurrent first opens created the tables, then one process read the version
    before another had written it ("store schema version None")."""
    n = 12
    go = tmp_path / "go"
    procs = [
        subprocess.Popen([sys.executable, "-c", OPEN_AND_CLAIM, db_url, str(synthetic), str(tmp_path / f"ready{i}"), str(go)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for i in range(n)
    ]
    deadline = time.monotonic() + 120
    while not all((tmp_path / f"ready{i}").exists() for i in range(n)) and time.monotonic() < deadline:
        time.sleep(0.01)
    go.touch()  # every process imported everything: they now open the store within milliseconds
    outputs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0] * n, [err for _, err in outputs if err]
    claimed = [int(i) for out, _ in outputs for i in out.split()]
    store = Store.open(db_url)
    runs = store.list_runs()
    assert len(runs) == 6  # one run per key although twelve processes enqueued them
    assert sorted(claimed) == sorted(r.id for r in runs)  # each claimed exactly once
    assert all(r.status == "running" and r.attempts == 1 for r in runs)
    with store.engine.connect() as conn:
        assert conn.execute(text("SELECT version FROM schema_version")).scalars().all() == [SCHEMA_VERSION]
    store.close()
