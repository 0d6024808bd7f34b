"""A worker: claim a queued run, heartbeat while the family runs it, record the outcome.

The same loop runs in the CLI process (``--workers 1``) and in each process of the
local pool; only the ``emit`` callback that carries progress events differs.
"""

from __future__ import annotations

import hashlib
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from tactile_rl.families import get_family
from tactile_rl.families.base import (
    KEEP_CHECKPOINTS,
    SAFE_NAME,
    FamilyContract,
    Job,
    StopPointReached,
)
from tactile_rl.families.checkpoint import (
    checkpoint_index,
    is_legacy,
    legacy_message,
    prune_checkpoints,
)
from tactile_rl.runner.events import EmitFn, RunEnded, RunProgress, RunStarted, WorkerLog
from tactile_rl.runner.storage import ArtifactMismatch, Published, RunStorage, StorageError
from tactile_rl.store import (
    CheckpointRef,
    Lease,
    RunInfo,
    RunLost,
    RunStatus,
    Store,
    StoreError,
    worker_name,
)


@dataclass(frozen=True)
class WorkerConfig:
    """Everything a worker process needs; picklable so the pool can hand it to children."""

    db_url: str
    runs_root: str
    """Run storage: a directory (parent of every run directory; ``<runs_root>/_cache`` is
    shared between runs) or a URI that runs sync their artifacts to (see ``storage``)."""
    lease_s: float = 60.0
    """A running run whose heartbeat is older than this is considered orphaned."""
    max_attempts: int = 3
    """Attempts before an orphaned run is marked failed instead of requeued."""
    flush_rows: int = 5000
    """Metric rows buffered before a write."""
    flush_s: float = 2.0
    """Seconds between metric writes at most."""
    torch_threads: int = 1
    """Threads torch may use inside a run (runs are parallelised across workers)."""
    scratch_root: str | None = None
    """This node's folder for run directories when ``runs_root`` is a URI; None: ``TRL_SCRATCH``
    or ``<tmp>/trl-scratch-<uid>``."""
    publish_retry_s: float = 60.0
    """How long an artifact upload that run storage refuses is retried (with backoff) before
    the run fails; the run resumes from its last recorded checkpoint when repeated."""
    keep_checkpoints: int = KEEP_CHECKPOINTS
    checkpoint_every_s: float = 0.0
    """Wall-clock seconds between a run's checkpoints at least (``--checkpoint-minutes``; the
    family's loop also saves at phase ends, stop points and the end); 0: after every epoch or
    chunk. Not part of the run: it changes what a crash costs, not what is learned."""
    db_retry_s: float = 60.0
    """How long a store call that fails on the connection (a database restart, a network
    blip) is retried with backoff before the worker gives up."""
    """Checkpoints kept per run, locally and in run storage: the newest, and the previous one
    that a resume falls back to when the newest does not verify."""

    def storage(self) -> RunStorage:
        return RunStorage.of(self.runs_root, self.scratch_root)

    @property
    def heartbeat_s(self) -> float:
        """Seconds between heartbeats: four per lease, so one missed beat is no loss."""
        return max(self.lease_s / 4, 0.05)


class StoreRecorder:
    """Batches a run's metric rows into the store and throttles progress events.

    Every write goes through the attempt's :class:`Lease`, which the store checks; once the
    run is lost (``lost`` set by the heartbeat, or a write refused) every further call
    raises :class:`RunLost`, which stops the family's loop.
    """

    def __init__(self, store: Store, run: RunInfo, config: WorkerConfig, emit: EmitFn,
                 storage: RunStorage | None = None, lost: threading.Event | None = None) -> None:
        self._store = store
        self._storage = storage or config.storage()
        self._run = run
        self._lease = run.lease
        self._lost = lost if lost is not None else threading.Event()
        self._config = config
        self._emit = emit
        self._rows: list[tuple[int, str, float, float]] = []
        self._t0 = time.perf_counter()
        self._last_flush = self._t0
        self._last_progress = 0.0
        self.last_values: dict[str, float] = {}

    def _check_held(self) -> None:
        if self._lost.is_set():
            raise RunLost(f"run {self._run.id} was taken from this worker (its heartbeat found it requeued)")

    def log(self, step: int, values: Mapping[str, float]) -> None:
        self._check_held()
        now = time.perf_counter()
        wall, step = now - self._t0, int(step)
        self._rows.extend((step, key, float(value), wall) for key, value in values.items())
        if len(self._rows) >= self._config.flush_rows or now - self._last_flush >= self._config.flush_s:
            self.flush()

    def artifact(self, kind: str, path: Path) -> None:
        self._check_held()
        self.flush()  # a checkpoint must never be recorded ahead of the metrics it covers
        # Uploaded (atomically) before it is recorded: a recorded artifact is always reachable,
        # and its size and sha256 are what a resume checks before loading it.
        published = self._publish(Path(path))
        self._check_held()
        db_retry(lambda: self._store.add_artifact(self._lease, kind, published.ref, published.size,
                                                  published.sha256),
                 self._emit, self._run.label, self._config.db_retry_s)
        if kind == "checkpoint" and checkpoint_index(Path(path)) is not None:
            keep = self._config.keep_checkpoints
            prune_checkpoints(Path(path), keep)
            self._storage.prune(published.ref, keep)

    def _publish(self, path: Path) -> Published:
        """Upload, retrying with backoff while run storage refuses writes (an outage, a
        throttled bucket) for up to ``publish_retry_s``; the last error then fails the run."""
        deadline = time.monotonic() + self._config.publish_retry_s
        wait = 0.5
        while True:
            try:
                return self._storage.publish(path)
            except StorageError as exc:
                if time.monotonic() + wait > deadline:
                    raise
                self._emit(WorkerLog(f"{self._run.label}: {exc}; retrying in {wait:g} s"))
                time.sleep(wait)
                self._check_held()
                wait = min(wait * 2, 15.0)

    def progress(self, step: int, total: int | None, label: str = "", **show: float) -> None:
        self._check_held()
        now = time.perf_counter()
        self.last_values = {k: float(v) for k, v in show.items()}
        if now - self._last_progress < 0.1 and (total is None or step < total):
            return
        self._last_progress = now
        text = " ".join(f"{k} {v:.3g}" for k, v in show.items())
        self._emit(RunProgress(self._run.id, int(step), total, f"{label} {text}".strip(), self.last_values))

    def flush(self) -> None:
        if self._rows:
            rows, self._rows = self._rows, []
            try:
                # A failed batch is rolled back whole, so retrying it stores each row once.
                db_retry(lambda: self._store.write_metrics(self._lease, rows),
                         self._emit, self._run.label, self._config.db_retry_s)
            except RunLost:
                self._lost.set()
                raise
        self._last_flush = time.perf_counter()


class _Heartbeat:
    """Refreshes the run's lease from a background thread while the family works; sets
    ``lost`` (and stops) when the store says the attempt no longer holds the run."""

    def __init__(self, store: Store, lease: Lease, every_s: float, lost: threading.Event) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._beat, args=(store, lease, every_s, lost), daemon=True
        )

    def _beat(self, store: Store, lease: Lease, every_s: float, lost: threading.Event) -> None:
        while not self._stop.wait(every_s):
            try:
                held = store.heartbeat(lease)
            except Exception:  # noqa: BLE001 — a missed beat is retried; the lease tolerates it
                continue
            if not held:
                lost.set()
                return

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


NAME_MAX = 255
"""The longest file name (bytes) the usual file systems hold (ext4, xfs, tmpfs, NTFS, APFS)."""


def _folder_name(part: str) -> str:
    """``part``, or where it is longer than :data:`NAME_MAX` its head and a digest of the whole:
    the same folder for the same name, on every attempt."""
    if len(part.encode()) <= NAME_MAX:
        return part
    digest = hashlib.sha256(part.encode()).hexdigest()[:16]
    return part[:NAME_MAX - len(digest) - 1] + "-" + digest  # safe names are ASCII: a char is a byte


def run_directory(runs_root: Path, run: RunInfo) -> Path:
    """``<runs_root>/<experiment>/<task>/seed<N>-<budget>-<settings hash>``, always inside
    ``runs_root``: a component that is not a safe name (the registry allows no other, but a
    store can be written by other code) is a ``ValueError``, not a folder elsewhere. Safe at
    any length: a component longer than a file name can be (the registry refuses ids and tasks
    longer than the store's columns; other code may not) is cut to its head and a digest."""
    parts = (run.experiment, run.task, f"seed{run.seed}-{run.budget}-{run.settings_hash}")
    bad = [p for p in parts if not SAFE_NAME.fullmatch(p)]
    if bad:  # a safe name has no separator and no leading dot, so the join cannot climb out
        shown = repr(bad[0]) if len(bad[0]) <= 60 else repr(bad[0][:60]) + "…"
        raise ValueError(f"run {run.id}: {shown} cannot name a folder inside {runs_root}")
    return runs_root.joinpath(*map(_folder_name, parts))


class _Refused(Exception):
    """A claimed run that cannot start, failed with this message (one line) before it runs."""


class StoreUnwritable(StoreError):
    """The store itself cannot be written (its disk is full, it went read-only): the worker
    stops, saying so in one line (a :class:`StoreError`: the CLI prints it, exit 2). Nothing can be recorded then, so its run stays ``running``
    under this worker's ``host:pid``, which the next command on this host finds gone and
    requeues at once (``Store.requeue_gone``)."""


def unwritable_reason(exc: BaseException) -> str | None:
    """Why the store refused a write because it cannot be written at all (SQLite's "database
    or disk is full" and "attempt to write a readonly database", PostgreSQL's disk_full), or
    None for any other error (a dropped connection is retried, a bug is raised)."""
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip().splitlines()[0] if str(orig).strip() else ""
    if getattr(orig, "sqlstate", None) == "53100" or any(
            marker in text for marker in ("database or disk is full", "readonly database", "No space left on device")):
        return text[:160]
    return None


def execute_run(store: Store, run: RunInfo, config: WorkerConfig, emit: EmitFn) -> RunStatus:
    """Run one claimed run to completion; returns its final status (for a run this worker
    lost, the status the run has now). A run that cannot start (its stored settings, its run
    folder, an old checkpoint, a needed run's missing checkpoint) is failed with the reason in
    one line, never left running; only a store that cannot be written leaves it so
    (:class:`StoreUnwritable`)."""
    family = get_family(run.family)
    storage = config.storage()
    lease = run.lease
    lost = threading.Event()
    retry_s = config.db_retry_s
    started = time.perf_counter()
    emit(RunStarted(run.id, run.label))
    try:
        job = _prepare(store, storage, run, config, emit, lost)
    except _Refused as exc:
        reason = str(exc)
        db_retry(lambda: store.finish(lease, RunStatus.FAILED, reason), emit, run.label, retry_s)
        emit(RunEnded(run.id, RunStatus.FAILED, time.perf_counter() - started))
        return RunStatus.FAILED
    recorder = StoreRecorder(store, run, config, emit, storage, lost)
    t0 = time.perf_counter()
    status, error, stop = _run_family(family, job, recorder, store, run, config, emit, lost)
    lost_to: str | None = None
    if lost.is_set() or not db_retry(lambda: store.finish(lease, status, error), emit, run.label, retry_s):
        # Fenced: another attempt (or the queue) has the run; this worker records nothing more
        # of it, but the time its own attempt took (which the store ended at its last heartbeat).
        _safe(lambda: db_retry(lambda: store.end_lost_attempt(lease), emit, run.label, retry_s), emit,
              f"{run.label}: the lost attempt's end not recorded")
        now = db_retry(lambda: store.get_run(run.id), emit, run.label, retry_s)
        status = now.status if now is not None else RunStatus.QUEUED
        lost_to = f"now {status}" + (f" under {now.worker}" if now is not None and now.worker and
                                      status == RunStatus.RUNNING else "")
        emit(WorkerLog(f"{run.label}: this worker lost the run (it was requeued; {lost_to}); "
                       "stopped without recording more"))
    emit(RunEnded(run.id, status, time.perf_counter() - t0, recorder.last_values, lost_to))
    if stop is not None:
        raise stop
    return status


def _prepare(store: Store, storage: RunStorage, run: RunInfo, config: WorkerConfig, emit: EmitFn,
             lost: threading.Event) -> Job:
    """The claimed run's :class:`Job`: its settings rebuilt (and checked) from the store, its
    folder, the checkpoint it resumes from, the final checkpoints of the runs it needs.
    :class:`_Refused` (one line) where the run cannot start."""
    from tactile_rl.specs import settings_from_json

    retry_s = config.db_retry_s
    try:
        settings = settings_from_json(run.family, run.settings)
    except (TypeError, ValueError) as exc:  # stored by other code, or by a trl with other ranges
        raise _Refused(f"the stored settings of run {run.id} do not check: {exc}") from None
    runs_root = storage.local_root
    try:
        run_dir = run_directory(runs_root, run)
        run_dir.mkdir(parents=True, exist_ok=True)
        cache_dir = runs_root / "_cache"
        cache_dir.mkdir(parents=True, exist_ok=True)
    except ValueError as exc:  # written by other code than the registry: fail it, keep working
        raise _Refused(str(exc)) from None
    except OSError as exc:
        raise _Refused(f"cannot create the run folder under {runs_root}: {exc.strerror or exc}") from None
    resume = _resume_from(store, storage, run, emit, retry_s, lost)
    if resume is not None and is_legacy(resume):
        # Written by trl before checkpoint files: loading it would unpickle it.
        raise _Refused(legacy_message(resume))
    # The runs this one needs are done (claim_next waits for them): hand over their final
    # checkpoints, by experiment id, fetched like the run's own.
    needs = db_retry(lambda: {dep.experiment: _needed_checkpoint(store, storage, dep)
                              for dep in store.needs_of(run.id)}, emit, run.label, retry_s)
    return Job(
        experiment=run.experiment, family=run.family, task=run.task, seed=run.seed,
        budget=run.budget, settings=settings,
        run_dir=run_dir, cache_dir=cache_dir, resume_from=resume, run_id=run.id, needs=needs,
        stop_at=run.stop_at, checkpoint_every_s=config.checkpoint_every_s,
    )


def _needed_checkpoint(store: Store, storage: RunStorage, dep: RunInfo) -> Path | None:
    """The final checkpoint of ``dep``, a run this one needs: the newest that verifies, as for a
    resume; None where it recorded none. One it recorded but whose file is gone (deleted,
    truncated) is :class:`_Refused`, naming the file and how to make it again."""
    local, _, warning = resume_point(store, storage, dep.id)
    if local is not None or warning is None:
        return local
    newest = store.checkpoints(dep.id)[0]
    try:
        storage.fetch(newest.path, newest.size, newest.sha256)
        problem = f"{newest.path} does not verify"
    except (ArtifactMismatch, OSError) as exc:
        problem = str(exc)
    # The fix first: a summary shows a failed run's error cut at 160 characters; the file after it.
    raise _Refused(f"needs run {dep.id} ({dep.label}), whose checkpoint is gone; make it again with "
                   f"`trl run {dep.experiment} --force --task {dep.task} --seed {dep.seed} --budget {dep.budget}`, "
                   f"then repeat this command (checkpoint {problem})")


def _resume_from(store: Store, storage: RunStorage, run: RunInfo, emit: EmitFn, retry_s: float,
                 lost: threading.Event) -> Path | None:
    """The checkpoint this attempt resumes from, or None: any earlier attempt's (dead worker or
    node, Ctrl-C, failure), fetched from the run storage when another node wrote it and
    checked against what was recorded; a damaged one falls back to the one before (--force
    clears them). Its warning, if any, is recorded and said; the metric rows after its mark
    are rewound. ``lost`` is set when the run is no longer this attempt's."""
    lease = run.lease
    resume, checkpoint, warning = db_retry(lambda: resume_point(store, storage, run.id), emit, run.label, retry_s)
    try:
        if warning:
            db_retry(lambda: store.add_warning(lease, warning), emit, run.label, retry_s)
            emit(WorkerLog(f"{run.label}: {warning}"))
        db_retry(lambda: store.rewind_metrics(lease, checkpoint), emit, run.label, retry_s)
    except RunLost:
        lost.set()
    return resume


def _run_family(family: FamilyContract, job: Job, recorder: StoreRecorder, store: Store, run: RunInfo,
                config: WorkerConfig, emit: EmitFn, lost: threading.Event
                ) -> tuple[RunStatus, str | None, KeyboardInterrupt | None]:
    """``family.run`` under a heartbeat; returns the status to record, its error, and the
    Ctrl-C / SIGTERM that stopped it (re-raised once the run is recorded). A failure is
    recorded, not raised; ``lost`` is set when the run was taken from this attempt."""
    status: RunStatus = RunStatus.DONE
    error: str | None = None
    stop: KeyboardInterrupt | None = None
    try:
        with _Heartbeat(store, run.lease, config.heartbeat_s, lost):
            recorder._check_held()
            family.run(job, recorder)
        recorder.flush()
    except RunLost:
        lost.set()
    except StoreUnwritable:  # not the run's failure: nothing can be recorded, the worker stops
        raise
    except StopPointReached as exc:  # its checkpoint is saved and recorded: resumable
        status = RunStatus.STOPPED
        error = f"{exc} {_stop_unit(family)}; continue it with a later --stop-at, or without one to its end"
        _safe(recorder.flush, emit, f"{run.label}: metrics of the stopped attempt not flushed")
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM in the CLI process, a cancelled Ray task
        stop = exc
        status, error = RunStatus.INTERRUPTED, "interrupted by the user (Ctrl-C); the same command resumes it"
        _safe(recorder.flush, emit, f"{run.label}: metrics of the interrupted attempt not flushed")
    except Exception as exc:  # any failure of a run is recorded, not raised
        status = RunStatus.FAILED
        error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
        _safe(recorder.flush, emit, f"{run.label}: metrics of the failed attempt not flushed")
    return status, error, stop


def _stop_unit(family: FamilyContract) -> str:
    return getattr(family, "stop_unit", None) or "units"


T = TypeVar("T")


def db_retry(fn: Callable[[], T], emit: EmitFn, who: str, timeout_s: float) -> T:
    """``fn()``, retried with backoff while it fails on the database connection (the server
    restarting, a dropped connection: SQLAlchemy's ``OperationalError`` / ``InterfaceError``,
    or psycopg's own from the driver cursor a metric ``COPY`` runs on) for up to
    ``timeout_s``; the first failure is said once.

    A connection can die after the server committed the write but before its reply came
    (the COMMIT is then neither known done nor known undone), so every store write that is
    retried here is idempotent: a metric row already stored is left out (unique run, key and
    step), an artifact recorded already word for word is not recorded again, a warning, a
    claim and a finish whose COMMIT went through are recognised (``store/queue.py``). So the
    retry stores each write once, whether the first attempt was rolled back or committed.

    A store that cannot be written at all (:func:`unwritable_reason`: a full disk, a read-only
    store) is not retried: :class:`StoreUnwritable` at once, in one line."""
    from sqlalchemy.exc import InterfaceError, OperationalError

    retryable: tuple[type[BaseException], ...] = (OperationalError, InterfaceError)
    psycopg = sys.modules.get("psycopg")  # loaded where the store is PostgreSQL; SQLite's come wrapped
    if psycopg is not None:
        retryable = (*retryable, psycopg.OperationalError, psycopg.InterfaceError)
    deadline = time.monotonic() + timeout_s
    wait, said = 0.25, False
    while True:
        try:
            return fn()
        except retryable as exc:
            full = unwritable_reason(exc)
            if full is not None:
                raise StoreUnwritable(f"{who}: the store cannot be written ({full})") from None
            if time.monotonic() + wait > deadline:
                raise
            if not said:
                reason = str(getattr(exc, "orig", exc)).strip().splitlines()[0][:160]
                emit(WorkerLog(f"{who}: the store did not answer ({reason}); retrying for up to {timeout_s:.0f} s"))
                said = True
            time.sleep(wait)
            wait = min(wait * 2, 5.0)


def resume_point(store: Store, storage: RunStorage, run_id: int) -> tuple[Path | None, CheckpointRef | None, str | None]:
    """The newest recorded checkpoint of the run that is whole and what was written (size
    and sha256 as recorded), as a local file, with its row and a warning when it is not the
    newest; ``(None, None, warning)`` when none verifies (the run starts over), and
    ``(None, None, None)`` when it has none."""
    refs = store.checkpoints(run_id)
    problems: list[str] = []
    for ref in refs:
        try:
            local = storage.fetch(ref.path, ref.size, ref.sha256)
        except (ArtifactMismatch, OSError) as exc:
            problems.append(str(exc))
            continue
        if not problems:
            return local, ref, None
        return local, ref, (f"checkpoint {problems[0]}; resumed from the previous verified checkpoint "
                            f"{ref.path}" + (f" ({len(problems) - 1} more skipped)" if len(problems) > 1 else ""))
    if not refs:
        return None, None, None
    return None, None, (f"checkpoint {problems[0]}; no verified checkpoint remains "
                        f"({len(refs)} recorded), so the run restarted from its beginning")


def _safe(fn: Callable[[], None], emit: EmitFn | None = None, what: str = "") -> None:
    """Call ``fn`` on a failure path; its own error must not hide the run's, but is said."""
    try:
        fn()
    except Exception as exc:  # noqa: BLE001 — reported, the run's own error is what is recorded
        if emit is not None:
            emit(WorkerLog(f"{what}: {type(exc).__name__}: {exc}"))


def work_loop(config: WorkerConfig, emit: EmitFn, run_ids: Sequence[int] | None = None,
              worker: str | None = None, store: Store | None = None) -> int:
    """Claim and execute runs until none are queued; returns how many this worker ran.

    ``worker``: the name runs are claimed under (default ``host:pid``); an executor that
    names its workers can requeue exactly the runs of one that died. ``store``: an open
    store to reuse (a long-lived worker process); it is left open.
    """
    limit_threads(config.torch_threads)
    own_store = store is None
    store = store or Store.open(config.db_url)
    worker = worker or worker_name()
    done = 0
    try:
        while True:
            db_retry(lambda: store.requeue_stale(config.lease_s, config.max_attempts), emit, worker,
                     config.db_retry_s)
            run = db_retry(lambda: store.claim_next(worker, run_ids, lease_s=config.lease_s), emit, worker,
                           config.db_retry_s)
            if run is None:
                return done
            execute_run(store, run, config, emit)
            done += 1
    except StoreUnwritable as exc:
        from tactile_rl.store import display_url

        raise StoreUnwritable(f"--db {display_url(config.db_url)}: {exc}: this worker ({worker}) stopped; "
                              "make room, then repeat the command: it requeues the run at once") from None
    finally:
        if own_store:
            store.close()


THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""The variables the BLAS and OpenMP pools read when a library loads them; :func:`limit_threads`
alone sets them."""


def limit_threads(n: int) -> None:
    """Each run gets ``n`` threads: :data:`THREAD_VARS` set (kept where the user set them) for
    what loads later in this process and in the processes it starts — a pool's children, which
    import numpy before their first run, and a Ray driver's workers (``FORWARDED_ENV``) — and
    torch's own count where torch is loaded already. Every worker calls it (``work_loop``), and
    a pool before it starts its children."""
    import os

    for var in THREAD_VARS:
        os.environ.setdefault(var, str(n))
    # Families import torch lazily, after this: the variables above then take effect.
    # If torch is already loaded (inline worker in a long-lived process), set it directly.
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)

