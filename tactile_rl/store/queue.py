"""The queue: runs in, claimed by one worker at a time under a lease, out as done, failed
or interrupted, with the dependency graph between runs (``run_needs``).

Every write a worker makes names its :class:`Lease`; the store checks the lease inside the
write's transaction, so a worker that lost its run (paused past its lease, cut off,
requeued by hand) cannot add metrics, artifacts or a final status to it. A mixin of
:class:`~tactile_rl.store.Store`.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
from collections.abc import Callable, Iterable, Sequence
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, Engine, Select, and_, delete, func, insert, select, update
from sqlalchemy.orm import InstrumentedAttribute, Session, aliased
from sqlalchemy.orm.util import AliasedClass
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
)
from tactile_rl.store.records import CheckpointRef, EnqueueResult, HeldRun, Lease, RunInfo, RunLost

Needed = aliased(Run, name="needed")
"""The runs table again, as the needed side of :class:`RunNeed`."""

# PostgreSQL advisory lock (transaction-scoped) that serialises enqueueing; SQLite needs
# none: every transaction there holds the database's write lock.
ENQUEUE_LOCK_KEY = 0x74726C01
METRICS_COPY = "COPY metrics (run_id, step, key, value, wall_s) FROM STDIN (FORMAT BINARY)"
"""PostgreSQL's bulk load of a metric batch (a fixed statement; the rows travel as data, in
binary so that the server parses no text)."""
METRICS_COPY_TYPES = ["int4", "int4", "varchar", "float8", "float8"]
"""The PostgreSQL types of those columns, as the ``metrics`` table declares them."""
METRICS_STAGE = ("CREATE TEMPORARY TABLE IF NOT EXISTS trl_metrics_in "
                 "(n int4, run_id int4, step int4, key varchar(128), value float8, wall_s float8) ON COMMIT DELETE ROWS")
"""A batch some of whose rows are stored already goes through this session's temporary
table (emptied at each commit) ..."""
METRICS_STAGE_COPY = "COPY trl_metrics_in (n, run_id, step, key, value, wall_s) FROM STDIN (FORMAT BINARY)"
METRICS_MERGE = ("INSERT INTO metrics (run_id, step, key, value, wall_s) "
                 "SELECT run_id, step, key, value, wall_s FROM trl_metrics_in ORDER BY n "
                 "ON CONFLICT (run_id, key, step) DO NOTHING")
"""... into ``metrics`` in the batch's order, leaving out every row whose (run, key, step) is there."""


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


def held_by(lease: Lease) -> ColumnElement[bool]:
    """The lease predicate: the run is running under ``lease``'s attempt and worker."""
    return and_(Run.id == lease.run_id, Run.attempt_id == lease.attempt_id, Run.worker == lease.worker,
                Run.status == RunStatus.RUNNING)


def ready() -> ColumnElement[bool]:
    """Whether a runs row is ready to run: queued, and waiting on no run it needs (a run waits
    while a run it needs, ``RunNeed``, is not done). The store's one test of readiness: a
    worker's claim (:func:`next_claimable`) and :meth:`QueueMixin.ready_runs` both use it."""
    # The waiting query correlates on the outer runs row.
    waiting = (
        select(RunNeed.id).join(Needed, Needed.id == RunNeed.needs_id)
        .where(RunNeed.run_id == Run.id, Needed.status != RunStatus.DONE)
        .exists()
    )
    return and_(Run.status == RunStatus.QUEUED, ~waiting)


def next_claimable(run_ids: Sequence[int] | None) -> Select[int]:
    """The oldest ready run (among ``run_ids`` if given), locked for the claim."""
    # PostgreSQL: skip rows another worker's claim has locked instead of queueing
    # behind it; SQLite has no row locks (BEGIN IMMEDIATE serialises claims).
    query = select(Run.id).where(ready()).order_by(Run.id).limit(1).with_for_update(skip_locked=True, of=Run)
    if run_ids is not None:
        query = query.where(Run.id.in_(list(run_ids)))
    return query



def _appended(warnings: str | None, line: str) -> str:
    """The run's warnings with ``line`` after them."""
    return f"{warnings}\n{line}" if warnings else line


def lease_expired(heartbeat_at: datetime | None, own_lease_s: float | None, default_lease_s: float,
                  now: datetime) -> bool:
    """Whether a running run's worker has been silent past its lease: its own (``own_lease_s``,
    kept with the attempt) or, where the attempt recorded none, ``default_lease_s``. A run
    with no heartbeat on record (only a store older than heartbeats has one) never expires,
    as before."""
    lease_s = own_lease_s if own_lease_s is not None else default_lease_s
    return heartbeat_at is not None and heartbeat_at < now - timedelta(seconds=lease_s)

class QueueMixin:
    """Enqueue, claim, heartbeat, finish and requeue runs; the writes a lease fences."""

    engine: Engine
    has_schema: bool
    clock: Callable[[], datetime]
    """Now, in UTC without tzinfo: the time of claims, heartbeats, finishes and leases
    (:class:`~tactile_rl.store.Store`'s, injectable)."""
    _unconfirmed: dict[tuple[Any, ...], Any]
    """Writes of this store object whose COMMIT may or may not have gone through (the
    connection died before its reply): what the same write, repeated (``db_retry``), checks
    first, so that it is made once. Keyed by the write and its arguments."""

    def _lock(self, conn: Connection | Session, key: int) -> None:
        """Hold PostgreSQL advisory lock ``key`` until the transaction ends (no-op on SQLite)."""
        if self.engine.dialect.name == "postgresql":
            conn.execute(select(func.pg_advisory_xact_lock(key)))

    # ---------------------------------------------------------------- enqueueing
    def enqueue(self, keys: Iterable[Any], *, force: bool = False, stop_at: int | None = None) -> EnqueueResult:
        """Insert runs for ``keys`` (``specs.RunKey``) or requeue existing ones.

        Done runs are skipped unless ``force``; interrupted and failed runs are requeued
        with their attempt counter reset; queued and running runs are left alone. The runs
        a key needs (``key.needs``) are enqueued first the same way, never forced, and
        linked to it (:class:`RunNeed`); their ids are in the result too.
        ``stop_at``: the stop point of every run of ``keys`` that is not done (``runs.stop_at``;
        None: to the end). A run stopped at that point or later is left as it is
        (``skipped_stopped``); one stopped earlier is queued again to go on to the new point. A
        running run keeps the stop point it started with until its next attempt. The runs
        they need always run to their end (a dependant waits for them to be done).
        Concurrent enqueues of the same keys are serialised (SQLite's write lock, an
        advisory lock on PostgreSQL), so each key gets exactly one run.
        """
        result = EnqueueResult([], [], [])
        now = self.clock()
        revision = git_revision()
        seen: dict[tuple[Any, ...], int] = {}

        def put(s: Session, key: Any, force: bool, stop: int | None) -> int:
            ident = (key.experiment, key.task, key.seed, key.budget, key.settings_hash)
            if ident in seen:
                return seen[ident]
            needed = [put(s, n, False, None) for n in getattr(key, "needs", ())]
            run_id = seen[ident] = self._enqueue_one(s, key, force, stop, now, revision, result)
            for needs_id in needed:
                if s.scalar(select(RunNeed.id).where(RunNeed.run_id == run_id,
                                                     RunNeed.needs_id == needs_id)) is None:
                    s.add(RunNeed(run_id=run_id, needs_id=needs_id))
            return run_id

        with Session(self.engine) as s, s.begin():
            self._lock(s, ENQUEUE_LOCK_KEY)
            for key in keys:
                put(s, key, force, stop_at)
        return result

    def _enqueue_one(self, s: Session, key: Any, force: bool, stop_at: int | None, now: datetime,
                     revision: str | None, result: EnqueueResult) -> int:
        """Insert or requeue the run of one key (see :meth:`enqueue`); its id, also added to
        the matching list of ``result``."""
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
            self._note_changed_settings(s, key, result)
            run = Run(
                experiment=key.experiment, family=key.family, task=key.task, seed=key.seed,
                budget=key.budget, settings_hash=key.settings_hash, settings=dict(key.settings),
                status=RunStatus.QUEUED, attempts=0, created_at=now,
                package_version=__version__, git_revision=revision, stop_at=stop_at,
                overrides=list(getattr(key, "overrides", ())) or None,
            )
            s.add(run)
            s.flush()
            result.queued.append(run.id)
            return run.id
        if existing.status in (RunStatus.QUEUED, RunStatus.RUNNING):
            existing.stop_at = stop_at
            result.skipped_active.append(existing.id)
        elif existing.status == RunStatus.DONE and not force:
            result.skipped_done.append(existing.id)
        elif (existing.status == RunStatus.STOPPED and not force and stop_at is not None
              and existing.stop_at is not None and existing.stop_at >= stop_at):
            result.skipped_stopped.append(existing.id)
        else:
            if force and existing.status == RunStatus.DONE:
                # A forced redo starts clean: old metrics would mix with new ones.
                s.execute(delete(Metric).where(Metric.run_id == existing.id))
                s.execute(delete(Artifact).where(Artifact.run_id == existing.id))
                s.execute(delete(Attempt).where(Attempt.run_id == existing.id))
                existing.warning = None
            existing.status = RunStatus.QUEUED
            existing.stop_at = stop_at
            existing.attempts = 0
            existing.error = None
            existing.worker = None
            existing.package_version = __version__
            existing.git_revision = revision
            result.queued.append(existing.id)
        return existing.id

    @staticmethod
    def _note_changed_settings(s: Session, key: Any, result: EnqueueResult) -> None:
        """Where the store holds runs of ``key``'s experiment, task, seed and budget under
        other settings, add the fields that differ from the newest of them to
        ``result.changed_settings``."""
        earlier = s.scalar(
            select(Run.settings).where(
                Run.experiment == key.experiment, Run.task == key.task, Run.seed == key.seed,
                Run.budget == key.budget, Run.settings_hash != key.settings_hash,
            ).order_by(Run.id.desc()).limit(1)
        )
        if earlier is None:
            return
        neutral = getattr(key, "neutral_settings", {})  # a field added since: the earlier run had its value
        earlier = {**neutral, **earlier}
        new = {**neutral, **json.loads(json.dumps(dict(key.settings)))}  # as the JSON column gives it back
        fields = {name for name in {*earlier, *new} if name not in earlier or name not in new
                  or earlier[name] != new[name]}
        noted = result.changed_settings.setdefault(key.experiment, [])
        noted[:] = sorted({*noted, *fields})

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
        # A claim of ``worker`` whose reply was lost (its connection died at COMMIT) may have
        # gone through: then the run it took is the answer, not a second run.
        unconfirmed = self._unconfirmed.pop(("claim", worker), None)
        if unconfirmed is not None:
            claimed = self._claimed_at(worker, unconfirmed)
            if claimed is not None:
                return claimed
        self.fail_blocked()
        while True:
            now = self.clock()
            claimed = None
            self._unconfirmed[("claim", worker)] = now  # until the COMMIT is answered
            with Session(self.engine) as s, s.begin():
                run_id = s.scalar(next_claimable(run_ids))
                if run_id is None:
                    self._unconfirmed.pop(("claim", worker), None)
                    return None
                result = s.execute(
                    update(Run)
                    .where(Run.id == run_id, Run.status == RunStatus.QUEUED)
                    .values(
                        status=RunStatus.RUNNING, worker=worker, attempts=Run.attempts + 1,
                        started_at=now, heartbeat_at=now, finished_at=None, error=None,
                    )
                )
                if result.rowcount == 1:  # type: ignore[attr-defined]
                    number = 1 + (s.scalar(select(func.max(Attempt.number)).where(Attempt.run_id == run_id)) or 0)
                    attempt = Attempt(run_id=run_id, number=number, worker=worker, started_at=now,
                                      lease_s=lease_s, status=AttemptStatus.RUNNING)
                    s.add(attempt)
                    s.flush()
                    s.execute(update(Run).where(Run.id == run_id).values(attempt_id=attempt.id))
                    run = s.get(Run, run_id)
                    assert run is not None
                    s.refresh(run)
                    claimed = RunInfo.of(run)
                # else another worker claimed it between our select and update: try the next
            self._unconfirmed.pop(("claim", worker), None)  # committed, and the reply came
            if claimed is not None:
                return claimed

    def _claimed_at(self, worker: str, started_at: datetime) -> RunInfo | None:
        """The run ``worker``'s claim at ``started_at`` took, if that claim committed and its
        attempt still holds the run (a claim's time is its attempt's ``started_at``)."""
        with Session(self.engine) as s:
            run = s.scalar(
                select(Run).join(Attempt, Attempt.id == Run.attempt_id)
                .where(Attempt.worker == worker, Attempt.started_at == started_at,
                       Run.worker == worker, Run.status == RunStatus.RUNNING)
            )
            return RunInfo.of(run) if run is not None else None

    def _held(self, s: Session, lease: Lease) -> bool:
        """Whether ``lease`` still holds its run; locks the run row until the transaction ends
        (PostgreSQL ``FOR SHARE``: a concurrent requeue waits for this write to commit)."""
        return s.scalar(
            select(Run.id).where(held_by(lease)).with_for_update(read=True)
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
                update(Run).where(held_by(lease)).values(heartbeat_at=self.clock())
            )
            return bool(result.rowcount)  # type: ignore[attr-defined]

    def finish(self, lease: Lease, status: RunStatus, error: str | None = None) -> bool:
        """Close a run we hold with ``done``, ``failed``, ``interrupted`` or ``stopped``.

        Returns False, and changes nothing, when the run is no longer held by ``lease``.
        """
        if status not in ENDED_STATUSES:
            raise ValueError(f"a run ends done, failed, interrupted or stopped, not {status!r}")
        now = self.clock()
        with Session(self.engine) as s, s.begin():
            result = s.execute(
                update(Run).where(held_by(lease))
                .values(status=status, finished_at=now, heartbeat_at=now, error=error, attempt_id=None)
            )
            if not result.rowcount:  # type: ignore[attr-defined]
                # The same finish again, after its COMMIT went through and the reply was lost:
                # the attempt says it ended so (only this attempt's finish writes that status
                # on it; losing the run ends it ``lost`` or ``requeued``).
                ended = s.scalar(select(Attempt.status).where(Attempt.id == lease.attempt_id,
                                                              Attempt.worker == lease.worker,
                                                              Attempt.ended_at.is_not(None)))
                if ended != status.value:
                    return False
            else:
                s.execute(update(Attempt).where(Attempt.id == lease.attempt_id).values(ended_at=now, status=status.value))
        if status == RunStatus.FAILED:
            self.fail_blocked()
        return True

    # ---------------------------------------------------------------- dependencies
    def ready_runs(self, run_ids: Sequence[int] | None = None) -> list[RunInfo]:
        """The runs (among ``run_ids`` if given) that a worker may claim now, oldest first:
        queued, with every run they need done (:func:`ready`, the test ``claim_next`` makes).
        Runs that need a failed run are failed first (:meth:`fail_blocked`), as a claim does.
        For an executor that hands runs out itself (one Ray task per run)."""
        self.fail_blocked()
        with Session(self.engine) as s:
            query = select(Run).where(ready()).order_by(Run.id)
            if run_ids is not None:
                query = query.where(Run.id.in_(list(run_ids)))
            return [RunInfo.of(r) for r in s.scalars(query)]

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
                            status=RunStatus.FAILED, finished_at=self.clock(),
                            error=f"needs run {dependency.id} ({dependency.experiment}/{dependency.task}/"
                                  f"seed{dependency.seed}/{dependency.budget}), which failed: {reason}",
                        )
                    )
                    failed.append(run_id)

    def needs_of(self, run_id: int) -> list[RunInfo]:
        """The runs ``run_id`` needs, by id."""
        return self._linked(Needed, RunNeed.needs_id, RunNeed.run_id == run_id)

    def needed_by(self, run_id: int) -> list[RunInfo]:
        """The runs that need ``run_id``, by id."""
        return self._linked(Run, RunNeed.run_id, RunNeed.needs_id == run_id)

    def _linked(self, side: type[Run] | AliasedClass[Run], link: InstrumentedAttribute[int],
                where: ColumnElement[bool]) -> list[RunInfo]:
        """The runs on ``side`` of the ``run_needs`` rows that match ``where``, by id."""
        if not self.has_schema:
            return []
        with Session(self.engine) as s:
            rows = s.scalars(select(side).join(RunNeed, link == side.id).where(where).order_by(side.id)).all()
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
        ended = run.heartbeat_at if how == AttemptStatus.LOST and run.heartbeat_at else self.clock()
        if run.attempt_id is not None:
            s.execute(update(Attempt).where(Attempt.id == run.attempt_id).values(ended_at=ended, status=how.value))
        run.attempt_id = None
        if max_attempts is not None and run.attempts >= max_attempts:
            run.status = RunStatus.FAILED
            run.error = f"{error}; gave up after {run.attempts} attempts"
            run.finished_at = self.clock()
            return False
        run.status = RunStatus.QUEUED
        run.error = f"requeued: {error}"
        return True

    def requeue_stale(self, lease_s: float, max_attempts: int) -> tuple[list[int], list[int]]:
        """Runs whose worker stopped heartbeating: requeue them, or fail them past ``max_attempts``.

        A run is stale once its worker has been silent for that worker's own lease (kept with
        the attempt); ``lease_s``, the caller's, stands in for attempts that recorded none. So
        a worker with a short lease never takes runs from a healthy one that heartbeats at a
        long lease's pace, and ``trl status`` (:meth:`held_runs`) tells the same time.

        Returns (requeued ids, failed ids).
        """
        requeued: list[int] = []
        failed: list[int] = []
        now = self.clock()
        with Session(self.engine) as s:
            candidates = [run_id for run_id, heartbeat, own in s.execute(
                select(Run.id, Run.heartbeat_at, Attempt.lease_s)
                .outerjoin(Attempt, Attempt.id == Run.attempt_id)
                .where(Run.status == RunStatus.RUNNING)
            ).all() if lease_expired(heartbeat, own, lease_s, now)]
        if not candidates:
            return requeued, failed
        with Session(self.engine) as s, s.begin():
            locked = s.scalars(
                select(Run).where(Run.id.in_(candidates), Run.status == RunStatus.RUNNING)
                .order_by(Run.id).with_for_update()
            ).all()
            for run in locked:
                own = s.scalar(select(Attempt.lease_s).where(Attempt.id == run.attempt_id))
                if not lease_expired(run.heartbeat_at, own, lease_s, self.clock()):
                    continue  # it heartbeated between the read and the lock
                error = f"worker {run.worker} stopped heartbeating"
                if self._release(s, run, AttemptStatus.LOST, error, max_attempts):
                    requeued.append(run.id)
                else:
                    failed.append(run.id)
        return requeued, failed

    def requeue_worker(self, worker: str, max_attempts: int, reason: str,
                       run_ids: Sequence[int] | None = None) -> tuple[list[int], list[int]]:
        """Runs held by ``worker`` (only ``run_ids`` among them, if given), known to be gone (its
        process or node died): requeue them now, without waiting for the lease, or fail them
        past ``max_attempts``.

        Returns (requeued ids, failed ids).
        """
        requeued: list[int] = []
        failed: list[int] = []
        query = select(Run).where(Run.status == RunStatus.RUNNING, Run.worker == worker)
        if run_ids is not None:
            query = query.where(Run.id.in_(list(run_ids)))
        with Session(self.engine) as s, s.begin():
            held = s.scalars(query.order_by(Run.id).with_for_update()).all()
            for run in held:
                if self._release(s, run, AttemptStatus.LOST, reason, max_attempts):
                    requeued.append(run.id)
                else:
                    failed.append(run.id)
        return requeued, failed

    def end_lost_attempt(self, lease: Lease) -> None:
        """A fenced worker's own attempt, taken from it (requeued, or lost past its lease): its
        end set to now, when the worker stopped working on it, where the store ended it earlier
        (at its last heartbeat, or at the hand requeue), so that the attempt's time counts whole.
        Only that attempt's row, never the run: the run belongs to whoever holds it now."""
        now = self.clock()
        with Session(self.engine) as s, s.begin():
            s.execute(update(Attempt).where(
                Attempt.id == lease.attempt_id, Attempt.run_id == lease.run_id, Attempt.worker == lease.worker,
                Attempt.status != AttemptStatus.RUNNING.value, Attempt.ended_at < now,
            ).values(ended_at=now))

    def running_holders(self) -> list[tuple[int, str, datetime]]:
        """``(run id, worker, when its attempt began)`` of every running run: what a command
        checks against the processes of its own host (``runner.liveness``)."""
        with Session(self.engine) as s:
            rows = s.execute(
                select(Run.id, Run.worker, Attempt.started_at).join(Attempt, Attempt.id == Run.attempt_id)
                .where(Run.status == RunStatus.RUNNING).order_by(Run.id)
            ).all()
        return [(run_id, worker, started) for run_id, worker, started in rows if worker]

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

    def hold(self, run_ids: Sequence[int], reason: str = "held by hand (trl hold)") -> list[int]:
        """Hold queued runs back: each becomes ``interrupted``, which no worker claims, with
        ``reason`` as its error, until :meth:`requeue` (``trl requeue``) or an enqueue of its
        key (``trl run`` / ``trl queue``) queues it again; a checkpoint it had is kept, so it
        resumes. Runs that need a held run wait for it. Runs not queued are left alone.
        Returns the ids held."""
        held: list[int] = []
        with Session(self.engine) as s, s.begin():
            runs = s.scalars(
                select(Run).where(Run.id.in_(list(run_ids)), Run.status == RunStatus.QUEUED)
                .order_by(Run.id).with_for_update()
            ).all()
            for run in runs:
                run.status = RunStatus.INTERRUPTED
                run.error = f"{reason}; `trl requeue {run.id}` releases it"
                held.append(run.id)
        return held

    def held_runs(self, run_ids: Sequence[int] | None = None, default_lease_s: float = 60.0) -> list[HeldRun]:
        """Running runs whose worker has been silent for half its lease or more (two missed
        heartbeats at one per quarter lease): still held by it, until the lease runs out and
        the next worker or command requeues them."""
        now = self.clock()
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
                lease = timedelta(seconds=lease_s if lease_s is not None else default_lease_s)
                if run.heartbeat_at is None or now - run.heartbeat_at < lease / 2:
                    continue
                info = RunInfo.of(run)
                held.append(HeldRun(run.id, info.label, run.worker or "?", run.heartbeat_at, run.heartbeat_at + lease))
        return held

    # -------------------------------------------------------------------- writing
    def write_metrics(self, lease: Lease, rows: Sequence[tuple[int, str, float, float]]) -> None:
        """Insert ``(step, key, value, wall_s)`` rows in one transaction, if ``lease`` still
        holds the run; else raise :class:`RunLost` and write nothing.

        Exactly once: a row whose (run, key, step) is stored already is left out (the batch
        written again after its COMMIT's reply was lost adds nothing). SQLite: one
        ``INSERT OR IGNORE`` executemany. PostgreSQL: one binary ``COPY`` into ``metrics``,
        which the unique key refuses whole when any row is there already; only then the batch
        goes again through a temporary table and ``INSERT … ON CONFLICT DO NOTHING``, so the
        usual batch keeps COPY's speed."""
        if not rows:
            return
        clean = [(step, key, None if value is None or math.isnan(value) else value, wall)
                 for step, key, value, wall in rows]
        if self.engine.dialect.name == "postgresql":
            from psycopg.errors import UniqueViolation

            try:
                self._copy_metrics(lease, clean, METRICS_COPY, None)
            except UniqueViolation:  # rolled back whole: some rows are stored already
                self._copy_metrics(lease, clean, METRICS_STAGE_COPY, METRICS_MERGE)
            return
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, f"{len(rows)} metric rows")
            s.execute(insert(Metric).prefix_with("OR IGNORE"), [
                {"run_id": lease.run_id, "step": step, "key": key, "value": value, "wall_s": wall}
                for step, key, value, wall in clean
            ])

    def _copy_metrics(self, lease: Lease, rows: Sequence[tuple[int, str, float | None, float]], copy_sql: str,
                      merge_sql: str | None) -> None:
        """PostgreSQL: the fence check, then ``copy_sql`` streams the rows (one round trip,
        binary: the server parses no text) and ``merge_sql``, if any, moves them from the
        temporary table into ``metrics``; one transaction."""
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, f"{len(rows)} metric rows")
            cursor = s.connection().connection.driver_connection.cursor()  # type: ignore[union-attr]
            if merge_sql is None:
                with cursor.copy(copy_sql) as copy:
                    copy.set_types(METRICS_COPY_TYPES)
                    for step, key, value, wall in rows:
                        copy.write_row((lease.run_id, step, key, value, wall))
                return
            cursor.execute(METRICS_STAGE)
            with cursor.copy(copy_sql) as copy:
                copy.set_types(["int4", *METRICS_COPY_TYPES])
                for n, (step, key, value, wall) in enumerate(rows):
                    copy.write_row((n, lease.run_id, step, key, value, wall))
            cursor.execute(merge_sql)

    def add_artifact(self, lease: Lease, kind: str, path: str | Path, size: int | None = None,
                     sha256: str | None = None) -> None:
        """Record a file the attempt holding the run wrote (with its ``size`` and ``sha256``,
        which a resume checks); :class:`RunLost` if it lost the run. A checkpoint's
        ``metric_mark`` is the run's highest metric id at this moment.

        Exactly once: where the run's newest artifact of ``kind`` is this one already (path,
        size, sha256 and mark), nothing is added. A unique key on the path would be wrong: a
        resume that fell back from a damaged checkpoint records the same path again, rewritten,
        with a new digest and mark, and that record must count."""
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, f"{kind} artifact")
            mark = None
            if kind == "checkpoint":
                mark = s.scalar(select(func.max(Metric.id)).where(Metric.run_id == lease.run_id)) or 0
            newest = s.execute(
                select(Artifact.path, Artifact.size, Artifact.sha256, Artifact.metric_mark)
                .where(Artifact.run_id == lease.run_id, Artifact.kind == kind)
                .order_by(Artifact.id.desc()).limit(1)
            ).first()
            if newest is not None and tuple(newest) == (str(path), size, sha256, mark):
                # Recorded already, word for word: this is the same record again (its first
                # COMMIT went through, the reply was lost). A second row would say nothing more.
                return
            s.add(Artifact(run_id=lease.run_id, kind=kind, path=str(path), created_at=self.clock(),
                           metric_mark=mark, size=size, sha256=sha256))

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
        """Append a line to the run's warnings (``trl show``); :class:`RunLost` if it lost the run.

        Exactly once: while the same line's last append is unconfirmed (its connection died
        before the COMMIT's reply came), the append is made only if the warnings are not
        already what it would have made of them. (The same line from another attempt, later,
        is appended: it happened again.)"""
        pending = ("warning", lease, text)
        with Session(self.engine) as s, s.begin():
            self._check_held(s, lease, "warning")
            run = s.get(Run, lease.run_id)
            assert run is not None
            if pending in self._unconfirmed and run.warning == _appended(self._unconfirmed[pending], text):
                self._unconfirmed.pop(pending)
                return  # the unconfirmed append went through
            self._unconfirmed[pending] = run.warning
            run.warning = _appended(run.warning, text)
        self._unconfirmed.pop(pending, None)  # committed, and the reply came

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
