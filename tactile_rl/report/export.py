"""``trl export --format csv | parquet``: the store's runs, metrics and artifacts as files.

Three files in the folder, ``runs``, ``metrics`` and ``artifacts`` (``.csv`` or ``.parquet``),
each a frame as the store reads it (``Store.runs_frame`` …), a run's settings as sorted JSON.
TensorBoard's format is ``export_tensorboard.py``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from tactile_rl.store import Store

FRAME_FORMATS: tuple[str, ...] = ("csv", "parquet")
"""The formats :func:`write_frames` writes."""


class ExportError(Exception):
    """A file of the export could not be written: ``path``, and the ``OSError`` why."""

    def __init__(self, path: Path, cause: OSError) -> None:
        super().__init__(f"cannot write {path} ({cause.strerror or cause})")
        self.path = path
        self.cause = cause


def write_frames(store: Store, out: Path, fmt: str) -> Iterator[tuple[Path, int]]:
    """Write ``runs``, ``metrics`` and ``artifacts`` into ``out`` as ``fmt`` (one of
    :data:`FRAME_FORMATS`), yielding each file's path and rows once it is written. A file
    that cannot be written raises :class:`ExportError`; the files before it stay."""
    runs = store.runs_frame()
    runs["settings"] = runs["settings"].map(lambda s: json.dumps(s, sort_keys=True))
    frames = {"runs": runs, "metrics": store.metrics_frame(), "artifacts": store.artifacts_frame()}
    for name, frame in frames.items():
        path = out / f"{name}.{fmt}"
        try:
            if fmt == "csv":
                frame.to_csv(path, index=False)
            else:
                frame.to_parquet(path, index=False)
        except OSError as exc:
            raise ExportError(path, exc) from None
        yield path, len(frame)
