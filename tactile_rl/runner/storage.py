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

import os
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pyarrow.fs as pafs

SCRATCH_ENV = "TRL_SCRATCH"


class StorageError(ValueError):
    """The run storage location cannot be used."""


def is_uri(location: str) -> bool:
    """``s3://…``, ``file:///…``: a URI (the filesystem layer); anything else is a plain path."""
    scheme, sep, _ = location.partition("://")
    return bool(sep) and scheme.isalnum() and len(scheme) > 1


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
    def local_root(self) -> Path:
        """Parent of the run folders on this node."""
        return self.scratch if self.synced else Path(self.location)

    def _fs(self) -> tuple[pafs.FileSystem, str]:
        import pyarrow.fs as pafs

        try:
            fs, root = pafs.FileSystem.from_uri(self.location)
        except (ValueError, OSError) as exc:  # pyarrow: unknown scheme, unreachable bucket …
            raise StorageError(
                f"--runs-dir {self.location}: not a storage location pyarrow can open ({exc}); "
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
                raise StorageError(f"--runs-dir {self.location}: {probe} is not a writable directory; choose another")
            return
        import pyarrow.fs as pafs

        fs, root = self._fs()
        try:
            fs.create_dir(root, recursive=True)
            info = fs.get_file_info(root)
        except OSError as exc:
            raise StorageError(f"--runs-dir {self.location}: cannot create it ({exc})") from None
        if info.type != pafs.FileType.Directory:
            raise StorageError(f"--runs-dir {self.location}: exists and is not a directory")

    # -------------------------------------------------------------- artifacts
    def publish(self, path: Path) -> str:
        """Make an artifact under ``local_root`` reachable from every node; returns what the
        store records (the local path, or its URI after an atomic upload)."""
        path = Path(path).resolve()
        if not self.synced:
            return str(path)
        try:
            relative = path.relative_to(self.local_root.resolve())
        except ValueError:
            return str(path)  # outside the run folders (a user's file): recorded as it is
        fs, root = self._fs()
        dest = f"{root}/{relative.as_posix()}"
        fs.create_dir(dest.rsplit("/", 1)[0], recursive=True)
        partial = f"{dest}.part-{uuid.uuid4().hex[:8]}"
        with path.open("rb") as src, fs.open_output_stream(partial) as out:
            while chunk := src.read(1 << 20):
                out.write(chunk)
        fs.move(partial, dest)
        return f"{self.location.rstrip('/')}/{relative.as_posix()}"

    def fetch(self, ref: str) -> Path:
        """A local copy of a recorded artifact: a local path is returned as it is; a URI is
        downloaded to the same place under this node's scratch folder (always: a file
        may be replaced under the same name)."""
        if not is_uri(ref):
            return Path(ref)
        prefix = self.location.rstrip("/") + "/"
        if not ref.startswith(prefix):
            raise StorageError(f"artifact {ref} is not under the run storage {self.location}; "
                               "resume with the --runs-dir the run was started with")
        relative = ref[len(prefix):]
        local = self.scratch / relative
        fs, root = self._fs()
        remote = f"{root}/{relative}"
        local.parent.mkdir(parents=True, exist_ok=True)
        partial = local.with_name(local.name + f".part-{uuid.uuid4().hex[:8]}")
        with fs.open_input_stream(remote) as src, partial.open("wb") as out:
            while chunk := src.read(1 << 20):
                out.write(chunk)
        partial.replace(local)
        return local
