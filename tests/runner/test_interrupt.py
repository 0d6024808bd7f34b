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

REGISTRY = """
schema = 1
[families.synthetic]
[families.synthetic.budgets.tiny]
steps = 1500
work = 10
checkpoint_every = 50
[families.synthetic.budgets.small]
[families.synthetic.budgets.paper]
[[experiments]]
id = "LONG"
family = "synthetic"
tasks = ["work"]
"""


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # shells start background jobs with SIGINT ignored


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_marks_running_runs_interrupted_and_the_same_command_resumes(tmp_path: Path, workers: int) -> None:
    (tmp_path / "experiments.toml").write_text(REGISTRY)
    env = {**os.environ, "TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
           "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    cmd = [sys.executable, "-m", "tactile_rl.cli", "run", "LONG", "--seeds", "3", "--budget", "tiny", "--workers", str(workers)]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=_default_sigint, text=True)
    store = None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        time.sleep(0.3)
        if (tmp_path / "results.db").exists():
            store = store or Store.open(env["TRL_DB"])
            running = [r for r in store.list_runs() if r.status == "running"]
            if len(running) == workers and all(store.metric_count(r.id) > 0 for r in running):
                break
    else:
        proc.kill()
        pytest.fail("runs never started")
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert "interrupted" in out
    statuses = sorted(r.status for r in store.list_runs())
    interrupted = [r.id for r in store.list_runs() if r.status == "interrupted"]
    checkpoints = {i: store.last_checkpoint(i) for i in interrupted}
    assert statuses.count(RunStatus.INTERRUPTED) == workers
    assert set(statuses) <= {"interrupted", "queued", "done"}

    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    runs = store.list_runs()
    assert all(r.status == "done" for r in runs)
    for r in runs:
        steps = store.metrics_frame([r.id], keys=["value"])["step"]
        assert steps.size == steps.nunique() == 1500  # every step once: no duplicates after resuming
        if checkpoints.get(r.id) is not None:  # resumed from its checkpoint, not from step 0
            resumed = store.metrics_frame([r.id], keys=["resumed_from"])["value"].tolist()
            assert resumed == [float(checkpoints[r.id].stem.split("-")[1])]


def _wait_until_a_run_logs(store: Store, proc: subprocess.Popen[str]) -> None:
    """Return once a run of ``proc`` (a worker) runs and has logged a metric; kill it and fail
    the test if none has within 120 s."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        time.sleep(0.3)
        running = [r for r in store.list_runs() if r.status == "running"]
        if running and store.metric_count(running[0].id) > 0:
            return
    proc.kill()
    pytest.fail("the run never started")


def test_a_stopped_worker_names_the_runs_to_requeue_and_doing_so_resumes_them(tmp_path: Path) -> None:
    (tmp_path / "experiments.toml").write_text(REGISTRY)
    env = {**os.environ, "TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
           "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    trl = [sys.executable, "-m", "tactile_rl.cli"]
    queued = subprocess.run([*trl, "queue", "LONG", "--seeds", "1", "--budget", "tiny"], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert queued.returncode == 0, queued.stdout + queued.stderr
    proc = subprocess.Popen([*trl, "worker"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True, text=True)
    store = Store.open(env["TRL_DB"])
    _wait_until_a_run_logs(store, proc)
    os.killpg(proc.pid, signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert [r.status for r in store.list_runs()] == ["interrupted"]
    run_id = store.list_runs()[0].id
    assert f"resume them with `trl requeue {run_id}` and `trl worker`" in " ".join(out.split()), out
    for args in (["requeue", str(run_id)], ["worker"]):
        done = subprocess.run([*trl, *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
    assert [r.status for r in store.list_runs()] == ["done"]
    assert store.metrics_frame([run_id], keys=["value"])["step"].nunique() == 1500


def test_a_worker_with_a_pidfile_stops_cleanly_on_kill_of_the_pid_it_wrote(tmp_path: Path) -> None:
    """``trl worker --pidfile F`` in the background, then ``kill $(cat F)``: what a user does."""
    (tmp_path / "experiments.toml").write_text(REGISTRY)
    env = {**os.environ, "TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
           "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    trl = [sys.executable, "-m", "tactile_rl.cli"]
    pidfile = tmp_path / "run" / "worker.pid"
    queued = subprocess.run([*trl, "queue", "LONG", "--seeds", "1", "--budget", "tiny"], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=120)
    assert queued.returncode == 0, queued.stdout + queued.stderr
    proc = subprocess.Popen([*trl, "worker", "--pidfile", str(pidfile)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True, text=True)
    store = Store.open(env["TRL_DB"])
    _wait_until_a_run_logs(store, proc)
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
