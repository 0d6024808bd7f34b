"""Stop points (``trl run/queue --stop-at N``): a run stops at N, resumable, and the same run
goes on later; tested on a real tactile tiny run (2 epochs) against an uninterrupted one."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import text

from tactile_rl.cli import main
from tactile_rl.store import RunStatus, Store

TINY = ["E1", "--task", "Egg", "--budget", "tiny", "--seed", "0"]


def _metrics(db: str, run_id: int) -> pd.DataFrame:
    store = Store.open(db)
    with store.engine.connect() as conn:
        frame = pd.read_sql(text("SELECT step, key, value FROM metrics WHERE run_id = :r ORDER BY step, key"),
                            conn, params={"r": run_id})
    store.close()
    return frame[~frame["key"].str.startswith("time/")].reset_index(drop=True)


def test_a_run_stopped_at_an_epoch_goes_on_from_there_to_what_an_uninterrupted_run_logs(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'stopped.db'}"
    assert main(["--db", db, "run", *TINY, "--stop-at", "1"]) == 0  # reaching the stop point is success
    out = capsys.readouterr().out
    assert "1 run(s) stopped at their stop point (1), resumable" in out
    store = Store.open(db)
    run = store.get_run(1)
    assert (run.status, run.stop_at) == (RunStatus.STOPPED, 1)
    (ref,) = store.checkpoints(1)
    assert ref.path.endswith("checkpoint-00000001.ckpt")
    (attempt,) = store.attempts_of(1)
    assert attempt.status == "stopped"
    store.close()
    assert _metrics(db, 1).query("key == 'test/success_rate'")["step"].tolist() == [0]

    # The same command again: already there, nothing runs, exit 0.
    assert main(["--db", db, "queue", *TINY, "--stop-at", "1"]) == 0
    assert "1 run(s) already stopped at --stop-at 1 or later" in capsys.readouterr().out
    assert main(["--db", db, "status", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["runs"]
    assert row["status"] == "stopped"
    # `trl requeue` cannot say how far: it names the command that can.
    assert main(["--db", db, "requeue", "1"]) == 2
    assert "is stopped at its stop point (--stop-at 1)" in capsys.readouterr().err

    # Without --stop-at: the same run (id 1, attempt 2) goes on to its end from epoch 1.
    assert main(["--db", db, "run", *TINY]) == 0
    store = Store.open(db)
    run = store.get_run(1)
    assert (run.status, run.stop_at) == (RunStatus.DONE, None)
    assert [a.status for a in store.attempts_of(1)] == ["stopped", "done"]
    store.close()

    straight = f"sqlite:///{tmp_path / 'straight.db'}"
    assert main(["--db", straight, "run", *TINY]) == 0
    resumed, whole = _metrics(db, 1), _metrics(straight, 1)
    assert resumed["step"].max() == 1
    pd.testing.assert_frame_equal(resumed, whole)  # bit for bit: the stop changed nothing


def test_stop_at_is_refused_in_one_line_where_it_cannot_be_meant(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    assert main(["--db", db, "queue", "Q", "--budget", "tiny", "--stop-at", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --stop-at: the contour family's runs have no stop points")
    assert len(err.splitlines()) == 1
    assert main(["--db", db, "queue", *TINY, "--stop-at", "0"]) == 2
    assert "--stop-at must be at least 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "results.db").exists()  # nothing was stored


def test_checkpoint_minutes_writes_fewer_checkpoints_and_the_run_learns_the_same(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'rare.db'}"
    # 1,000 minutes: no checkpoint is due by time in a tiny run, only the final one is written
    assert main(["--db", db, "run", *TINY, "--checkpoint-minutes", "1000"]) == 0
    store = Store.open(db)
    (ref,) = store.checkpoints(1)
    assert ref.path.endswith("checkpoint-00000002.ckpt")
    store.close()
    straight = f"sqlite:///{tmp_path / 'straight.db'}"
    assert main(["--db", straight, "run", *TINY]) == 0
    pd.testing.assert_frame_equal(_metrics(db, 1), _metrics(straight, 1))
    assert main(["--db", db, "run", *TINY, "--checkpoint-minutes", "-1"]) == 2
