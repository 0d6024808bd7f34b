"""Checkpoints that are damaged, carry a pickle payload, or cannot be written: a real tactile
run (E1 on Egg at `tiny`, two epochs, a checkpoint file after each) through the CLI.

Each fault is made by hand between two commands, then the next command is checked: the
run finishes, every metric row is stored once, and what the user sees says what happened.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import subprocess
import zipfile
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sqlalchemy import delete, insert, update

from tactile_rl.cli import main
from tactile_rl.families.checkpoint import CheckpointError, file_digest, read_checkpoint
from tactile_rl.store import RunStatus, Store
from tactile_rl.store.models import Artifact, Run

RUN = ["run", "E1", "--task", "Egg", "--budget", "tiny", "--seeds", "1"]


class _Payload:
    """Unpickling this creates ``marker``: what an attacker who can write run storage would plant."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, ...]]:
        return (os.system, (f"touch {self.marker}",))


def _rows(store: Store, run_id: int) -> pd.DataFrame:
    """The run's metric rows that do not depend on the clock, in a stable order."""
    frame = store.metrics_frame([run_id])
    frame = frame[~frame["key"].str.startswith("time/")]
    return frame[["step", "key", "value"]].sort_values(["step", "key"]).reset_index(drop=True)


@pytest.fixture
def finished(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
             ) -> tuple[Store, int, pd.DataFrame, list[Path]]:
    """A finished E1 tiny run: its store, id, metric rows and its two checkpoint files."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TRL_DB", f"sqlite:///{tmp_path / 'results.db'}")
    assert main(RUN) == 0
    capsys.readouterr()
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    (run,) = store.list_runs()
    files = [Path(ref.path) for ref in reversed(store.checkpoints(run.id))]
    assert [p.name for p in files] == ["checkpoint-00000001.ckpt", "checkpoint-00000002.ckpt"]
    return store, run.id, _rows(store, run.id), files


def _interrupted(store: Store, run_id: int) -> None:
    """As if the run's worker had died after its last checkpoint: queued again."""
    with store.engine.begin() as conn:
        conn.execute(update(Run).where(Run.id == run_id).values(status=RunStatus.QUEUED.value))


def test_a_truncated_checkpoint_falls_back_to_the_previous_one(
        finished: tuple[Store, int, pd.DataFrame, list[Path]], capsys: pytest.CaptureFixture[str]) -> None:
    store, run_id, rows, (first, last) = finished
    with last.open("r+b") as f:  # the fault: the latest checkpoint cut short
        f.truncate(last.stat().st_size // 2)
    _interrupted(store, run_id)
    assert main(["worker"]) == 0
    out = capsys.readouterr().out
    assert "resumed from the previous verified checkpoint" in " ".join(out.split())
    run = store.get_run(run_id)
    assert run.status == RunStatus.DONE
    assert "truncated or replaced" in (run.warning or "")
    # Epoch 1 was trained again from checkpoint 1: the same rows as before, each once.
    pd.testing.assert_frame_equal(_rows(store, run_id), rows)
    assert read_checkpoint(last, tensors=False).meta["epochs_done"] == 2  # rewritten whole
    assert main(["show", str(run_id)]) == 0
    shown = " ".join(capsys.readouterr().out.split())
    assert "warning: checkpoint" in shown and "resumed from the previous verified checkpoint" in shown


def test_with_no_verified_checkpoint_left_the_run_restarts_and_says_so(
        finished: tuple[Store, int, pd.DataFrame, list[Path]], capsys: pytest.CaptureFixture[str]) -> None:
    store, run_id, rows, (first, last) = finished
    last.write_bytes(b"not a checkpoint")
    first.unlink()
    _interrupted(store, run_id)
    assert main(["worker"]) == 0
    capsys.readouterr()
    run = store.get_run(run_id)
    assert run.status == RunStatus.DONE and "restarted from its beginning" in (run.warning or "")
    pd.testing.assert_frame_equal(_rows(store, run_id), rows)


def test_a_checkpoint_carrying_a_pickle_payload_is_refused_and_never_runs(
        finished: tuple[Store, int, pd.DataFrame, list[Path]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    import torch as th

    store, run_id, rows, (first, last) = finished
    marker = tmp_path / "owned"
    # A checkpoint file of the right layout whose torch state and arrays are pickles, with a
    # manifest that matches them, so only the loader stands between the payload and a run.
    buffer = io.BytesIO()
    th.save({"params": _Payload(marker)}, buffer)
    with zipfile.ZipFile(last) as zf:
        manifest = json.loads(zf.read("manifest.json"))
    evil = tmp_path / "evil.ckpt"
    npy = io.BytesIO()
    np.save(npy, np.array([_Payload(marker)], dtype=object), allow_pickle=True)
    for member, data, why in (("tensors.pt", buffer.getvalue(), "refused its torch state"),
                              ("arrays/replay/obs.npy", npy.getvalue(), "allow_pickle=False")):
        with zipfile.ZipFile(last) as zf:
            others = {n: zf.read(n) for n in zf.namelist() if n not in ("manifest.json", member)}
        members = {**manifest["members"], member: {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}}
        with zipfile.ZipFile(evil, "w") as zf:
            for name, content in {**others, member: data}.items():
                zf.writestr(name, content)
            zf.writestr("manifest.json", json.dumps({**manifest, "members": members}))
        with pytest.raises(CheckpointError) as refused:
            read_checkpoint(evil)
        message = str(refused.value)
        assert "\n" not in message and str(evil) in message and why in message, message
        assert not marker.exists()
    # Planted in run storage under the recorded name: its sha256 is not what was recorded,
    # so the resume falls back to checkpoint 1 and never opens it.
    shutil.copyfile(evil, last)
    _interrupted(store, run_id)
    assert main(["worker"]) == 0
    capsys.readouterr()
    assert not marker.exists()
    assert store.get_run(run_id).status == RunStatus.DONE
    pd.testing.assert_frame_equal(_rows(store, run_id), rows)


def test_an_old_folder_checkpoint_is_refused_with_how_to_convert(
        finished: tuple[Store, int, pd.DataFrame, list[Path]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    import torch as th

    store, run_id, _, (first, last) = finished
    marker = tmp_path / "owned"
    legacy = last.parent / "checkpoint-00000003"  # what trl before checkpoint files wrote
    legacy.mkdir()
    th.save({"format": 2, "params": _Payload(marker)}, legacy / "state.pt")
    with store.engine.begin() as conn:  # recorded as trl before schema 3 did: no size, no sha256
        conn.execute(insert(Artifact).values(run_id=run_id, kind="checkpoint", path=str(legacy),
                                             created_at=datetime(2026, 1, 1), metric_mark=0))
    _interrupted(store, run_id)
    assert main(["worker"]) == 1
    capsys.readouterr()
    failed = store.get_run(run_id)
    assert failed.status == RunStatus.FAILED and "trl checkpoint convert" in (failed.error or "")
    assert "\n" not in (failed.error or "") and not marker.exists()


def test_a_full_disk_leaves_no_partial_checkpoint_and_the_run_resumes_once_space_is_free(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    # Room for the first checkpoint (~0.2 MB), not for the second beside it.
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(runs)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({mounted.stderr.strip()}); needs root")
    try:
        monkeypatch.chdir(tmp_path)
        db = f"sqlite:///{tmp_path / 'results.db'}"
        monkeypatch.setenv("TRL_DB", db)
        monkeypatch.setenv("TRL_RUNS", str(runs))
        assert main(RUN) == 1
        out = " ".join(capsys.readouterr().out.split())
        assert "No space left on device" in out or "failed" in out
        store = Store.open(db)
        (run,) = store.list_runs()
        assert run.status == RunStatus.FAILED
        assert "No space left on device" in (run.error or "") and "checkpoint-00000002.ckpt" in (run.error or "")
        left = sorted(p.name for p in runs.rglob("checkpoint-*"))
        assert left == ["checkpoint-00000001.ckpt"]  # no partial .tmp filling the disk
        (ref,) = store.checkpoints(run.id)
        assert file_digest(Path(ref.path)) == (ref.size, ref.sha256)
        subprocess.run(["mount", "-o", "remount,size=8m", str(runs)], check=True)
        assert main(RUN) == 0  # the same command: resumes from checkpoint 1
        capsys.readouterr()
        done = store.get_run(run.id)
        assert done.status == RunStatus.DONE and done.warning is None
        steps = _rows(store, run.id).query("key == 'test/success_rate'")["step"].tolist()
        assert steps == [0, 1]  # each epoch once
    finally:
        subprocess.run(["umount", "-l", str(runs)], check=False)


def _as_old_folder(ckpt_file: Path, folder: Path) -> None:
    """Write ``ckpt_file``'s state in the layout trl 0.1 used: ``state.pt`` and a pickled buffer."""
    import pickle

    import torch as th

    from tactile_rl.families.tactile.her import EpisodeReplayBuffer

    ckpt = read_checkpoint(ckpt_file)
    meta = ckpt.meta
    version, internal, gauss = meta["rng"]["python"]
    n = meta["rng"]["numpy"]
    folder.mkdir()
    th.save({"format": 2, "epochs_done": meta["epochs_done"], "num_timesteps": meta["num_timesteps"],
             "n_updates": meta["n_updates"], "episode_num": meta["episode_num"], "norm_rows": meta["norm_rows"],
             "params": ckpt.tensors["params"], "extra": meta["extra"],
             "rng": {"python": (version, tuple(internal), gauss),
                     "numpy": (n["name"], ckpt.arrays["rng/numpy_keys"], n["pos"], n["has_gauss"], n["cached"]),
                     "torch": ckpt.tensors["rng/torch"], "explore": meta["explore_rng"]}}, folder / "state.pt")
    buffer = object.__new__(EpisodeReplayBuffer)  # as 0.1 pickled it: its attributes, rows written only
    buffer.__dict__.update({**meta["replay"], "env": None,
                            **{k[len("replay/"):]: v for k, v in ckpt.arrays.items() if k.startswith("replay/")}})
    with open(folder / "replay_buffer.pkl", "wb") as f:
        pickle.dump(buffer, f)


def test_trl_checkpoint_convert_makes_an_old_checkpoint_resumable(
        finished: tuple[Store, int, pd.DataFrame, list[Path]], capsys: pytest.CaptureFixture[str]) -> None:
    store, run_id, rows, (first, last) = finished
    ref_first = store.checkpoints(run_id)[-1]
    old = first.with_name("checkpoint-00000001")
    _as_old_folder(first, old)
    first.unlink()
    last.unlink()
    with store.engine.begin() as conn:  # what trl 0.1 recorded: the folder, no digest
        conn.execute(delete(Artifact).where(Artifact.run_id == run_id))
        conn.execute(insert(Artifact).values(run_id=run_id, kind="checkpoint", path=str(old),
                                             created_at=datetime(2026, 1, 1), metric_mark=ref_first.metric_mark))
    _interrupted(store, run_id)
    assert main(["worker"]) == 1  # refused, with how to convert
    capsys.readouterr()
    assert "trl checkpoint convert" in (store.get_run(run_id).error or "")
    assert main(["checkpoint", "convert", str(run_id)]) == 0
    assert "checkpoint-00000001 → checkpoint-00000001.ckpt" in capsys.readouterr().out
    assert not old.exists() and first.is_file()
    (ref,) = store.checkpoints(run_id)
    assert (ref.path, ref.metric_mark) == (str(first), ref_first.metric_mark) and ref.sha256 is not None
    assert main(RUN) == 0  # the same command resumes it from the converted checkpoint
    capsys.readouterr()
    assert store.get_run(run_id).status == RunStatus.DONE
    pd.testing.assert_frame_equal(_rows(store, run_id), rows)
    assert main(["checkpoint", "convert", "--all"]) == 0
    assert "nothing to convert" in capsys.readouterr().out
