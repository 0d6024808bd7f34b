"""The tactile study's run: DDPG + HER on one task × condition (paper §2.3–2.5, §3).

One run is one experiment on one task and one seed:

- **E1–E10**: :func:`~.agent.train` on ``make_env(job.task, settings.condition)`` for
  ``settings.epochs`` epochs. After every epoch ``e`` (0-based) it logs at step ``e``
  ``test/success_rate`` (Fig. 4/6, Tables 4–7), ``test/mean_q`` (Fig. 5),
  ``train/success_rate``, ``train/critic_loss``, ``train/actor_loss``, ``train/episodes``,
  ``train/timesteps``, ``time/epoch_s``, ``time/epoch_cpu_s``, and records the checkpoint
  ``run_dir/checkpoint-<epochs done>`` (a new folder per epoch, the older one removed once
  the new one is recorded).
- **E11** (registry condition ``E11``): trains nothing. The registry's ``needs = "E4"``
  makes the runner finish the E4 run with the same task, seed and budget first and hand
  over its final checkpoint (``Job.needs``); the paper probed the Boolean ``-v0`` agents
  (Table 3's caption, "from 1 to 0"), i.e. E4. The run loads that agent and its settings
  from the checkpoint, runs ``settings.probe_episodes`` deterministic episodes of it on
  the dependency's condition (the paper: 20 per agent, 100 per task over five) and logs at
  step 0, for every one of the 92 sensors under its paper name ``<name>`` (Table 8's,
  e.g. ``IF DP Tip``), all from those same episodes:

  - ``e11/activations/<name>`` — states at which the sensor was active (> 0), the probe's
    ``active_steps``: the count of Table 8 and the denominator of its mean;
  - ``e11/q_difference/<name>`` — mean ``|Q(s, a) − Q(s with the sensor set to 0, a)|``
    over those states (nan where never active; :func:`~.probes.probe_agent`);
  - ``e11/q_total_abs_dq/<name>`` — the sum of those ``|ΔQ|``, so that several seeds pool
    exactly as the paper's five trained weights (total / activations);
  - ``e11/probe_episodes`` and ``e11/probe_states`` (state–action pairs probed).

Stop point: ``job.stop_at`` (``trl run/queue --stop-at N``, in epochs done) ends training
after epoch N with its checkpoint written; the runner records the run as ``stopped``, and a
later command without the stop point (or with a later one) continues it.

Resume: ``job.resume_from`` (the last checkpoint artifact) continues training bit-identically
after its last epoch (:func:`~.agent.train`); the runner has already dropped the metrics
logged after that checkpoint. An E11 run that died probes again (same weights, same
episodes). Torch, MuJoCo and SB3 load only in here.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING

import numpy as np

from tactile_rl.families.base import Job, Recorder, as_settings
from tactile_rl.families.tactile.settings import ConditionId, TactileSettings

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

    from tactile_rl.families.tactile.agent import PaperDDPG

PROBE: ConditionId = "E11"
"""The registry's condition of the probe experiment."""


def run(job: Job, recorder: Recorder) -> None:
    """Train one run, or for E11 probe the trained agent it needs; see the module docstring."""
    from tactile_rl.families.tactile.agent import train
    from tactile_rl.families.tactile.envs import make_env

    settings = as_settings(job.settings, TactileSettings)
    if settings.condition == PROBE:
        probe_needed(job, settings, recorder)
        return
    # functools.partial of importable names: it also travels to subprocess envs.
    env_fn = functools.partial(make_env, job.task, settings.condition,
                               env_version=settings.env_version,
                               max_episode_steps=settings.max_episode_steps,
                               e3_noise=settings.e3_noise)
    train(env_fn, settings, job.seed, recorder, job.run_dir, resume_from=job.resume_from, stop_at=job.stop_at,
          checkpoint_every_s=job.checkpoint_every_s)


def probe_needed(job: Job, settings: TactileSettings, recorder: Recorder) -> dict[str, np.ndarray]:
    """E11: load the agent of the run this one needs (its final checkpoint) and probe it."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.tactile.agent import checkpoint_settings, load_weights, make_agent
    from tactile_rl.families.tactile.envs import make_env

    trained_runs = {name: path for name, path in job.needs.items() if path is not None}
    if len(trained_runs) != 1:
        raise ValueError(
            f"{job.experiment} probes the trained agent of the one experiment it needs "
            f"(registry: needs = \"E4\"); this run was handed {dict(job.needs) or 'none'}"
        )
    (needed, checkpoint), = trained_runs.items()
    trained = dataclasses.replace(TactileSettings(**checkpoint_settings(checkpoint)),
                                  workers=1, rollouts_per_worker=1, replay="pooled")
    trained = dataclasses.replace(trained, buffer_size=trained.max_episode_steps)
    env_fn = functools.partial(make_env, job.task, trained.condition,
                               env_version=trained.env_version,
                               max_episode_steps=trained.max_episode_steps,
                               e3_noise=trained.e3_noise)
    vec = DummyVecEnv([env_fn])
    try:
        model = make_agent(vec, trained, job.seed)
        load_weights(model, checkpoint)
        return probe(model, vec, trained, settings.probe_episodes, job.seed, recorder)
    finally:
        vec.close()


def probe_seed(seed: int) -> int:
    """Seed of the probe's episodes: its own stream, apart from training and testing."""
    return int(np.random.SeedSequence([seed, 11]).generate_state(1)[0] % (2**31 - 1000))


def probe(model: PaperDDPG, vec: VecEnv, trained: TactileSettings, episodes: int, seed: int,
          recorder: Recorder) -> dict[str, np.ndarray]:
    """E11 on a trained agent: ``episodes`` deterministic episodes of its policy on ``vec``
    (one env of its own condition); activation counts and the Q-difference probe from the
    same states, logged at step 0. Returns the per-sensor arrays (92 each, the asset's order)."""
    from tactile_rl.families.tactile import sensors
    from tactile_rl.families.tactile.probes import probe_agent

    recorder.progress(0, 1, "probe")
    vec.seed(probe_seed(seed))
    dq = probe_agent(model, vec, episodes, trained.max_episode_steps)
    names = sensors.sensor_map().paper_names
    values: dict[str, float] = {"e11/probe_episodes": float(episodes),
                                "e11/probe_states": float(dq.states)}
    mean = dq.mean_abs_dq
    for i, name in enumerate(names):
        values[f"e11/activations/{name}"] = float(dq.active_steps[i])
        values[f"e11/q_difference/{name}"] = float(mean[i])
        values[f"e11/q_total_abs_dq/{name}"] = float(dq.total_abs_dq[i])
    recorder.log(0, values)
    recorder.progress(1, 1, "probe")
    return {"activations": dq.active_steps, "q_difference": mean, "q_total_abs_dq": dq.total_abs_dq}
