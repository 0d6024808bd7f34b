"""Live progress: one bar per active run (step, key metric, time elapsed and left) and an
overall bar for the whole command (runs ended, time elapsed and left).

Time left is rich's estimate (:class:`~rich.progress.TimeRemainingColumn`): what is left over
the speed of the last :data:`SPEED_WINDOW_S` seconds. A run's speed is its steps per second
since its first progress event (a run's set-up, and the steps a resumed run had already done,
are not counted). The command's bar counts each active run's share of the work it had left
when it started here (``(f − f0) / (1 − f0)`` of its fraction ``f = step / total``), so a run
resumed at 90 % counts as one run to do, and runs that end only add what was left of them:
the command's speed is runs' worth of work per second across every worker, and its time left
is that speed over the runs not yet ended. Until two progress events have been seen, the time
left shows ``-:--:--``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    Task,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from tactile_rl.runner.events import Event, RunEnded, RunProgress, RunStarted, WorkerLog
from tactile_rl.store.models import RunStatus

SPEED_WINDOW_S = 1800.0
"""Seconds of progress that the speed (and so the time left) is measured over: long, because
one progress event may come only every few minutes (an evaluation, a paper epoch's cycle)."""
RUN_EVERY_S = 0.5
"""Seconds between updates of a run's bar (its first and last step always update it): every
update is a speed sample, and a window of them is summed on each redraw."""
OVERALL_EVERY_S = 1.0
"""Seconds between updates of the command's bar from run progress (a run's end always updates it)."""


@dataclass
class RunOutcome:
    run_id: int
    label: str = ""
    status: RunStatus = RunStatus.RUNNING
    seconds: float = 0.0
    values: dict[str, float] = field(default_factory=dict)


class _Count(MofNCompleteColumn):
    """``step/total`` of a run; the command's ``ended/runs`` (its bar also counts runs' parts)."""

    def render(self, task: Task) -> Text:
        ended = task.fields.get("ended")
        if ended is None:
            return super().render(task)
        total = int(task.total or 0)
        return Text(f"{ended:{len(str(total))}d}/{total}", style="progress.download")


class _Left(TimeRemainingColumn):
    """rich's time remaining, followed by ``left`` (nothing for a run whose total is unknown)."""

    def render(self, task: Task) -> Text:
        text = super().render(task)
        if task.total is not None:
            text.append(" left")
        return text


class ProgressDisplay:
    """Consumes worker events; shows them live when ``live`` (a terminal), else prints one line per run.

    ``clock`` (seconds, monotonic) is what the bars measure time with: rich's own clock unless given.
    """

    def __init__(self, console: Console, total_runs: int, live: bool,
                 clock: Callable[[], float] | None = None) -> None:
        self.console = console
        self.live = live
        self.outcomes: dict[int, RunOutcome] = {}
        self._tasks: dict[int, TaskID] = {}
        self._start_fraction: dict[int, float] = {}
        self._share: dict[int, float] = {}
        """Each active run's share of the work it had left when it started here (0 … 1)."""
        self._updated_at: dict[int, float] = {}
        self._ended = 0
        self._total_runs = total_runs
        self._progress = Progress(
            TextColumn("{task.description}", justify="left"),
            BarColumn(bar_width=24),
            _Count(),
            TextColumn("{task.fields[text]}"),
            TimeElapsedColumn(),
            _Left(),
            console=console,
            transient=False,
            disable=not live,
            speed_estimate_period=SPEED_WINDOW_S,
            get_time=clock,
        )
        self._clock = self._progress.get_time
        self._overall = self._progress.add_task("[bold]all runs", total=total_runs, text="", ended=0)
        self._overall_at = self._clock()

    def __enter__(self) -> ProgressDisplay:
        self._progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._progress.stop()

    def refresh(self) -> None:
        """Draw the live display now (it also redraws itself several times a second)."""
        self._progress.refresh()

    @property
    def time_left(self) -> float | None:
        """Seconds the whole command is estimated to have left; None until it can tell."""
        return self._progress.tasks[self._overall].time_remaining if self._total_runs else None

    def __call__(self, event: Event) -> None:
        match event:
            case RunStarted(run_id, label, total):
                self.outcomes[run_id] = RunOutcome(run_id, label)
                self._tasks[run_id] = self._progress.add_task(label, total=total, text="")
            case RunProgress(run_id, step, total, text, values):
                if run_id in self._tasks:
                    self.outcomes[run_id].values = dict(values)
                    now, last = self._clock(), self._updated_at.get(run_id)
                    if last is not None and now - last < RUN_EVERY_S and not (total and step >= total):
                        return
                    self._updated_at[run_id] = now
                    self._progress.update(self._tasks[run_id], completed=step, total=total, text=text)
                    if total:
                        fraction = min(max(step / total, 0.0), 1.0)
                        start = self._start_fraction.setdefault(run_id, fraction)
                        self._share[run_id] = (fraction - start) / (1.0 - start) if start < 1.0 else 1.0
                        if self._clock() - self._overall_at >= OVERALL_EVERY_S:
                            self._update_overall()
            case RunEnded(run_id, status, seconds, values, lost_to):
                outcome = self.outcomes.setdefault(run_id, RunOutcome(run_id))
                outcome.status, outcome.seconds = status, seconds
                outcome.values = dict(values) or outcome.values
                task = self._tasks.pop(run_id, None)
                if task is not None:
                    self._progress.remove_task(task)
                self._share.pop(run_id, None)
                self._start_fraction.pop(run_id, None)
                self._updated_at.pop(run_id, None)
                self._ended += 1
                self._update_overall()
                if not self.live:
                    what = (f"lost to another worker ({lost_to}) after {seconds:.1f} s" if lost_to is not None
                            else f"{status} in {seconds:.1f} s")
                    line = " ".join(filter(None, (f"{outcome.label}: {what}",
                                                  _values_text(outcome.values), self._left_text())))
                    self.console.print(line)
            case WorkerLog(text):
                self.console.print(text)

    def _update_overall(self) -> None:
        self._overall_at = self._clock()
        self._progress.update(self._overall, completed=min(self._ended + sum(self._share.values()), self._total_runs),
                              ended=self._ended)

    def _left_text(self) -> str:
        """``· 3/15 runs ended, 0:20:00 left`` for the one-line-per-run output (none once all ended)."""
        if self._ended >= self._total_runs:
            return ""
        left = self.time_left
        when = "time left not known yet" if left is None else f"{_hms(left)} left"
        return f"· {self._ended}/{self._total_runs} runs ended, {when}"


def _hms(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours:d}:{minutes:02d}:{secs:02d}"


def _values_text(values: dict[str, Any]) -> str:
    return " ".join(f"{k} {v:.3g}" for k, v in values.items())
