"""One command's runs, start to end: what ``trl run`` and ``trl worker`` do between queuing
and printing, as a library call that needs no command line.

:func:`make_executor` builds the executor a command asks for (``--executor``, ``--workers``,
``--ray-address``). :func:`execute_runs` requeues the runs of workers that died, names the ones held by a worker
gone silent inside its lease, hands the queued runs to an executor while a display shows their
progress, turns SIGTERM into the same clean stop as Ctrl-C, and decides the exit code from
what the store holds afterwards. The CLI prints what the :class:`Outcome` says.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, Literal

from tactile_rl.runner.events import EmitFn, Event, RunEnded, RunProgress, RunStarted
from tactile_rl.store.models import RunStatus

if TYPE_CHECKING:
    from tactile_rl.runner.executor import Executor
    from tactile_rl.runner.worker import WorkerConfig
    from tactile_rl.store import HeldRun, RunInfo, Store


class ExitCode(IntEnum):
    """What a command that executes runs exits with."""

    OK = 0
    """Every run of the command is done, or stopped at its stop point (``--stop-at``)."""
    RUN_FAILED = 1
    """A run of the command failed (whatever became of the others)."""
    NOT_DONE = 3
    """No run failed, but not every run is done: some are in progress under another worker
    (one that holds them, or took them from this one: fencing), or queued again and not yet
    rerun. Nothing is wrong here; the same command repeated once they end skips them."""
    INTERRUPTED = 130
    """Ctrl-C: running runs were marked interrupted; the same command resumes them."""
    TERMINATED = 143
    """SIGTERM (timeout, systemd, a batch scheduler): as Ctrl-C."""


class Terminated(KeyboardInterrupt):
    """Raised by the SIGTERM handler :func:`execute_runs` installs: executors stop on it as on
    Ctrl-C (their ``except KeyboardInterrupt`` catches it)."""


DisplayFactory = Callable[[int], AbstractContextManager[EmitFn]]
"""Opens the progress display for ``n`` queued runs; inside it, events go to what it yields."""


@dataclass(frozen=True)
class Outcome:
    """What became of a command's runs."""

    code: ExitCode
    run_ids: list[int]
    """The runs the command covered, for its summary: the ones it was given, or (``trl worker``,
    given none) the ones its workers touched."""
    values: dict[int, dict[str, float]]
    """The last values each run showed while it ran here."""
    held: list[HeldRun]
    """Runs held by a worker that went silent inside its lease, when the command started."""
    queued: int
    """Runs queued when the command started; 0: there was nothing to run."""
    stopped: Literal["interrupted", "terminated"] | None
    """Ctrl-C or SIGTERM stopped the command."""
    unfinished: list[RunInfo]
    """Runs neither done nor failed at the end (none after a stop is counted here)."""


class _Tally:
    """The runs the events name and the last values each showed."""

    def __init__(self) -> None:
        self.values: dict[int, dict[str, float]] = {}

    def __call__(self, event: Event) -> None:
        match event:
            case RunStarted(run_id):
                self.values.setdefault(run_id, {})
            case RunProgress(run_id, values=values) if run_id in self.values:
                self.values[run_id] = dict(values)
            case RunEnded(run_id, values=values):
                self.values[run_id] = dict(values) or self.values.get(run_id, {})


def requeue_gone_workers(store: Store, max_attempts: int) -> list[str]:
    """Requeue now (or fail past ``max_attempts``) the running runs whose worker is certainly
    gone: a process of this host that no longer runs, or whose id another program has since
    (``runner.liveness``). Runs of workers on other hosts keep their lease. A line per run."""
    from tactile_rl.runner.liveness import gone_reason

    gone: dict[str, tuple[str, list[int]]] = {}
    for run_id, worker, claimed_at in store.running_holders():
        reason = gone_reason(worker, claimed_at)
        if reason is not None:
            gone.setdefault(worker, (reason, []))[1].append(run_id)
    lines: list[str] = []
    for worker, (reason, ids) in gone.items():
        requeued, failed = store.requeue_worker(worker, max_attempts, reason, ids)
        labels = {r.id: r.label for r in store.list_runs(requeued + failed)}
        lines += [f"run {i} {labels[i]}: {reason}; requeued now, without waiting out its lease" for i in requeued]
        lines += [f"run {i} {labels[i]}: {reason}; failed after {max_attempts} attempts" for i in failed]
    return lines


def make_executor(kind: str = "local", workers: int = 1, address: str | None = None) -> Executor:
    """The executor ``trl run`` and ``trl worker`` hand their runs to (``--executor``,
    ``--workers``, ``--ray-address``), not yet connected: ``local`` is one worker in this
    process (``workers`` 1) or a pool of ``workers`` processes; ``ray`` joins the cluster at
    ``address``, or starts a local instance of ``workers`` CPUs (all of this machine's when 1)."""
    from tactile_rl.runner.executor import ExecutorError, InlineExecutor, LocalPoolExecutor

    if kind == "local":
        if address is not None:
            raise ExecutorError("--ray-address needs --executor ray")
        return InlineExecutor() if workers == 1 else LocalPoolExecutor(workers)
    if kind == "ray":
        from tactile_rl.runner.ray_executor import RayExecutor

        return RayExecutor(address, num_cpus=workers if workers > 1 and address is None else None)
    raise ExecutorError(f"unknown executor {kind!r}; choose local or ray")


def describe_worker(worker: str) -> str | None:
    """For `trl status`: whose worker ``worker`` is, as the executor that named it says
    (:meth:`Executor.describe_worker`); None where no executor made that name (a ``host:pid``
    worker, which says itself)."""
    from tactile_rl.runner.executor import InlineExecutor, LocalPoolExecutor
    from tactile_rl.runner.ray_executor import RayExecutor

    for kind in (InlineExecutor, LocalPoolExecutor, RayExecutor):
        whose = kind.describe_worker(worker)
        if whose is not None:
            return whose
    return None


def execute_runs(store: Store, run_ids: Sequence[int] | None, executor: Executor, display: DisplayFactory,
                 config: WorkerConfig, on_held: Callable[[list[HeldRun]], None] | None = None,
                 on_gone: Callable[[list[str]], None] | None = None) -> Outcome:
    """Execute the queued runs among ``run_ids`` (every queued run if None) on ``executor``.

    Before anything runs, the runs of workers on this host that are gone are requeued at once
    (a line each to ``on_gone``: :func:`requeue_gone_workers`), stale runs (silent past their
    lease) are requeued, and the runs held by a worker silent inside its lease are passed to
    ``on_held``. With no queued run, nothing starts. SIGTERM, while this runs in the main
    thread, stops like Ctrl-C. The executor is used, not closed: whoever opened it closes it.
    """
    ids = list(run_ids) if run_ids is not None else None
    gone = requeue_gone_workers(store, config.max_attempts)
    if on_gone is not None and gone:
        on_gone(gone)
    store.requeue_stale(config.lease_s, config.max_attempts)
    held = store.held_runs(ids, default_lease_s=config.lease_s)
    if on_held is not None and held:
        on_held(held)
    pending = [r for r in store.list_runs(ids) if r.status == RunStatus.QUEUED]
    if not pending:  # `trl run` whose runs are done or held elsewhere; `trl worker` with nothing queued
        return _settled(store, ids or [], {}, held, 0)

    tally = _Tally()
    stopped: Literal["interrupted", "terminated"] | None = None
    terminated = threading.Event()

    def on_sigterm(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one clean stop; a second TERM must not cut it short
        terminated.set()  # some libraries (Ray's wait) re-raise it as a plain KeyboardInterrupt
        raise Terminated

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_sigterm) if main else None
    try:
        with display(len(pending)) as show:
            def emit(event: Event) -> None:
                tally(event)
                show(event)

            try:
                executor.execute(config, ids, emit)
            except KeyboardInterrupt as exc:
                stopped = "terminated" if isinstance(exc, Terminated) or terminated.is_set() else "interrupted"
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    covered = ids if ids is not None else sorted(tally.values)
    if stopped is not None:
        code = ExitCode.TERMINATED if stopped == "terminated" else ExitCode.INTERRUPTED
        return Outcome(code, covered, tally.values, held, len(pending), stopped, [])
    return _settled(store, covered, tally.values, held, len(pending))


def _settled(store: Store, covered: list[int], values: dict[int, dict[str, float]], held: list[HeldRun],
             queued: int) -> Outcome:
    """The outcome once nothing of this command runs any more: 0 only when every run it covers
    is done or stopped at its stop point (what was asked of it); 1 when one failed; else 3."""
    runs = store.list_runs(covered) if covered else []
    failed = [r for r in runs if r.status == RunStatus.FAILED]
    unfinished = [r for r in runs if r.status not in (RunStatus.DONE, RunStatus.FAILED, RunStatus.STOPPED)]
    code = ExitCode.RUN_FAILED if failed else ExitCode.NOT_DONE if unfinished else ExitCode.OK
    return Outcome(code, covered, values, held, queued, None, unfinished)


@dataclass(frozen=True)
class SummaryRow:
    """One run of a command's summary (``trl run`` and ``trl worker`` print them as a table)."""

    run_id: int
    label: str
    status: str
    tries: int
    """Every attempt the run has had."""
    seconds: float
    """Their time added up (a resumed run's too); nan without attempts."""
    result: dict[str, float]
    """What it last showed: the values of its live display here, else for a done run its
    family's ``summary_keys`` read back from the store (:func:`stored_result`)."""
    error: str | None
    """A failed run's error: its first line, at most 160 characters; else None."""


def summary_rows(store: Store, run_ids: Sequence[int], values: dict[int, dict[str, float]] | None = None
                 ) -> list[SummaryRow]:
    """The summary of the runs ``run_ids``, in the store's order; ``values``: what each showed
    while it ran here (an :class:`Outcome`'s ``values``)."""
    runs = store.list_runs(list(run_ids)) if run_ids else []
    totals = store.attempt_totals([r.id for r in runs]) if runs else {}
    rows = []
    for r in runs:
        tries, seconds = totals.get(r.id, (0, float("nan")))
        shown = (values or {}).get(r.id) or (stored_result(store, r) if r.status == RunStatus.DONE else {})
        error = r.error.splitlines()[0][:160] if r.status == RunStatus.FAILED and r.error else None
        rows.append(SummaryRow(r.id, r.label, r.status, tries, seconds, shown, error))
    return rows


def stored_result(store: Store, run: RunInfo) -> dict[str, float]:
    """What a run finished earlier showed when it ended: its family's summary keys, read
    back from the run's last metrics."""
    from tactile_rl.families import get_family
    from tactile_rl.families.base import FamilyError

    try:
        pairs = get_family(run.family).summary_keys
    except (KeyError, FamilyError):  # a plug-in no longer installed: show the rest
        return {}
    if not pairs:
        return {}
    last = store.last_metrics(run.id)
    return {label: last[key][1] for label, key in pairs if key in last}
