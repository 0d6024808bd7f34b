"""The results store: the only module that talks SQL (through SQLAlchemy, never string-built).

SQLite (the default) runs in WAL mode with a busy timeout, and every transaction
begins ``IMMEDIATE`` so that concurrent worker processes queue for the write lock
instead of failing with "database is locked" on a read-to-write upgrade.
"""

from __future__ import annotations

import math
import os
import socket
import sqlite3
import subprocess
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import (
    Connection,
    Engine,
    and_,
    create_engine,
    delete,
    event,
    func,
    insert,
    or_,
    select,
    update,
)
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, DatabaseError, OperationalError
from sqlalchemy.orm import Session, aliased
from sqlalchemy.sql.elements import ColumnElement

from tactile_rl import __version__
from tactile_rl.store.models import (
    ENDED_STATUSES,
    Artifact,
    Attempt,
    AttemptStatus,
    Metric,
    Run,
    RunNeed,
    RunStatus,
    utcnow,
)
from tactile_rl.store.schema import SchemaError, ensure_schema
from tactile_rl.store.urls import display_url, scrub

if TYPE_CHECKING:  # workers write through the store without loading pandas
    import pandas as pd

Needed = aliased(Run, name="needed")
"""The runs table again, as the needed side of :class:`RunNeed`."""

SQLITE_BUSY_TIMEOUT_S = 60.0
# PostgreSQL advisory locks (transaction-scoped) that serialise schema creation and enqueueing;
# SQLite needs none: every transaction there holds the database's write lock.
ENQUEUE_LOCK_KEY = 0x74726C01
METRICS_COPY = "COPY metrics (run_id, step, key, value, wall_s) FROM STDIN (FORMAT BINARY)"
"""PostgreSQL's bulk load of a metric batch (a fixed statement; the rows travel as data, in
binary so that the server parses no text)."""
METRICS_COPY_TYPES = ["int4", "int4", "varchar", "float8", "float8"]
"""The PostgreSQL types of those columns, as the ``metrics`` table declares them."""
CLUSTER_EXTRA = "pip install 'tactile-rl[cluster]'"
"""What to install for a server database (psycopg 3) and Ray."""


class StoreError(RuntimeError):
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

    @property
    def all_ids(self) -> list[int]:
        return sorted({*self.queued, *self.skipped_done, *self.skipped_active})


def git_revision() -> str | None:
    """The source tree's git revision, if it is a checkout."""
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
            capture_output=True, text=True, timeout=2, check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def worker_name(pid: int | None = None) -> str:
    """``host:pid`` of this process (or of process ``pid`` on this host)."""
    return f"{socket.gethostname()}:{os.getpid() if pid is None else pid}"


class Store:
    """A results database at a SQLAlchemy URL; ``Store.open`` validates it."""

    def __init__(self, engine: Engine, url: str) -> None:
        self.engine = engine
        self.url = url
        self.has_schema = False
        """False for a store opened with ``create=False`` that holds no trl schema yet."""

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, url: str, *, create: bool = True) -> Store:
        """Connect, check the URL is a usable database, create the schema if missing."""
        try:
            parsed = make_url(url)
        except ArgumentError:
            raise StoreError(f"--db {display_url(url)!r} is not a database URL; use e.g. sqlite:///results.db") from None
        is_sqlite = parsed.get_backend_name() == "sqlite"
        if is_sqlite:
            db_path = parsed.database
            if db_path and db_path != ":memory:":
                parent = Path(db_path).expanduser().resolve().parent
                if not parent.is_dir():
                    raise StoreError(f"--db {display_url(url)}: directory {parent} does not exist; create it or choose another path")
                if Path(db_path).exists() and not os.access(db_path, os.W_OK):
                    raise StoreError(f"--db {display_url(url)}: file is not writable; fix its permissions or choose another path")
                if not Path(db_path).exists() and not os.access(parent, os.W_OK):
                    raise StoreError(f"--db {display_url(url)}: directory {parent} is not writable; choose another path")
            engine = create_engine(
                url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S, "check_same_thread": False}
            )
            _configure_sqlite(engine)
        else:
            try:
                engine = create_engine(url, pool_pre_ping=True)
            except ImportError as exc:
                raise StoreError(_missing_driver(display_url(url), parsed.get_backend_name(), exc)) from None
            except ArgumentError as exc:
                raise StoreError(f"--db {display_url(url)}: cannot use this database URL ({scrub(str(exc), url)})") from None
        store = cls(engine, url)
        try:
            if is_sqlite:
                _retry_locked(lambda: store._ensure_schema(create))
            else:
                store._ensure_schema(create)
        except (OperationalError, DatabaseError) as exc:
            reason = str(exc.orig) if getattr(exc, "orig", None) else str(exc)
            engine.dispose()
            raise StoreError(f"--db {display_url(url)}: cannot open the store ({scrub(reason.splitlines()[0], url)})") from None
        return store

    def _ensure_schema(self, create: bool) -> None:
        """Create the schema in a new store (``create``) or migrate an older one
        (``schema.py``: one ordered list of migrations)."""
        try:
            self.has_schema = ensure_schema(self.engine, display_url(self.url), create)
        except SchemaError as exc:
            raise StoreError(str(exc)) from None

    def _lock(self, conn: Connection | Session, key: int) -> None:
        """Hold PostgreSQL advisory lock ``key`` until the transaction ends (no-op on SQLite)."""
        if self.engine.dialect.name == "postgresql":
            conn.execute(select(func.pg_advisory_xact_lock(key)))

    def close(self) -> None:
        self.engine.dispose()

    # ---------------------------------------------------------------- enqueueing
    def enqueue(self, keys: Iterable[Any], *, force: bool = False) -> EnqueueResult:
        """Insert runs for ``keys`` (``specs.RunKey``) or requeue existing ones.

        Done runs are skipped unless ``force``; interrupted and failed runs are requeued
        with their attempt counter reset; queued and running runs are left alone. The runs
        a key needs (``key.needs``) are enqueued first the same way, never forced, and
        linked to it (:class:`RunNeed`); their ids are in the result too.
        Concurrent enqueues of the same keys are serialised (SQLite's write lock, an
        advisory lock on PostgreSQL), so each key gets exactly one run.
        """
        queued: list[int] = []
        done: list[int] = []
        active: list[int] = []
        now = utcnow()
        revision = git_revision()
        seen: dict[tuple[Any, ...], int] = {}

        def one(s: Session, key: Any, force: bool) -> int:
            existing = s.scalar(
                select(Run).where(
                    Run.experiment == key.experiment,
                    Run.task == key.task,
                    Run.seed == key.seed,
                    Run.budget == key.budget,
                    Run.settings_hash == key.settings_hash,
                )
            )
            if existing is None:
                run = Run(
                    experiment=key.experiment, family=key.family, task=key.task, seed=key.seed,
                    budget=key.budget, settings_hash=key.settings_hash, settings=dict(key.settings),
                    status=RunStatus.QUEUED, attempts=0, created_at=now,
                    package_version=__version__, git_revision=revision,
                )
                s.add(run)
                s.flush()
                queued.append(run.id)
                return run.id
            if existing.status in (RunStatus.QUEUED, RunStatus.RUNNING):
                active.append(existing.id)
            elif existing.status == RunStatus.DONE and not force:
                done.append(existing.id)
            else:
                if force and existing.status == RunStatus.DONE:
                    # A forced redo starts clean: old metrics would mix with new ones.
                    s.execute(delete(Metric).where(Metric.run_id == existing.id))
                    s.execute(delete(Artifact).where(Artifact.run_id == existing.id))
                    s.execute(delete(Attempt).where(Attempt.run_id == existing.id))
                    existing.warning = None
                existing.status = RunStatus.QUEUED
                existing.attempts = 0
                existing.error = None
                existing.worker = None
                existing.package_version = __version__
                existing.git_revision = revision
                queued.append(existing.id)
            return existing.id

        def put(s: Session, key: Any, force: bool) -> int:
            ident = (key.experiment, key.task, key.seed, key.budget, key.settings_hash)
            if ident in seen:
                return seen[ident]
            needed = [put(s, n, False) for n in getattr(key, "needs", ())]
            run_id = seen[ident] = one(s, key, force)
            for needs_id in needed:
                if s.scalar(select(RunNeed.id).where(RunNeed.run_id == run_id,
                                                     RunNeed.needs_id == needs_id)) is None:
                    s.add(RunNeed(run_id=run_id, needs_id=needs_id))
            return run_id

        with Session(self.engine) as s, s.begin():
            self._lock(s, ENQUEUE_LOCK_KEY)
            for key in keys:
                put(s, key, force)
        return EnqueueResult(queued, done, active)

    # ------------------------------------------------------------------- claiming
    def claim_next(
        self, worker: str, run_ids: Sequence[int] | None = None, *, lease_s: float | None = None
    ) -> RunInfo | None:
        """Atomically move the oldest queued run (among ``run_ids`` if given) to running,
        as a new attempt; the returned run's :attr:`RunInfo.lease` fences the worker's writes.

        ``SELECT … FOR UPDATE SKIP LOCKED`` on PostgreSQL, then a compare-and-set on the
        status column: two workers can never claim one run, on SQLite or on a server database.
        ``lease_s``: the worker's lease, kept with the attempt so that ``trl status`` can say
        when a silent worker's run will be requeued.
        """
        self.fail_blocked()
        while True:
            with Session(self.engine) as s, s.begin():
                # A run waits while a run it needs is not done (RunNeed); the waiting query
                # correlates on the outer runs row.
                waiting = (
                    select(RunNeed.id).join(Needed, Needed.id == RunNeed.needs_id)
                    .where(RunNeed.run_id == Run.id, Needed.status != RunStatus.DONE)
                    .exists()
                )
                # PostgreSQL: skip rows another worker's claim has locked instead of queueing
                # behind it; SQLite has no row locks (BEGIN IMMEDIATE serialises claims).
                query = (
                    select(Run.id).where(Run.status == RunStatus.QUEUED, ~waiting).order_by(Run.id)
                    .limit(1).with_for_update(skip_locked=True, of=Run)
                )
                if run_ids is not None:
                    query = query.where(Run.id.in_(list(run_ids)))
                run_id = s.scalar(query)
                if run_id is None:
                    return None
                now = utcnow()
                result = s.execute(
                    update(Run)
                    .where(Run.id == run_id, Run.status == RunStatus.QUEUED)
                    .values(
                        status=RunStatus.RUNNING, worker=worker, attempts=Run.attempts + 1,
                        started_at=now, heartbeat_at=now, finished_at=None, error=None,
                    )
                )
                if result.rowcount != 1:  # type: ignore[attr-defined]
                    continue  # another worker claimed it between our select and update
                number = 1 + (s.scalar(select(func.max(Attempt.number)).where(Attempt.run_id == run_id)) or 0)
                attempt = Attempt(run_id=run_id, number=number, worker=worker, started_at=now,
                                  lease_s=lease_s, status=AttemptStatus.RUNNING)
                s.add(attempt)
                s.flush()
                s.execute(update(Run).where(Run.id == run_id).values(attempt_id=attempt.id))
                run = s.get(Run, run_id)
                assert run is not None
                s.refresh(run)
                return RunInfo.of(run)

    def _held(self, s: Session, lease: Lease) -> bool:
        """Whether ``lease`` still holds its run; locks the run row until the transaction ends
        (PostgreSQL ``FOR SHARE``: a concurrent requeue waits for this write to commit)."""
        return s.scalar(
            select(Run.id)
            .where(Run.id == lease.run_id, Run.attempt_id == lease.attempt_id,
                   Run.worker == lease.worker, Run.status == RunStatus.RUNNING)
            .with_for_update(read=True)
        ) is not None

    def _check_held(self, s: Session, lease: Lease, what: str) -> None:
        if not self._held(s, lease):
            raise RunLost(
                f"run {lease.run_id} is no longer held by attempt {lease.attempt_id} of worker {lease.worker}; "
                f"its {what} were refused"
            )

    def heartbeat(self, lease: Lease) -> bool:
        """Refresh a running run's lease; False if the run is no longer held by ``lease``."""
        with Session(self.engine) as s, s.begin():
            result = s.execute(
                update(Run)
                .where(Run.id == lease.run_id, Run.attempt_id == lease.attempt_id,
                       Run.worker == lease.worker, Run.status == RunStatus.RUNNING)
                .values(heartbeat_at=utcnow())
            )
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def finish(self, lease: Lease, status: RunStatus, error: str | None = None) -> bool:
        """Close a run we hold with ``done``, ``failed`` or ``interrupted``.

        Returns False, and changes nothing, when the run is no longer held by ``lease``.
        """
        if status not in ENDED_STATUSES:
            raise ValueError(f"a run ends done, failed or interrupted, not {status!r}")
        now = utcnow()
        with Session(self.engine) as s, s.begin():
            result = s.execute(
                update(Run)
                .where(Run.id == lease.run_id, Run.attempt_id == lease.attempt_id,
                       Run.worker == lease.worker, Run.status == RunStatus.RUNNING)
                .values(status=status, finished_at=now, heartbeat_at=now, error=error, attempt_id=None)
            )
            if not result.rowcount:  # type: ignore[attr-defined]
                return False
            s.execute(update(Attempt).where(Attempt.id == lease.attempt_id).values(ended_at=now, status=status.value))
        if status == RunStatus.FAILED:
            self.fail_blocked()
        return True


    # ---------------------------------------------------------------- dependencies
    def fail_blocked(self) -> list[int]:
        """Fail every queued run that needs a failed run, naming it (transitively: a run
        that needs such a run fails next). Returns the ids failed."""
        failed: list[int] = []
        while True:
            with Session(self.engine) as s, s.begin():
                rows = s.execute(
                    select(RunNeed.run_id, Needed)
                    .join(Needed, Needed.id == RunNeed.needs_id)
                    .join(Run, Run.id == RunNeed.run_id)
                    .where(Run.status == RunStatus.QUEUED, Needed.status == RunStatus.FAILED)
                    .order_by(RunNeed.run_id, Needed.id)
                ).all()
                if not rows:
                    return failed
                first: dict[int, Run] = {}
                for run_id, dependency in rows:
                    first.setdefault(run_id, dependency)
                for run_id, dependency in first.items():
                    reason = (dependency.error or "").splitlines()[0][:200] if dependency.error else "no error recorded"
                    s.execute(
                        update(Run).where(Run.id == run_id, Run.status == RunStatus.QUEUED).values(
                            status=RunStatus.FAILED, finished_at=utcnow(),
                            error=f"needs run {dependency.id} ({dependency.experiment}/{dependency.task}/"
                                  f"seed{dependency.seed}/{dependency.budget}), which failed: {reason}",
                        )
                    )
                    failed.append(run_id)

    def needs_of(self, run_id: int) -> list[RunInfo]:
        """The runs ``run_id`` needs, by id."""
        if not self.has_schema:
            return []
        with Session(self.engine) as s:
            rows = s.scalars(select(Needed).join(RunNeed, RunNeed.needs_id == Needed.id)
                             .where(RunNeed.run_id == run_id).order_by(Needed.id)).all()
            return [RunInfo.of(r) for r in rows]

    def needed_by(self, run_id: int) -> list[RunInfo]:
        """The runs that need ``run_id``, by id."""
        if not self.has_schema:
            return []
        with Session(self.engine) as s:
            rows = s.scalars(select(Run).join(RunNeed, RunNeed.run_id == Run.id)
                             .where(RunNeed.needs_id == run_id).order_by(Run.id)).all()
            return [RunInfo.of(r) for r in rows]

    def waiting_counts(self) -> dict[tuple[str, str], tuple[int, list[str]]]:
        """(experiment, budget) → (queued runs waiting on a run they need, the experiments
        they need): what ``trl status`` shows beside the counts."""
        if not self.has_schema:
            return {}
        with Session(self.engine) as s:
            rows = s.execute(
                select(Run.experiment, Run.budget, Run.id, Needed.experiment, Needed.status)
                .join(RunNeed, RunNeed.run_id == Run.id).join(Needed, Needed.id == RunNeed.needs_id)
            ).all()
        waiting: dict[tuple[str, str], set[int]] = {}
        needs: dict[tuple[str, str], set[str]] = {}
        for experiment, budget, run_id, needed, status in rows:
            needs.setdefault((experiment, budget), set()).add(needed)
            if status != RunStatus.DONE:
                waiting.setdefault((experiment, budget), set())
                waiting[(experiment, budget)].add(run_id)
        return {k: (len(waiting.get(k, set())), sorted(v)) for k, v in needs.items()}

    def _release(self, s: Session, run: Run, how: AttemptStatus, error: str, max_attempts: int | None) -> bool:
        """Take a running run from its attempt: requeue it, or fail it past ``max_attempts``.
        Returns True if it was requeued. The attempt ends at its last heartbeat for a lost
        worker, now for a hand requeue."""
        ended = run.heartbeat_at if how == AttemptStatus.LOST and run.heartbeat_at else utcnow()
        if run.attempt_id is not None:
            s.execute(update(Attempt).where(Attempt.id == run.attempt_id).values(ended_at=ended, status=how.value))
        run.attempt_id = None
        if max_attempts is not None and run.attempts >= max_attempts:
            run.status = RunStatus.FAILED
            run.error = f"{error}; gave up after {run.attempts} attempts"
            run.finished_at = utcnow()
            return False
        run.status = RunStatus.QUEUED
        run.error = f"requeued: {error}"
        return True

    def requeue_stale(self, lease_s: float, max_attempts: int) -> tuple[list[int], list[int]]:
        """Runs whose worker stopped heartbeating: requeue them, or fail them past ``max_attempts``.

        Returns (requeued ids, failed ids).
        """
        cutoff = utcnow() - timedelta(seconds=lease_s)
        requeued: list[int] = []
        failed: list[int] = []
        with Session(self.engine) as s, s.begin():
            stale = s.scalars(
                select(Run).where(Run.status == RunStatus.RUNNING, Run.heartbeat_at < cutoff).with_for_update()
            ).all()
            for run in stale:
                error = f"worker {run.worker} stopped heartbeating"
                if self._release(s, run, AttemptStatus.LOST, error, max_attempts):
                    requeued.append(run.id)
                else:
                    failed.append(run.id)
        return requeued, failed

    def requeue_worker(self, worker: str, max_attempts: int, reason: str) -> tuple[list[int], list[int]]:
        """Runs held by ``worker``, known to be gone (its process or node died): requeue them
        now, without waiting for the lease, or fail them past ``max_attempts``.

        Returns (requeued ids, failed ids).
        """
        requeued: list[int] = []
        failed: list[int] = []
        with Session(self.engine) as s, s.begin():
            held = s.scalars(
                select(Run).where(Run.status == RunStatus.RUNNING, Run.worker == worker).with_for_update()
            ).all()
            for run in held:
                if self._release(s, run, AttemptStatus.LOST, reason, max_attempts):
                    requeued.append(run.id)
                else:
                    failed.append(run.id)
        return requeued, failed

    def requeue(self, run_ids: Sequence[int], reason: str = "by hand (trl requeue)") -> list[int]:
        """Requeue runs now: running ones are taken from their worker (its later writes are
        refused), failed and interrupted ones are queued again. Queued and done runs are left
        alone. Returns the ids requeued."""
        requeued: list[int] = []
        with Session(self.engine) as s, s.begin():
            runs = s.scalars(select(Run).where(Run.id.in_(list(run_ids))).order_by(Run.id).with_for_update()).all()
            for run in runs:
                if run.status == RunStatus.RUNNING:
                    self._release(s, run, AttemptStatus.REQUEUED, f"{reason}, taken from worker {run.worker}", None)
                elif run.status in (RunStatus.FAILED, RunStatus.INTERRUPTED):
                    run.status = RunStatus.QUEUED
                    run.attempts = 0
                    run.error = None
                else:
                    continue
                requeued.append(run.id)
        return requeued

    def held_runs(self, run_ids: Sequence[int] | None = None, default_lease_s: float = 60.0) -> list[HeldRun]:
        """Running runs whose worker has been silent for half its lease or more (two missed
        heartbeats at one per quarter lease): still held by it, until the lease runs out and
        the next worker or command requeues them."""
        now = utcnow()
        query = (
            select(Run, Attempt.lease_s)
            .outerjoin(Attempt, Attempt.id == Run.attempt_id)
            .where(Run.status == RunStatus.RUNNING)
            .order_by(Run.id)
        )
        if run_ids is not None:
            query = query.where(Run.id.in_(list(run_ids)))
        held: list[HeldRun] = []
        with Session(self.engine) as s:
            for run, lease_s in s.execute(query).all():
                lease = timedelta(seconds=lease_s or default_lease_s)
                if run.heartbeat_at is None or now - run.heartbeat_at < lease / 2:
                    continue
                info = RunInfo.of(run)
                held.append(HeldRun(run.id, info.label, run.worker or "?", run.heartbeat_at, run.heartbeat_at + lease))
        return held

    # -------------------------------------------------------------------- writing
    def write_metrics(self, lease: Lease, rows: Sequence[tuple[int, str, float, float]]) -> None:
        """Insert ``(step, key, value, wall_s)`` rows in one transaction (one executemany),
        if ``lease`` still holds the run; else raise :class:`RunLost` and write nothing."""
        if not rows:
            return
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, f"{len(rows)} metric rows")
            if self.engine.dialect.name == "postgresql":
                # COPY streams the batch in one round trip: several times the rows/s of a
                # multi-row INSERT, in the same transaction as the fence check above.
                cursor = s.connection().connection.driver_connection.cursor()  # type: ignore[union-attr]
                with cursor.copy(METRICS_COPY) as copy:
                    copy.set_types(METRICS_COPY_TYPES)
                    for step, key, value, wall in rows:
                        copy.write_row((lease.run_id, step, key, None if value is None or math.isnan(value) else value, wall))
                return
            payload = [
                {"run_id": lease.run_id, "step": step, "key": key,
                 "value": None if (value is None or math.isnan(value)) else value, "wall_s": wall}
                for step, key, value, wall in rows
            ]
            s.execute(insert(Metric), payload)

    def add_artifact(self, lease: Lease, kind: str, path: str | Path, size: int | None = None,
                     sha256: str | None = None) -> None:
        """Record a file the attempt holding the run wrote (with its ``size`` and ``sha256``,
        which a resume checks); :class:`RunLost` if it lost the run. A checkpoint's
        ``metric_mark`` is the run's highest metric id at this moment."""
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, f"{kind} artifact")
            mark = None
            if kind == "checkpoint":
                mark = s.scalar(select(func.max(Metric.id)).where(Metric.run_id == lease.run_id)) or 0
            s.add(Artifact(run_id=lease.run_id, kind=kind, path=str(path), created_at=utcnow(),
                           metric_mark=mark, size=size, sha256=sha256))

    def checkpoints(self, run_id: int) -> list[CheckpointRef]:
        """The run's recorded checkpoints, newest first (a path recorded twice: its newest row)."""
        with Session(self.engine) as s:
            rows = s.execute(
                select(Artifact.id, Artifact.path, Artifact.size, Artifact.sha256, Artifact.metric_mark)
                .where(Artifact.run_id == run_id, Artifact.kind == "checkpoint")
                .order_by(Artifact.id.desc())
            ).all()
        seen: set[str] = set()
        out = []
        for row in rows:
            if row.path not in seen:
                seen.add(row.path)
                out.append(CheckpointRef(row.id, row.path, row.size, row.sha256, row.metric_mark))
        return out

    def replace_checkpoint(self, artifact_id: int, path: str, size: int, sha256: str) -> bool:
        """Point a recorded checkpoint at a converted file (``trl checkpoint convert``), keeping
        its metric mark; refused (False) while its run is running."""
        with Session(self.engine) as s, s.begin():
            art = s.get(Artifact, artifact_id)
            run = s.get(Run, art.run_id) if art is not None else None
            if art is None or run is None or run.status == RunStatus.RUNNING:
                return False
            art.path, art.size, art.sha256 = path, size, sha256
            return True

    def add_warning(self, lease: Lease, text: str) -> None:
        """Append a line to the run's warnings (``trl show``); :class:`RunLost` if it lost the run."""
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, "warning")
            run = s.get(Run, lease.run_id)
            assert run is not None
            run.warning = f"{run.warning}\n{text}" if run.warning else text

    def rewind_metrics(self, lease: Lease, checkpoint: str | Path | CheckpointRef | None) -> int:
        """Before a new attempt: drop the metrics recorded after ``checkpoint`` (all of them
        when None), so the attempt's rows continue the checkpoint's without duplicates."""
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, "rewind")
            query = delete(Metric).where(Metric.run_id == lease.run_id)
            if isinstance(checkpoint, CheckpointRef):
                query = query.where(Metric.id > (checkpoint.metric_mark or 0))
            elif checkpoint is not None:
                mark = s.scalar(
                    select(Artifact.metric_mark)
                    .where(Artifact.run_id == lease.run_id, Artifact.kind == "checkpoint",
                           Artifact.path == str(checkpoint))
                    .order_by(Artifact.id.desc())
                    .limit(1)
                )
                query = query.where(Metric.id > (mark or 0))
            result = s.execute(query)
            return int(result.rowcount or 0)  # type: ignore[attr-defined]

    # ------------------------------------------------------------------- attempts
    def attempts_of(self, run_id: int) -> list[AttemptInfo]:
        with Session(self.engine) as s:
            rows = s.scalars(select(Attempt).where(Attempt.run_id == run_id).order_by(Attempt.number)).all()
            return [AttemptInfo(a.number, a.worker, a.started_at, a.ended_at, a.status) for a in rows]

    def attempt_totals(self, run_ids: Sequence[int]) -> dict[int, tuple[int, float]]:
        """run id → (attempts made, seconds over all attempts); a running attempt counts until now."""
        now = utcnow()
        totals: dict[int, tuple[int, float]] = {}
        with Session(self.engine) as s:
            rows = s.execute(
                select(Attempt.run_id, Attempt.started_at, Attempt.ended_at).where(Attempt.run_id.in_(list(run_ids)))
            ).all()
        for run_id, started, ended in rows:
            tries, seconds = totals.get(run_id, (0, 0.0))
            totals[run_id] = (tries + 1, seconds + ((ended or now) - started).total_seconds())
        return totals

    # -------------------------------------------------------------------- reading
    def get_run(self, run_id: int) -> RunInfo | None:
        with Session(self.engine) as s:
            run = s.get(Run, run_id)
            return RunInfo.of(run) if run else None

    def list_runs(self, run_ids: Sequence[int] | None = None, family: str | None = None) -> list[RunInfo]:
        with Session(self.engine) as s:
            query = select(Run).order_by(Run.id)
            if run_ids is not None:
                query = query.where(Run.id.in_(list(run_ids)))
            if family is not None:
                query = query.where(Run.family == family)
            return [RunInfo.of(r) for r in s.scalars(query)]

    def status_counts(self) -> list[dict[str, Any]]:
        """Runs per (family, experiment, budget, status)."""
        with Session(self.engine) as s:
            rows = s.execute(
                select(Run.family, Run.experiment, Run.budget, Run.status, func.count())
                .group_by(Run.family, Run.experiment, Run.budget, Run.status)
                .order_by(Run.family, Run.experiment, Run.budget, Run.status)
            ).all()
        return [
            {"family": f, "experiment": e, "budget": b, "status": st, "runs": n}
            for f, e, b, st, n in rows
        ]

    def last_checkpoint(self, run_id: int) -> Path | None:
        path = self.last_checkpoint_ref(run_id)
        return Path(path) if path else None

    def last_checkpoint_ref(self, run_id: int) -> str | None:
        """The last checkpoint as recorded: a local path or a run-storage URI."""
        with Session(self.engine) as s:
            path = s.scalar(
                select(Artifact.path)
                .where(Artifact.run_id == run_id, Artifact.kind == "checkpoint")
                .order_by(Artifact.id.desc())
                .limit(1)
            )
        return path or None

    def last_metrics(self, run_id: int) -> dict[str, tuple[int, float]]:
        """Each key's value at its last step: key → (step, value)."""
        latest = (
            select(Metric.key, func.max(Metric.id).label("mid"))
            .where(Metric.run_id == run_id)
            .group_by(Metric.key)
            .subquery()
        )
        with Session(self.engine) as s:
            rows = s.execute(
                select(Metric.key, Metric.step, Metric.value).join(latest, Metric.id == latest.c.mid)
            ).all()
        return {k: (step, math.nan if v is None else v) for k, step, v in rows}

    def metric_count(self, run_id: int | None = None) -> int:
        with Session(self.engine) as s:
            query = select(func.count()).select_from(Metric)
            if run_id is not None:
                query = query.where(Metric.run_id == run_id)
            return int(s.scalar(query) or 0)

    def runs_frame(self, family: str | None = None, statuses: Sequence[RunStatus] | None = None) -> pd.DataFrame:
        """One row per run: ``run_id, experiment, family, task, seed, budget, status, settings``."""
        import pandas as pd

        query = select(
            Run.id.label("run_id"), Run.experiment, Run.family, Run.task, Run.seed, Run.budget,
            Run.status, Run.attempts, Run.settings, Run.started_at, Run.finished_at,
        ).order_by(Run.id)
        if family is not None:
            query = query.where(Run.family == family)
        if statuses is not None:
            query = query.where(Run.status.in_(list(statuses)))
        with Session(self.engine) as s:
            rows = s.execute(query).all()
        columns = ["run_id", "experiment", "family", "task", "seed", "budget", "status",
                   "attempts", "settings", "started_at", "finished_at"]
        return pd.DataFrame([tuple(r) for r in rows], columns=columns)

    def metrics_frame(
        self, run_ids: Sequence[int] | None = None, keys: Sequence[str] | None = None
    ) -> pd.DataFrame:
        """Long-format metrics ``run_id, step, key, value, wall_s``.

        ``keys`` holds exact keys and ``prefix*`` patterns; None means every key.
        """
        import pandas as pd

        query = select(Metric.run_id, Metric.step, Metric.key, Metric.value, Metric.wall_s)
        if run_ids is not None:
            query = query.where(Metric.run_id.in_(list(run_ids)))
        if keys is not None:
            exact = [k for k in keys if not k.endswith("*")]
            prefixes = [k[:-1] for k in keys if k.endswith("*")]
            conditions: list[ColumnElement[bool]] = []
            if exact:
                conditions.append(Metric.key.in_(exact))
            # A prefix as a key range ('quarter/' ≤ key < 'quarter0') lets the index serve it.
            conditions.extend(and_(Metric.key >= p, Metric.key < _prefix_end(p)) for p in prefixes if p)
            if "" in prefixes:
                conditions.append(Metric.key.is_not(None))
            if not conditions:
                return pd.DataFrame(columns=["run_id", "step", "key", "value", "wall_s"])
            query = query.where(or_(*conditions))
        frame = self._fetch_frame(query, ["run_id", "step", "key", "value", "wall_s"])
        frame["value"] = frame["value"].astype(float)  # NULL (stored NaN) → NaN
        # Few distinct keys, many rows: a categorical makes filtering and grouping fast.
        frame["key"] = frame["key"].astype("category")
        return frame.sort_values(["run_id", "key", "step"], kind="stable", ignore_index=True)

    def _fetch_frame(self, query: Any, columns: list[str]) -> pd.DataFrame:
        """Run a SQLAlchemy select on the driver's cursor and build a frame from plain tuples.

        The statement is compiled by SQLAlchemy with bound parameters; skipping its Row
        objects makes a million-row read several times faster.
        """
        import pandas as pd

        compiled = query.compile(dialect=self.engine.dialect, compile_kwargs={"render_postcompile": True})
        with self.engine.connect() as conn:
            cursor = conn.connection.driver_connection.cursor()  # type: ignore[union-attr]
            try:
                if compiled.positiontup is not None:
                    cursor.execute(str(compiled), tuple(compiled.params[name] for name in compiled.positiontup))
                else:
                    cursor.execute(str(compiled), compiled.params)
                data = cursor.fetchall()
            finally:
                cursor.close()
        return pd.DataFrame.from_records(data, columns=columns, coerce_float=True)

    def artifacts_frame(self, run_ids: Sequence[int] | None = None) -> pd.DataFrame:
        import pandas as pd

        query = select(Artifact.run_id, Artifact.kind, Artifact.path, Artifact.created_at).order_by(Artifact.id)
        if run_ids is not None:
            query = query.where(Artifact.run_id.in_(list(run_ids)))
        with Session(self.engine) as s:
            rows = s.execute(query).all()
        return pd.DataFrame([tuple(r) for r in rows], columns=["run_id", "kind", "path", "created_at"])


def _missing_driver(url: str, backend: str, exc: ImportError) -> str:
    module = exc.name or str(exc)
    if backend != "postgresql":
        return f"--db {url}: the database driver is not installed (no module {module!r}); install it with pip"
    if module == "psycopg":
        return f"--db {url}: the PostgreSQL driver psycopg is not installed; {CLUSTER_EXTRA}"
    return (f"--db {url}: this URL asks for the driver {module!r}, which is not installed; "
            f"use postgresql+psycopg://… (psycopg 3, from {CLUSTER_EXTRA})")


def _prefix_end(prefix: str) -> str:
    """The smallest string greater than every string that starts with ``prefix``."""
    return prefix[:-1] + chr(ord(prefix[-1]) + 1)


def _retry_locked(fn: Callable[[], object], timeout_s: float = SQLITE_BUSY_TIMEOUT_S) -> None:
    """Call ``fn`` until SQLite stops answering "database is locked".

    SQLite's busy timeout does not cover every lock: when a new file is switched to WAL by
    many processes at once, or a lock upgrade would deadlock, it answers at once.
    """
    deadline = time.monotonic() + timeout_s
    delay = 0.005
    while True:
        try:
            fn()
            return
        except (sqlite3.OperationalError, OperationalError) as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
        time.sleep(delay)
        delay = min(delay * 2, 0.2)


def _configure_sqlite(engine: Engine) -> None:
    """WAL, busy timeout, and BEGIN IMMEDIATE for every transaction (SQLAlchemy's pysqlite recipe)."""

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # let us emit BEGIN ourselves
        cursor = dbapi_conn.cursor()
        cursor.execute("PRAGMA busy_timeout = 60000")  # = SQLITE_BUSY_TIMEOUT_S
        _retry_locked(lambda: cursor.execute("PRAGMA journal_mode = WAL"))
        cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")
