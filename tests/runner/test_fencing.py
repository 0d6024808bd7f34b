"""Fault 4, fencing: a worker that lost its run (paused past its lease, requeued by hand)
stops the run and writes nothing more for it — the store refuses, not only the worker."""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from tactile_rl.runner.events import RunProgress, WorkerLog
from tactile_rl.runner.executor import InlineExecutor, _child
from tactile_rl.runner.worker import WorkerConfig, execute_run
from tactile_rl.specs import load_registry
from tactile_rl.store import AttemptStatus, RunStatus, Store

SLOW = """
[[experiments]]
id = "SLOW"
family = "synthetic"
tasks = ["work"]
settings = { work = 200, checkpoint_every = 0 }
"""
"""About 40 ms of matrix products per step: runs long enough to be caught mid-way."""


@pytest.fixture
def slow(synthetic: Path) -> Path:
    synthetic.write_text(synthetic.read_text() + SLOW)
    return synthetic


def _store(url: str, registry: Path, budget: str) -> tuple[Store, int]:
    store = Store.open(url)
    (run_id,) = store.enqueue(load_registry(registry).expand(["SLOW"], [0], budget)).queued
    return store, run_id


def _wait_for(predicate, timeout_s: float = 60.0) -> None:  # noqa: ANN001
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_a_paused_worker_that_lost_its_run_writes_nothing_when_it_wakes(
    slow: Path, tmp_path: Path, db_url: str
) -> None:
    store, run_id = _store(db_url, slow, "small")
    config = WorkerConfig(db_url=db_url, runs_root=str(tmp_path / "runs"), lease_s=1.0, flush_s=0.0)
    events: mp.Queue = mp.get_context("spawn").Queue()
    paused = mp.get_context("spawn").Process(target=_child, args=(config, [run_id], events))
    paused.start()
    pid = paused.pid
    assert pid is not None
    try:
        _wait_for(lambda: store.metric_count(run_id) > 0)
        os.kill(pid, signal.SIGSTOP)  # a frozen process (or a partitioned node)
        time.sleep(config.lease_s + 0.3)
        # Another worker finds the run stale, requeues it and runs it to the end.
        InlineExecutor().execute(config, [run_id], lambda e: None)
        done = store.get_run(run_id)
        rows = store.metric_count(run_id)
        assert done.status == RunStatus.DONE and rows == 30 * 2
    finally:
        os.kill(pid, signal.SIGCONT)
    paused.join(timeout=60)
    assert paused.exitcode == 0
    # Woken, the old attempt tried to go on: its writes were refused and it stopped.
    after = store.get_run(run_id)
    assert (after.status, after.finished_at, after.worker) == (done.status, done.finished_at, done.worker)
    assert store.metric_count(run_id) == rows
    steps = store.metrics_frame([run_id], keys=["value"])["step"].tolist()
    assert sorted(steps) == list(range(30))  # each step once, from the attempt that holds the run
    assert [a.status for a in store.attempts_of(run_id)] == [AttemptStatus.LOST, AttemptStatus.DONE]
    logs = []
    while not events.empty():
        logs.append(events.get())
    assert any(isinstance(e, WorkerLog) and "lost the run" in e.text for e in logs), logs
    store.close()


def test_the_heartbeat_finding_the_run_requeued_stops_the_run(slow: Path, tmp_path: Path, db_url: str) -> None:
    store, run_id = _store(db_url, slow, "paper")  # 60 steps: several seconds of work
    # No metric write until the end: only the heartbeat can notice the loss.
    config = WorkerConfig(db_url=db_url, runs_root=str(tmp_path / "runs"), lease_s=0.4, flush_s=3600, flush_rows=10**9)
    run = store.claim_next("worker-a", lease_s=config.lease_s)
    assert run is not None
    events: list = []
    result: dict[str, object] = {}

    def work() -> None:
        result["status"] = execute_run(store, run, config, events.append)

    thread = threading.Thread(target=work)
    thread.start()
    _wait_for(lambda: any(isinstance(e, RunProgress) for e in events))
    assert store.requeue([run_id]) == [run_id]
    thread.join(timeout=60)
    assert result["status"] == RunStatus.QUEUED  # stopped; the run waits for its next attempt
    assert store.metric_count(run_id) == 0  # its buffered rows were refused
    progress = [e for e in events if isinstance(e, RunProgress)]
    assert progress[-1].step < 60  # it stopped before its last step …
    run_after = store.get_run(run_id)
    assert run_after.status == RunStatus.QUEUED and "taken from worker worker-a" in str(run_after.error)
    assert any(isinstance(e, WorkerLog) and "lost the run" in e.text for e in events)
    # … and the next attempt runs it in full.
    InlineExecutor().execute(dataclasses.replace(config, lease_s=30.0, flush_s=0.0), [run_id], lambda e: None)
    assert store.get_run(run_id).status == RunStatus.DONE
    assert sorted(store.metrics_frame([run_id], keys=["value"])["step"]) == list(range(60))
    store.close()
