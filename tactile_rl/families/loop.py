"""The training loop of a chunked family, written once: train a chunk, evaluate, save a
checkpoint, log, record, report progress, stop where asked.

The tactile trainer (an epoch per chunk) and the curricula chain (a chunk of PPO rollouts)
follow the same protocol, in the way Stable-Baselines3's ``CheckpointCallback`` and
``EvalCallback`` own theirs around every algorithm's ``learn``. A family supplies the work as
a generator of :class:`Pending` chunks: each knows where the run stands before it (``start``,
in the family's stop unit: epochs done, chain timesteps) and trains and evaluates only when
called, returning a :class:`Chunk` (its metric rows, how to save its state, its progress).
:func:`run_chunks` owns the rest:

1. before a chunk, the stop point: ``Stop.at`` (the run's ``--stop-at``, ``Job.stop_at``)
   reached means no more training; the generator is closed (its ``finally`` closes the envs)
   and :class:`~tactile_rl.families.base.StopPointReached` tells the runner the run stopped
   there, resumable;
2. the chunk runs;
3. its checkpoint is written to a new file (:func:`~tactile_rl.families.base.checkpoint_path`
   at the chunk's ``mark``), timed, and the time goes into the chunk's last row as
   ``time/checkpoint_s`` (wall) with the file's size as ``time/checkpoint_bytes``;
4. the rows are logged and then the checkpoint is recorded, so the recorded checkpoint and
   its metric mark always agree: a crash before the record leaves the previous checkpoint,
   whose mark excludes these rows;
5. ``Chunk.recorded`` (curricula keeps each phase's final model), progress, and the
   test-only stops (``after_chunks``, ``when``), which return instead of raising.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tactile_rl.families.base import Recorder, StopPointReached, checkpoint_path

Rows = Sequence[tuple[int, Mapping[str, float]]]
"""Metric rows of a chunk, ``(step, values)``, in the order they are logged."""


@dataclass(frozen=True)
class Chunk:
    """What one trained and evaluated chunk hands the loop."""

    mark: int
    """Where the run stands after it, in the family's stop unit (epochs done, chain timesteps):
    the checkpoint's index and what a stop point is compared with."""
    rows: Rows
    """Its metric rows; the last one also gets the checkpoint's time and size."""
    save: Callable[[Path], Path]
    """Writes everything a resume needs to the path given; returns the file written."""
    progress: tuple[int, int | None, str]
    """``(step, total, label)`` for :meth:`Recorder.progress`."""
    show: Mapping[str, float] = field(default_factory=dict)
    """The few values the live display shows."""
    recorded: Callable[[Path], None] | None = None
    """Called with the checkpoint once it is recorded (curricula: a phase's final model)."""


@dataclass(frozen=True)
class Pending:
    """A chunk not trained yet."""

    start: int
    """Where the run stands before it, in the family's stop unit."""
    run: Callable[[], Chunk]
    """Trains and evaluates the chunk."""


@dataclass(frozen=True)
class Stop:
    """Where training stops."""

    at: int | None = None
    """The run's stop point (``Job.stop_at``): no chunk starts at or past it, and reaching it
    raises :class:`StopPointReached`; None: to the end."""
    after_chunks: int | None = None
    """Return after this many chunks of this call (tests, scripts)."""
    when: Callable[[Mapping[str, float]], bool] | None = None
    """Called with each chunk's last row; True returns there (scripts)."""

    def reached(self, start: int) -> bool:
        return self.at is not None and start >= self.at


@dataclass
class Outcome:
    """What :func:`run_chunks` did."""

    chunks: int = 0
    """Chunks trained by this call."""
    mark: int | None = None
    """Where the run stands after the last of them (None: none ran)."""


def run_chunks(chunks: Iterator[Pending], recorder: Recorder, run_dir: Path, stop: Stop | None = None) -> Outcome:
    """Run ``chunks`` through the protocol of the module docstring; returns what ran, or raises
    :class:`StopPointReached` at ``stop.at``."""
    stop = stop or Stop()
    outcome = Outcome()
    try:
        for pending in chunks:
            if stop.reached(pending.start):
                raise StopPointReached(pending.start)
            chunk = pending.run()
            _record(chunk, recorder, Path(run_dir))
            outcome.chunks += 1
            outcome.mark = chunk.mark
            last = chunk.rows[-1][1] if chunk.rows else {}
            if stop.after_chunks is not None and outcome.chunks >= stop.after_chunks:
                return outcome
            if stop.when is not None and stop.when(last):
                return outcome
            if stop.reached(chunk.mark):
                raise StopPointReached(chunk.mark)
    finally:
        close = getattr(chunks, "close", None)
        if close is not None:
            close()  # a generator's finally (its envs) runs now, not at garbage collection
    return outcome


def _record(chunk: Chunk, recorder: Recorder, run_dir: Path) -> None:
    """Steps 3–5 of the protocol for one chunk."""
    t0 = time.perf_counter()
    path = chunk.save(checkpoint_path(run_dir, chunk.mark))
    saved = {"time/checkpoint_s": time.perf_counter() - t0, "time/checkpoint_bytes": float(path.stat().st_size)}
    rows = list(chunk.rows) or [(chunk.mark, {})]
    *head, (last_step, last_values) = rows
    for step, values in head:
        recorder.log(step, values)
    recorder.log(last_step, {**last_values, **saved})
    recorder.artifact("checkpoint", path)
    if chunk.recorded is not None:
        chunk.recorded(path)
    step, total, label = chunk.progress
    recorder.progress(step, total, label, **chunk.show)


__all__ = ["Chunk", "Outcome", "Pending", "Rows", "Stop", "run_chunks"]
