"""The worker pool end to end on the synthetic family: execution, failures, dead workers, resume."""

from __future__ import annotations

import multiprocessing as mp
import os
from pathlib import Path

import pytest

from tactile_rl.runner.events import Event, RunEnded, RunProgress, RunStarted
from tactile_rl.runner.executor import InlineExecutor, LocalPoolExecutor
from tactile_rl.runner.worker import THREAD_VARS, WorkerConfig, limit_threads
from tactile_rl.specs import load_registry
from tactile_rl.store import Store
from tests.conftest import silence


def setup(
    tmp_path: Path, registry: Path, ids: list[str], seeds: int, budget: str = "tiny", url: str | None = None
) -> tuple[Store, list[int], WorkerConfig]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    store = Store.open(url or f"sqlite:///{tmp_path / 'results.db'}")
    result = store.enqueue(load_registry(registry).expand(ids, list(range(seeds)), budget))
    # A lease no heartbeat misses on a loaded machine: a dead worker's silence is set, not waited for.
    config = WorkerConfig(db_url=store.url, runs_root=str(tmp_path / "runs"), lease_s=60.0, flush_s=0.0)
    return store, result.queued, config


def final_values(store: Store, run_id: int) -> list[float]:
    frame = store.metrics_frame([run_id], keys=["value"])
    return frame.sort_values("step")["value"].tolist()


def test_inline_executor_runs_everything_and_records_failures(synthetic: Path, tmp_path: Path) -> None:
    store, ids, config = setup(tmp_path, synthetic, ["S1", "S2"], 2)
    events: list[Event] = []
    InlineExecutor().execute(config, ids, events.append)
    runs = {r.id: r for r in store.list_runs(ids)}
    assert [r.status for r in runs.values()] == ["done", "done", "failed", "failed"]
    assert "synthetic failure at step 3" in str(runs[ids[2]].error)
    assert len(final_values(store, ids[0])) == 10
    assert len(final_values(store, ids[2])) == 3  # metrics before the failure are kept
    ended = [e for e in events if isinstance(e, RunEnded)]
    assert [(e.run_id, e.status) for e in ended] == [(i, r.status) for i, r in runs.items()]
    assert [e.run_id for e in events if isinstance(e, RunStarted)] == ids
    assert any(isinstance(e, RunProgress) for e in events)
    assert ended[0].values["value"] == pytest.approx(final_values(store, ids[0])[-1])


def test_pool_of_workers_claims_each_run_once_without_lock_errors(synthetic: Path, tmp_path: Path, db_url: str) -> None:
    store, ids, config = setup(tmp_path, synthetic, ["S1"], 24, url=db_url)
    LocalPoolExecutor(3).execute(config, ids, lambda e: None)
    runs = store.list_runs(ids)
    assert all(r.status == "done" and r.attempts == 1 for r in runs)
    assert len({r.worker for r in runs}) >= 2
    assert store.metric_count() == 24 * 10 * 2


def test_a_dead_worker_is_requeued_and_resumes_from_its_checkpoint(synthetic: Path, tmp_path: Path) -> None:
    # Reference: the same seed without a crash.
    ref_store, ref_ids, ref_config = setup(tmp_path / "ref", synthetic, ["S1"], 1)
    InlineExecutor().execute(ref_config, ref_ids, lambda e: None)
    expected = final_values(ref_store, ref_ids[0])

    store, ids, config = setup(tmp_path, synthetic, ["CRASH"], 1)
    # The first worker process dies at step 6 (after its checkpoint at step 4).
    ctx = mp.get_context("spawn")
    from tactile_rl.runner.executor import _child

    events = ctx.Queue()
    proc = ctx.Process(target=_child, args=(config, ids, events))
    proc.start()
    proc.join(timeout=120)
    assert proc.exitcode == 17
    assert store.get_run(ids[0]).status == "running"  # orphaned: nobody heartbeats it now
    silence(store, ids[0], 2 * config.lease_s)  # … and it has been silent for two leases
    InlineExecutor().execute(config, ids, lambda e: None)  # requeues the stale run, resumes it
    run = store.get_run(ids[0])
    assert run.status == "done" and run.attempts == 2
    frame = store.metrics_frame(ids, keys=["value"]).sort_values("step")
    # Steps 4 and 5 ran twice (before the crash and after resuming from step 4), but the
    # rows after the checkpoint were rewound: each step is recorded once …
    assert frame["step"].tolist() == list(range(10))
    assert store.metrics_frame(ids, keys=["resumed_from"])["value"].tolist() == [4.0]
    # … and the resumed run reproduces the uncrashed values exactly.
    assert frame["value"].tolist() == pytest.approx(expected, abs=0)
    assert store.last_checkpoint(ids[0]).name == "checkpoint-8.json"


def test_thread_variables_are_set_once_for_every_run_and_keep_the_users(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")  # the user's own: kept
    limit_threads(1)
    assert {var: os.environ[var] for var in THREAD_VARS} == {
        "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "3", "OPENBLAS_NUM_THREADS": "1"}
