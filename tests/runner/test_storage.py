"""Run storage: a directory or a URI (pyarrow.fs); artifacts uploaded atomically, fetched on resume."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.runner.storage import RunStorage, StorageError, endpoint_address, is_uri
from tactile_rl.store import Store


def test_uris_and_paths_are_told_apart() -> None:
    assert is_uri("s3://bucket/prefix") and is_uri("file:///tmp/x") and is_uri("gs://b/p")
    assert not is_uri("/tmp/runs") and not is_uri("runs") and not is_uri("C:/runs")


def test_publish_uploads_whole_files_and_fetch_brings_them_to_another_scratch(tmp_path: Path) -> None:
    shared = tmp_path / "shared"
    node_a = RunStorage.of(shared.as_uri(), tmp_path / "a")
    node_b = RunStorage.of(shared.as_uri(), tmp_path / "b")
    local = node_a.local_root / "E1" / "Egg" / "seed0" / "checkpoint.pt"
    local.parent.mkdir(parents=True)
    local.write_bytes(b"x" * 3_000_000)
    published = node_a.publish(local)
    ref = published.ref
    assert ref == f"{shared.as_uri()}/E1/Egg/seed0/checkpoint.pt"
    assert published.size == 3_000_000 and published.sha256 == hashlib.sha256(b"x" * 3_000_000).hexdigest()
    assert (shared / "E1/Egg/seed0/checkpoint.pt").read_bytes() == local.read_bytes()
    assert not list(shared.rglob("*.part-*"))
    # The same name replaced with new content: a fetch always brings the latest file.
    local.write_bytes(b"y" * 10)
    node_a.publish(local)
    fetched = node_b.fetch(ref)
    assert fetched == tmp_path / "b" / "E1/Egg/seed0/checkpoint.pt" and fetched.read_bytes() == b"y" * 10


def test_a_plain_directory_is_used_in_place(tmp_path: Path) -> None:
    storage = RunStorage.of(str(tmp_path / "runs"))
    assert not storage.synced and storage.local_root == tmp_path / "runs"
    path = tmp_path / "runs" / "ckpt.json"
    path.parent.mkdir()
    path.write_text("{}")
    assert storage.publish(path).ref == str(path) and storage.fetch(str(path)) == path


def test_a_fetch_from_another_storage_is_refused(tmp_path: Path) -> None:
    storage = RunStorage.of((tmp_path / "one").as_uri(), tmp_path / "s")
    with pytest.raises(StorageError, match="not under the run storage"):
        storage.fetch((tmp_path / "two" / "x").as_uri())


def test_a_run_with_a_storage_uri_records_uris_and_another_scratch_resumes_from_them(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    from sqlalchemy import update

    from tactile_rl.store.models import Run

    shared = tmp_path / "shared"
    monkeypatch.setenv("TRL_SCRATCH", str(tmp_path / "scratch-a"))
    assert main(["--runs-dir", shared.as_uri(), "run", "S1", "--budget", "tiny"]) == 0
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    (run,) = store.list_runs()
    ref = store.last_checkpoint_ref(run.id)
    assert ref is not None and ref.startswith(shared.as_uri() + "/S1/work/")
    assert (shared / ref.removeprefix(shared.as_uri() + "/")).is_file()
    values = store.metrics_frame([run.id], keys=["value"])["value"].tolist()
    # As if the run had died after its checkpoint at step 5: queued again, on a node whose
    # scratch folder never saw it.
    with store.engine.begin() as conn:
        conn.execute(update(Run).where(Run.id == run.id).values(status="queued"))
    shutil.rmtree(tmp_path / "scratch-a")
    monkeypatch.setenv("TRL_SCRATCH", str(tmp_path / "scratch-b"))
    assert main(["--runs-dir", shared.as_uri(), "worker"]) == 0
    capsys.readouterr()
    assert store.metrics_frame([run.id], keys=["resumed_from"])["value"].tolist() == [5.0]
    assert store.metrics_frame([run.id], keys=["value"])["value"].tolist() == values
    assert (tmp_path / "scratch-b" / ref.removeprefix(shared.as_uri() + "/")).is_file()  # fetched first


def test_bad_runs_dir_and_missing_ray_are_one_line_errors(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    code = main(["--runs-dir", "nosuchfs://x/y", "run", "S1", "--budget", "tiny"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: --runs-dir nosuchfs://x/y: not a storage location") and err.count("\n") == 1
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    code = main(["run", "S1", "--budget", "tiny", "--executor", "ray"])
    err = capsys.readouterr().err
    assert code == 2 and "pip install 'tactile-rl[cluster]'" in err and err.count("\n") == 1
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    assert store.list_runs() == []  # neither queued anything


def test_the_endpoint_an_s3_location_names_is_read_from_its_query() -> None:
    assert endpoint_address("s3://b/p?endpoint_override=127.0.0.1:9000&scheme=http") == ("127.0.0.1", 9000)
    assert endpoint_address("s3://b/p?scheme=http&endpoint_override=minio.lab") == ("minio.lab", 80)
    assert endpoint_address("s3://b/p?endpoint_override=https://minio.lab:9443") == ("minio.lab", 9443)
    assert endpoint_address("s3://b/p?endpoint_override=minio.lab") == ("minio.lab", 443)
    assert endpoint_address("s3://b/p") is None  # AWS's own endpoint: nothing of ours to probe
    assert endpoint_address("s3://b/p?region=eu-west-1") is None
    assert endpoint_address("gs://b/p?endpoint_override=x:1") is None
    assert endpoint_address("s3://b/p?endpoint_override=x:notaport") is None  # pyarrow reports it


def test_a_folder_artifact_is_uploaded_with_its_manifest_last_and_fetched_verified(tmp_path: Path) -> None:
    from tactile_rl.runner.storage import FOLDER_MANIFEST, ArtifactMismatch

    shared = tmp_path / "shared"
    node_a = RunStorage.of(shared.as_uri(), tmp_path / "a")
    node_b = RunStorage.of(shared.as_uri(), tmp_path / "b")
    folder = node_a.local_root / "E1" / "Egg" / "seed0" / "figures"
    (folder / "sub").mkdir(parents=True)
    (folder / "a.txt").write_text("alpha")
    (folder / "sub" / "b.bin").write_bytes(b"\x00" * 1000)
    published = node_a.publish(folder)
    remote = shared / "E1/Egg/seed0/figures"
    assert len((remote / FOLDER_MANIFEST).read_bytes()) == published.size
    fetched = node_b.fetch(published.ref, published.size, published.sha256)
    assert (fetched / "a.txt").read_text() == "alpha" and (fetched / "sub" / "b.bin").stat().st_size == 1000
    (remote / "a.txt").write_text("tampered")
    with pytest.raises(ArtifactMismatch, match="does not match the sha256"):
        node_b.fetch(published.ref, published.size, published.sha256)
    (remote / FOLDER_MANIFEST).unlink()  # an upload cut off before its manifest
    with pytest.raises(ArtifactMismatch, match="incomplete folder"):
        node_b.fetch(published.ref, published.size, published.sha256)
