"""``trl checkpoint convert``: the stored runs' checkpoints of trl 0.1 (folders with pickles)
rewritten once as checkpoint files (``families/legacy.py`` reads and writes them) and
recorded in their place with their size and sha256, the old folders removed."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from tactile_rl.errors import TrlError
from tactile_rl.store import RunInfo, RunStatus, Store


class ConversionRefused(TrlError, ValueError):
    """A run's checkpoints cannot be converted now: the run is running."""


@dataclass(frozen=True)
class Converted:
    """One old checkpoint folder, converted."""

    run: RunInfo
    folder: Path
    """The old folder (removed)."""
    file: Path
    """The checkpoint file that replaces it in the store."""


def convert_legacy_checkpoints(store: Store, runs: Iterable[RunInfo]) -> Iterator[Converted]:
    """Convert every old checkpoint folder recorded for ``runs`` (one without a sha256 that
    ``is_legacy``), yielding each once the store records its file. A running run, or one that
    starts while its checkpoint is converted, raises :class:`ConversionRefused` (the new file
    removed); what was converted before stays converted."""
    import shutil

    from tactile_rl.families.checkpoint import file_digest, is_legacy
    from tactile_rl.families.legacy import convert

    for run in runs:
        for ref in store.checkpoints(run.id):
            folder = Path(ref.path)
            if ref.sha256 is not None or not is_legacy(folder):
                continue
            if run.status == RunStatus.RUNNING:
                raise ConversionRefused(f"run {run.id} {run.label} is running; convert its checkpoints once it stopped")
            new = convert(folder)
            if not store.replace_checkpoint(ref.id, str(new), *file_digest(new)):
                new.unlink(missing_ok=True)
                raise ConversionRefused(f"run {run.id} {run.label} started while converting; convert it once it stopped")
            shutil.rmtree(folder, ignore_errors=True)
            shutil.rmtree(folder.with_name(folder.name + ".old"), ignore_errors=True)
            yield Converted(run, folder, new)
