"""Run dependencies (the registry's ``needs``) on the synthetic family: order, hand-over of
the final checkpoint, failure propagation, reuse of a done dependency, and the store's link."""

from __future__ import annotations

from pathlib import Path

import pytest

from tactile_rl.runner.executor import InlineExecutor, LocalPoolExecutor
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import load_registry
from tactile_rl.store import RunStatus, Store
from tests.conftest import SYNTHETIC_REGISTRY

CHAIN = SYNTHETIC_REGISTRY + """
[[experiments]]
id = "B"
family = "synthetic"
tasks = ["work"]
needs = "S1"

[[experiments]]
id = "C"
family = "synthetic"
tasks = ["work"]
needs = ["B", "S1"]

[[experiments]]
id = "AFTER-FAIL"
family = "synthetic"
tasks = ["work"]
needs = "S2"

[[experiments]]
id = "LAST"
family = "synthetic"
tasks = ["work"]
needs = "AFTER-FAIL"
"""


@pytest.fixture
def chain(synthetic: Path) -> Path:
    synthetic.write_text(CHAIN)
    return synthetic


def setup(tmp_path: Path, registry: Path, ids: list[str], seeds: int = 1, url: str | None = None):  # noqa: ANN201
    store = Store.open(url or f"sqlite:///{tmp_path / 'results.db'}")
    result = store.enqueue(load_registry(registry).expand(ids, list(range(seeds)), "tiny"))
    # A lease no heartbeat misses on a loaded machine (nothing here waits for one to run out):
    # with 1 s, a pool worker could requeue the other's run as lost between two beats.
    config = WorkerConfig(db_url=store.url, runs_root=str(tmp_path / "runs"), lease_s=60.0, flush_s=0.0)
    return store, result, config


def test_a_run_waits_for_what_it_needs_and_receives_its_final_checkpoint(chain: Path, tmp_path: Path) -> None:
    store, result, config = setup(tmp_path, chain, ["C"])
    runs = {r.experiment: r for r in store.list_runs(result.all_ids)}
    assert sorted(runs) == ["B", "C", "S1"]  # C brought in B and S1 (once, though both need it)
    assert [r.label for r in store.needs_of(runs["C"].id)] == ["S1/work/seed0/tiny", "B/work/seed0/tiny"]
    assert [r.experiment for r in store.needed_by(runs["S1"].id)] == ["B", "C"]
    # Only S1 can start: B and C wait.
    claimed = store.claim_next("w1", result.all_ids)
    assert claimed is not None and claimed.experiment == "S1"
    assert store.claim_next("w2", result.all_ids) is None
    assert store.finish(claimed.lease, RunStatus.INTERRUPTED)
    # Repeating the request requeues the interrupted dependency; the dependants still wait.
    again = store.enqueue(load_registry(chain).expand(["C"], [0], "tiny"))
    assert again.queued == [claimed.id] and len(again.skipped_active) == 2
    InlineExecutor().execute(config, result.all_ids, lambda e: None)
    done = {r.experiment: r for r in store.list_runs(result.all_ids)}
    assert [done[e].status for e in ("S1", "B", "C")] == ["done", "done", "done"]
    assert done["S1"].finished_at <= done["B"].started_at and done["B"].finished_at <= done["C"].started_at
    # S1's last checkpoint is at step 5 of 10 (the synthetic family checkpoints every 5).
    got = store.metrics_frame([done["C"].id], keys=["needs/*"]).set_index("key")["value"].to_dict()
    assert got == {"needs/B/checkpoint_step": 5.0, "needs/S1/checkpoint_step": 5.0}


def test_a_failed_dependency_fails_its_dependants_naming_it(chain: Path, tmp_path: Path) -> None:
    store, result, config = setup(tmp_path, chain, ["LAST"])
    InlineExecutor().execute(config, result.all_ids, lambda e: None)
    runs = {r.experiment: r for r in store.list_runs(result.all_ids)}
    assert [runs[e].status for e in ("S2", "AFTER-FAIL", "LAST")] == ["failed"] * 3
    assert runs["AFTER-FAIL"].attempts == 0 and runs["LAST"].attempts == 0  # never started
    assert runs["AFTER-FAIL"].error == (
        f"needs run {runs['S2'].id} (S2/work/seed0/tiny), which failed: "
        "RuntimeError: synthetic failure at step 3")
    assert runs["LAST"].error.startswith(f"needs run {runs['AFTER-FAIL'].id} (AFTER-FAIL/work/seed0/tiny), which failed: needs run")


def test_a_done_dependency_is_reused_not_rerun(chain: Path, tmp_path: Path) -> None:
    store, first, config = setup(tmp_path, chain, ["S1"], seeds=2)
    InlineExecutor().execute(config, first.all_ids, lambda e: None)
    _, second, _ = setup(tmp_path, chain, ["B"], seeds=2)
    assert sorted(second.skipped_done) == sorted(first.all_ids) and len(second.queued) == 2
    InlineExecutor().execute(config, second.all_ids, lambda e: None)
    assert all(r.attempts == 1 and r.status == "done" for r in store.list_runs(first.all_ids))
    # --force redoes the dependant only.
    _, forced, _ = setup_forced(tmp_path, chain, ["B"])
    assert [r.experiment for r in store.list_runs(forced.queued)] == ["B"]


def setup_forced(tmp_path: Path, registry: Path, ids: list[str]):  # noqa: ANN201
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    return store, store.enqueue(load_registry(registry).expand(ids, [0], "tiny"), force=True), None


def test_a_pool_keeps_the_order(chain: Path, tmp_path: Path, db_url: str) -> None:
    store, result, config = setup(tmp_path, chain, ["C"], seeds=3, url=db_url)
    LocalPoolExecutor(2).execute(config, result.all_ids, lambda e: None)
    runs = store.list_runs(result.all_ids)
    assert all(r.status == "done" for r in runs)
    for run in runs:
        for dep in store.needs_of(run.id):
            assert dep.finished_at <= run.started_at


def test_the_store_alone_says_which_runs_are_ready_and_claims_take_only_those(chain: Path, tmp_path: Path) -> None:
    store, result, _ = setup(tmp_path, chain, ["C", "LAST"])
    runs = {r.experiment: r for r in store.list_runs(result.all_ids)}
    ready = store.ready_runs(result.all_ids)
    assert sorted(r.experiment for r in ready) == ["S1", "S2"]  # what needs nothing
    assert [r.id for r in ready] == sorted(r.id for r in ready)  # oldest first, as claims go
    assert store.ready_runs([runs["B"].id]) == []  # B waits for S1
    first = store.claim_next("w1", result.all_ids)
    assert first is not None and first.id == ready[0].id  # a claim takes the oldest ready run
    second = store.claim_next("w2", result.all_ids)
    assert second is not None and second.id == ready[1].id
    by_id = {first.id: first, second.id: second}
    assert store.finish(by_id[runs["S1"].id].lease, RunStatus.DONE)
    assert [r.experiment for r in store.ready_runs(result.all_ids)] == ["B"]  # C needs B too
    assert store.finish(by_id[runs["S2"].id].lease, RunStatus.FAILED, "boom")
    assert [r.experiment for r in store.ready_runs()] == ["B"]  # every run: AFTER-FAIL and LAST failed
    failed = {r.experiment: r.error for r in store.list_runs(result.all_ids) if r.status == RunStatus.FAILED}
    assert sorted(failed) == ["AFTER-FAIL", "LAST", "S2"]
    assert failed["AFTER-FAIL"].startswith(f"needs run {runs['S2'].id} (S2/work/seed0/tiny), which failed: boom")
