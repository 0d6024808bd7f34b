"""``trl export --format tensorboard``: read back with TensorBoard's own reader, every scalar
at its step equals the store's row, the run and its settings are there as text; folders are
safe names; exporting again replaces; a missing tensorboard package is one line, exit 2."""

from __future__ import annotations

import json
import sys
from datetime import UTC
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.util import tensor_util

from tactile_rl.cli import main
from tactile_rl.report.export_tensorboard import folder_name
from tactile_rl.store import RunInfo, Store


def read(folder: Path) -> EventAccumulator:
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0, "tensors": 0})  # 0: keep every event
    acc.Reload()
    return acc


def text(acc: EventAccumulator, tag: str) -> str:
    (event,) = acc.Tensors(f"{tag}/text_summary")
    assert event.step == 0
    (value,) = tensor_util.make_ndarray(event.tensor_proto).tolist()
    return value.decode()


def test_every_run_becomes_a_tensorboard_run_read_back_by_tensorboard(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "S1", "S2", "--seeds", "2", "--budget", "tiny"]) == 1  # S2 fails at step 3
    capsys.readouterr()
    out = tmp_path / "tb"
    assert main(["export", "--out", str(out), "--format", "tensorboard"]) == 0
    printed = capsys.readouterr().out

    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    runs = store.list_runs()
    assert len(runs) == 4
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"{r.id}-{r.experiment}-work-seed{r.seed}-tiny" for r in runs)
    assert f"4 run(s); open them with: tensorboard --logdir {out}" in printed
    for run in runs:
        folder = out / folder_name(run)
        assert len(list(folder.glob("events.out.tfevents.*"))) == 1
        acc = read(folder)
        metrics = store.metrics_frame([run.id])
        assert f"wrote {folder} ({len(metrics)} scalars)" in printed
        assert sorted(acc.Tags()["scalars"]) == sorted(metrics["key"].astype(str).unique())
        start = run.started_at.replace(tzinfo=UTC).timestamp()
        for key, rows in metrics.groupby("key", observed=True):
            events = acc.Scalars(str(key))
            assert [e.step for e in events] == rows["step"].tolist()
            # TensorBoard keeps a scalar as float32.
            assert [e.value for e in events] == rows["value"].astype(np.float32).tolist()
            assert [e.wall_time - start for e in events] == pytest.approx(rows["wall_s"].tolist(), abs=1e-5)
        if run.experiment == "S2":  # failed at step 3: steps 0, 1, 2 were logged
            assert [e.step for e in acc.Scalars("value")] == [0, 1, 2]
        else:
            assert [e.step for e in acc.Scalars("value")] == list(range(10))

        about = text(acc, "run")
        for field, value in (("run", run.id), ("experiment", run.experiment), ("status", run.status),
                             ("seed", run.seed), ("budget", "tiny"), ("settings hash", run.settings_hash),
                             ("store", f"sqlite:///{tmp_path / 'results.db'}")):
            assert f"| {field} | {value} |" in about, about
        assert about.startswith("| field | value |\n|---|---|\n| run |")
        failed = run.experiment == "S2"
        assert ("| error | RuntimeError: synthetic failure at step 3 |" in about) is failed, about
        settings = text(acc, "settings")
        assert settings.splitlines() == ["| setting | value |", "|---|---|", *(
            f"| {key} | {v if isinstance(v := run.settings[key], str) else json.dumps(v)} |"
            for key in sorted(run.settings))]
        assert "| steps | 10 |" in settings and f"| fail_at_step | {3 if failed else -1} |" in settings

    # Exporting again replaces each run's event file: still one, with the same scalars.
    first = {r.id: len(read(out / folder_name(r)).Scalars("value")) for r in runs}
    assert main(["export", "--out", str(out), "--format", "tensorboard"]) == 0
    for run in runs:
        folder = out / folder_name(run)
        assert len(list(folder.glob("events.out.tfevents.*"))) == 1
        assert len(read(folder).Scalars("value")) == first[run.id]
    store.close()


def test_folder_names_are_one_safe_path_component() -> None:
    from datetime import datetime

    from tactile_rl.store import RunStatus

    now = datetime(2026, 1, 1)
    run = RunInfo(7, "my exp/../x", "fam", "pick place:v2", 3, "paper", {}, RunStatus.DONE, 1, None, now, now, now,
                  now, None, "0.1.0", None, "abc")
    assert folder_name(run) == "7-my_exp_.._x-pick_place_v2-seed3-paper"
    assert "/" not in folder_name(run)


def test_a_missing_tensorboard_package_is_one_line_naming_the_install(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    assert main(["run", "S1", "--budget", "tiny"]) == 0
    capsys.readouterr()
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # what `import tensorboard` meets when it is not installed
    assert main(["export", "--out", str(tmp_path / "tb"), "--format", "tensorboard"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1
    assert err.startswith("error: --format tensorboard needs the tensorboard package")
    assert "pip install 'tactile-rl[tensorboard]'" in err
    assert not (tmp_path / "tb").exists()  # nothing written
    assert main(["export", "--out", str(tmp_path / "tb"), "--format", "tb"]) == 2
    assert "choose csv, parquet or tensorboard" in capsys.readouterr().err
