"""What a worker tells the display: small frozen records, picklable across the pool's queue.

A worker emits :class:`RunStarted` once per run, :class:`RunProgress` as the family
reports (throttled), and :class:`RunEnded` with the final status; :class:`WorkerLog`
carries a line that belongs to no run (a worker process that failed).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from tactile_rl.store.models import RunStatus


@dataclass(frozen=True)
class RunStarted:
    """A worker claimed ``run_id`` and is starting it."""

    run_id: int
    label: str
    """``experiment/task/seed<N>/budget``."""
    total: int | None = None
    """Steps the run will take, when known before it starts."""


@dataclass(frozen=True)
class RunProgress:
    """The family reached ``step`` of ``total``."""

    run_id: int
    step: int
    total: int | None
    text: str
    """What the bar shows beside the count (label and a few values)."""
    values: Mapping[str, float] = field(default_factory=dict)
    """The key values the family chose to show (``reward``, ``success_rate`` …)."""


@dataclass(frozen=True)
class RunEnded:
    """The run finished with ``status`` after ``seconds`` of this attempt."""

    run_id: int
    status: RunStatus
    seconds: float
    values: Mapping[str, float] = field(default_factory=dict)
    """The last values the run showed."""
    lost_to: str | None = None
    """Where this worker lost the run to another (fencing), who has it now: ``status`` is then
    the run's status now, not this attempt's, and ``seconds`` what the attempt worked."""


@dataclass(frozen=True)
class WorkerLog:
    """A line to print that belongs to no run."""

    text: str


Event = RunStarted | RunProgress | RunEnded | WorkerLog
EmitFn = Callable[[Event], None]
