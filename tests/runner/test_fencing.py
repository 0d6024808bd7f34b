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

from tactile_rl.runner.events import Event, RunProgress, WorkerLog
from tactile_rl.runner.executor import InlineExecutor, _child
from tactile_rl.runner.worker import WorkerConfig, execute_run
from tactile_rl.specs import load_registry
from tactile_rl.store import AttemptStatus, RunStatus, Store
from tests.conftest import silence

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


def _stopped(pid: int) -> bool:
    """Whether process ``pid`` is stopped (SIGSTOP has taken effect), from /proc."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("T", "t")


class _WatchedStore(Store):
    """The store, and an event set when a heartbeat finds its attempt no longer holds the run."""

    refused: threading.Event

    def heartbeat(self, lease):  # noqa: ANN001, ANN201
        held = super().heartbeat(lease)
        if not held:
            self.refused.set()
        return held


def test_a_paused_worker_that_lost_its_run_writes_nothing_when_it_wakes(
    slow: Path, tmp_path: Path, db_url: str
) -> None:
    store, run_id = _store(db_url, slow, "small")
    # A lease no loaded machine outlasts; the pause outlasts it because the test moves the
    # silent worker's last heartbeat two leases back, not because the test waits.
    config = WorkerConfig(db_url=db_url, runs_root=str(tmp_path / "runs"), lease_s=60.0, flush_s=0.0)
    # The paused worker holds its rows until the run's end: it is stopped between writes,
    # never inside a transaction (a stopped writer would hold SQLite's lock).
    paused_config = dataclasses.replace(config, flush_s=3600, flush_rows=10**9)
    events: mp.Queue = mp.get_context("spawn").Queue()
    paused = mp.get_context("spawn").Process(target=_child, args=(paused_config, [run_id], events))
    paused.start()
    pid = paused.pid
    assert pid is not None
    logs: list[Event] = []
    try:
        while not any(isinstance(e, RunProgress) for e in logs):  # it is inside the run's steps
            logs.append(events.get(timeout=60))
        os.kill(pid, signal.SIGSTOP)  # a frozen process (or a partitioned node)
        _wait_for(lambda: _stopped(pid))
        silence(store, run_id, 2 * config.lease_s)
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
    while not events.empty():
        logs.append(events.get())
    assert any(isinstance(e, WorkerLog) and "lost the run" in e.text for e in logs), logs
    store.close()


def test_the_heartbeat_finding_the_run_requeued_stops_the_run(slow: Path, tmp_path: Path, db_url: str) -> None:
    _, run_id = _store(db_url, slow, "paper")  # 60 steps: several seconds of work
    store = _WatchedStore.open(db_url)
    assert isinstance(store, _WatchedStore)
    store.refused = threading.Event()
    # No metric write until the end: only the heartbeat can notice the loss. The lease sets
    # only how often it beats (lease / 4): nothing here looks for stale runs, and the run
    # waits for the heartbeat's verdict, so no timing decides the outcome.
    config = WorkerConfig(db_url=db_url, runs_root=str(tmp_path / "runs"), lease_s=0.4, flush_s=3600, flush_rows=10**9)
    run = store.claim_next("worker-a", lease_s=config.lease_s)
    assert run is not None
    events: list = []
    result: dict[str, object] = {}

    def emit(event: Event) -> None:  # called by the run's own thread
        events.append(event)
        if isinstance(event, RunProgress) and not store.refused.is_set():
            # The run is taken from its worker mid-way; the run goes on once a heartbeat saw it.
            assert store.requeue([run_id]) == [run_id]
            assert store.refused.wait(timeout=60), "no heartbeat found the run requeued"

    def work() -> None:
        result["status"] = execute_run(store, run, config, emit)

    thread = threading.Thread(target=work)
    thread.start()
    thread.join(timeout=120)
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
