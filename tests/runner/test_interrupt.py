"""Ctrl-C: running runs are marked interrupted, the command exits 130, and repeating it resumes them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tactile_rl.store import RunStatus, Store
from tests.conftest import synthetic_registry

GATE_STEP = 700
"""LONG's runs stop before this step (after checkpoint 700, which flushes their metrics to the
store) and wait there until the test creates the gate file: :func:`_setup`."""


def _setup(tmp_path: Path) -> tuple[dict[str, str], Path]:
    """The registry and the environment of the commands; returns the environment and the gate
    file: LONG's runs wait at :data:`GATE_STEP` until it exists. So a run is stopped while it
    runs however fast or slow the machine, and the test lets it finish by creating the file."""
    gate = tmp_path / "gate"
    (tmp_path / "experiments.toml").write_text(
        synthetic_registry({"steps": 1500, "work": 10, "checkpoint_every": 50}, {"LONG": {"wait_at_step": GATE_STEP, "wait_for": str(gate)}}))
    env = {**os.environ, "TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
           "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    return env, gate


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # shells start background jobs with SIGINT ignored


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_marks_running_runs_interrupted_and_the_same_command_resumes(tmp_path: Path, workers: int) -> None:
    env, gate = _setup(tmp_path)
    cmd = [sys.executable, "-m", "tactile_rl.cli", "run", "LONG", "--seeds", "3", "--budget", "tiny", "--workers", str(workers)]
    store = Store.open(env["TRL_DB"])  # the schema made here: the test never reads one half made
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=_default_sigint, text=True)
    _wait_at_the_gate(store, proc, workers)
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert "interrupted" in out
    statuses = sorted(r.status for r in store.list_runs())
    interrupted = [r.id for r in store.list_runs() if r.status == "interrupted"]
    checkpoints = {i: store.last_checkpoint(i) for i in interrupted}
    assert statuses.count(RunStatus.INTERRUPTED) == workers
    assert set(statuses) <= {"interrupted", "queued"}  # each run waits at the gate: none got done

    gate.touch()
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    runs = store.list_runs()
    assert all(r.status == "done" for r in runs)
    for r in runs:
        steps = store.metrics_frame([r.id], keys=["value"])["step"]
        assert steps.size == steps.nunique() == 1500  # every step once: no duplicates after resuming
        if r.id in checkpoints:  # resumed from its checkpoint at the gate, not from step 0
            resumed = store.metrics_frame([r.id], keys=["resumed_from"])["value"].tolist()
            assert resumed == [float(GATE_STEP)], checkpoints[r.id]


def _wait_at_the_gate(store: Store, proc: subprocess.Popen[str], runs: int = 1) -> None:
    """Return once ``runs`` runs of ``proc`` run and wait at the gate: each has recorded its
    checkpoint at :data:`GATE_STEP` (which flushed its metrics first), and nothing moves until
    the test creates the gate file. Kill ``proc`` and fail the test if that takes over 300 s:
    a bound on a broken run, not a wait that anything relies on."""
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        running = [r for r in store.list_runs() if r.status == "running"]
        checkpoints = [store.last_checkpoint(r.id) for r in running]
        if len(running) == runs and all(c is not None and c.name == f"checkpoint-{GATE_STEP}.json" for c in checkpoints):
            return
        if proc.poll() is not None:
            pytest.fail(f"the command ended (exit {proc.returncode}) before its runs reached the gate:\n"
                        f"{proc.communicate()[0]}")
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"{runs} run(s) never reached the gate at step {GATE_STEP}")


def test_a_stopped_worker_names_the_runs_to_requeue_and_doing_so_resumes_them(tmp_path: Path) -> None:
    env, gate = _setup(tmp_path)
    trl = [sys.executable, "-m", "tactile_rl.cli"]
    queued = subprocess.run([*trl, "queue", "LONG", "--seeds", "1", "--budget", "tiny"], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert queued.returncode == 0, queued.stdout + queued.stderr
    proc = subprocess.Popen([*trl, "worker"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True, text=True)
    store = Store.open(env["TRL_DB"])
    _wait_at_the_gate(store, proc)
    os.killpg(proc.pid, signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert [r.status for r in store.list_runs()] == ["interrupted"]
    run_id = store.list_runs()[0].id
    assert f"resume them with `trl requeue {run_id}` and `trl worker`" in out, out
    gate.touch()
    for args in (["requeue", str(run_id)], ["worker"]):
        done = subprocess.run([*trl, *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
    assert [r.status for r in store.list_runs()] == ["done"]
    assert store.metrics_frame([run_id], keys=["value"])["step"].nunique() == 1500


def test_a_worker_with_a_pidfile_stops_cleanly_on_kill_of_the_pid_it_wrote(tmp_path: Path) -> None:
    """``trl worker --pidfile F`` in the background, then ``kill $(cat F)``: what a user does.
    The run waits at the gate, which the test never opens: the first worker is certainly still
    running, and holding the file, when the second starts."""
    env, _ = _setup(tmp_path)
    trl = [sys.executable, "-m", "tactile_rl.cli"]
    pidfile = tmp_path / "run" / "worker.pid"
    queued = subprocess.run([*trl, "queue", "LONG", "--seeds", "1", "--budget", "tiny"], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert queued.returncode == 0, queued.stdout + queued.stderr
    proc = subprocess.Popen([*trl, "worker", "--pidfile", str(pidfile)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True, text=True)
    store = Store.open(env["TRL_DB"])
    _wait_at_the_gate(store, proc)
    assert pidfile.read_text().strip() == str(proc.pid)
    second = subprocess.run([*trl, "worker", "--pidfile", str(pidfile)], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert second.returncode == 2 and second.stdout == ""
    assert second.stderr.strip() == (f"error: {pidfile} belongs to a running worker (pid {proc.pid}); "
                                     f"stop it with `kill {proc.pid}` or give another --pidfile")
    os.kill(int(pidfile.read_text()), signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 143, out
    assert [r.status for r in store.list_runs()] == ["interrupted"] and not pidfile.exists()
    assert store.metrics_frame([store.list_runs()[0].id], keys=["value"])["step"].max() == GATE_STEP - 1
