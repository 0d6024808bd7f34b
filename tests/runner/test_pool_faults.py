"""Faults of the local pool, on real processes: a worker killed with SIGKILL, the parent sent SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tactile_rl.store import RunInfo, Store, StoreError
from tests.conftest import synthetic_registry

STEPS = 120
GATE_STEP = 60
"""Q's runs stop before this step, after their checkpoint at it, and wait until the test creates
the gate file: the faults land while both run, however fast or loaded the machine."""


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # shells start background jobs with SIGINT ignored


def _start(tmp_path: Path) -> tuple[subprocess.Popen[str], dict[str, str], list[str], Path]:
    """``trl run Q`` on two seeds and two workers; returns the process, its environment, the
    command and the gate file (:data:`GATE_STEP`)."""
    gate = tmp_path / "gate"
    (tmp_path / "experiments.toml").write_text(
        synthetic_registry({"steps": STEPS, "step_s": 0.04, "checkpoint_every": 10}, {"Q": {"wait_at_step": GATE_STEP, "wait_for": str(gate)}}))
    env = {**os.environ, "TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
           "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    cmd = [sys.executable, "-m", "tactile_rl.cli", "run", "Q", "--seeds", "2", "--budget", "tiny", "--workers", "2"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=_default_sigint, text=True)
    return proc, env, cmd, gate


def _wait_running(proc: subprocess.Popen[str], store_url: str, db: Path) -> tuple[Store, list[RunInfo]]:
    """Both runs running and waiting at the gate (their last checkpoint the one at
    :data:`GATE_STEP`): they stay so until the test creates the gate file."""
    store = None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        time.sleep(0.2)
        if db.exists():
            try:
                store = store or Store.open(store_url)
            except StoreError:  # caught the CLI creating the schema (issue 8, fault 3)
                continue
            running = [r for r in store.list_runs() if r.status == "running"]
            if len(running) == 2 and all((store.last_checkpoint_ref(r.id) or "").endswith(f"/checkpoint-{GATE_STEP}.json")
                                         for r in running):
                return store, running
        if proc.poll() is not None:
            pytest.fail(f"the command ended (exit {proc.returncode}) before its runs reached the gate:\n{proc.communicate()[0]}")
    proc.kill()
    pytest.fail(f"the runs never reached the gate at step {GATE_STEP}")


def _pid(run: RunInfo) -> int:
    assert run.worker is not None
    return int(run.worker.rsplit(":", 1)[1])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_a_killed_pool_worker_is_replaced_and_the_same_command_finishes_every_run(tmp_path: Path) -> None:
    proc, env, _, gate = _start(tmp_path)
    store, running = _wait_running(proc, env["TRL_DB"], tmp_path / "results.db")
    victim = running[0]
    os.kill(_pid(victim), signal.SIGKILL)
    gate.touch()  # the other run goes on, and the victim's next attempt passes the gate
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, out  # every run done
    assert "died (exit code -9); requeued" in out
    runs = {r.id: r for r in store.list_runs()}
    assert all(r.status == "done" for r in runs.values())
    assert runs[victim.id].attempts == 2 and runs[running[1].id].attempts == 1
    for r in runs.values():
        steps = store.metrics_frame([r.id], keys=["value"])["step"]
        assert steps.size == steps.nunique() == STEPS  # zero lost, zero duplicated rows
    resumed = store.metrics_frame([victim.id], keys=["resumed_from"])["value"].tolist()
    assert resumed == [float(GATE_STEP)]  # from its checkpoint at the gate, not from step 0


def test_sigterm_stops_the_pool_like_ctrl_c(tmp_path: Path) -> None:
    proc, env, cmd, gate = _start(tmp_path)
    store, running = _wait_running(proc, env["TRL_DB"], tmp_path / "results.db")
    pids = [_pid(r) for r in running]
    os.kill(proc.pid, signal.SIGTERM)  # the parent alone, as timeout, systemd and schedulers do
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 143, out
    assert "terminated (SIGTERM)" in out
    assert sorted(r.status for r in store.list_runs()) == ["interrupted", "interrupted"]
    assert not any(_alive(pid) for pid in pids)  # no orphans left running
    gate.touch()
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout + again.stderr
    for r in store.list_runs():
        steps = store.metrics_frame([r.id], keys=["value"])["step"]
        assert r.status == "done" and steps.size == steps.nunique() == STEPS
