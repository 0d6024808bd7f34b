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
3. its rows are logged;
4. when a checkpoint is due, it is written to a new file
   (:func:`~tactile_rl.families.base.checkpoint_path` at the chunk's ``mark``), timed, its
   time and size logged at the chunk's last step (``time/checkpoint_s``, wall seconds of
   the write; ``time/checkpoint_bytes``), and then recorded, so the recorded checkpoint and
   its metric mark always agree: a crash before the record leaves the previous checkpoint,
   whose mark excludes these rows, and a resume rewinds them;
5. ``Chunk.recorded`` (curricula keeps each phase's final model), progress, and the
   test-only stops (``after_chunks``, ``when``), which return instead of raising.

A checkpoint is due after every chunk by default. With ``Checkpoints(every_s=S)`` (the
worker's ``--checkpoint-minutes``) it is due once S seconds of wall-clock have passed since
the last one, and always at a chunk with a ``recorded`` hook (a phase's end), at the stop
point, at an early return and after the last chunk: a replay buffer that grows to gigabytes
is then written every S seconds instead of every epoch, and a crash costs at most the
chunks since. What is learned does not change (saving reads the state, it draws nothing).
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


@dataclass(frozen=True)
class Checkpoints:
    """How often the loop writes a checkpoint."""

    every_s: float = 0.0
    """Wall-clock seconds between checkpoints at least (``--checkpoint-minutes`` × 60); 0: after
    every chunk. Phase ends, stop points, early returns and the last chunk are always saved."""


@dataclass
class Outcome:
    """What :func:`run_chunks` did."""

    chunks: int = 0
    """Chunks trained by this call."""
    mark: int | None = None
    """Where the run stands after the last of them (None: none ran)."""


def run_chunks(chunks: Iterator[Pending], recorder: Recorder, run_dir: Path, stop: Stop | None = None,
               checkpoints: Checkpoints | None = None) -> Outcome:
    """Run ``chunks`` through the protocol of the module docstring; returns what ran, or raises
    :class:`StopPointReached` at ``stop.at``."""
    stop = stop or Stop()
    every_s = (checkpoints or Checkpoints()).every_s
    outcome = Outcome()
    unsaved: Chunk | None = None  # the last chunk, when its checkpoint was not due
    last_save = time.perf_counter()
    try:
        for pending in chunks:
            if stop.reached(pending.start):
                if unsaved is not None:
                    _save(unsaved, recorder, Path(run_dir))
                raise StopPointReached(pending.start)
            chunk = pending.run()
            for step, values in chunk.rows:
                recorder.log(step, values)
            outcome.chunks += 1
            outcome.mark = chunk.mark
            last = chunk.rows[-1][1] if chunk.rows else {}
            ends = ((stop.after_chunks is not None and outcome.chunks >= stop.after_chunks)
                    or (stop.when is not None and stop.when(last)) or stop.reached(chunk.mark))
            due = every_s <= 0 or chunk.recorded is not None or ends or time.perf_counter() - last_save >= every_s
            unsaved = chunk
            if due:
                _save(chunk, recorder, Path(run_dir))
                unsaved, last_save = None, time.perf_counter()
            step, total, label = chunk.progress
            recorder.progress(step, total, label, **chunk.show)
            if ends:
                if stop.reached(chunk.mark) and not (stop.after_chunks is not None and outcome.chunks >= stop.after_chunks):
                    raise StopPointReached(chunk.mark)
                return outcome
        if unsaved is not None:  # the last chunk: the run's final checkpoint
            _save(unsaved, recorder, Path(run_dir))
    finally:
        close = getattr(chunks, "close", None)
        if close is not None:
            close()  # a generator's finally (its envs) runs now, not at garbage collection
    return outcome


def _save(chunk: Chunk, recorder: Recorder, run_dir: Path) -> None:
    """Step 4 of the protocol (and the phase-end hook) for one chunk whose rows are logged."""
    t0 = time.perf_counter()
    path = chunk.save(checkpoint_path(run_dir, chunk.mark))
    saved = {"time/checkpoint_s": time.perf_counter() - t0, "time/checkpoint_bytes": float(path.stat().st_size)}
    last_step = chunk.rows[-1][0] if chunk.rows else chunk.mark
    recorder.log(last_step, saved)
    recorder.artifact("checkpoint", path)
    if chunk.recorded is not None:
        chunk.recorded(path)


__all__ = ["Checkpoints", "Chunk", "Outcome", "Pending", "Rows", "Stop", "run_chunks"]
