"""Live progress: one bar per active run (step and key metric) and an overall bar."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)

from tactile_rl.runner.events import Event, RunEnded, RunProgress, RunStarted, WorkerLog
from tactile_rl.store.models import RunStatus


@dataclass
class RunOutcome:
    run_id: int
    label: str = ""
    status: RunStatus = RunStatus.RUNNING
    seconds: float = 0.0
    values: dict[str, float] = field(default_factory=dict)


class ProgressDisplay:
    """Consumes worker events; shows them live when ``live`` (a terminal), else prints one line per run."""

    def __init__(self, console: Console, total_runs: int, live: bool) -> None:
        self.console = console
        self.live = live
        self.outcomes: dict[int, RunOutcome] = {}
        self._tasks: dict[int, TaskID] = {}
        self._progress = Progress(
            TextColumn("{task.description}", justify="left"),
            BarColumn(bar_width=24),
            MofNCompleteColumn(),
            TextColumn("{task.fields[text]}"),
            TimeElapsedColumn(),
            console=console,
            transient=False,
            disable=not live,
        )
        self._overall = self._progress.add_task("[bold]all runs", total=total_runs, text="")

    def __enter__(self) -> ProgressDisplay:
        self._progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._progress.stop()

    def __call__(self, event: Event) -> None:
        match event:
            case RunStarted(run_id, label, total):
                self.outcomes[run_id] = RunOutcome(run_id, label)
                self._tasks[run_id] = self._progress.add_task(label, total=total, text="")
            case RunProgress(run_id, step, total, text, values):
                if run_id in self._tasks:
                    self._progress.update(self._tasks[run_id], completed=step, total=total, text=text)
                    self.outcomes[run_id].values = dict(values)
            case RunEnded(run_id, status, seconds, values):
                outcome = self.outcomes.setdefault(run_id, RunOutcome(run_id))
                outcome.status, outcome.seconds = status, seconds
                outcome.values = dict(values) or outcome.values
                task = self._tasks.pop(run_id, None)
                if task is not None:
                    self._progress.remove_task(task)
                self._progress.advance(self._overall)
                if not self.live:
                    self.console.print(f"{outcome.label}: {status} in {seconds:.1f} s {_values_text(outcome.values)}")
            case WorkerLog(text):
                self.console.print(text)


def _values_text(values: dict[str, Any]) -> str:
    return " ".join(f"{k} {v:.3g}" for k, v in values.items())
