"""The tactile study's run: DDPG + HER on one task × condition (paper §2.3–2.5, §3).

One run is one experiment on one task and one seed:

- **E1–E10**: :func:`~.agent.train` on ``make_env(job.task, settings.condition)`` for
  ``settings.epochs`` epochs. After every epoch ``e`` (0-based) it logs at step ``e``
  ``test/success_rate`` (Fig. 4/6, Tables 4–7), ``test/mean_q`` (Fig. 5),
  ``train/success_rate``, ``train/critic_loss``, ``train/actor_loss``, ``train/episodes``,
  ``train/timesteps``, ``time/epoch_s``, and records the checkpoint ``run_dir/checkpoint``.
- **E11** (registry condition ``E11``): the paper probed trained E2 agents, so the run
  first trains the E2 condition with the same settings (the same metrics as above), then
  probes the trained agent on E2 envs of the task (§3, Table 8) and logs at step
  ``settings.epochs``, for every one of the 92 sensors under its paper name ``<name>``
  (Table 8's, e.g. ``IF DP Tip``):

  - ``e11/activations/<name>`` — steps at which the sensor read > 0 over
    ``settings.probe_episodes`` deterministic episodes of the trained policy
    (:func:`~.activations.count_activations`);
  - ``e11/q_difference/<name>`` — mean ``|Q(s, a) − Q(s with the sensor set to 0, a)|``
    over the state–action pairs of ``probe_episodes`` policy episodes in which it was
    active (nan where never active; :func:`~.probes.probe_agent`);
  - ``e11/q_active_steps/<name>`` and ``e11/q_total_abs_dq/<name>`` — the probe's sums,
    so that several seeds pool exactly as the paper's five trained weights;
  - ``e11/probe_episodes`` and ``e11/probe_states`` (state–action pairs probed).

Resume: ``job.resume_from`` (the last checkpoint artifact) continues training bit-identically
after its last epoch (:func:`~.agent.train`); the runner has already dropped the metrics
logged after that checkpoint. An E11 run that died while probing resumes from the final
checkpoint, trains nothing and probes again. Torch, MuJoCo and SB3 load only in here.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING

import numpy as np

from tactile_rl.families.base import Job, Recorder, resolve_settings
from tactile_rl.families.tactile.settings import TactileSettings

if TYPE_CHECKING:
    from tactile_rl.families.tactile.agent import PaperDDPG

PROBE = "E11"
"""The registry's condition of the probe experiment."""
PROBED_CONDITION = "E2"
"""The condition E11 trains and probes: the paper probed trained E2 agents (§3)."""


def training_settings(settings: TactileSettings) -> TactileSettings:
    """The settings the agent trains with: E11 trains the E2 condition."""
    if settings.condition == PROBE:
        return dataclasses.replace(settings, condition=PROBED_CONDITION)
    return settings


def run(job: Job, recorder: Recorder) -> None:
    """Train (and for E11 probe) one run; see the module docstring for what is logged."""
    from tactile_rl.families.tactile.agent import train
    from tactile_rl.families.tactile.envs import make_env

    settings = resolve_settings(job.settings, TactileSettings)
    trained = training_settings(settings)
    # functools.partial of importable names: it also travels to subprocess envs.
    env_fn = functools.partial(make_env, job.task, trained.condition,
                               env_version=trained.env_version,
                               max_episode_steps=trained.max_episode_steps)
    model = train(env_fn, trained, job.seed, recorder, job.run_dir, resume_from=job.resume_from)
    if settings.condition == PROBE:
        probe(model, job.task, trained, job.seed, recorder)


def probe_seed(seed: int) -> int:
    """Seed of the probe's episodes: its own stream, apart from training and testing."""
    return int(np.random.SeedSequence([seed, 11]).generate_state(1)[0] % (2**31 - 1000))


def probe(model: PaperDDPG, task: str, settings: TactileSettings, seed: int,
          recorder: Recorder) -> dict[str, np.ndarray]:
    """E11 on a trained agent: activation counts and the Q-difference probe, logged at step
    ``settings.epochs``. Returns the per-sensor arrays (92 each, the asset's order)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.tactile import sensors
    from tactile_rl.families.tactile.activations import count_activations
    from tactile_rl.families.tactile.envs import make_env
    from tactile_rl.families.tactile.probes import probe_agent

    episodes, T = settings.probe_episodes, settings.max_episode_steps
    recorder.progress(0, 2, "probe")
    # Both tools start from the same seeded reset, so their first episode is the same one;
    # later ones differ (the probe's VecEnv draws a goal at its auto-reset and another at
    # the next round's reset, count_activations one per episode).
    env = make_env(task, settings.condition, env_version=settings.env_version,
                   max_episode_steps=T)
    try:
        counts = count_activations(env, lambda obs: model.predict(obs, deterministic=True)[0],
                                   episodes, seed=probe_seed(seed))
    finally:
        env.close()
    recorder.progress(1, 2, "probe")
    vec = DummyVecEnv([functools.partial(make_env, task, settings.condition,
                                         env_version=settings.env_version,
                                         max_episode_steps=T)])
    try:
        vec.seed(probe_seed(seed))
        dq = probe_agent(model, vec, episodes, T)
    finally:
        vec.close()
    names = sensors.sensor_map().paper_names
    values: dict[str, float] = {"e11/probe_episodes": float(episodes),
                                "e11/probe_states": float(dq.states)}
    mean = dq.mean_abs_dq
    for i, name in enumerate(names):
        values[f"e11/activations/{name}"] = float(counts[i])
        values[f"e11/q_difference/{name}"] = float(mean[i])
        values[f"e11/q_active_steps/{name}"] = float(dq.active_steps[i])
        values[f"e11/q_total_abs_dq/{name}"] = float(dq.total_abs_dq[i])
    recorder.log(settings.epochs, values)
    recorder.progress(2, 2, "probe")
    return {"activations": counts, "q_difference": mean, "q_active_steps": dq.active_steps,
            "q_total_abs_dq": dq.total_abs_dq}
