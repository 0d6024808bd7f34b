"""Executors: where claimed runs execute. The local process pool is the embedded default.

A distributed engine plugs in beside it by implementing :class:`Executor` — it gets
the same :class:`WorkerConfig` (whose ``db_url`` may then point at a server database)
and must call :func:`tactile_rl.runner.worker.work_loop` (or claim and
``execute_run`` itself) wherever its workers live.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import time
from collections.abc import Callable, Sequence
from typing import Protocol

from tactile_rl.runner.events import EmitFn, Event, WorkerLog
from tactile_rl.runner.worker import WorkerConfig, work_loop


class Executor(Protocol):
    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        """Run queued runs (only ``run_ids`` if given) until none are left; forward events to ``emit``.
        Raises KeyboardInterrupt after a clean stop when the user interrupts."""


class InlineExecutor:
    """One worker in the calling process: no start-up cost, easiest to debug."""

    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        work_loop(config, emit, run_ids)


def _child(config: WorkerConfig, run_ids: Sequence[int] | None, events: mp.Queue) -> None:
    try:
        work_loop(config, events.put, run_ids)
    except KeyboardInterrupt:
        pass  # the run was marked interrupted by execute_run
    except Exception as exc:  # report, don't hang the parent
        events.put(WorkerLog(f"worker failed: {type(exc).__name__}: {exc}"))


class LocalPoolExecutor:
    """``workers`` processes on this machine, each claiming runs from the shared store."""

    def __init__(self, workers: int, poll_s: float = 0.05) -> None:
        if workers < 1:
            raise ValueError("workers must be ≥ 1")
        self.workers = workers
        self.poll_s = poll_s

    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        # Each run gets one core: BLAS and OpenMP pools read these when a child loads them.
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(var, str(config.torch_threads))
        ctx = mp.get_context("spawn")
        events: mp.Queue = ctx.Queue()
        procs = [ctx.Process(target=_child, args=(config, run_ids, events), daemon=False) for _ in range(self.workers)]
        for p in procs:
            p.start()
        interrupted = False
        try:
            while any(p.is_alive() for p in procs):
                _drain(events, emit, self.poll_s)
        except KeyboardInterrupt:
            interrupted = True
            # Children got the same SIGINT; give them time to mark their runs interrupted.
            deadline = time.monotonic() + 30
            while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
                try:
                    _drain(events, emit, self.poll_s)
                except KeyboardInterrupt:
                    continue
            for p in procs:
                if p.is_alive():
                    p.terminate()
        for p in procs:
            p.join()
        _drain(events, emit, 0)
        if interrupted:
            raise KeyboardInterrupt


def _drain(events: mp.Queue, emit: Callable[[Event], None], wait_s: float) -> None:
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


def make_executor(workers: int) -> Executor:
    return InlineExecutor() if workers == 1 else LocalPoolExecutor(workers)
