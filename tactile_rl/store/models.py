"""SQLAlchemy 2 models of the results store: runs, their attempts, metrics (long format),
artifacts, schema version."""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum

from sqlalchemy import (
    JSON,
    BigInteger,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class RunStatus(StrEnum):
    """Where a run is in its life: ``queued → running → done | failed | interrupted``.

    Stored as its string value, so ``RunStatus.DONE == "done"``; a failed or interrupted
    run is requeued by the next command that asks for it.
    """

    QUEUED = "queued"
    """Waiting for a worker to claim it."""
    RUNNING = "running"
    """Claimed by a worker that heartbeats it."""
    DONE = "done"
    """Finished; a repeat of the command skips it (``--force`` redoes it)."""
    FAILED = "failed"
    """The family raised (error stored) or its workers died too often."""
    INTERRUPTED = "interrupted"
    """Stopped by Ctrl-C; the same command resumes it from its last checkpoint."""
    STOPPED = "stopped"
    """Reached its stop point (``runs.stop_at``, ``--stop-at N``) with its checkpoint saved:
    a command without the stop point, or with a later one, continues it."""


ENDED_STATUSES = (RunStatus.DONE, RunStatus.FAILED, RunStatus.INTERRUPTED, RunStatus.STOPPED)
"""Final statuses a worker records for the attempt it holds."""


class AttemptStatus(StrEnum):
    """How one attempt at a run ended (``running`` while it goes on)."""

    RUNNING = "running"
    """Its worker holds the run and heartbeats it."""
    DONE = "done"
    FAILED = "failed"
    INTERRUPTED = "interrupted"
    """Ctrl-C or SIGTERM; the run resumes in a later attempt."""
    STOPPED = "stopped"
    """The run reached its stop point; a later attempt continues it past that point."""
    LOST = "lost"
    """Its worker stopped heartbeating past the lease, or was seen to die; the run was requeued."""
    REQUEUED = "requeued"
    """Taken from its worker by hand (``trl requeue``)."""


def utcnow() -> datetime:
    """Now, in UTC, without tzinfo (as every DateTime column holds it)."""
    return datetime.now(UTC).replace(tzinfo=None)


class Base(DeclarativeBase):
    pass


class SchemaVersion(Base):
    __tablename__ = "schema_version"

    version: Mapped[int] = mapped_column(Integer, primary_key=True)
    applied_at: Mapped[datetime] = mapped_column(DateTime)


class Run(Base):
    """One (experiment, task, seed, budget, settings) combination and its execution state."""

    __tablename__ = "runs"
    __table_args__ = (
        UniqueConstraint("experiment", "task", "seed", "budget", "settings_hash", name="uq_run_key"),
        Index("ix_runs_status", "status", "id"),
        Index("ix_runs_family", "family", "experiment"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    experiment: Mapped[str] = mapped_column(String(64))
    family: Mapped[str] = mapped_column(String(32))
    task: Mapped[str] = mapped_column(String(64))
    seed: Mapped[int] = mapped_column(Integer)
    budget: Mapped[str] = mapped_column(String(16))
    settings_hash: Mapped[str] = mapped_column(String(16))
    settings: Mapped[dict] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), default=RunStatus.QUEUED.value)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    """Attempts since the run was last queued by a command (retries of dead workers count
    against ``max_attempts``); every attempt ever made is a row of ``attempts``."""
    attempt_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    """The attempt that holds the run while it is running: the fencing token every write
    of a worker is checked against."""
    worker: Mapped[str | None] = mapped_column(String(128), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    package_version: Mapped[str] = mapped_column(String(32))
    git_revision: Mapped[str | None] = mapped_column(String(64), nullable=True)
    warning: Mapped[str | None] = mapped_column(Text, nullable=True)
    """What an attempt had to work around (a damaged checkpoint it fell back from); ``trl show``."""
    stop_at: Mapped[int | None] = mapped_column(Integer, nullable=True)
    """Where the run stops, resumable, in its family's stop unit (tactile: epochs done;
    curricula: chain timesteps); set by ``trl run/queue --stop-at N``; NULL: to the end.
    Not part of the run's key: the run stopped at 70 epochs is the same run at 300."""
    overrides: Mapped[list | None] = mapped_column(JSON, nullable=True)
    """The settings the command that first queued the run gave by ``--set`` (a table's entry
    as ``timesteps.reach``), sorted; NULL: none, every setting from the registry (schema 6).
    Only a mark for ``trl show``: the values are in ``settings``, and so in the key."""


class RunNeed(Base):
    """A dependency between runs: ``run_id`` may start only once ``needs_id`` is done
    (the registry's ``needs``). Added to stores of schema 1 when they are next opened."""

    __tablename__ = "run_needs"
    __table_args__ = (
        UniqueConstraint("run_id", "needs_id", name="uq_run_need"),
        Index("ix_run_needs_needs", "needs_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    needs_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))


class Attempt(Base):
    """One claim of a run by a worker, from claim to its end: tries and total time."""

    __tablename__ = "attempts"
    __table_args__ = (Index("ix_attempts_run", "run_id", "number"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    number: Mapped[int] = mapped_column(Integer)
    """1, 2, … over the run's whole life (a command that requeues the run does not reset it)."""
    worker: Mapped[str] = mapped_column(String(128))
    started_at: Mapped[datetime] = mapped_column(DateTime)
    ended_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    """For a lost attempt: its last heartbeat, the last moment it is known to have worked."""
    lease_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    """The lease its worker ran under: a silent worker's run is requeued this long after its
    last heartbeat."""
    status: Mapped[str] = mapped_column(String(16), default=AttemptStatus.RUNNING.value)


class Metric(Base):
    """One named scalar of a run at a step; ``wall_s`` is seconds since the run started.

    (run, key, step) is unique (schema 5): a write repeated after its reply was lost adds no
    row (``ON CONFLICT DO NOTHING`` / ``INSERT OR IGNORE``, ``store/queue.py``)."""

    __tablename__ = "metrics"
    __table_args__ = (Index("ix_metrics_run_key_step", "run_id", "key", "step", unique=True),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    step: Mapped[int] = mapped_column(Integer)
    key: Mapped[str] = mapped_column(String(128))
    value: Mapped[float | None] = mapped_column(Float, nullable=True)
    """NaN is stored as NULL (SQLite has no NaN) and read back as NaN."""
    wall_s: Mapped[float] = mapped_column(Float)


class MetricDuplicate(Base):
    """A metric row that migration 5 found a second time (the same run, key and step as a row
    with a lower id, which stays in ``metrics``): moved here, not deleted, so that the unique
    key could be created; ``Store.open`` said how many. Its columns are the row's, as it was."""

    __tablename__ = "metrics_duplicates"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    """The row's id in ``metrics``."""
    run_id: Mapped[int] = mapped_column(Integer)
    step: Mapped[int] = mapped_column(Integer)
    key: Mapped[str] = mapped_column(String(128))
    value: Mapped[float | None] = mapped_column(Float, nullable=True)
    wall_s: Mapped[float] = mapped_column(Float)
    moved_at: Mapped[datetime] = mapped_column(DateTime)


class Artifact(Base):
    """A file a run produced (checkpoint, classifier, figure …)."""

    __tablename__ = "artifacts"
    __table_args__ = (Index("ix_artifacts_run", "run_id", "kind"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    path: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(DateTime)
    metric_mark: Mapped[int | None] = mapped_column(Integer, nullable=True)
    size: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    """Bytes written (a folder: of its manifest); NULL in rows from before schema 3."""
    sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    """sha256 of what was written (a folder: of its manifest); checked before a resume loads it."""
    """For checkpoints: the run's highest metric id when it was written. A resumed attempt
    deletes the run's metrics above it, so no step is ever recorded twice."""


class CostMeasurement(Base):
    """One measurement ``trl plan`` took: the CPU-seconds of one item of a family's cost part
    in one cost class (``families/costs.py``), on one machine, with one code version. Plans
    reuse it on the same machine and package version (``store/cost_measurements.py``)."""

    # The table keeps the name it was created with (schema 3): renaming it needs a migration
    # on SQLite and PostgreSQL, for a name no user types. "Calibration" otherwise means only
    # the contour testbed's tuning (families/contour/calibration.py).
    __tablename__ = "calibrations"
    __table_args__ = (Index("ix_calibrations_class", "family", "part", "class_hash"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    family: Mapped[str] = mapped_column(String(32))
    part: Mapped[str] = mapped_column(String(64))
    """What an item is (``env step``, ``learner cycle``)."""
    cost_class: Mapped[str] = mapped_column(Text)
    """The settings that change an item's cost, as canonical JSON."""
    class_hash: Mapped[str] = mapped_column(String(16))
    """sha256 of ``cost_class`` (indexed; the JSON can be long)."""
    cpu_s_per_item: Mapped[float] = mapped_column(Float)
    detail: Mapped[str] = mapped_column(Text)
    """What was timed, in words."""
    hostname: Mapped[str] = mapped_column(String(128))
    cpu: Mapped[str] = mapped_column(String(256))
    """CPU model and count."""
    platform: Mapped[str] = mapped_column(String(128))
    package_version: Mapped[str] = mapped_column(String(32))
    git_revision: Mapped[str | None] = mapped_column(String(64), nullable=True)
    load_average: Mapped[float | None] = mapped_column(Float, nullable=True)
    """The machine's 1-minute load average when it was measured (how busy it was)."""
    measured_at: Mapped[datetime] = mapped_column(DateTime)
