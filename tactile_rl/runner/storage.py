"""Run storage: where run folders live so that whichever node resumes a run finds its checkpoint.

``--runs-dir`` / ``TRL_RUNS`` is either

- a local or shared directory (``runs/``, ``/nfs/trl-runs``): runs write into it directly,
  and a shared mount is already visible to every node; or
- a URI that pyarrow's filesystem layer understands (``file:///…``, ``s3://bucket/prefix``,
  ``gs://…``, ``hdfs://…``): runs write into a local scratch folder on their node
  (``TRL_SCRATCH``, default ``<tmp>/trl-scratch``), every artifact they record is
  uploaded under the URI atomically (written beside its final name, then moved, so a
  reader sees the whole file or none), and the store records the URI. A resumed attempt
  on another node downloads its checkpoint into its own scratch folder first.

This is the scheme Ray Tune uses for ``storage_path``: local writes, synced artifacts.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import socket
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import parse_qs, urlsplit

from tactile_rl.errors import TrlError
from tactile_rl.families.checkpoint import file_digest, newest_first

if TYPE_CHECKING:
    import pyarrow.fs as pafs

SCRATCH_ENV = "TRL_SCRATCH"
ENDPOINT_TIMEOUT_S = 5.0
"""How long :meth:`RunStorage.check` waits for an S3 ``endpoint_override`` to accept a TCP
connection before it reports the endpoint unreachable."""


class StorageError(TrlError, ValueError):
    """The run storage location cannot be used."""


def display_location(location: str) -> str:
    """The location with any password in it (``s3://KEY:SECRET@bucket/…``, ``?secret_key=…``)
    replaced by ``***``: for messages and records."""
    import re

    if not is_uri(location):
        return location
    scheme, _, rest = location.partition("://")
    authority, slash, path = rest.partition("/")
    if "@" in authority:
        user = authority.rsplit("@", 1)[0].split(":", 1)[0]
        authority = f"{user}:***@{authority.rsplit('@', 1)[1]}"
    out = f"{scheme}://{authority}{slash}{path}"
    return re.sub(r"((?:secret_key|session_token|password|token)=)[^&]*", r"\1***", out, flags=re.I)


def is_uri(location: str) -> bool:
    """``s3://…``, ``file:///…``: a URI (the filesystem layer); anything else is a plain path."""
    scheme, sep, _ = location.partition("://")
    return bool(sep) and scheme.isalnum() and len(scheme) > 1


def endpoint_address(location: str) -> tuple[str, int] | None:
    """The host and port that an ``s3://…?endpoint_override=HOST:PORT`` location sends its
    requests to (port 80 with ``scheme=http``, else 443 when the override names none), or
    None where the location names no endpoint of its own (AWS's, or another filesystem)."""
    if not location.startswith("s3://") or "?" not in location:
        return None
    query = parse_qs(location.split("?", 1)[1])
    endpoint = query.get("endpoint_override", [""])[0]
    if not endpoint:
        return None
    scheme = query.get("scheme", ["https"])[0]
    parts = urlsplit(endpoint if "://" in endpoint else f"//{endpoint}")
    try:
        port = parts.port
    except ValueError:
        return None  # not a port number: pyarrow reports the location itself
    if not parts.hostname:
        return None
    return parts.hostname, port or (80 if scheme == "http" else 443)


def runs_root(runs_dir: str | None, db_url: str) -> str:
    """Where run folders go: ``runs_dir`` (``--runs-dir`` / ``TRL_RUNS``: a directory, made
    absolute, or a storage URI as given), else ``runs/`` beside a SQLite store, else ``runs/``
    in the working directory."""
    if runs_dir:
        return runs_dir if is_uri(runs_dir) else str(Path(runs_dir).resolve())
    from tactile_rl.store import sqlite_file

    path = sqlite_file(db_url)
    if path is not None:
        return str(path.resolve().parent / "runs")
    return str(Path("runs").resolve())


def default_scratch() -> Path:
    """This node's scratch folder for runs whose storage is a URI."""
    env = os.environ.get(SCRATCH_ENV)
    if env:
        return Path(env).expanduser().resolve()
    return Path(tempfile.gettempdir()) / f"trl-scratch-{os.getuid()}"


@dataclass(frozen=True)
class RunStorage:
    """One run-storage location (a directory or a URI) and this node's scratch folder."""

    location: str
    """What the user gave: a directory or a URI."""
    scratch: Path
    """Local folder the runs write into when ``location`` is a URI."""

    @classmethod
    def of(cls, location: str, scratch: str | Path | None = None) -> RunStorage:
        return cls(location, Path(scratch) if scratch else default_scratch())

    @property
    def synced(self) -> bool:
        """True when runs write to scratch and artifacts are uploaded to ``location``."""
        return is_uri(self.location)

    @property
    def shown(self) -> str:
        """The location for messages: any secret in it masked."""
        return display_location(self.location)

    @property
    def base(self) -> str:
        """What recorded artifact URIs start with: the location without its query (endpoint,
        options) and without credentials, so a store names no secret and no host setting."""
        scheme, _, rest = self.location.split("?", 1)[0].partition("://")
        authority, slash, path = rest.partition("/")
        return f"{scheme}://{authority.rsplit('@', 1)[-1]}{slash}{path}".rstrip("/")

    @property
    def local_root(self) -> Path:
        """Parent of the run folders on this node."""
        return self.scratch if self.synced else Path(self.location)

    def _fs(self) -> tuple[pafs.FileSystem, str]:
        import pyarrow.fs as pafs

        try:
            fs, root = pafs.FileSystem.from_uri(self.location)
        except (ValueError, OSError) as exc:  # pyarrow: unknown scheme, unreachable bucket …
            raise StorageError(
                f"--runs-dir {self.shown}: not a storage location pyarrow can open ({exc}); "
                "use a directory, file:///abs/path, s3://bucket/prefix, gs://… or hdfs://…"
            ) from None
        return fs, root.rstrip("/")

    def check(self) -> None:
        """Fail early (before anything is queued) when the location cannot be used."""
        if not self.synced:
            path = Path(self.location)
            probe = path
            while not probe.exists() and probe != probe.parent:
                probe = probe.parent
            if not probe.is_dir() or not os.access(probe, os.W_OK):
                raise StorageError(f"--runs-dir {self.shown}: {probe} is not a writable directory; choose another")
            return
        import pyarrow.fs as pafs

        self._check_endpoint()
        fs, root = self._fs()
        marker = f"{root}/.trl-write-probe-{uuid.uuid4().hex[:8]}"
        try:
            fs.create_dir(root, recursive=True)
            info = fs.get_file_info(root)
            if info.type not in (pafs.FileType.Directory, pafs.FileType.NotFound):
                raise StorageError(f"--runs-dir {self.shown}: exists and is not a directory")
            # A bucket that lists but refuses writes fails here, not at a run's first checkpoint.
            with fs.open_output_stream(marker) as out:
                out.write(b"trl")
            fs.delete_file(marker)
        except OSError as exc:
            reason = " ".join(str(exc).split())
            raise StorageError(f"--runs-dir {self.shown}: cannot write there ({reason[:300]}); check the "
                               "bucket or folder exists, the endpoint is reachable and the credentials "
                               "may write") from None

    def _check_endpoint(self) -> None:
        """Refuse an S3 ``endpoint_override`` that accepts no connection, at once: pyarrow's
        S3 client retries a refused endpoint with back-off for about 13 s before it fails."""
        address = endpoint_address(self.location)
        if address is None:
            return
        host, port = address
        try:
            socket.create_connection((host, port), timeout=ENDPOINT_TIMEOUT_S).close()
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            if isinstance(exc, TimeoutError):
                reason = f"no answer in {ENDPOINT_TIMEOUT_S:g} s"
            raise StorageError(f"--runs-dir {self.shown}: cannot reach the endpoint {host}:{port} ({reason}); "
                               "start the S3 server there or correct endpoint_override") from None

    # -------------------------------------------------------------- artifacts
    def publish(self, path: Path) -> Published:
        """Make an artifact under ``local_root`` reachable from every node; returns what the
        store records: the local path, or its URI after an atomic upload, with the size and
        sha256 of what was written (a folder: of its manifest).

        A file is uploaded beside its final name and moved there, so a reader sees the whole
        file or none. A folder's files are uploaded first and its manifest
        (``.trl-manifest.json``: every file's size and sha256) last: a folder without a
        manifest is incomplete, and :meth:`fetch` refuses it.
        """
        path = Path(path).resolve()
        if path.is_dir():
            manifest = _folder_manifest(path)
            digest = (len(manifest), hashlib.sha256(manifest).hexdigest())
        else:
            digest = file_digest(path)
        if not self.synced:
            return Published(str(path), *digest)
        try:
            relative = path.relative_to(self.local_root.resolve())
        except ValueError:
            return Published(str(path), *digest)  # outside the run folders (a user's file): as it is
        fs, root = self._fs()
        dest = f"{root}/{relative.as_posix()}"
        try:
            if path.is_dir():
                for file in sorted(p for p in path.rglob("*") if p.is_file()):
                    self._upload(fs, file, f"{dest}/{file.relative_to(path).as_posix()}")
                self._upload(fs, manifest, f"{dest}/{FOLDER_MANIFEST}")
            else:
                self._upload(fs, path, dest)
        except OSError as exc:
            raise StorageError(f"cannot upload {path.name} to {self.shown} ({exc})") from exc
        return Published(f"{self.base}/{relative.as_posix()}", *digest)

    def _upload(self, fs: pafs.FileSystem, source: Path | bytes, dest: str) -> None:
        """Write a file's (or these bytes') content beside ``dest`` and move it there: a reader
        sees all of it or nothing; a failed upload removes its partial object."""
        fs.create_dir(dest.rsplit("/", 1)[0], recursive=True)
        partial = f"{dest}.part-{uuid.uuid4().hex[:8]}"
        try:
            with (io.BytesIO(source) if isinstance(source, bytes) else source.open("rb")) as src, \
                    fs.open_output_stream(partial) as out:
                while chunk := src.read(1 << 20):
                    out.write(chunk)
            fs.move(partial, dest)
        except BaseException:
            with contextlib.suppress(OSError):
                fs.delete_file(partial)
            raise

    def fetch(self, ref: str, size: int | None = None, sha256: str | None = None) -> Path:
        """A local copy of a recorded artifact, checked against the ``size`` and ``sha256``
        recorded with it (when given): a local path is checked where it is; a URI is
        downloaded to the same place under this node's scratch folder (always: a file may
        be replaced under the same name). :class:`ArtifactMismatch` when it is missing,
        incomplete or not what was written."""
        if not is_uri(ref):
            local = Path(ref)
            if not local.exists():
                raise ArtifactMismatch(f"{ref} is missing")
            _verify(local, size, sha256, ref)
            return local
        prefix = self.base + "/"
        if not ref.startswith(prefix):
            raise StorageError(f"artifact {ref} is not under the run storage {self.base}; "
                               "resume with the --runs-dir the run was started with")
        relative = ref[len(prefix):]
        local = self.scratch / relative
        fs, root = self._fs()
        remote = f"{root}/{relative}"
        import pyarrow.fs as pafs

        try:
            kind = fs.get_file_info(remote).type
            if kind == pafs.FileType.NotFound:
                raise ArtifactMismatch(f"{ref} is missing")
            if kind == pafs.FileType.Directory:
                self._fetch_folder(fs, remote, local, ref)
            else:
                self._download(fs, remote, local)
        except ArtifactMismatch:
            raise
        except OSError as exc:
            raise ArtifactMismatch(f"{ref} cannot be read ({exc})") from exc
        _verify(local, size, sha256, ref)
        return local

    def _download(self, fs: pafs.FileSystem, remote: str, local: Path) -> None:
        local.parent.mkdir(parents=True, exist_ok=True)
        partial = local.with_name(local.name + f".part-{uuid.uuid4().hex[:8]}")
        try:
            with fs.open_input_stream(remote) as src, partial.open("wb") as out:
                while chunk := src.read(1 << 20):
                    out.write(chunk)
            partial.replace(local)
        finally:
            partial.unlink(missing_ok=True)

    def _fetch_folder(self, fs: pafs.FileSystem, remote: str, local: Path, ref: str) -> None:
        try:
            with fs.open_input_stream(f"{remote}/{FOLDER_MANIFEST}") as src:
                manifest = json.loads(src.read())
        except (OSError, ValueError):
            raise ArtifactMismatch(f"{ref} is an incomplete folder (no {FOLDER_MANIFEST})") from None
        if local.is_dir():
            shutil.rmtree(local)
        local.mkdir(parents=True)
        for name in manifest["files"]:
            if name.startswith("/") or ".." in Path(name).parts:
                raise ArtifactMismatch(f"{ref}: its manifest names {name!r} outside the folder")
            self._download(fs, f"{remote}/{name}", local / name)

    def prune(self, kept: str, keep: int = 2) -> None:
        """In run storage, remove all but the ``keep`` newest checkpoint files beside the
        recorded ``kept`` (this node's copies are pruned by ``checkpoint.prune_checkpoints``)."""
        if not self.synced or not is_uri(kept):
            return
        import pyarrow.fs as pafs

        prefix = self.base + "/"
        if not kept.startswith(prefix):
            return
        fs, root = self._fs()
        parent = f"{root}/{kept[len(prefix):]}".rsplit("/", 1)[0]
        try:
            infos = fs.get_file_info(pafs.FileSelector(parent))
        except OSError:
            return  # pruning is housekeeping: the next checkpoint tries again
        names = [Path(i.path).name for i in infos if i.type == pafs.FileType.File]
        survivors = {Path(kept).name, *(p.name for p in newest_first([Path(n) for n in names])[:max(keep, 1)])}
        for name in names:
            if name.startswith("checkpoint-") and name not in survivors:
                with contextlib.suppress(OSError):
                    fs.delete_file(f"{parent}/{name}")


FOLDER_MANIFEST = ".trl-manifest.json"
"""The last file a folder artifact's upload writes: its files' sizes and sha256."""


class ArtifactMismatch(StorageError):
    """A recorded artifact is missing, incomplete, or not what was written."""


@dataclass(frozen=True)
class Published:
    """What the store records of a published artifact."""

    ref: str
    size: int
    sha256: str


def _folder_manifest(folder: Path) -> bytes:
    files = {}
    for file in sorted(p for p in folder.rglob("*") if p.is_file() and p.name != FOLDER_MANIFEST):
        size, sha = file_digest(file)
        files[file.relative_to(folder).as_posix()] = {"size": size, "sha256": sha}
    return json.dumps({"files": files}, sort_keys=True).encode()


def _verify(local: Path, size: int | None, sha256: str | None, ref: str) -> None:
    if sha256 is None:
        return  # recorded before artifacts carried digests: trusted as before
    if local.is_dir():
        data = _folder_manifest(local)
        got = (len(data), hashlib.sha256(data).hexdigest())
    else:
        got = file_digest(local)
    if size is not None and got[0] != size:
        raise ArtifactMismatch(f"{ref} has {got[0]} bytes, {size} were written (truncated or replaced)")
    if got[1] != sha256:
        raise ArtifactMismatch(f"{ref} does not match the sha256 recorded when it was written (damaged or replaced)")
