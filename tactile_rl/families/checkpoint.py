"""The checkpoint file: one file per checkpoint, a manifest of its parts, no pickle inside.

A checkpoint is a single uncompressed zip file (``checkpoint-<index>.ckpt``) with:

- ``manifest.json`` — the format name, the family's JSON metadata (counters, settings, the
  Python RNG state as numbers) and, for every other member, its size in bytes and sha256;
- ``arrays/<name>.npy`` — NumPy arrays (replay buffers, normaliser statistics, NumPy RNG
  keys), written and read with ``allow_pickle=False``: an object array cannot be stored or
  loaded;
- ``tensors.pt`` (optional) — torch state (network weights, optimiser states, the torch RNG
  state), read with ``torch.load(weights_only=True)``: tensors, numbers, strings, lists and
  dicts only, never an arbitrary class.

So loading a checkpoint runs no code from it, whoever wrote the file. Every member is
checked against the manifest as it is read, and the runner checks the whole file's size
and sha256 against what the store recorded before handing it to a run
(:func:`file_digest`); a damaged file is a :class:`CheckpointError`, never a half-loaded
model.

Writing goes to ``<name>.tmp`` beside the final name and is renamed into place: a reader
sees the whole file or none, and a failed write (a full disk) removes its partial file
before the error propagates. One file per checkpoint is also what run storage uploads
(``runner/storage.py``), atomically, to any URI.

Checkpoints written by trl before this format (folders holding ``state.pt`` and pickles)
are refused with a message naming ``trl checkpoint convert``, which rewrites one once, on
the user's say-so, because reading it means unpickling it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import random
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

FORMAT = "trl-checkpoint/1"
SUFFIX = ".ckpt"
MANIFEST = "manifest.json"
TENSORS = "tensors.pt"
_CHUNK = 1 << 20


class CheckpointError(ValueError):
    """A checkpoint cannot be used: damaged, of an old layout, or carrying what is not data."""


@dataclass
class Checkpoint:
    """What a checkpoint holds, loaded."""

    meta: dict[str, Any]
    """JSON metadata of the family (counters, settings, RNG states as numbers)."""
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    """NumPy arrays by name."""
    tensors: dict[str, Any] = field(default_factory=dict)
    """Torch state (weights, optimiser states, RNG state) by name."""


# --- digests ------------------------------------------------------------------------------


def file_digest(path: Path) -> tuple[int, str]:
    """Size in bytes and sha256 (hex) of a file."""
    h = hashlib.sha256()
    size = 0
    with Path(path).open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
            size += len(chunk)
    return size, h.hexdigest()


class _HashingWriter(io.RawIOBase):
    """Pass-through writer that counts and hashes what goes through it."""

    def __init__(self, out: IO[bytes]) -> None:
        self._out = out
        self.sha = hashlib.sha256()
        self.size = 0

    def writable(self) -> bool:
        return True

    def write(self, data: Any) -> int:
        view = memoryview(data).cast("B")
        self._out.write(view)
        self.sha.update(view)
        self.size += len(view)
        return len(view)


class _HashingReader(io.RawIOBase):
    """Pass-through reader that counts and hashes what is read through it."""

    def __init__(self, src: IO[bytes]) -> None:
        self._src = src
        self.sha = hashlib.sha256()
        self.size = 0

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        view = memoryview(b).cast("B")
        data = self._src.read(len(view))
        n = len(data)
        view[:n] = data
        self.sha.update(data)
        self.size += n
        return n

    def drain(self) -> None:
        """Read (and hash) whatever the consumer left, so the whole member is checked."""
        while chunk := self._src.read(_CHUNK):
            self.sha.update(chunk)
            self.size += len(chunk)


# --- writing ------------------------------------------------------------------------------


def write_checkpoint(path: Path, meta: dict[str, Any], arrays: dict[str, np.ndarray] | None = None,
                     tensors: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint file at ``path`` (``.ckpt`` added if missing); returns its path.

    ``meta`` must be JSON (numbers may be Python ints of any size); ``arrays`` plain NumPy
    arrays (no object dtype); ``tensors`` what ``torch.save`` writes and
    ``torch.load(weights_only=True)`` reads back. A failed write leaves nothing behind and
    raises ``OSError`` naming the path.
    """
    path = Path(path)
    if path.suffix != SUFFIX:
        path = path.with_name(path.name + SUFFIX)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    members: dict[str, dict[str, Any]] = {}
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            for name, array in (arrays or {}).items():
                array = np.asarray(array)
                if array.dtype.hasobject:
                    raise TypeError(f"checkpoint array {name!r} has dtype {array.dtype}: store plain numbers")
                member = f"arrays/{name}.npy"
                with zf.open(member, "w", force_zip64=True) as raw:
                    out = _HashingWriter(raw)
                    np.lib.format.write_array(out, np.ascontiguousarray(array), allow_pickle=False)
                members[member] = {"size": out.size, "sha256": out.sha.hexdigest()}
            if tensors:
                import torch as th

                buffer = io.BytesIO()
                th.save(tensors, buffer)
                data = buffer.getvalue()
                zf.writestr(TENSORS, data)
                members[TENSORS] = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
            manifest = {"format": FORMAT, "meta": meta, "members": members}
            zf.writestr(MANIFEST, json.dumps(manifest, allow_nan=True))
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, zipfile.BadZipFile):
            raise OSError(exc.errno, f"cannot write checkpoint {path}: {exc.strerror or exc}") from exc
        raise
    return path


# --- reading ------------------------------------------------------------------------------


def is_legacy(path: Path) -> bool:
    """A checkpoint folder written before this format (``state.pt`` and pickles)."""
    path = Path(path)
    return path.is_dir() and ((path / "state.pt").exists() or (path.with_name(path.name + ".old") / "state.pt").exists())


def legacy_message(path: Path) -> str:
    return (f"checkpoint {path} is a folder written by an older trl (pickled state, which trl no "
            f"longer loads because unpickling runs code); if you trust it, convert it once with "
            f"`trl checkpoint convert {path}`, or start the run afresh with --force")


def _read_manifest(zf: zipfile.ZipFile, path: Path) -> dict[str, Any]:
    try:
        manifest = json.loads(zf.read(MANIFEST))
    except KeyError:
        raise CheckpointError(f"checkpoint {path} has no {MANIFEST}: not a trl checkpoint file") from None
    except ValueError as exc:
        raise CheckpointError(f"checkpoint {path}: its manifest is not JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        got = manifest.get("format") if isinstance(manifest, dict) else None
        raise CheckpointError(f"checkpoint {path}: format {got!r}, this trl reads {FORMAT!r}")
    names = set(zf.namelist()) - {MANIFEST}
    listed = set(manifest.get("members", {}))
    if names != listed:
        extra = sorted(names ^ listed)
        raise CheckpointError(f"checkpoint {path}: members do not match its manifest ({', '.join(extra)})")
    return manifest


def _member_bytes(zf: zipfile.ZipFile, name: str, expected: dict[str, Any], path: Path) -> bytes:
    data = zf.read(name)
    if len(data) != expected["size"] or hashlib.sha256(data).hexdigest() != expected["sha256"]:
        raise CheckpointError(f"checkpoint {path}: {name} does not match its manifest (damaged)")
    return data


def read_checkpoint(path: Path, *, tensors: bool = True) -> Checkpoint:
    """Load a checkpoint file, checking every member against its manifest.

    ``tensors=False`` skips the torch part (metadata and arrays only). Raises
    :class:`CheckpointError` (one line) for a damaged file, an old folder checkpoint, or a
    member that is not plain data (a pickle payload is refused, never run).
    """
    path = Path(path)
    if path.is_dir():
        if is_legacy(path):
            raise CheckpointError(legacy_message(path))
        raise CheckpointError(f"checkpoint {path} is a folder, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise CheckpointError(f"checkpoint {path} is damaged or incomplete ({exc})") from None
    with zf:
        manifest = _read_manifest(zf, path)
        members: dict[str, dict[str, Any]] = manifest["members"]
        out = Checkpoint(meta=dict(manifest.get("meta") or {}))
        try:
            for name, expected in members.items():
                if name.startswith("arrays/") and name.endswith(".npy"):
                    # Streamed (a replay buffer may be GBs): one copy, hashed as it is read.
                    with zf.open(name) as raw:
                        reader = _HashingReader(raw)
                        array = np.lib.format.read_array(reader, allow_pickle=False)
                        reader.drain()
                    if reader.size != expected["size"] or reader.sha.hexdigest() != expected["sha256"]:
                        raise CheckpointError(f"checkpoint {path}: {name} does not match its manifest (damaged)")
                    out.arrays[name[len("arrays/"):-len(".npy")]] = array
                elif name == TENSORS:
                    if tensors:
                        data = _member_bytes(zf, name, expected, path)
                        out.tensors = _load_tensors(data, path)
                else:
                    raise CheckpointError(f"checkpoint {path}: unknown member {name}")
        except CheckpointError:
            raise
        except (ValueError, zipfile.BadZipFile, OSError, EOFError) as exc:
            raise CheckpointError(f"checkpoint {path} is damaged ({type(exc).__name__}: {exc})") from None
    return out


def _load_tensors(data: bytes, path: Path) -> dict[str, Any]:
    import pickle

    import torch as th

    try:
        state = th.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()
        why = next((line for line in first if "Unsupported" in line or "global" in line), first[0] if first else "")
        raise CheckpointError(f"checkpoint {path}: refused its torch state, which holds more than "
                              f"tensors and numbers ({why.strip()[:160]})") from None
    except (RuntimeError, EOFError) as exc:
        raise CheckpointError(f"checkpoint {path}: torch state is damaged ({str(exc).splitlines()[0]})") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path}: torch state is a {type(state).__name__}, not a dict")
    return state


# --- RNG state as data --------------------------------------------------------------------


RngParts = tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]
"""RNG states split into a checkpoint's (meta, arrays, tensors)."""


def rng_parts(python: Any, numpy: Any, torch: Any) -> RngParts:
    """``random.getstate()``, ``np.random.get_state()`` and ``torch.get_rng_state()`` values as
    (meta, arrays, tensors) parts of a checkpoint, which :func:`restore_global_rng` reads."""
    version, internal, gauss = python
    name, keys, pos, has_gauss, cached = numpy
    meta = {"python": [version, list(internal), gauss],
            "numpy": {"name": name, "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)}}
    return {"rng": meta}, {"rng/numpy_keys": np.asarray(keys)}, {"rng/torch": torch}


def global_rng_state() -> RngParts:
    """Python's, NumPy's and torch's global RNG states as (meta, arrays, tensors) parts."""
    import torch as th

    return rng_parts(random.getstate(), np.random.get_state(), th.get_rng_state())


def restore_global_rng(ckpt: Checkpoint) -> None:
    """Set Python's, NumPy's and torch's global RNG states from :func:`global_rng_state`."""
    import torch as th

    rng = ckpt.meta["rng"]
    version, internal, gauss = rng["python"]
    random.setstate((int(version), tuple(int(x) for x in internal), gauss))
    n = rng["numpy"]
    np.random.set_state((n["name"], ckpt.arrays["rng/numpy_keys"], n["pos"], n["has_gauss"], n["cached"]))
    th.set_rng_state(ckpt.tensors["rng/torch"])


def checkpoint_index(path: Path) -> int | None:
    """The index in ``checkpoint-<index>.ckpt``, or None for another name."""
    name = Path(path).name
    if not (name.startswith("checkpoint-") and name.endswith(SUFFIX)):
        return None
    digits = name[len("checkpoint-"):-len(SUFFIX)]
    return int(digits) if digits.isdigit() else None


def newest_first(paths: list[Path]) -> list[Path]:
    """Checkpoint files by index, newest first (other names left out)."""
    indexed = [(i, p) for p in paths if (i := checkpoint_index(p)) is not None]
    return [p for _, p in sorted(indexed, key=lambda ip: ip[0], reverse=True)]


def prune_checkpoints(kept: Path, keep: int = 2) -> list[Path]:
    """Remove all but the ``keep`` newest checkpoint files beside ``kept`` (``kept`` always
    survives), and what older trl left there: ``checkpoint-*`` folders, the legacy
    ``checkpoint`` folder, stray ``.tmp`` files. Returns what was removed."""
    import shutil

    kept = Path(kept)
    parent = kept.parent
    files = newest_first([p for p in parent.glob(f"checkpoint-*{SUFFIX}") if p.is_file()])
    survivors = {kept, *files[:max(keep, 1)]}
    removed: list[Path] = []
    for old in [*parent.glob("checkpoint-*"), parent / "checkpoint"]:
        if old in survivors or not (old.exists() or old.is_symlink()):
            continue
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)
        removed.append(old)
    return removed


__all__ = [
    "FORMAT", "SUFFIX", "Checkpoint", "RngParts", "rng_parts", "CheckpointError", "checkpoint_index", "file_digest", "global_rng_state",
    "is_legacy", "legacy_message", "newest_first", "prune_checkpoints", "read_checkpoint", "restore_global_rng",
    "write_checkpoint",
]
