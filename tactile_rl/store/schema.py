"""The store's schema: its version as one number, and one ordered list of migrations.

A new store gets every table at once (``Base.metadata.create_all``) and the current
version. An older store is brought up to date when it is opened, one migration at a time,
each in one transaction that holds the schema lock (SQLite's write lock; a
transaction-scoped advisory lock on PostgreSQL) and first re-reads the version, so many
processes opening an old store at once upgrade it exactly once. A store newer than this
trl is refused. (The layout follows sqlite-utils' ``migrations``: a list of numbered
steps, applied in order, each recorded.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy import (
    Connection,
    Engine,
    and_,
    case,
    delete,
    func,
    insert,
    inspect,
    literal,
    select,
    text,
    update,
)

from tactile_rl.store.models import (
    ENDED_STATUSES,
    Attempt,
    AttemptStatus,
    Base,
    Metric,
    MetricDuplicate,
    Run,
    RunStatus,
    SchemaVersion,
    utcnow,
)

SCHEMA_LOCK_KEY = 0x74726C00
"""PostgreSQL advisory-lock key that schema creation and migrations hold."""


class SchemaError(RuntimeError):
    """The database holds no trl store, or one this trl cannot read."""


@dataclass(frozen=True)
class Migration:
    version: int
    """The version a store has after this step."""
    what: str
    apply: Callable[[Connection], str | None]
    """The step, in the migration's transaction; what it returns is a note for the user
    (``ensure_schema``'s ``notes``: ``Store.open`` logs each as a warning)."""


def lock(conn: Connection, engine: Engine) -> None:
    """Hold the schema lock until the transaction ends (SQLite: its write lock already)."""
    if engine.dialect.name == "postgresql":
        conn.execute(select(func.pg_advisory_xact_lock(SCHEMA_LOCK_KEY)))


def _add_columns(conn: Connection, table: str, columns: dict[str, str]) -> None:
    have = {c["name"] for c in inspect(conn).get_columns(table)}
    for name, sql_type in columns.items():
        if name not in have:
            conn.execute(text(f"ALTER TABLE {table} ADD COLUMN {name} {sql_type}"))


def _to_2(conn: Connection) -> str | None:
    """``runs.attempt_id`` and the ``attempts`` table, with one attempt row per run that
    ever started (its last attempt; earlier ones were not recorded)."""
    _add_columns(conn, "runs", {"attempt_id": "INTEGER"})
    Attempt.__table__.create(conn, checkfirst=True)  # type: ignore[attr-defined]
    ended = case((Run.status == RunStatus.RUNNING, None), else_=func.coalesce(Run.finished_at, Run.heartbeat_at))
    status = case((Run.status.in_(list(ENDED_STATUSES)), Run.status), else_=AttemptStatus.LOST.value)
    conn.execute(insert(Attempt).from_select(
        ["run_id", "number", "worker", "started_at", "ended_at", "status"],
        select(Run.id, func.coalesce(Run.attempts, 1), func.coalesce(Run.worker, "unknown"),
               Run.started_at, ended, status).where(Run.started_at.is_not(None)),
    ))
    latest = select(func.max(Attempt.id)).where(Attempt.run_id == Run.id).scalar_subquery()
    conn.execute(update(Run).where(Run.status == RunStatus.RUNNING).values(attempt_id=latest))
    return None


def _to_3(conn: Connection) -> str | None:
    """Verified checkpoints: ``artifacts.size`` and ``artifacts.sha256`` (what was written;
    rows from before stay NULL and are trusted as before), ``runs.warning`` (what a resume
    had to fall back on); and every table this version has that the store lacks
    (``run_needs`` in stores written before dependencies, ``calibrations``)."""
    _add_columns(conn, "artifacts", {"size": "BIGINT", "sha256": "VARCHAR(64)"})
    _add_columns(conn, "runs", {"warning": "TEXT"})
    Base.metadata.create_all(conn)  # checkfirst: only the missing tables
    return None


def _to_4(conn: Connection) -> str | None:
    """Stop points: ``runs.stop_at`` (NULL in every run from before: they run to their end)."""
    _add_columns(conn, "runs", {"stop_at": "INTEGER"})
    return None


def _to_5(conn: Connection) -> str | None:
    """Writes exactly once: (run, key, step) unique in ``metrics``, so that a metric batch
    written again after its reply was lost adds nothing. A store written before may hold a
    row twice (that very fault): of each (run, key, step) the first row (lowest id) stays, and
    every later one is moved, as it was, to ``metrics_duplicates`` — never deleted — and
    the note returned says how many (``Store.open`` reports it). The non-unique index of
    the same columns is replaced by the unique one (same name)."""
    MetricDuplicate.__table__.create(conn, checkfirst=True)  # type: ignore[attr-defined]
    first = (
        select(Metric.run_id, Metric.key, Metric.step, func.min(Metric.id).label("keep"))
        .group_by(Metric.run_id, Metric.key, Metric.step)
        .having(func.count() > 1)
        .subquery()
    )
    later = (
        select(Metric.id, Metric.run_id, Metric.step, Metric.key, Metric.value, Metric.wall_s, literal(utcnow()))
        .join(first, and_(Metric.run_id == first.c.run_id, Metric.key == first.c.key,
                          Metric.step == first.c.step, Metric.id > first.c.keep))
    )
    conn.execute(insert(MetricDuplicate).from_select(["id", "run_id", "step", "key", "value", "wall_s", "moved_at"],
                                                     later))
    moved = conn.scalar(select(func.count()).select_from(MetricDuplicate)) or 0  # a new table: these only
    if moved:
        conn.execute(delete(Metric).where(Metric.id.in_(select(MetricDuplicate.id))))
    conn.execute(text("DROP INDEX IF EXISTS ix_metrics_run_key_step"))
    for index in Metric.__table__.indexes:  # type: ignore[attr-defined]
        index.create(conn, checkfirst=True)
    if not moved:
        return None
    return (f"{moved} duplicate metric row(s) (the same run, key and step as an earlier row, e.g. a write "
            "repeated after its reply was lost) moved to the table metrics_duplicates; the first of each "
            "stays in metrics (see docs/cluster.md, Writes exactly once)")


def _to_6(conn: Connection) -> str | None:
    """Settings given on the command line: ``runs.overrides`` (``--set``; NULL in every run
    from before: their settings all came from the registry)."""
    _add_columns(conn, "runs", {"overrides": "JSON"})
    return None


MIGRATIONS: tuple[Migration, ...] = (
    Migration(2, "attempts: one row per claim", _to_2),
    Migration(3, "artifact size and sha256, run warnings, run_needs and calibrations tables", _to_3),
    Migration(4, "run stop points (runs.stop_at)", _to_4),
    Migration(5, "metrics unique per (run, key, step); earlier duplicates moved to metrics_duplicates", _to_5),
    Migration(6, "settings given by --set (runs.overrides)", _to_6),
)
SCHEMA_VERSION = MIGRATIONS[-1].version


def _version(conn: Connection) -> int | None:
    return conn.scalar(select(func.max(SchemaVersion.version)))


def stored_version(engine: Engine) -> int | None:
    """The schema version a store holds; None where it holds no trl schema (a read only)."""
    with engine.connect() as conn:
        if not engine.dialect.has_table(conn, "schema_version"):
            return None
        return _version(conn)


def ensure_schema(engine: Engine, name: str, create: bool, notes: list[str] | None = None) -> bool:
    """Create the schema in a new store (``create``) or migrate an older one to
    :data:`SCHEMA_VERSION`; returns whether the store now has a schema. ``name``: how
    errors name the store (its URL without password); ``notes``: gets what the migrations
    applied here have to tell (once each, by the process that applied them)."""
    with engine.connect() as conn:
        has_runs = engine.dialect.has_table(conn, "runs")
        has_version = engine.dialect.has_table(conn, "schema_version")
    if has_runs and not has_version:
        raise SchemaError(f"--db {name}: holds a 'runs' table but no schema_version; not a trl store")
    if not has_version:
        if not create:
            return False
        with engine.begin() as conn:
            lock(conn, engine)
            Base.metadata.create_all(conn)  # checkfirst: a process that waited creates nothing
            if conn.scalar(select(func.count()).select_from(SchemaVersion)) == 0:
                conn.execute(insert(SchemaVersion).values(version=SCHEMA_VERSION, applied_at=utcnow()))
    with engine.connect() as conn:
        version = _version(conn)
    if version is None or version > SCHEMA_VERSION:
        raise SchemaError(f"--db {name}: store schema version {version}, this trl reads up to "
                          f"{SCHEMA_VERSION}; use the trl version that wrote it")
    for step in MIGRATIONS:
        if step.version <= version:
            continue
        note = None
        with engine.begin() as conn:
            lock(conn, engine)
            if (_version(conn) or 0) >= step.version:
                continue  # another process applied it while we waited for the lock
            note = step.apply(conn)
            conn.execute(insert(SchemaVersion).values(version=step.version, applied_at=utcnow()))
        if note and notes is not None:  # committed: say it
            notes.append(f"schema {step.version}: {note}")
    return True


__all__ = ["MIGRATIONS", "SCHEMA_LOCK_KEY", "SCHEMA_VERSION", "Migration", "SchemaError", "ensure_schema", "lock",
           "stored_version"]
