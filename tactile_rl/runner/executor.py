"""Executors: where claimed runs execute. The local process pool is the embedded default.

Every executor implements :class:`Executor`: ``connect`` (check, before anything is queued,
that it can serve the store), ``execute`` (run queued runs until none are left) and
``close``; it is a context manager that closes on exit, as a VecEnv is closed. A distributed
engine plugs in beside the local ones by subclassing it — it gets the same
:class:`WorkerConfig` (whose ``db_url`` may then point at a server database) and must call
:func:`tactile_rl.runner.worker.work_loop` (or claim and ``execute_run`` itself) wherever its
workers live, and :func:`requeue_dead_worker` when it knows one of them is gone.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue
import signal
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from typing import Self

from tactile_rl.errors import TrlError
from tactile_rl.runner.events import EmitFn, Event, WorkerLog
from tactile_rl.runner.worker import StoreUnwritable, WorkerConfig, limit_threads, work_loop
from tactile_rl.store import RunStatus, Store, worker_name


class ExecutorError(TrlError, ValueError):
    """An executor asked for with options it does not take (an address for the local one)."""


class Executor(ABC):
    """Where runs execute: ``with make_executor("local", 2) as ex: ex.connect(url); ex.execute(config, ids, emit)``."""

    def connect(self, db_url: str) -> None:  # noqa: B027 — optional: most executors have nothing to check
        """Check that this executor can serve the store at ``db_url`` (join its cluster, refuse a
        store its workers cannot share) before anything is queued; a bad setup raises a
        one-line error. Idempotent; ``execute`` connects if this was not called."""

    @abstractmethod
    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        """Run queued runs (only ``run_ids`` if given) until none are left; forward events to ``emit``.
        Raises KeyboardInterrupt after a clean stop when the user interrupts. May be called again."""

    def close(self) -> None:  # noqa: B027 — optional: most executors hold nothing between calls
        """Release what ``connect`` or ``execute`` acquired (a Ray instance started here). Idempotent."""

    @classmethod
    def describe_worker(cls, worker: str) -> str | None:
        """For `trl status`: whose worker ``worker`` is, where this executor named it (each
        executor that names its workers parses those names); None for a name it did not make.
        The local executors' workers are ``host:pid`` (``store.worker_name``): that says itself."""
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def requeue_dead_worker(store: Store, worker: str, reason: str, max_attempts: int, emit: EmitFn) -> list[int]:
    """The runs held by ``worker``, known to be gone (its process or node died): requeued now,
    without the lease wait, or failed past ``max_attempts``; each said in one line. Returns the
    ids requeued."""
    requeued, failed = store.requeue_worker(worker, max_attempts, reason)
    for run_id in requeued:
        emit(WorkerLog(f"run {run_id}: {reason}; requeued"))
    for run_id in failed:
        emit(WorkerLog(f"run {run_id}: {reason}; failed after {max_attempts} attempts"))
    return requeued


class InlineExecutor(Executor):
    """One worker in the calling process: no start-up cost, easiest to debug."""

    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        work_loop(config, emit, run_ids)


def _interrupt_once(signum: int, frame: object) -> None:
    """A worker's SIGINT: the first one stops its run (marked interrupted); later ones — the
    terminal's and the parent's forwarded one arrive together — must not cut that short."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


@dataclass(frozen=True)
class _StoreGone:
    """A pool worker found the store cannot be written and stopped (:class:`StoreUnwritable`'s
    line): the parent starts no replacement and raises it once its workers have stopped."""

    reason: str


PR_SET_PDEATHSIG = 1
"""Linux's prctl option: the signal this process gets when its parent dies."""
PARENT_POLL_S = 1.0
"""Where that is not available, how often a worker looks whether its parent is still there."""


def _die_with_parent(parent: int) -> None:
    """Stop this pool worker as Ctrl-C stops it (its run marked interrupted, resumable) once its
    parent ``trl`` process is gone, however it went (``kill -9`` too): Linux's
    ``PR_SET_PDEATHSIG``, else a thread that polls the parent's pid. A parent gone before this
    was set up is seen at once."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGINT), 0, 0, 0) == 0
    except (OSError, AttributeError):  # not Linux
        armed = False
    if not armed:
        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(PARENT_POLL_S)
            os.kill(os.getpid(), signal.SIGINT)

        threading.Thread(target=watch, name="trl-parent-watch", daemon=True).start()
    if os.getppid() != parent:  # it died before the signal was armed
        os.kill(os.getpid(), signal.SIGINT)


def _child(config: WorkerConfig, run_ids: Sequence[int] | None, events: mp.Queue, parent: int | None = None) -> None:
    signal.signal(signal.SIGINT, _interrupt_once)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        if parent is not None:
            _die_with_parent(parent)
        work_loop(config, events.put, run_ids)
    except KeyboardInterrupt:
        if parent is not None and os.getppid() != parent:
            events.cancel_join_thread()  # nobody reads the events any more: exit without waiting to send them
    except StoreUnwritable as exc:
        events.put(_StoreGone(str(exc)))
    except Exception as exc:  # report, don't hang the parent
        events.put(WorkerLog(f"worker failed: {type(exc).__name__}: {exc}"))


class LocalPoolExecutor(Executor):
    """``workers`` processes on this machine, each claiming runs from the shared store.

    The parent watches its children: one that dies (``kill -9``, out of memory, a crash in
    native code) has its run requeued at once — the parent knows the process is gone, so
    there is no lease to wait for — and a replacement starts while runs are left.
    """

    def __init__(self, workers: int, poll_s: float = 0.05) -> None:
        if workers < 1:
            raise ValueError("workers must be ≥ 1")
        self.workers = workers
        self.poll_s = poll_s

    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        limit_threads(config.torch_threads)  # before the children start: they load numpy first
        ctx = mp.get_context("spawn")
        events: mp.Queue = ctx.Queue()
        store = Store.open(config.db_url)

        def start() -> BaseProcess:
            proc = ctx.Process(target=_child, args=(config, run_ids, events, os.getpid()), daemon=False)
            proc.start()
            return proc

        gone: list[str] = []

        def forward(event: Event | _StoreGone) -> None:
            if isinstance(event, _StoreGone):
                gone.append(event.reason)
            else:
                emit(event)

        procs = [start() for _ in range(self.workers)]
        interrupted: KeyboardInterrupt | None = None
        try:
            while procs:
                _drain(events, forward, self.poll_s)
                for proc in [p for p in procs if not p.is_alive()]:
                    procs.remove(proc)
                    proc.join()
                    if proc.exitcode != 0:
                        _drain(events, forward, 0)
                        # Where the store cannot be written, a requeue cannot be either: the
                        # next command requeues the runs of dead workers on this host.
                        if not gone and self._replace_dead(store, config, run_ids, proc, emit):
                            procs.append(start())
        except KeyboardInterrupt as exc:  # re-raised as it came: SIGTERM's kind is kept
            interrupted = exc
            # A terminal's Ctrl-C reached the children too; SIGTERM (or a signal sent to this
            # process alone) did not: forward it, so that every worker marks its run interrupted.
            for proc in procs:
                if proc.is_alive() and proc.pid is not None:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(proc.pid, signal.SIGINT)
            deadline = time.monotonic() + 30
            while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
                try:
                    _drain(events, forward, self.poll_s)
                except KeyboardInterrupt:
                    continue
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
        finally:
            for proc in procs:
                proc.join()
            _drain(events, forward, 0)
            store.close()
        if interrupted is not None:
            raise interrupted
        if gone:
            raise StoreUnwritable(gone[0])

    def _replace_dead(self, store: Store, config: WorkerConfig, run_ids: Sequence[int] | None,
                      proc: BaseProcess, emit: EmitFn) -> bool:
        """Requeue the runs of a worker that died; True when a replacement should start."""
        worker = worker_name(proc.pid)
        requeue_dead_worker(store, worker, f"worker {worker} died (exit code {proc.exitcode})", config.max_attempts, emit)
        return any(r.status == RunStatus.QUEUED for r in store.list_runs(run_ids))


def _drain(events: mp.Queue, emit: Callable[[Event | _StoreGone], None], wait_s: float) -> None:
    try:
        item = events.get(timeout=wait_s) if wait_s > 0 else events.get_nowait()
    except queue.Empty:
        return
    emit(item)
    while True:
        try:
            emit(events.get_nowait())
        except queue.Empty:
            return
