"""Run storage that refuses writes for a while: a `file://` URI on a tmpfs that is remounted
read-only in the middle of a run, then writable again. The uploads are retried with backoff,
the run finishes, and every checkpoint and metric row is stored once. The run waits at a gate
while the storage turns read-only, and the storage turns writable again once the test has
seen an upload retried: no step of it depends on how fast the machine is."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tactile_rl.store import RunStatus, Store

GATE_STEP = 4
"""The run waits before this step (after its checkpoint at it) until the test creates the gate
file: the storage is made read-only while it waits, so the next upload certainly meets it."""


def test_uploads_are_retried_while_run_storage_refuses_writes(
        synthetic: Path, tmp_path: Path) -> None:
    gate = tmp_path / "gate"
    with synthetic.open("a") as f:  # a checkpoint every 2 steps
        f.write('\n[[experiments]]\nid = "SLOW"\nfamily = "synthetic"\ntasks = ["work"]\n'
                f'settings = {{ step_s = 0.05, checkpoint_every = 2, steps = 20, wait_at_step = {GATE_STEP}, '
                f'wait_for = {json.dumps(str(gate))} }}\n')
    shared = tmp_path / "shared"
    shared.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(shared)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.strip()}); needs root")
    db = f"sqlite:///{tmp_path / 'results.db'}"
    store = Store.open(db)  # the schema made here: the test never reads one half made
    lines: list[str] = []
    retrying = threading.Event()

    def read(stream: object) -> None:
        for line in stream:  # type: ignore[attr-defined]
            lines.append(line)
            if "retrying in" in line:
                retrying.set()

    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tactile_rl.cli", "--db", db, "--runs-dir", shared.as_uri(),
             "run", "SLOW", "--budget", "tiny"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env={**os.environ, "TRL_SCRATCH": str(tmp_path / "scratch"), "PYTHONUNBUFFERED": "1"})
        reader = threading.Thread(target=read, args=(proc.stdout,), daemon=True)
        reader.start()
        deadline = time.monotonic() + 300  # a bound on a broken run, not a wait anything relies on
        while time.monotonic() < deadline and proc.poll() is None:  # wait until it waits at the gate
            runs = store.list_runs()
            if runs and (store.last_checkpoint_ref(runs[0].id) or "").endswith(f"/checkpoint-{GATE_STEP}.json"):
                break
            time.sleep(0.1)
        else:
            pytest.fail(f"the run never reached the gate at step {GATE_STEP}:\n{''.join(lines)}")
        subprocess.run(["mount", "-o", "remount,ro", str(shared)], check=True)
        gate.touch()  # the run goes on; its next checkpoint's upload meets the read-only storage …
        assert retrying.wait(timeout=300), "".join(lines)  # … and is retried: writable again
        subprocess.run(["mount", "-o", "remount,rw", str(shared)], check=True)
        assert proc.wait(timeout=120) == 0, "".join(lines)
        reader.join(timeout=60)
        out = "".join(lines)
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
