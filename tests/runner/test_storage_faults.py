"""Run storage that refuses writes for a while: a `file://` URI on a tmpfs that is remounted
read-only in the middle of a run, then writable again. The uploads are retried with backoff,
the run finishes, and every checkpoint and metric row is stored once."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tactile_rl.store import RunStatus, Store


def test_uploads_are_retried_while_run_storage_refuses_writes(
        synthetic: Path, tmp_path: Path) -> None:
    with synthetic.open("a") as f:  # a checkpoint every 0.6 s for 6 s
        f.write('\n[[experiments]]\nid = "SLOW"\nfamily = "synthetic"\ntasks = ["work"]\n'
                'settings = { step_s = 0.3, checkpoint_every = 2, steps = 20 }\n')
    shared = tmp_path / "shared"
    shared.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(shared)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip()}); needs root")
    db = f"sqlite:///{tmp_path / 'results.db'}"
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tactile_rl.cli", "--db", db, "--runs-dir", shared.as_uri(),
             "run", "SLOW", "--budget", "tiny"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env={**os.environ, "TRL_SCRATCH": str(tmp_path / "scratch"), "COLUMNS": "200"})
        store = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait for its first recorded checkpoint
            if (tmp_path / "results.db").exists():
                store = store or Store.open(db)
                runs = store.list_runs()
                if runs and store.checkpoints(runs[0].id):
                    break
            time.sleep(0.1)
        assert store is not None
        subprocess.run(["mount", "-o", "remount,ro", str(shared)], check=True)
        time.sleep(2.5)  # at least three checkpoints fall into this window
        subprocess.run(["mount", "-o", "remount,rw", str(shared)], check=True)
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, out
        assert "retrying in" in out and "Read-only file system" in out and "Traceback" not in out
        (run,) = store.list_runs()
        assert run.status == RunStatus.DONE and run.attempts == 1
        values = store.metrics_frame([run.id], keys=["value"])
        assert values["step"].tolist() == list(range(20))  # every step once
        refs = store.checkpoints(run.id)
        assert [r.path.rsplit("-", 1)[-1] for r in reversed(refs)] == [f"{i}.json" for i in range(2, 20, 2)]
        for ref in refs:  # each recorded checkpoint was uploaded whole
            remote = shared / ref.path.removeprefix(shared.as_uri() + "/")
            assert remote.is_file() and remote.stat().st_size == ref.size
        assert not list(shared.rglob("*.part-*"))
    finally:
        if proc.poll() is None:
            proc.kill()
        subprocess.run(["umount", "-l", str(shared)], check=False)
