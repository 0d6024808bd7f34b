"""What the store hands out: plain data (safe to pass between processes) and its errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from tactile_rl.errors import TrlError
from tactile_rl.store.models import Run, RunStatus


class StoreError(TrlError, RuntimeError):
    """The store cannot be opened or used (unreachable, unwritable, not a database)."""


class RunLost(StoreError):
    """A worker wrote for a run it no longer holds: the run was requeued (its heartbeat went
    stale, or ``trl requeue``) and may be owned by another worker's attempt now."""


@dataclass(frozen=True)
class Lease:
    """What a worker holds while it runs a run: the fencing token of its writes.

    The store accepts metrics, artifacts, heartbeats and a final status for ``run_id`` only
    while the run is running under ``attempt_id``; a worker that lost the run (paused
    process, network partition, requeued by hand) is refused, whatever it believes.
    """

    run_id: int
    worker: str
    attempt_id: int


@dataclass(frozen=True)
class HeldRun:
    """A running run whose worker has gone quiet but is still inside its lease."""

    run_id: int
    label: str
    worker: str
    heartbeat_at: datetime
    requeue_at: datetime
    """When the next worker or command to look requeues it, unless its worker beats again."""

    def describe(self, now: datetime, whose: str | None = None) -> str:
        """One line; ``whose`` says more about the worker (the driver of a Ray task)."""
        quiet = (now - self.heartbeat_at).total_seconds()
        left = (self.requeue_at - now).total_seconds()
        worker = f"{self.worker} ({whose})" if whose else self.worker
        head = f"run {self.run_id} {self.label} is held by worker {worker}, silent for {quiet:.0f} s; "
        if left <= 0:
            when = f"its lease ran out at {self.requeue_at:%H:%M:%S} UTC: the next worker or command requeues it"
        else:
            when = (f"it is requeued at {self.requeue_at:%H:%M:%S} UTC (in {left:.0f} s) unless that worker "
                    "beats again")
        return f"{head}{when}; `trl requeue {self.run_id}` requeues it now"

    def as_json(self) -> dict[str, object]:
        """As ``trl status --json`` lists it under ``stale``: times in UTC, ISO 8601 with ``Z``."""
        return {"run": self.run_id, "label": self.label, "worker": self.worker,
                "heartbeat_at": self.heartbeat_at.isoformat() + "Z", "requeue_at": self.requeue_at.isoformat() + "Z"}


@dataclass(frozen=True)
class AttemptInfo:
    """One attempt at a run as plain data."""

    number: int
    worker: str
    started_at: datetime
    ended_at: datetime | None
    status: str

    def seconds(self, now: datetime) -> float:
        return ((self.ended_at or now) - self.started_at).total_seconds()


@dataclass(frozen=True)
class RunInfo:
    """A run row as plain data (safe to pass between processes)."""

    id: int
    experiment: str
    family: str
    task: str
    seed: int
    budget: str
    settings: dict[str, Any]
    status: RunStatus
    attempts: int
    worker: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    heartbeat_at: datetime | None
    error: str | None
    package_version: str
    git_revision: str | None
    settings_hash: str
    attempt_id: int | None = None
    """The attempt holding the run while it runs (see :class:`Lease`)."""
    warning: str | None = None
    """What an attempt had to work around, e.g. a damaged checkpoint it fell back from."""
    stop_at: int | None = None
    """Where the run stops, resumable (its family's stop unit); None: to the end."""
    overrides: list[str] | None = None
    """The settings the command that queued the run gave by ``--set``; None: none."""

    @classmethod
    def of(cls, run: Run) -> RunInfo:
        values = {name: getattr(run, name) for name in cls.__dataclass_fields__}
        values["status"] = RunStatus(values["status"])
        return cls(**values)

    @property
    def label(self) -> str:
        return f"{self.experiment}/{self.task}/seed{self.seed}/{self.budget}"

    @property
    def lease(self) -> Lease:
        """The lease of the attempt that claimed this run (a run returned by ``claim_next``)."""
        if self.attempt_id is None or self.worker is None:
            raise StoreError(f"run {self.id} is not held by a worker")
        return Lease(self.id, self.worker, self.attempt_id)


@dataclass(frozen=True)
class CheckpointRef:
    """One recorded checkpoint: where it is and what was written there."""

    id: int
    """The artifact row's id."""
    path: str
    """A local path or a run-storage URI."""
    size: int | None
    sha256: str | None
    """None for rows recorded before schema 3 (trusted unverified)."""
    metric_mark: int | None


@dataclass(frozen=True)
class EnqueueResult:
    queued: list[int]
    """Run ids now queued (new, or requeued because interrupted/failed/forced)."""
    skipped_done: list[int]
    """Run ids already done (repeat with --force to redo)."""
    skipped_active: list[int]
    """Run ids already queued or running."""
    skipped_stopped: list[int] = field(default_factory=list)
    """Run ids already stopped at the stop point the command asks for."""
    changed_settings: dict[str, list[str]] = field(default_factory=dict)
    """Experiments whose newly queued runs have other settings than the store's earlier runs
    of the same experiment, task, seed and budget: the settings fields that differ, sorted
    (a field only one side has counts). Reports draw the newest settings only."""

    @property
    def all_ids(self) -> list[int]:
        return sorted({*self.queued, *self.skipped_done, *self.skipped_active, *self.skipped_stopped})

