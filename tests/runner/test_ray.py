"""The Ray executor on a real local multi-node cluster (``ray.cluster_utils.Cluster``: real
raylets on this machine) with a PostgreSQL store and a run storage URI, and on a local
Ray instance with SQLite. One cluster serves the module; the test that removes a node runs last."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import ray  # in the test extra: the tests fail, never skip, without it
from ray.cluster_utils import Cluster

from tactile_rl.cli import main
from tactile_rl.runner.events import Event, WorkerLog
from tactile_rl.runner.executor import InlineExecutor
from tactile_rl.runner.ray_executor import RayExecutor
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import load_registry
from tactile_rl.store import Store
from tests.conftest import synthetic_registry

STEPS = 40
TINY = {"steps": STEPS, "step_s": 0.05, "checkpoint_every": 5}
REGISTRY = synthetic_registry(TINY, {"R": {}})


def _gated(step: int, gate: Path, steps: int = STEPS) -> str:
    """The registry with R's runs waiting before ``step`` (after their checkpoint at it) until
    the file ``gate`` exists: a fault then lands while the runs run, however loaded the machine."""
    return synthetic_registry({**TINY, "steps": steps}, {"R": {"wait_at_step": step, "wait_for": str(gate)}})


def _at(store: Store, run_id: int, step: int) -> bool:
    """Whether the run's last recorded checkpoint is the one at ``step`` (where it waits)."""
    return (store.last_checkpoint_ref(run_id) or "").endswith(f"/checkpoint-{step}.json")


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    """A head that runs no runs (0 CPUs) and two worker nodes of one CPU each."""
    os.environ["TRL_FAMILY_MODULES"] = "synthetic=tactile_rl.runner.synthetic"
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False})
    nodes = [c.add_node(num_cpus=1) for _ in range(2)]
    c.wait_for_nodes()
    c.worker_nodes_list = nodes  # type: ignore[attr-defined]
    yield c
    if ray.is_initialized():
        ray.shutdown()
    c.shutdown()


@pytest.fixture
def registry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "experiments.toml"
    path.write_text(REGISTRY)
    monkeypatch.setenv("TRL_FAMILY_MODULES", "synthetic=tactile_rl.runner.synthetic")
    monkeypatch.setenv("TRL_EXPERIMENTS", str(path))
    # Each node its own scratch folder: what one node writes there, no other node sees.
    monkeypatch.setenv("TRL_SCRATCH", str(tmp_path / "scratch" / "{node}"))
    return path


def _queue(url: str, registry: Path, seeds: int) -> tuple[Store, list[int]]:
    store = Store.open(url)
    return store, store.enqueue(load_registry(registry).expand(["R"], list(range(seeds)), "tiny")).queued


def _values(store: Store, run_id: int) -> list[float]:
    return store.metrics_frame([run_id], keys=["value"]).sort_values("step")["value"].tolist()


def _nodes_of(tmp_path: Path, run_id: int, store: Store) -> set[str]:
    """The nodes whose scratch folder holds the run's folder."""
    run = store.get_run(run_id)
    assert run is not None
    pattern = f"R/work/seed{run.seed}-tiny-*"
    return {p.name for p in (tmp_path / "scratch").iterdir() if list(p.glob(pattern))}


def test_sqlite_with_a_multi_node_cluster_is_refused_and_nothing_is_stored(
        cluster: Cluster, registry: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "results.db"
    code = main(["--db", f"sqlite:///{db}", "run", "R", "--budget", "tiny",
                 "--executor", "ray", "--ray-address", cluster.address])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: --db sqlite:///") and "cannot be shared by a Ray cluster of 3 nodes" in err
    assert "use PostgreSQL" in err and len(err.strip().splitlines()) == 1
    assert not db.exists()
    ray.shutdown()


def test_runs_spread_over_nodes_and_sync_artifacts_to_the_storage_uri(
        cluster: Cluster, registry: Path, tmp_path: Path, pg_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    shared = tmp_path / "shared"
    common = ["--db", pg_url, "--runs-dir", shared.as_uri()]
    assert main([*common, "queue", "R", "--seeds", "4", "--budget", "tiny"]) == 0
    assert main([*common, "worker", "--executor", "ray", "--ray-address", cluster.address]) == 0
    out = capsys.readouterr().out
    store = Store.open(pg_url)
    runs = store.list_runs()
    ids = [r.id for r in runs]
    assert [r.status for r in runs] == ["done"] * 4 and all(r.attempts == 1 for r in runs)
    assert all(store.metric_count(i) == 2 * STEPS for i in ids)
    for r in runs:  # the summary table, as with the local pool
        assert f"{r.label}: done" in out and r.label in out.split("Runs", 1)[1]
    # Both worker nodes ran runs (each holds run folders in its own scratch) …
    nodes = set().union(*(_nodes_of(tmp_path, i, store) for i in ids))
    assert len(nodes) == 2
    # … and every checkpoint was recorded as a URI under the shared location, whole.
    arts = store.artifacts_frame(ids)
    assert len(arts) == 4 * (STEPS // 5 - 1)
    assert arts["path"].str.startswith(shared.as_uri() + "/").all()
    last = store.last_checkpoint_ref(ids[0])
    assert last is not None
    state = json.loads(Path(last.removeprefix("file://")).read_text())
    assert state["step"] == STEPS - 5
    assert not list(shared.rglob("*.part-*"))  # uploads are moved into place, none left half-written


def test_a_removed_node_requeues_its_run_which_resumes_from_its_checkpoint_elsewhere(
        cluster: Cluster, registry: Path, tmp_path: Path, pg_url: str) -> None:
    gate, gate_step = tmp_path / "gate", 20
    registry.write_text(_gated(gate_step, gate))
    # Reference: the same seeds and settings, uninterrupted (the gate open), inline.
    gate.touch()
    ref_store, ref_ids = _queue(f"sqlite:///{tmp_path / 'ref.db'}", registry, 2)
    InlineExecutor().execute(WorkerConfig(db_url=ref_store.url, runs_root=str(tmp_path / "ref")), ref_ids, lambda e: None)
    gate.unlink()

    store, ids = _queue(pg_url, registry, 2)
    shared = tmp_path / "shared"
    config = WorkerConfig(db_url=pg_url, runs_root=shared.as_uri(), flush_s=0.0)
    victim: dict[str, object] = {}

    def remove_a_node() -> None:
        """Once both runs wait at the gate, remove the node of the first and wipe its scratch;
        then open the gate."""
        deadline = time.monotonic() + 300  # a bound on a broken run, not a wait anything relies on
        while time.monotonic() < deadline:
            time.sleep(0.1)
            runs = store.list_runs(ids)
            if all(r.status == "running" for r in runs) and all(_at(store, i, gate_step) for i in ids):
                node_dir = _nodes_of(tmp_path, ids[0], store)
                if len(node_dir) != 1:
                    continue
                name = node_dir.pop()
                node = next(n for n in cluster.worker_nodes_list if n.node_id.startswith(name))  # type: ignore[attr-defined]
                victim.update(checkpoint=store.last_checkpoint_ref(ids[0]), node=name)
                cluster.remove_node(node)
                shutil.rmtree(tmp_path / "scratch" / name)  # its disk is gone with it
                gate.touch()
                return
        gate.touch()  # the runs never both waited there: let the executor end (the test fails)

    remover = threading.Thread(target=remove_a_node)
    remover.start()
    events: list[Event] = []
    with RayExecutor(cluster.address) as executor:
        executor.execute(config, ids, events.append)
    remover.join()
    assert victim, "the node was never removed"
    runs = {r.id: r for r in store.list_runs(ids)}
    assert runs[ids[0]].status == "done" and runs[ids[0]].attempts == 2
    assert runs[ids[1]].status == "done" and runs[ids[1]].attempts == 1
    assert any("requeued" in e.text for e in events if isinstance(e, WorkerLog))
    for run_id, ref_id in zip(ids, ref_ids, strict=True):
        steps = store.metrics_frame([run_id], keys=["value"])["step"]
        assert steps.size == steps.nunique() == STEPS  # zero lost, zero duplicated rows
        assert _values(store, run_id) == pytest.approx(_values(ref_store, ref_id), abs=0)
    # The second attempt ran on the surviving node and resumed from the checkpoint it fetched
    # from the storage URI (the removed node's scratch is gone).
    assert _nodes_of(tmp_path, ids[0], store) == {p.name for p in (tmp_path / "scratch").iterdir()} - {victim["node"]}
    step = json.loads(Path(str(victim["checkpoint"]).removeprefix("file://")).read_text())["step"]
    resumed = store.metrics_frame([ids[0]], keys=["resumed_from"])["value"].tolist()
    assert step == gate_step and resumed == [float(step)]


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_a_local_ray_instance_with_sqlite_runs_is_interrupted_by_ctrl_c_and_resumes(tmp_path: Path) -> None:
    gate, gate_step = tmp_path / "gate", 100
    (tmp_path / "experiments.toml").write_text(_gated(gate_step, gate, steps=200))
    env = {**os.environ, "TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
           "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    env.pop("RAY_ADDRESS", None)
    cmd = [sys.executable, "-m", "tactile_rl.cli", "run", "R", "--seeds", "2", "--budget", "tiny",
           "--executor", "ray", "--workers", "2"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=_default_sigint, text=True)
    store = None
    deadline = time.monotonic() + 300  # a bound on a broken run, not a wait anything relies on
    while time.monotonic() < deadline:
        time.sleep(0.3)
        try:
            store = store or Store.open(env["TRL_DB"], create=False)
            running = [r for r in store.list_runs() if r.status == "running"]
        except Exception:  # noqa: BLE001 — the CLI may still be creating the store
            continue
        if len(running) == 2 and all(_at(store, r.id, gate_step) for r in running):
            break  # both wait at the gate: they stay there until the test opens it
    else:
        proc.kill()
        pytest.fail(f"the runs never reached the gate at step {gate_step}")
    os.killpg(proc.pid, signal.SIGINT)
    out, _ = proc.communicate(timeout=90)
    assert proc.returncode == 130, out
    assert [r.status for r in store.list_runs()] == ["interrupted", "interrupted"]
    gate.touch()
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert again.returncode == 0, again.stdout + again.stderr
    for r in store.list_runs():
        steps = store.metrics_frame([r.id], keys=["value"])["step"]
        assert r.status == "done" and steps.size == steps.nunique() == 200
        assert store.metrics_frame([r.id], keys=["resumed_from"])["value"].tolist()  # resumed, not redone
