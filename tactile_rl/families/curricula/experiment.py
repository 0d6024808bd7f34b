"""The curricula study's run: the whole transfer chain of one curriculum, or scratch.

One run is one experiment (``all``, ``random``, ``developed`` on task ``chain``, or
``scratch`` on task ``pick_place``) and one seed; :func:`~.ppo.train_chain` trains
``settings.phases`` in order and logs what its docstring lists. Resume: ``job.resume_from``
(the last checkpoint artifact) continues mid-phase or at the next phase; the runner has
already dropped the metrics logged after that checkpoint. Stop point: ``job.stop_at``
(``--stop-at N``, chain timesteps) ends the chain at the first chunk boundary at or past N,
resumable. Needs: a run that needs another (``phase23-*`` needs ``phase1-*``) continues that
run's chain from its final checkpoint (``job.needs``), as one run of both runs' phases would
(:func:`~.ppo.read_continuation`). Torch, SB3 and PyBullet load only in here.
"""

from __future__ import annotations

from pathlib import Path

from tactile_rl.families.base import Job, Recorder, as_settings
from tactile_rl.families.curricula.settings import CurriculaSettings, check_task


def run(job: Job, recorder: Recorder) -> None:
    """Train the run's chain (see :mod:`.ppo`), continuing the chain of the run it needs, if any."""
    from tactile_rl.families.curricula.ppo import train_chain

    settings = as_settings(job.settings, CurriculaSettings)
    check_task(job.task, settings)  # the registry checked it at load; a run queued by another registry too
    needed = needed_chain(job)
    train_chain(settings, job.seed, recorder, job.run_dir, resume_from=job.resume_from, stop_at=job.stop_at,
                continue_from=needed[1] if needed else None, needed=needed[0] if needed else "the needed run",
                checkpoint_every_s=job.checkpoint_every_s)


def needed_chain(job: Job) -> tuple[str, Path] | None:
    """The run whose chain this one continues: ``(experiment id, its final checkpoint)`` from
    ``job.needs``, or None where the run needs none. ``ValueError`` (one line) where it needs
    more than one, or the one it needs recorded no checkpoint."""
    if not job.needs:
        return None
    if len(job.needs) > 1:
        raise ValueError(f"{job.experiment} continues the chain of one run it needs, but needs "
                         f"{len(job.needs)}: {', '.join(job.needs)}")
    (name, path), = job.needs.items()
    if path is None:
        raise ValueError(f"{job.experiment} continues the chain of {name}, whose run recorded no checkpoint")
    return name, Path(path)
