"""``execute_runs`` without the command line: the pending check, held runs, SIGTERM and Ctrl-C,
and the exit code, with real executors and the real progress display."""

from __future__ import annotations

import _thread
import io
import os
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from rich.console import Console

from tactile_rl.runner.events import EmitFn, Event, RunProgress
from tactile_rl.runner.executor import Executor, ExecutorError, InlineExecutor, LocalPoolExecutor
from tactile_rl.runner.orchestrate import ExitCode, execute_runs, make_executor
from tactile_rl.runner.progress import ProgressDisplay
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import load_registry
from tactile_rl.store import HeldRun, RunStatus, Store

LONG = """
[[experiments]]
id = "LONG"
family = "synthetic"
tasks = ["work"]
settings = { steps = 400, step_s = 0.02, checkpoint_every = 20 }
"""
PAST_FIRST_CHECKPOINT = 30
"""A step of LONG's after its first checkpoint (step 20) is in the store."""


class Shown:
    """The real progress display, printing into a string, and the totals it was opened with.

    ``act_past_step``: call ``act`` once, from the display itself, when a run's progress is
    past that step: in the event's own path (for the inline executor, the run's own thread),
    so the stop lands mid-run however loaded the machine is."""

    def __init__(self, act_past_step: int | None = None, act: Callable[[], None] | None = None) -> None:
        self.out = io.StringIO()
        self.totals: list[int] = []
        self._act_past_step = act_past_step
        self._act = act

    @contextmanager
    def __call__(self, total: int) -> Iterator[EmitFn]:
        self.totals.append(total)
        with ProgressDisplay(Console(file=self.out, width=160), total_runs=total, live=False) as display:
            if self._act is None:
                yield display
                return

            def emit(event: Event) -> None:
                display(event)
                if (self._act is not None and isinstance(event, RunProgress)
                        and self._act_past_step is not None and event.step > self._act_past_step):
                    act, self._act = self._act, None
                    act()

            yield emit


def _setup(tmp_path: Path, registry: Path, ids: list[str], seeds: int = 1) -> tuple[Store, list[int], WorkerConfig]:
    registry.write_text(registry.read_text() + LONG)
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    queued = store.enqueue(load_registry(registry).expand(ids, list(range(seeds)), "tiny")).queued
    return store, queued, WorkerConfig(db_url=store.url, runs_root=str(tmp_path / "runs"), flush_s=0.0)


def test_every_run_done_exits_0_with_the_values_the_runs_showed(synthetic: Path, tmp_path: Path) -> None:
    store, ids, config = _setup(tmp_path, synthetic, ["S1"], 2)
    shown = Shown()
    with InlineExecutor() as executor:
        outcome = execute_runs(store, ids, executor, shown, config)
    assert outcome.code == ExitCode.OK and outcome.stopped is None and not outcome.unfinished
    assert outcome.queued == 2 and shown.totals == [2] and outcome.run_ids == ids
    assert [r.status for r in store.list_runs(ids)] == ["done", "done"]
    assert set(outcome.values) == set(ids) and all("value" in v for v in outcome.values.values())
    assert "S1/work/seed0/tiny: done" in shown.out.getvalue()


def test_make_executor_builds_each_kind_from_the_commands_options() -> None:
    from tactile_rl.runner.ray_executor import RayExecutor

    assert isinstance(make_executor("local", 1), InlineExecutor)
    pool = make_executor("local", 3)
    assert isinstance(pool, LocalPoolExecutor) and pool.workers == 3
    local_ray = make_executor("ray", 4)  # not connected: no Ray starts here
    assert isinstance(local_ray, RayExecutor) and local_ray.address is None and local_ray.num_cpus == 4
    cluster = make_executor("ray", 4, "auto")  # a cluster's CPUs are its own
    assert isinstance(cluster, RayExecutor) and cluster.address == "auto" and cluster.num_cpus is None
    every_cpu = make_executor("ray", 1)  # a local instance of all of this machine's CPUs
    assert isinstance(every_cpu, RayExecutor) and every_cpu.num_cpus is None
    with pytest.raises(ExecutorError, match="--ray-address needs --executor ray"):
        make_executor("local", 2, "auto")
    with pytest.raises(ExecutorError, match="choose local or ray"):
        make_executor("dask", 2)


def test_nothing_queued_opens_no_display_and_exits_0(synthetic: Path, tmp_path: Path) -> None:
    store, ids, config = _setup(tmp_path, synthetic, ["S1"])
    with InlineExecutor() as executor:
        assert execute_runs(store, ids, executor, Shown(), config).code == ExitCode.OK
        shown = Shown()
        again = execute_runs(store, ids, executor, shown, config)
    assert again.code == ExitCode.OK and again.queued == 0 and shown.totals == [] and again.run_ids == ids


def test_a_failed_run_exits_1_and_a_worker_covers_the_runs_it_touched(synthetic: Path, tmp_path: Path) -> None:
    store, ids, config = _setup(tmp_path, synthetic, ["S1", "S2"])
    with make_executor("local", 2) as executor:
        assert isinstance(executor, LocalPoolExecutor)
        outcome = execute_runs(store, None, executor, Shown(), config)  # `trl worker`: every queued run
    assert outcome.code == ExitCode.RUN_FAILED and sorted(outcome.run_ids) == sorted(ids)
    assert sorted(r.status for r in store.list_runs(ids)) == ["done", "failed"]
    assert not outcome.unfinished  # failed is finished: exit 1 for the failure itself


def test_a_run_held_by_a_silent_worker_is_named_before_running_and_exits_3(synthetic: Path, tmp_path: Path) -> None:
    store, ids, config = _setup(tmp_path, synthetic, ["S1"], 2)
    held = store.claim_next("node7:4242", [ids[0]], lease_s=config.lease_s)
    assert held is not None
    with store.engine.begin() as con:  # the worker went quiet 40 s ago: past half its 60 s lease
        con.exec_driver_sql("UPDATE runs SET heartbeat_at = datetime(heartbeat_at, '-40 seconds') WHERE id = ?",
                            (held.id,))
    named: list[list[HeldRun]] = []
    shown = Shown()
    with InlineExecutor() as executor:
        outcome = execute_runs(store, ids, executor, shown, config, on_held=named.append)
    assert [[h.run_id for h in n] for n in named] == [[held.id]] and named[0][0].worker == "node7:4242"
    assert outcome.held == named[0] and outcome.queued == 1 and shown.totals == [1]
    assert outcome.code == ExitCode.NOT_DONE  # nothing failed: in progress elsewhere
    assert [(r.id, r.status) for r in outcome.unfinished] == [(held.id, RunStatus.RUNNING)]


def test_nothing_queued_but_a_run_held_by_a_silent_worker_exits_3_not_0(synthetic: Path, tmp_path: Path) -> None:
    """Repeating `trl run` while its only run is held by a worker gone silent (a dead driver's, inside
    the lease) runs nothing, names it, and exits 3: nothing failed, not every run of the command is done."""
    store, ids, config = _setup(tmp_path, synthetic, ["S1"])
    held = store.claim_next("node7:4242", ids, lease_s=config.lease_s)
    assert held is not None
    with store.engine.begin() as con:
        con.exec_driver_sql("UPDATE runs SET heartbeat_at = datetime(heartbeat_at, '-40 seconds') WHERE id = ?",
                            (held.id,))
    named: list[list[HeldRun]] = []
    shown = Shown()
    with InlineExecutor() as executor:
        outcome = execute_runs(store, ids, executor, shown, config, on_held=named.append)
    assert outcome.queued == 0 and shown.totals == [] and [h.run_id for h in named[0]] == ids
    assert outcome.code == ExitCode.NOT_DONE and [r.id for r in outcome.unfinished] == ids


@pytest.mark.parametrize("executor_kind", ["inline", "pool"])
def test_sigterm_stops_like_ctrl_c_exits_143_and_restores_the_handler(
        synthetic: Path, tmp_path: Path, executor_kind: str) -> None:
    store, ids, config = _setup(tmp_path, synthetic, ["LONG"])
    executor: Executor = InlineExecutor() if executor_kind == "inline" else LocalPoolExecutor(1)
    before = signal.getsignal(signal.SIGTERM)
    shown = Shown(PAST_FIRST_CHECKPOINT, lambda: os.kill(os.getpid(), signal.SIGTERM))
    with executor:
        outcome = execute_runs(store, ids, executor, shown, config)
    assert outcome.code == ExitCode.TERMINATED and outcome.stopped == "terminated"
    assert [r.status for r in store.list_runs(ids)] == ["interrupted"]
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.fixture
def python_sigint() -> Iterator[None]:
    """Python's own SIGINT handler (KeyboardInterrupt), as in a terminal. A test process
    started in the background by a shell inherits SIGINT ignored, and then Ctrl-C — and
    ``_thread.interrupt_main`` — does nothing."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def test_ctrl_c_exits_130_and_the_same_call_resumes(synthetic: Path, tmp_path: Path, python_sigint: None) -> None:
    store, ids, config = _setup(tmp_path, synthetic, ["LONG"])
    shown = Shown(PAST_FIRST_CHECKPOINT, lambda: _thread.interrupt_main(signal.SIGINT))
    with InlineExecutor() as executor:
        outcome = execute_runs(store, ids, executor, shown, config)
        assert outcome.code == ExitCode.INTERRUPTED and outcome.stopped == "interrupted"
        assert [r.status for r in store.list_runs(ids)] == ["interrupted"]
        store.enqueue(load_registry(synthetic).expand(["LONG"], [0], "tiny"))  # what repeating `trl run` does
        again = execute_runs(store, ids, executor, Shown(), config)
    assert again.code == ExitCode.OK
    steps = store.metrics_frame(ids, keys=["value"])["step"]
    assert steps.size == steps.nunique() == 400
    assert store.metrics_frame(ids, keys=["resumed_from"])["value"].tolist()  # resumed, not redone
