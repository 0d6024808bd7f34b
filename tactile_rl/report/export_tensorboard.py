"""``trl export --format tensorboard``: the store's runs as TensorBoard runs.

One folder per stored run, named ``<run id>-<experiment>-<task>-seed<N>-<budget>`` (characters
other than letters, digits, ``.``, ``_`` and ``-`` become ``_``), holding one event file written
by TensorBoard's own writer (torch's ``SummaryWriter``, as Stable-Baselines3 uses): every metric
row as a scalar of its key at its step, and two texts at step 0 — ``run`` (what the store knows
about the run, the store named with its password masked) and ``settings`` (the resolved
settings, one row per setting). ``tensorboard --logdir DIR`` then shows every run's curves.

A scalar's wall time is the run's start (its last attempt's) plus the row's seconds since
its attempt started, so a run resumed across attempts has its earlier rows placed from the
last attempt's start. Exporting into the same folder again replaces each run's event files.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from tactile_rl.store import RunInfo, Store

INSTALL_HINT = "pip install 'tactile-rl[tensorboard]' (or: pip install tensorboard)"


@dataclass(frozen=True)
class ExportedRun:
    run_id: int
    folder: Path
    scalars: int


def missing_tensorboard() -> str | None:
    """A one-line reason when the ``tensorboard`` package (which torch's writer needs) is not
    installed; None when it is."""
    try:
        import tensorboard  # noqa: F401
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError as exc:
        return f"--format tensorboard needs the tensorboard package ({exc.name or 'tensorboard'} is missing): {INSTALL_HINT}"
    return None


def folder_name(run: RunInfo) -> str:
    """``3-Q-bag-seed0-paper``: safe as one path component on any file system."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", f"{run.id}-{run.experiment}-{run.task}-seed{run.seed}-{run.budget}")


def _cell(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value, sort_keys=True, default=str)
    return text.replace("|", "\\|").replace("\n", " ")


def _table(head: str, rows: Mapping[str, Any]) -> str:
    """A two-column markdown table (TensorBoard's text plugin renders markdown)."""
    return "\n".join([f"| {head} | value |", "|---|---|", *(f"| {_cell(k)} | {_cell(v)} |" for k, v in rows.items())])


def run_text(run: RunInfo, store_name: str) -> str:
    """The ``run`` text: identity, status, timings, code and the store it came from."""
    return _table("field", {
        "run": run.id, "experiment": run.experiment, "family": run.family, "task": run.task, "seed": run.seed,
        "budget": run.budget, "status": str(run.status), "attempts": run.attempts,
        "settings hash": run.settings_hash, "created": f"{run.created_at:%Y-%m-%d %H:%M:%S} UTC",
        "started": f"{run.started_at:%Y-%m-%d %H:%M:%S} UTC" if run.started_at else "",
        "finished": f"{run.finished_at:%Y-%m-%d %H:%M:%S} UTC" if run.finished_at else "",
        "trl": run.package_version, "git": run.git_revision or "", "store": store_name,
        **({"error": run.error.splitlines()[0]} if run.error else {}),
    })


def settings_text(settings: Mapping[str, Any]) -> str:
    """The ``settings`` text: one row per resolved setting, its value as JSON."""
    return _table("setting", {key: settings[key] for key in sorted(settings)})


def _epoch(when: datetime | None) -> float:
    """A store time (UTC without tzinfo) as seconds since the epoch; 0 when unknown."""
    return when.replace(tzinfo=UTC).timestamp() if when is not None else 0.0


def write_tensorboard(store: Store, out: Path, store_name: str) -> list[ExportedRun]:
    """Write one TensorBoard run folder under ``out`` for every run in ``store``; ``store_name``
    is how the ``run`` text names the store (give it masked: ``display_url``)."""
    from torch.utils.tensorboard import SummaryWriter

    exported: list[ExportedRun] = []
    for run in store.list_runs():
        folder = out / folder_name(run)
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("events.out.tfevents.*"):
            old.unlink()
        metrics = store.metrics_frame([run.id])
        start = _epoch(run.started_at or run.created_at)
        writer = SummaryWriter(log_dir=str(folder), max_queue=4096, flush_secs=3600)
        try:
            writer.add_text("run", run_text(run, store_name), 0, walltime=start)
            writer.add_text("settings", settings_text(run.settings), 0, walltime=start)
            for key, step, value, wall in zip(metrics["key"].astype(str).tolist(), metrics["step"].tolist(),
                                              metrics["value"].tolist(), metrics["wall_s"].tolist(), strict=True):
                writer.add_scalar(key, value, int(step), walltime=start + float(wall or 0.0))
        finally:
            writer.close()
        exported.append(ExportedRun(run.id, folder, len(metrics)))
    return exported
