"""The results store: the only module that talks SQL (through SQLAlchemy, never string-built).

SQLite (the default) runs in WAL mode with a busy timeout, and every transaction
begins ``IMMEDIATE`` so that concurrent worker processes queue for the write lock
instead of failing with "database is locked" on a read-to-write upgrade.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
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
    SCHEMA_VERSION,
    Artifact,
    Base,
    Metric,
    Run,
    RunNeed,
    RunStatus,
    SchemaVersion,
)

if TYPE_CHECKING:  # workers write through the store without loading pandas
    import pandas as pd

Needed = aliased(Run, name="needed")
"""The runs table again, as the needed side of :class:`RunNeed`."""

SQLITE_BUSY_TIMEOUT_S = 60.0
# PostgreSQL advisory locks (transaction-scoped) that serialise schema creation and enqueueing;
# SQLite needs none: every transaction there holds the database's write lock.
SCHEMA_LOCK_KEY = 0x74726C00
ENQUEUE_LOCK_KEY = 0x74726C01
CLUSTER_EXTRA = "pip install 'tactile-rl[cluster]'"
"""What to install for a server database (psycopg 3) and Ray."""


class StoreError(RuntimeError):
    """The store cannot be opened or used (unreachable, unwritable, not a database)."""


def utcnow() -> datetime:
    return datetime.now(UTC).replace(tzinfo=None)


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

    @classmethod
    def of(cls, run: Run) -> RunInfo:
        values = {name: getattr(run, name) for name in cls.__dataclass_fields__}
        values["status"] = RunStatus(values["status"])
        return cls(**values)

    @property
    def label(self) -> str:
        return f"{self.experiment}/{self.task}/seed{self.seed}/{self.budget}"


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
        self.has_needs = False
        """Whether it holds the run-dependency table (a store of schema 1 written before
        dependencies existed, opened read-only, does not)."""

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, url: str, *, create: bool = True) -> Store:
        """Connect, check the URL is a usable database, create the schema if missing."""
        try:
            parsed = make_url(url)
        except ArgumentError:
            raise StoreError(f"--db {url!r} is not a database URL; use e.g. sqlite:///results.db") from None
        is_sqlite = parsed.get_backend_name() == "sqlite"
        if is_sqlite:
            db_path = parsed.database
            if db_path and db_path != ":memory:":
                parent = Path(db_path).expanduser().resolve().parent
                if not parent.is_dir():
                    raise StoreError(f"--db {url}: directory {parent} does not exist; create it or choose another path")
                if Path(db_path).exists() and not os.access(db_path, os.W_OK):
                    raise StoreError(f"--db {url}: file is not writable; fix its permissions or choose another path")
                if not Path(db_path).exists() and not os.access(parent, os.W_OK):
                    raise StoreError(f"--db {url}: directory {parent} is not writable; choose another path")
            engine = create_engine(
                url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S, "check_same_thread": False}
            )
            _configure_sqlite(engine)
        else:
            try:
                engine = create_engine(url, pool_pre_ping=True)
            except ImportError as exc:
                raise StoreError(_missing_driver(url, parsed.get_backend_name(), exc)) from None
            except ArgumentError as exc:
                raise StoreError(f"--db {url}: cannot use this database URL ({exc})") from None
        store = cls(engine, url)
        try:
            store._ensure_schema(create)
        except (OperationalError, DatabaseError) as exc:
            reason = str(exc.orig) if getattr(exc, "orig", None) else str(exc)
            engine.dispose()
            raise StoreError(f"--db {url}: cannot open the store ({reason.splitlines()[0]})") from None
        return store

    def _ensure_schema(self, create: bool) -> None:
        """Check the schema version; create the schema in a new store (``create``).

        Creation is one transaction that holds the database's write lock (SQLite's
        ``BEGIN IMMEDIATE``; a transaction-scoped advisory lock on PostgreSQL), so many
        processes opening a new store at once queue: the first creates tables and version
        row together, the others then find both.
        """
        with self.engine.connect() as conn:
            has_runs = self.engine.dialect.has_table(conn, "runs")
            has_version = self.engine.dialect.has_table(conn, "schema_version")
        if has_runs and not has_version:
            raise StoreError(f"--db {self.url}: holds a 'runs' table but no schema_version; not a trl store")
        if not has_version:
            if not create:
                return
            with self.engine.begin() as conn:
                self._lock(conn, SCHEMA_LOCK_KEY)
                Base.metadata.create_all(conn)  # checkfirst: a process that waited creates nothing
                if conn.scalar(select(func.count()).select_from(SchemaVersion)) == 0:
                    conn.execute(insert(SchemaVersion).values(version=SCHEMA_VERSION, applied_at=utcnow()))
        with Session(self.engine) as s:
            version = s.scalar(select(func.max(SchemaVersion.version)))
        if version != SCHEMA_VERSION:
            raise StoreError(
                f"--db {self.url}: store schema version {version}, this trl reads {SCHEMA_VERSION}; "
                "use a new store file or the trl version that wrote it"
            )
        if create:
            # Stores written before run dependencies existed get their (empty) table.
            with self.engine.begin() as conn:
                self._lock(conn, SCHEMA_LOCK_KEY)
                Base.metadata.create_all(conn, tables=[RunNeed.__table__])  # type: ignore[list-item]
        with self.engine.connect() as conn:
            self.has_needs = self.engine.dialect.has_table(conn, RunNeed.__tablename__)
        self.has_schema = True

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
    def claim_next(self, worker: str, run_ids: Sequence[int] | None = None) -> RunInfo | None:
        """Atomically move the oldest queued run (among ``run_ids`` if given) to running.

        ``SELECT … FOR UPDATE SKIP LOCKED`` on PostgreSQL, then a compare-and-set on the
        status column: two workers can never claim one run, on SQLite or on a server database.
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
                if result.rowcount == 1:  # type: ignore[attr-defined]
                    run = s.get(Run, run_id)
                    assert run is not None
                    s.refresh(run)
                    return RunInfo.of(run)

    def heartbeat(self, run_id: int, worker: str) -> bool:
        """Refresh a running run's lease; False if the run is no longer ours."""
        with Session(self.engine) as s, s.begin():
            result = s.execute(
                update(Run)
                .where(Run.id == run_id, Run.worker == worker, Run.status == RunStatus.RUNNING)
                .values(heartbeat_at=utcnow())
            )
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def finish(self, run_id: int, worker: str, status: RunStatus, error: str | None = None) -> None:
        """Close a run we hold with ``done``, ``failed`` or ``interrupted``."""
        with Session(self.engine) as s, s.begin():
            s.execute(
                update(Run)
                .where(Run.id == run_id, Run.worker == worker)
                .values(status=status, finished_at=utcnow(), heartbeat_at=utcnow(), error=error)
            )
        if status == RunStatus.FAILED:
            self.fail_blocked()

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
        if not self.has_needs:
            return []
        with Session(self.engine) as s:
            rows = s.scalars(select(Needed).join(RunNeed, RunNeed.needs_id == Needed.id)
                             .where(RunNeed.run_id == run_id).order_by(Needed.id)).all()
            return [RunInfo.of(r) for r in rows]

    def needed_by(self, run_id: int) -> list[RunInfo]:
        """The runs that need ``run_id``, by id."""
        if not self.has_needs:
            return []
        with Session(self.engine) as s:
            rows = s.scalars(select(Run).join(RunNeed, RunNeed.run_id == Run.id)
                             .where(RunNeed.needs_id == run_id).order_by(Run.id)).all()
            return [RunInfo.of(r) for r in rows]

    def waiting_counts(self) -> dict[tuple[str, str], tuple[int, list[str]]]:
        """(experiment, budget) → (queued runs waiting on a run they need, the experiments
        they need): what ``trl status`` shows beside the counts."""
        if not self.has_needs:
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

    def requeue_stale(self, lease_s: float, max_attempts: int) -> tuple[list[int], list[int]]:
        """Runs whose worker stopped heartbeating: requeue them, or fail them past ``max_attempts``.

        Returns (requeued ids, failed ids).
        """
        cutoff = utcnow() - timedelta(seconds=lease_s)
        requeued: list[int] = []
        failed: list[int] = []
        with Session(self.engine) as s, s.begin():
            stale = s.scalars(
                select(Run).where(Run.status == RunStatus.RUNNING, Run.heartbeat_at < cutoff)
            ).all()
            for run in stale:
                if run.attempts >= max_attempts:
                    run.status = RunStatus.FAILED
                    run.error = f"worker {run.worker} stopped heartbeating; gave up after {run.attempts} attempts"
                    run.finished_at = utcnow()
                    failed.append(run.id)
                else:
                    run.status = RunStatus.QUEUED
                    run.error = f"requeued: worker {run.worker} stopped heartbeating"
                    requeued.append(run.id)
        return requeued, failed

    def requeue_worker(self, worker: str, max_attempts: int, reason: str) -> tuple[list[int], list[int]]:
        """Runs held by ``worker``, known to be gone (its process or node died): requeue them
        now, without waiting for the lease, or fail them past ``max_attempts``.

        Returns (requeued ids, failed ids).
        """
        requeued: list[int] = []
        failed: list[int] = []
        with Session(self.engine) as s, s.begin():
            held = s.scalars(select(Run).where(Run.status == RunStatus.RUNNING, Run.worker == worker)).all()
            for run in held:
                if run.attempts >= max_attempts:
                    run.status = RunStatus.FAILED
                    run.error = f"{reason}; gave up after {run.attempts} attempts"
                    run.finished_at = utcnow()
                    failed.append(run.id)
                else:
                    run.status = RunStatus.QUEUED
                    run.error = f"requeued: {reason}"
                    requeued.append(run.id)
        return requeued, failed

    # -------------------------------------------------------------------- writing
    def write_metrics(self, run_id: int, rows: Sequence[tuple[int, str, float, float]]) -> None:
        """Insert ``(step, key, value, wall_s)`` rows in one transaction (one executemany)."""
        if not rows:
            return
        payload = [
            {"run_id": run_id, "step": step, "key": key,
             "value": None if (value is None or math.isnan(value)) else value, "wall_s": wall}
            for step, key, value, wall in rows
        ]
        with self.engine.begin() as conn:
            conn.execute(insert(Metric), payload)

    def add_artifact(self, run_id: int, kind: str, path: str | Path) -> None:
        with Session(self.engine) as s, s.begin():
            mark = None
            if kind == "checkpoint":
                mark = s.scalar(select(func.max(Metric.id)).where(Metric.run_id == run_id)) or 0
            s.add(Artifact(run_id=run_id, kind=kind, path=str(path), created_at=utcnow(), metric_mark=mark))

    def rewind_metrics(self, run_id: int, checkpoint: str | Path | None) -> int:
        """Before a new attempt: drop the metrics recorded after ``checkpoint`` (all of them
        when None), so the attempt's rows continue the checkpoint's without duplicates."""
        with Session(self.engine) as s, s.begin():
            query = delete(Metric).where(Metric.run_id == run_id)
            if checkpoint is not None:
                mark = s.scalar(
                    select(Artifact.metric_mark)
                    .where(Artifact.run_id == run_id, Artifact.kind == "checkpoint", Artifact.path == str(checkpoint))
                    .order_by(Artifact.id.desc())
                    .limit(1)
                )
                query = query.where(Metric.id > (mark or 0))
            result = s.execute(query)
            return int(result.rowcount or 0)  # type: ignore[attr-defined]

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


def _configure_sqlite(engine: Engine) -> None:
    """WAL, busy timeout, and BEGIN IMMEDIATE for every transaction (SQLAlchemy's pysqlite recipe)."""

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # let us emit BEGIN ourselves
        cursor = dbapi_conn.cursor()
        cursor.execute("PRAGMA busy_timeout = 60000")  # = SQLITE_BUSY_TIMEOUT_S
        cursor.execute("PRAGMA journal_mode = WAL")
        cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")
