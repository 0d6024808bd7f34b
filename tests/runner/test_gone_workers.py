"""A run held by a worker of this host that is gone is requeued at once, and said; a worker on
another host keeps its lease (issue 30 part 3)."""

from __future__ import annotations

import socket
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

from sqlalchemy import update

from tactile_rl.runner.liveness import gone_reason, process_started
from tactile_rl.runner.orchestrate import requeue_gone_workers
from tactile_rl.specs import load_registry
from tactile_rl.store import RunStatus, Store
from tactile_rl.store.models import Attempt, utcnow


def _claimed(store: Store, registry: Path, worker: str, seed: int, ago_s: float = 0.0) -> int:
    """A run claimed by ``worker`` ``ago_s`` seconds ago."""
    (run_id,) = store.enqueue(load_registry(registry).expand(["S1"], [seed], "tiny")).queued
    run = store.claim_next(worker, [run_id])
    assert run is not None
    with store.engine.begin() as conn:
        conn.execute(update(Attempt).where(Attempt.id == run.lease.attempt_id)
                     .values(started_at=utcnow() - timedelta(seconds=ago_s)))
    return run_id


def test_runs_of_gone_workers_on_this_host_are_requeued_and_others_keep_their_lease(
        synthetic: Path, tmp_path: Path) -> None:
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    host = socket.gethostname()
    ended = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                           check=True)
    dead = _claimed(store, synthetic, f"{host}:{int(ended.stdout)}", 0)
    # A live process that started after the claim: the pid was given to another program.
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        reused = _claimed(store, synthetic, f"{host}:{other.pid}", 1, ago_s=3600)
        alive = _claimed(store, synthetic, f"{host}:{other.pid}", 2)  # claimed by that very process
        elsewhere = _claimed(store, synthetic, "another-host:1", 3)  # only its heartbeat tells
        assert (started := process_started(other.pid)) is not None and started > utcnow() - timedelta(minutes=5)
        lines = requeue_gone_workers(store, max_attempts=3)
        assert lines == [
            f"run {dead} S1/work/seed0/tiny: its worker {host}:{int(ended.stdout)} is no longer running on this "
            "host; requeued now, without waiting out its lease",
            f"run {reused} S1/work/seed1/tiny: its worker {host}:{other.pid} is gone: pid {other.pid} is now another "
            "program, started after the claim; requeued now, without waiting out its lease",
        ]
        status = {r.id: r.status for r in store.list_runs()}
        assert status == {dead: RunStatus.QUEUED, reused: RunStatus.QUEUED, alive: RunStatus.RUNNING,
                          elsewhere: RunStatus.RUNNING}
        assert requeue_gone_workers(store, max_attempts=3) == []  # said once
    finally:
        other.kill()
        other.wait()


def test_a_worker_name_that_is_not_a_local_process_is_never_called_gone() -> None:
    now = utcnow()
    host = socket.gethostname()
    assert gone_reason(f"{host}:1/ray-3-abcdef01", now) is None  # a Ray task's name
    assert gone_reason("elsewhere:999999", now) is None
    import os

    assert gone_reason(f"{host}:{os.getpid()}", now) is None  # this process
