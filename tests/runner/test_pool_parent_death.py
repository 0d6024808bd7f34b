"""``kill -9`` of the ``trl run`` parent: its pool workers see it gone and stop as on Ctrl-C,
their runs marked interrupted, and the same command resumes them (issue 30 part 5)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tactile_rl.runner.pidfile import alive
from tactile_rl.store import RunStatus, Store
from tests.runner.test_interrupt import GATE_STEP, _setup, _wait_at_the_gate


def test_pool_workers_stop_when_their_parent_is_killed_and_their_runs_resume(tmp_path: Path) -> None:
    env, gate = _setup(tmp_path)
    cmd = [sys.executable, "-m", "tactile_rl.cli", "run", "LONG", "--seeds", "2", "--budget", "tiny", "--workers", "2"]
    store = Store.open(env["TRL_DB"])
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True, text=True)
    _wait_at_the_gate(store, proc, 2)
    workers = [int((r.worker or "").rsplit(":", 1)[1]) for r in store.list_runs()]
    assert proc.pid not in workers and all(alive(pid) for pid in workers)
    os.kill(proc.pid, signal.SIGKILL)  # the parent alone: nothing is forwarded to its workers
    proc.wait(timeout=60)
    deadline = time.monotonic() + 120  # a bound on a broken worker, not a wait anything relies on
    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in workers), "the pool workers outlived their parent"
    runs = store.list_runs()
    assert [r.status for r in runs] == [RunStatus.INTERRUPTED] * 2
    assert all(r.error and "interrupted" in r.error for r in runs)
    gate.touch()
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    for run in store.list_runs():
        assert run.status == RunStatus.DONE
        resumed = store.metrics_frame([run.id], keys=["resumed_from"])["value"].tolist()
        assert resumed == [float(GATE_STEP)]  # resumed from the checkpoint before the gate
