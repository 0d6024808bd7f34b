"""Which runs ran side by side: a run's metric rows placed in time by its attempts, and
windows of overlapping time spans.

A metric row's ``wall_s`` counts from the start of the attempt that logged it (the worker's
recorder starts with each attempt), and the store keeps each attempt's start and end. A
resumed attempt first deletes the rows after its checkpoint, so a run's rows in step order
are its attempts' rows one attempt after another, ``wall_s`` starting again near 0 with each.
:func:`attempt_of_steps` recovers which attempt logged each row from the steps its attempts
resumed from (the checkpoints recorded before each started), :func:`attempt_of_rows` from the
rows' seconds alone where no checkpoint says; :func:`overlap_windows` groups
time spans that overlap, directly or through a chain of overlaps, into windows. Pure
functions over sequences; the family's report decides what spans it groups.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

LOST_SLACK_S = 60.0
"""Seconds a row may lie past a lost attempt's recorded end: it ends at its last heartbeat,
and rows flushed after it still reach the store. Any other attempt's end is recorded after
its rows were written, and a row's ``wall_s`` counts from a moment after the attempt's
start, so its rows lie inside it (:data:`END_TOLERANCE_S` for rounding)."""
END_TOLERANCE_S = 0.5


def attempt_durations(started: Sequence[datetime], ended: Sequence[datetime | None],
                      statuses: Sequence[str]) -> list[float]:
    """The seconds each attempt's rows may reach after its start, for :func:`attempt_of_rows`:
    its length, plus :data:`LOST_SLACK_S` for a ``lost`` one (:data:`END_TOLERANCE_S`
    otherwise), ``inf`` while it runs (no end)."""
    out = []
    for begin, end, status in zip(started, ended, statuses, strict=True):
        if end is None or end != end:  # None, or NaT
            out.append(float("inf"))
            continue
        out.append((end - begin).total_seconds() + (LOST_SLACK_S if status == "lost" else END_TOLERANCE_S))
    return out


def attempt_of_rows(wall_s: Sequence[float], durations_s: Sequence[float], slack_s: float = 0.0) -> list[int]:
    """For a run's rows in step order (each one's seconds since its attempt started), the
    index into ``durations_s`` (the run's attempts in number order: the seconds after its
    start that each one's rows may reach, :func:`attempt_durations`; ``inf`` while it runs) of
    the attempt that logged it; -1 where none fits.

    A row stays with the attempt of the row before it while its seconds do not fall back and
    fit in that attempt; otherwise it belongs to the next attempt it fits in (attempts that
    logged nothing, a start that failed, are passed over).

    Example::

        attempt_of_rows([5, 9, 3, 8], [10, 20])   # [0, 0, 1, 1]
    """
    out: list[int] = []
    current, last = 0, float("-inf")
    for w in wall_s:
        if current < len(durations_s) and last <= w <= durations_s[current] + slack_s:
            out.append(current)
            last = w
            continue
        nxt = next((j for j in range(current + 1, len(durations_s)) if w <= durations_s[j] + slack_s), None)
        if nxt is None:
            out.append(-1)
            continue
        current, last = nxt, w
        out.append(current)
    return out


def attempt_of_steps(steps: Sequence[float], resumed_from: Sequence[float]) -> list[int]:
    """For a run's rows, the index into ``resumed_from`` (the run's attempts in number order:
    the step of the checkpoint each one started from, ``-inf`` for none) of the attempt that
    logged each row: the last attempt that started before the row's step. A resumed attempt
    deletes the rows past its checkpoint and logs them anew, so a row past an attempt's
    starting step is that attempt's or a later one's, and a later attempt that started at or
    past the row's step did not log it.

    Example::

        attempt_of_steps([32, 64, 96, 128], [float("-inf"), 64, 64])   # [0, 0, 2, 2]
    """
    out = []
    for step in steps:
        fits = [i for i, start in enumerate(resumed_from) if start < step]
        out.append(fits[-1] if fits else -1)
    return out


def overlap_windows(starts: Sequence[datetime], ends: Sequence[datetime]) -> list[int]:
    """The window of each span ``[starts[i], ends[i]]``: spans that overlap share a window,
    and so do spans linked by a chain of overlaps; windows are numbered 0, 1, … in time
    order. Spans that only touch (one ends when the next starts) do not overlap.

    Example (hours)::

        overlap_windows([0, 1, 5], [2, 3, 6])   # [0, 0, 1]
    """
    order = sorted(range(len(starts)), key=lambda i: (starts[i], ends[i]))
    window = [0] * len(starts)
    current, reach = -1, None
    for i in order:
        if reach is None or starts[i] >= reach:
            current += 1
            reach = ends[i]
        elif ends[i] > reach:
            reach = ends[i]
        window[i] = current
    return window
