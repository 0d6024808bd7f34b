"""What the commands print, computed by the library without the CLI: the run summary, the
status rows, where run folders go, opening a store only where one exists, the export's files."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.report.export import ExportError, write_frames
from tactile_rl.runner.orchestrate import summary_rows
from tactile_rl.runner.storage import runs_root
from tactile_rl.store import Store, StoreError


@pytest.fixture
def store(synthetic: Path, capsys: pytest.CaptureFixture[str]) -> Store:
    """S1 done and S2 failed at step 3, one tiny run each."""
    assert main(["run", "S1", "S2", "--budget", "tiny"]) == 1
    capsys.readouterr()
    return Store.open(os.environ["TRL_DB"])


def test_the_summary_rows_hold_what_each_run_showed_or_why_it_failed(store: Store) -> None:
    rows = {r.label.split("/")[0]: r for r in summary_rows(store, [r.id for r in store.list_runs()])}
    done, failed = rows["S1"], rows["S2"]
    assert (done.status, done.tries, done.error) == ("done", 1, None) and done.seconds > 0
    assert done.result == {"value": store.last_metrics(done.run_id)["value"][1]}  # its summary_keys, read back
    assert failed.status == "failed" and failed.error == "RuntimeError: synthetic failure at step 3"
    assert summary_rows(store, []) == []


def test_the_status_rows_count_runs_with_their_needs(store: Store) -> None:
    assert [(r["experiment"], r["status"], r["runs"], r["needs"], r["waiting"]) for r in store.status_rows()] == [
        ("S1", "done", 1, [], 0), ("S2", "failed", 1, [], 0)]


def test_the_export_writes_three_frames_and_names_a_file_it_cannot_write(store: Store, tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    written = list(write_frames(store, tmp_path / "out", "csv"))
    # value and work_checksum per step: S1's 10 steps, S2's 3 before it failed; S1's checkpoint at step 5
    assert [(p.name, n) for p, n in written] == [("runs.csv", 2), ("metrics.csv", 26), ("artifacts.csv", 1)]
    (tmp_path / "a-file").write_text("")
    with pytest.raises(ExportError) as raised:
        list(write_frames(store, tmp_path / "a-file", "parquet"))
    assert raised.value.path.name == "runs.parquet"


def test_open_existing_creates_nothing(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'results.db'}"
    assert Store.open_existing(url) is None and not (tmp_path / "results.db").exists()
    with pytest.raises(StoreError, match="does not exist"):
        Store.open_existing(f"sqlite:///{tmp_path / 'no' / 'results.db'}")
    Store.open(url).close()
    opened = Store.open_existing(url)
    assert opened is not None and opened.has_schema
    opened.close()


def test_run_folders_go_beside_a_sqlite_store_unless_told(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert runs_root(None, "sqlite:///stores/results.db") == str(tmp_path.resolve() / "stores" / "runs")
    assert runs_root(None, "postgresql+psycopg://trl@db/trl") == str(tmp_path.resolve() / "runs")
    assert runs_root("elsewhere", "sqlite:///results.db") == str(tmp_path.resolve() / "elsewhere")
    assert runs_root("s3://bucket/runs", "sqlite:///results.db") == "s3://bucket/runs"
