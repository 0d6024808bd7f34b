"""The curricula study's run: the whole transfer chain of one curriculum, or scratch.

One run is one experiment (``all``, ``random``, ``developed`` on task ``chain``, or
``scratch`` on task ``pick_place``) and one seed; :func:`~.ppo.train_chain` trains
``settings.phases`` in order and logs what its docstring lists. Resume: ``job.resume_from``
(the last checkpoint artifact) continues mid-phase or at the next phase; the runner has
already dropped the metrics logged after that checkpoint. Stop point: ``job.stop_at``
(``--stop-at N``, chain timesteps) ends the chain at the first chunk boundary at or past N,
resumable. Torch, SB3 and PyBullet load
only in here.
"""

from __future__ import annotations

from tactile_rl.families.base import Job, Recorder, resolve_settings
from tactile_rl.families.curricula.settings import CurriculaSettings, check_task


def run(job: Job, recorder: Recorder) -> None:
    """Train the run's chain (see :mod:`.ppo`)."""
    from tactile_rl.families.curricula.ppo import train_chain

    settings = resolve_settings(job.settings, CurriculaSettings)
    check_task(job.task, settings)  # the registry checked it at load; a run queued by another registry too
    train_chain(settings, job.seed, recorder, job.run_dir, resume_from=job.resume_from, stop_at=job.stop_at)
