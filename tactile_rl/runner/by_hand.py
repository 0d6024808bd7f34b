"""The rules of moving runs by hand (``trl requeue``, ``trl hold``): which runs each command
refuses, and why, in the one line the CLI prints (exit 2, nothing changed)."""

from __future__ import annotations

from collections.abc import Sequence

from tactile_rl.store import RunInfo, RunStatus


def requeue_refusal(runs: Sequence[RunInfo]) -> str | None:
    """Why ``trl requeue`` refuses these runs, or None: a done run is redone only by
    ``trl run … --force``; a stopped one is continued by queuing it with a later stop point."""
    done = [r.id for r in runs if r.status == RunStatus.DONE]
    if done:
        return f"run {', '.join(map(str, done))} is done; `trl run … --force` redoes a done run"
    stopped = [r for r in runs if r.status == RunStatus.STOPPED]
    if stopped:
        return (f"run {', '.join(str(r.id) for r in stopped)} is stopped at its stop point (--stop-at "
                f"{stopped[0].stop_at}); the command that queued it with a later --stop-at, "
                "or without --stop-at, continues it")
    return None


def hold_refusal(runs: Sequence[RunInfo]) -> str | None:
    """Why ``trl hold`` refuses these runs, or None: a finished run (done, stopped) has nothing
    left to hold back, as ``trl requeue`` refuses it too."""
    finished = [r for r in runs if r.status in (RunStatus.DONE, RunStatus.STOPPED)]
    if finished:
        return (f"run {', '.join(str(r.id) for r in finished)} is {finished[0].status}: only queued runs "
                "can be held; `trl status` lists them")
    return None
