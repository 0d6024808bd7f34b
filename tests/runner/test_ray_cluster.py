"""A real ``ray start`` cluster with token authentication, as Ray 2.60 sets it up, and the
contour study on it through ``trl`` as a real process.

The module starts a head (``ray start --head``, 1 CPU) and a worker node (``ray start
--address``, 1 CPU) as real processes, each in its own process group, with their own HOME:
the head's ``~/.ray/auth_token`` comes from ``ray get-auth-token --generate`` (so the head
turns token authentication on, as it does for a user who ever ran ``ray.init()``), and the
worker node and the drivers are given it as docs/cluster.md says — ``RAY_AUTH_MODE=token``
and ``RAY_AUTH_TOKEN_PATH``. The store is a throwaway PostgreSQL database, run storage a
``file://`` URI. At the end each node's process group is stopped (never ``ray stop``, which
stops every Ray on the machine).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tactile_rl.cluster.rehearsal import stop_group
from tactile_rl.runner.executor import InlineExecutor
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tactile_rl.store import RunInfo, Store
from tests.conftest import silence

RAY = Path(sys.executable).with_name("ray")
TRL = [sys.executable, "-m", "tactile_rl.cli"]
OWN_ENV = ("RAY_ADDRESS", "RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "TRL_DB", "TRL_RUNS",
           "TRL_SCRATCH", "TRL_EXPERIMENTS", "TRL_FAMILY_MODULES", "TRL_RAY_ADDRESS")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _group(pgid: int) -> list[tuple[int, str]]:
    """(pid, command name) of every process in process group ``pgid``, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        name, fields = stat[stat.index("(") + 1:stat.rindex(")")], stat[stat.rindex(")") + 2:].split()
        if int(fields[2]) == pgid:
            found.append((int(entry.name), name))
    return found


@dataclass
class RayCluster:
    root: Path
    address: str
    token: Path
    head: int
    """Process group of the head's processes (the pid of its ``ray start``)."""
    worker: int
    """Process group of the worker node's processes."""

    def env(self, home: str, **extra: str) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if k not in OWN_ENV}
        return {**env, "HOME": str(self.root / home), "RAY_USAGE_STATS_ENABLED": "0", **extra}

    def driver_env(self, **extra: str) -> dict[str, str]:
        """A driver given the head's token as docs/cluster.md says (its own HOME has none)."""
        return self.env("driver-home", RAY_AUTH_MODE="token", RAY_AUTH_TOKEN_PATH=str(self.token), **extra)

    def worker_raylet(self) -> int:
        return next(pid for pid, name in _group(self.worker) if name == "raylet")


STARTUP_TIMEOUT = "timed out during startup"
"""What ``ray start`` says when its node did not register with the GCS within the 30 s Ray
allows (``ray/_private/node.py``, not configurable): on a loaded machine, a start to try again."""


def _ray_start(args: list[str], env: dict[str, str], tries: int = 3) -> int:
    """``ray start ARGS`` in its own process group; returns the group. A start that timed out
    (:data:`STARTUP_TIMEOUT`) is stopped and tried again, ``tries`` times in all."""
    ports = ["--dashboard-agent-listen-port", "--dashboard-agent-grpc-port", "--metrics-export-port",
             "--runtime-env-agent-port"]  # fixed by default: this node's own, beside other tests' Ray
    for attempt in range(1, tries + 1):
        cmd = [str(RAY), "start", *args, "--num-cpus", "1", "--disable-usage-stats",
               *[x for port in ports for x in (port, str(_free_port()))]]
        proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        out, _ = proc.communicate(timeout=180)
        if proc.returncode == 0:
            return proc.pid
        stop_group(proc.pid)
        if STARTUP_TIMEOUT not in out or attempt == tries:
            raise RuntimeError(f"{' '.join(cmd)} failed (try {attempt} of {tries}):\n{out}")
    raise AssertionError("unreachable")


@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[RayCluster]:
    root = Path(tempfile.mkdtemp(prefix="trl-ray-"))  # short: Ray's sockets live under it
    for home in ("head-home", "worker-home", "driver-home"):
        (root / home).mkdir()
    probe = RayCluster(root, "", root / "head-home" / ".ray" / "auth_token", 0, 0)
    subprocess.run([str(RAY), "get-auth-token", "--generate"], env=probe.env("head-home"), check=True,
                   capture_output=True, timeout=120)
    assert probe.token.read_text().strip()
    port = _free_port()
    head = _ray_start(["--head", "--port", str(port), "--include-dashboard", "false",
                       "--temp-dir", str(root / "ray")], probe.env("head-home"))
    cluster = RayCluster(root, f"127.0.0.1:{port}", probe.token, head, 0)
    try:
        # The worker node's HOME has no token: it joins with the head's, as docs/cluster.md says.
        cluster.worker = _ray_start(["--address", cluster.address],
                                    cluster.env("worker-home", RAY_AUTH_MODE="token", RAY_AUTH_TOKEN_PATH=str(probe.token)))
        yield cluster
    finally:
        for pgid in (cluster.worker, cluster.head):
            if pgid:
                stop_group(pgid)
        shutil.rmtree(root, ignore_errors=True)


def _trl(cluster: RayCluster, cwd: Path, *args: str, env: dict[str, str] | None = None,
         timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*TRL, *args], cwd=cwd, env=env or cluster.driver_env(), capture_output=True,
                          text=True, timeout=timeout)


def _start_driver(cluster: RayCluster, cwd: Path, env: dict[str, str], seeds: int) -> subprocess.Popen[str]:
    """``trl run Q`` on the cluster, its seeds' classifier runs (which Q needs) done first in
    this process: the two Q runs then start together, so a node killed kills one mid-run."""
    # What is tested is the Q runs on the cluster: their classifier a small one (the registry
    # in cwd, which trl reads first), so that training it costs a loaded machine little.
    small = "[families.contour.budgets.small]\nclassifier_samples = 2000\nclassifier_iterations = 2000\n"
    registry = PACKAGED_REGISTRY.read_text()
    assert small in registry
    # ... and its Q runs long enough (about ten times the trials: tens of seconds, where a Q
    # run of the packaged small budget takes 2-4 s) that the node is killed while one runs.
    (cwd / "experiments.toml").write_text(registry.replace(
        small, small.replace("= 2000", "= 300") + "test_bag_trials = 100\nindustrial_bag_trials = 30\n"))
    store = Store.open(env["TRL_DB"])
    queued = store.enqueue(load_registry(cwd / "experiments.toml").expand(["classifier"], list(range(seeds)), "small"))
    InlineExecutor().execute(WorkerConfig(db_url=env["TRL_DB"], runs_root=env["TRL_RUNS"],
                                          scratch_root=str(cwd / "scratch-here")), queued.all_ids, lambda e: None)
    assert all(r.status == "done" for r in store.list_runs(queued.all_ids))
    store.close()
    cmd = [*TRL, "run", "Q", "--budget", "small", "--seeds", str(seeds), "--executor", "ray",
           "--ray-address", cluster.address]
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def _wait_running(store_url: str, runs: int, proc: subprocess.Popen[str], timeout: float = 240) -> tuple[Store, list[RunInfo]]:
    """The store once ``runs`` Q runs all run, and those runs."""
    deadline = time.monotonic() + timeout
    store: Store | None = None
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        try:
            store = store or Store.open(store_url, create=False)
            found = [r for r in store.list_runs() if r.experiment == "Q"]
        except Exception:  # noqa: BLE001 — the driver may still be creating the schema
            continue
        if len(found) == runs and all(r.status == "running" for r in found):
            return store, found
    out = proc.communicate(timeout=60)[0] if proc.poll() is not None else ""
    proc.kill()
    pytest.fail(f"the runs never all ran (exit {proc.returncode}):\n{out}")


def _rows_once(store: Store, run_id: int) -> int:
    """The run's metric rows, after checking none is there twice."""
    frame = store.metrics_frame([run_id])
    assert not frame.duplicated(["step", "key"]).any(), f"run {run_id} has doubled rows"
    return len(frame)


def test_the_driver_survives_a_worker_node_killed_mid_run_and_finishes_every_run(
        ray_cluster: RayCluster, pg_url: str, tmp_path: Path) -> None:
    """Issue 19, part 3: `kill -9` of the worker node's raylet while both runs run."""
    env = ray_cluster.driver_env(TRL_DB=pg_url, TRL_RUNS=(tmp_path / "shared").as_uri(),
                                 TRL_SCRATCH=str(tmp_path / "scratch" / "{node}"))
    proc = _start_driver(ray_cluster, tmp_path, env, seeds=2)
    store, running = _wait_running(pg_url, 2, proc)
    os.kill(ray_cluster.worker_raylet(), signal.SIGKILL)  # the worker node dies with one of the two runs
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    assert "Traceback" not in out and "[state-dump]" not in out and "Raylet is terminated" not in out, out
    runs = [r for r in store.list_runs() if r.experiment == "Q"]  # the classifier runs: done before them
    assert [r.status for r in runs] == ["done", "done"]  # none left `running`
    lost = [r for r in runs if r.attempts == 2]
    kept = [r for r in runs if r.attempts == 1]
    assert len(lost) == 1 and len(kept) == 1, [(r.id, r.attempts) for r in runs]
    assert f"run {lost[0].id}: Ray task of worker " in out and "(NodeDiedError); requeued" in out
    assert [a.status for a in store.attempts_of(lost[0].id)] == ["lost", "done"]
    for r in runs:  # trl's own display stayed: a line per run, then the summary
        assert f"{r.label}: done" in out and r.label in out.split("Runs", 1)[1]
    # Every row once: the rerun run has as many as the one that ran undisturbed (the contour
    # run's rows do not depend on its seed), and none twice.
    assert _rows_once(store, lost[0].id) == _rows_once(store, kept[0].id) > 3000
    store.close()


def test_a_killed_driver_leaves_its_runs_to_their_lease_and_status_names_that_driver(
        ray_cluster: RayCluster, pg_url: str, tmp_path: Path) -> None:
    """Issue 19, part 5: `kill -9` of the driver. Its task goes with it, the run waits out its lease
    (time passing is simulated by ageing the stored heartbeat), `trl status` names the driver."""
    env = ray_cluster.driver_env(TRL_DB=pg_url, TRL_RUNS=(tmp_path / "shared").as_uri(),
                                 TRL_SCRATCH=str(tmp_path / "scratch" / "{node}"))
    proc = _start_driver(ray_cluster, tmp_path, env, seeds=1)
    store, (run,) = _wait_running(pg_url, 1, proc)
    proc.kill()
    proc.communicate(timeout=30)
    # Ray stops the job's tasks once its driver is gone, in its own time: wait for a whole
    # heartbeat period (every 15 s) without a beat, which no live task lets pass.
    deadline = time.monotonic() + 300  # a bound on a task that never stops, not a wait relied on
    last_beat = store.get_run(run.id).heartbeat_at
    while True:
        time.sleep(16)  # beyond one heartbeat: a live task would have beaten by now
        now = store.get_run(run.id)
        assert now.status == "running", now  # silent or beating, the run is left to its lease
        if now.heartbeat_at == last_beat:
            break  # silent, waiting out its lease
        assert time.monotonic() < deadline, "the run's task still beats long after its driver was killed"
        last_beat = now.heartbeat_at
    # Silence set from now, before each command, so a slow start of the command (a loaded
    # machine) does not carry the run past its 60 s lease: 30 s is half the lease, so stale.
    silence(store, run.id, 30)
    status = _trl(ray_cluster, tmp_path, "status", env=env)
    line = next(line for line in status.stdout.splitlines() if line.startswith("stale:"))
    driver = f"{socket.gethostname()}:{proc.pid}"
    assert f"run {run.id} Q/bag/seed0/small is held by worker {driver}/ray-{run.id}-" in line
    assert f"(a Ray task of the trl driver {driver}, which is gone: its tasks went with it)" in line
    same = ["run", "Q", "--budget", "small", "--seeds", "1", "--executor", "ray", "--ray-address", ray_cluster.address]
    silence(store, run.id, 30)
    inside = _trl(ray_cluster, tmp_path, *same, env=env)  # inside the lease: nothing to run, and not done
    assert inside.returncode == 3, inside.stdout + inside.stderr  # nothing failed; in progress elsewhere
    assert "which is gone" in inside.stdout and "1 run(s) not done (running)" in inside.stdout
    silence(store, run.id, 61)  # and past the lease: the same command requeues it and finishes
    again = _trl(ray_cluster, tmp_path, *same, env=env)
    assert again.returncode == 0, again.stdout + again.stderr
    done = store.get_run(run.id)
    assert done.status == "done" and [a.status for a in store.attempts_of(run.id)] == ["lost", "done"]
    assert _rows_once(store, run.id) > 3000
    store.close()


@pytest.mark.parametrize(
    ("auth", "said"),
    [
        ({}, "the Ray cluster there requires token authentication and this driver sent no token "
             "(RAY_AUTH_MODE is not set)"),
        ({"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": "not-the-token"},
         "the Ray cluster refused this driver's authentication token (from RAY_AUTH_TOKEN)"),
        ({"RAY_AUTH_MODE": "token"}, "RAY_AUTH_MODE=token but this driver has no token (~/.ray/auth_token"),
    ],
)
def test_a_driver_without_the_cluster_token_gets_one_line_and_exit_2_and_the_store_is_untouched(
        ray_cluster: RayCluster, tmp_path: Path, auth: dict[str, str], said: str) -> None:
    db = tmp_path / "results.db"
    env = ray_cluster.env("driver-home", TRL_DB=f"sqlite:///{db}", **auth)
    assert _trl(ray_cluster, tmp_path, "queue", "Q", "--seeds", "2", env=env).returncode == 0
    before = _snapshot(db)
    result = _trl(ray_cluster, tmp_path, "run", "Q", "--seeds", "2", "--executor", "ray",
                  "--ray-address", ray_cluster.address, env=env)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr.startswith(f"error: --ray-address {ray_cluster.address}: {said}")
    assert "RAY_AUTH_MODE=token and the head's token" in result.stderr and "docs/cluster.md" in result.stderr
    assert result.stderr.count("\n") == 1 and not result.stdout  # no GCS warnings around it
    assert _snapshot(db) == before


@pytest.mark.parametrize("scheme", ["", "ray://"])
def test_a_ray_address_with_no_cluster_gets_one_line_and_exit_2_and_the_store_is_untouched(
        tmp_path: Path, scheme: str) -> None:
    db = tmp_path / "results.db"
    env = {k: v for k, v in os.environ.items() if k not in OWN_ENV} | {"TRL_DB": f"sqlite:///{db}"}
    run = [*TRL, "run", "Q", "--seeds", "2", "--executor", "ray"]
    assert subprocess.run([*TRL, "queue", "Q", "--seeds", "2"], cwd=tmp_path, env=env, timeout=120).returncode == 0
    before = _snapshot(db)
    with socket.socket() as closed:  # a port nothing listens on (bound, never listening)
        closed.bind(("127.0.0.1", 0))
        port = closed.getsockname()[1]
        result = subprocess.run([*run, "--ray-address", f"{scheme}127.0.0.1:{port}"], cwd=tmp_path, env=env,
                                capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr == (f"error: --ray-address {scheme}127.0.0.1:{port}: no Ray cluster answers there (Connection refused); "
                             f"start its head with `ray start --head --port={port}` or give the head's address "
                             "(see docs/cluster.md, step 4)\n")
    assert not result.stdout
    assert _snapshot(db) == before


def _snapshot(db: Path) -> list[tuple[object, ...]]:
    con = sqlite3.connect(db)
    try:
        return [*con.execute("SELECT id, status, attempts, worker FROM runs ORDER BY id").fetchall(),
                *con.execute("SELECT count(*) FROM metrics").fetchall()]
    finally:
        con.close()
