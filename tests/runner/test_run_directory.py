"""Run folders stay inside the runs folder, whatever the store holds."""

from __future__ import annotations

from pathlib import Path

from tactile_rl.runner.executor import InlineExecutor
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import RunKey, load_registry
from tactile_rl.store import RunStatus, Store


def test_a_stored_run_whose_id_would_climb_out_fails_without_writing_outside(synthetic: Path, tmp_path: Path) -> None:
    runs = tmp_path / "deep" / "runs"
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    good = load_registry(synthetic).expand(["S1"], [0], "tiny")[0]
    # Written past the registry (which refuses such ids): the worker must still refuse it.
    bad = RunKey("../../escape", good.family, good.task, 0, "tiny", good.settings)
    ids = store.enqueue([bad, good]).queued
    InlineExecutor().execute(WorkerConfig(db_url=store.url, runs_root=str(runs)), ids, lambda e: None)
    escaped, ok = store.list_runs(ids)
    assert escaped.status == RunStatus.FAILED
    assert escaped.error is not None and "'../../escape' cannot name a folder inside" in escaped.error
    assert ok.status == RunStatus.DONE  # the worker went on with the next run
    assert not (tmp_path / "escape").exists() and not (tmp_path / "deep" / "escape").exists()
    assert (runs / "S1" / "work").is_dir()
