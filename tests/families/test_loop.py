"""The shared training loop (``families/loop.py``): stop points, checkpoint timing, order of writes."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterator
from pathlib import Path

import pytest

from tactile_rl.families.base import MemoryRecorder, StopPointReached
from tactile_rl.families.loop import Checkpoints, Chunk, Pending, Stop, run_chunks


class Work:
    """Chunks of 10 units from ``start``; remembers what ran and whether its ``finally`` did."""

    def __init__(self, start: int = 0, end: int = 50) -> None:
        self.start, self.end = start, end
        self.trained: list[int] = []
        self.closed = False

    def chunks(self) -> Iterator[Pending]:
        try:
            for at in range(self.start, self.end, 10):
                yield Pending(at, functools.partial(self._chunk, at))
        finally:
            self.closed = True

    def _chunk(self, at: int) -> Chunk:
        self.trained.append(at)

        def save(path: Path) -> Path:
            path.write_bytes(b"x" * (at + 1))
            return path

        return Chunk(mark=at + 10, rows=[(at + 5, {"u": 1.0}), (at + 10, {"v": float(at)})], save=save,
                     progress=(at + 10, self.end, "unit"), show={"v": float(at)})


def test_a_stop_point_ends_at_a_chunk_boundary_with_its_checkpoint_recorded(tmp_path: Path) -> None:
    work, rec = Work(), MemoryRecorder()
    with pytest.raises(StopPointReached) as stopped:
        run_chunks(work.chunks(), rec, tmp_path, Stop(at=25))
    # 25 lies inside the third chunk: it runs to its end (30), none starts after
    assert work.trained == [0, 10, 20] and stopped.value.mark == 30
    assert work.closed  # the family's envs are closed before the runner hears of the stop
    assert [p.name for _, p in rec.artifacts] == ["checkpoint-00000010.ckpt", "checkpoint-00000020.ckpt",
                                                  "checkpoint-00000030.ckpt"]


def test_a_run_resumed_at_or_past_its_stop_point_trains_nothing(tmp_path: Path) -> None:
    work, rec = Work(start=30), MemoryRecorder()
    with pytest.raises(StopPointReached) as stopped:
        run_chunks(work.chunks(), rec, tmp_path, Stop(at=30))
    assert work.trained == [] and stopped.value.mark == 30 and rec.artifacts == [] and work.closed


def test_each_chunk_logs_its_rows_with_the_checkpoint_time_and_size_before_recording_it(tmp_path: Path) -> None:
    work, rec = Work(end=20), MemoryRecorder()
    outcome = run_chunks(work.chunks(), rec, tmp_path)
    assert (outcome.chunks, outcome.mark) == (2, 20) and work.closed
    frame = rec.frame()
    sizes = frame[frame["key"] == "time/checkpoint_bytes"]
    # on each chunk's last row, the size of the file it wrote
    assert sizes["step"].tolist() == [10, 20] and sizes["value"].tolist() == [1.0, 11.0]
    assert (frame[frame["key"] == "time/checkpoint_s"]["value"] >= 0).all()
    assert frame[frame["key"] == "u"]["step"].tolist() == [5, 15]


def test_the_test_stops_return_instead_of_raising(tmp_path: Path) -> None:
    work = Work()
    assert run_chunks(work.chunks(), MemoryRecorder(), tmp_path, Stop(after_chunks=2)).mark == 20
    assert work.trained == [0, 10] and work.closed
    work = Work()
    outcome = run_chunks(work.chunks(), MemoryRecorder(), tmp_path, Stop(when=lambda v: v.get("v", 0) >= 20))  # same folder: new files
    assert outcome.mark == 30 and work.trained == [0, 10, 20]


def test_a_checkpoint_cadence_saves_the_last_chunk_the_stop_point_and_phase_ends_only(tmp_path: Path) -> None:
    rarely = Checkpoints(every_s=1e9)  # never due by time: what is always saved is left
    rec = MemoryRecorder()
    run_chunks(Work(end=50).chunks(), rec, tmp_path, checkpoints=rarely)
    assert [p.name for _, p in rec.artifacts] == ["checkpoint-00000050.ckpt"]  # the run's final one
    # every chunk's rows are logged all the same; the checkpoint's time and size once
    frame = rec.frame()
    assert frame[frame["key"] == "v"]["step"].tolist() == [10, 20, 30, 40, 50]
    assert frame[frame["key"] == "time/checkpoint_bytes"]["step"].tolist() == [50]

    rec = MemoryRecorder()
    with pytest.raises(StopPointReached):
        run_chunks(Work(end=50).chunks(), rec, tmp_path, Stop(at=25), rarely)
    assert [p.name for _, p in rec.artifacts] == ["checkpoint-00000030.ckpt"]

    class PhaseEnds(Work):
        def _chunk(self, at: int) -> Chunk:
            chunk = super()._chunk(at)
            kept: list[Path] = []
            return dataclasses.replace(chunk, recorded=kept.append) if at == 10 else chunk

    rec = MemoryRecorder()
    run_chunks(PhaseEnds(end=40).chunks(), rec, tmp_path, checkpoints=rarely)
    assert [p.name for _, p in rec.artifacts] == ["checkpoint-00000020.ckpt", "checkpoint-00000040.ckpt"]
