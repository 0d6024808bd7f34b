"""Run storage as a URI for every built-in family, at `tiny`: a `file:///…` folder and a real
S3 endpoint (moto_server on loopback). Checkpoints and artifacts are uploaded whole, at most
two checkpoints stay under the URI, and a run cut off after a checkpoint (tactile: its
first) resumes on a "fresh node" (its scratch folder deleted) from the checkpoint it
downloads, storing every metric row once."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pyarrow.fs as pafs
import pytest
from sqlalchemy import delete, update

from tactile_rl.cli import main
from tactile_rl.store import RunStatus, Store
from tactile_rl.store.models import Artifact, Metric, Run
from tests.s3 import MotoServer

# (experiment, task): each family's shortest run that checkpoints (contour: a learner, which needs
# the classifier run that checkpoints).
FAMILIES = {"contour": ("Q", "bag"), "tactile": ("E1", "Egg"), "curricula": ("developed", "chain")}


@pytest.fixture(params=["file", "s3"])
def storage_uri(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "file":
        return (tmp_path / "shared").as_uri()
    return str(request.getfixturevalue("s3_uri"))


def _listing(uri: str) -> dict[str, int]:
    """Every file under the URI (path relative to it → bytes)."""
    fs, root = pafs.FileSystem.from_uri(uri)
    root = root.rstrip("/")
    infos = fs.get_file_info(pafs.FileSelector(root, recursive=True))
    return {i.path[len(root) + 1:]: i.size for i in infos if i.type == pafs.FileType.File}


def _rows(store: Store, run_id: int) -> pd.DataFrame:
    frame = store.metrics_frame([run_id])
    frame = frame[~frame["key"].str.contains("time/|train_s|train_cpu_s|fps|eval_s", regex=True)]
    return frame[["step", "key", "value"]].sort_values(["step", "key"]).reset_index(drop=True)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_runs_through_a_storage_uri_and_resumes_on_a_fresh_node(
        family: str, storage_uri: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    experiment, task = FAMILIES[family]
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    monkeypatch.setenv("TRL_DB", db)
    monkeypatch.setenv("TRL_RUNS", storage_uri)
    monkeypatch.setenv("TRL_SCRATCH", str(tmp_path / "node-a"))
    command = ["run", experiment, "--task", task, "--budget", "tiny", "--seeds", "1"]
    assert main(command) == 0, capsys.readouterr()
    capsys.readouterr()
    store = Store.open(db)
    runs = {r.experiment: r for r in store.list_runs()}
    run = runs[experiment]
    assert all(r.status == RunStatus.DONE for r in runs.values())
    assert len(runs) == (2 if family == "contour" else 1)  # contour's Q needs its seed's classifier run
    arts = store.artifacts_frame([r.id for r in runs.values()])  # contour: the classifier run's
    prefix = storage_uri.split("?")[0].rstrip("/")
    assert len(arts) and all(p.startswith(prefix + "/") or p.startswith(storage_uri) for p in arts["path"])
    listed = _listing(storage_uri)
    assert not [p for p in listed if ".part-" in p]  # nothing half-uploaded left behind
    checkpoints = store.checkpoints(run.id)
    for ref in checkpoints:  # every recorded file under the URI is whole: its recorded size
        relative = ref.path.split("?")[0][len(prefix) + 1:]
        if relative in listed:
            assert listed[relative] == ref.size
    if family == "contour":
        # The classifier run's checkpoint went up whole; the Q run, redone on a fresh node,
        # is handed it from the URI (what it needs) and logs every row as before.
        (ref,) = store.checkpoints(runs["classifier"].id)
        assert listed[ref.path.split("?")[0][len(prefix) + 1:]] == ref.size
        rows = _rows(store, run.id)
        with store.engine.begin() as conn:
            conn.execute(delete(Metric).where(Metric.run_id == run.id))
            conn.execute(update(Run).where(Run.id == run.id).values(status=RunStatus.QUEUED.value))
        shutil.rmtree(tmp_path / "node-a")
        monkeypatch.setenv("TRL_SCRATCH", str(tmp_path / "node-b"))
        assert main(["worker"]) == 0, capsys.readouterr()
        assert store.get_run(run.id).status == RunStatus.DONE
        pd.testing.assert_frame_equal(_rows(store, run.id), rows)
        assert list((tmp_path / "node-b").rglob("classifier/**/checkpoint-*.ckpt"))
        return
    on_uri = sorted(p for p in listed if "/checkpoint-" in p)
    assert len(on_uri) == 2 and len(checkpoints) >= 2  # older ones pruned under the URI too
    rows = _rows(store, run.id)

    # Cut off after the older of the two checkpoints kept (tactile: its first; curricula: the
    # one before the last phase): the newer checkpoint's record and the rows after the
    # older one's mark are gone (as if its worker died between uploading the newer file and
    # recording it), and its node with it.
    first = checkpoints[1]
    with store.engine.begin() as conn:
        conn.execute(delete(Artifact).where(Artifact.run_id == run.id, Artifact.id > first.id))
        conn.execute(delete(Metric).where(Metric.run_id == run.id, Metric.id > (first.metric_mark or 0)))
        conn.execute(update(Run).where(Run.id == run.id).values(status=RunStatus.QUEUED.value))
    assert any(first.path.endswith(p) for p in on_uri)  # the fallback is kept
    shutil.rmtree(tmp_path / "node-a")
    monkeypatch.setenv("TRL_SCRATCH", str(tmp_path / "node-b"))
    assert main(["worker"]) == 0, capsys.readouterr()
    capsys.readouterr()
    resumed = store.get_run(run.id)
    assert resumed.status == RunStatus.DONE and resumed.warning is None
    pd.testing.assert_frame_equal(_rows(store, run.id), rows)  # every row once, as before
    fetched = list((tmp_path / "node-b").rglob("checkpoint-*.ckpt"))
    assert fetched, "the fresh node downloaded the checkpoint it resumed from"


def test_a_storage_uri_that_cannot_be_written_is_one_line_before_anything_is_queued(
        moto_server: MotoServer, s3_uri: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    closed = MotoServer.free_port()  # nothing listens there
    for uri, fault, cause in (
            (moto_server.uri("no-such-bucket"), "cannot write there", "no-such-bucket"),
            # refused at once by a TCP probe (pyarrow's own client retries for ~13 s)
            (f"s3://trl-runs/study?endpoint_override=127.0.0.1:{closed}&scheme=http",
             f"cannot reach the endpoint 127.0.0.1:{closed}", "connection refused")):
        code = main(["--db", db, "--runs-dir", uri, "run", "Q", "--budget", "tiny", "--seeds", "1"])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith(f"error: --runs-dir {uri}: {fault}") and err.count("\n") == 1
        assert cause in err.lower()
    assert Store.open(db).list_runs() == []  # nothing was queued, let alone claimed
