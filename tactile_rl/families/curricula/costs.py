"""What a curricula run costs, phase by phase, for ``trl plan`` (``families/costs.py``).

Each phase of a run's chain is three parts:

- **env step** — one step of one arm env of the phase with the curriculum's sensors (the
  camera's rendering is most of a step where it is on). Training: the phase's timesteps
  (whole rollouts), spread over the env processes with ``vec_env = "subproc"``; evaluation:
  ``evaluations × eval_episodes × the phase's episode length`` (an upper bound: an episode
  that succeeds ends earlier), in the run's own process. Cost class: phase, curriculum,
  dropout probability, and the solver's iterations where they are not the default.
- **PPO epoch-step** — one PPO epoch's share of one collected timestep (minibatch gradient
  steps: ``timesteps × n_epochs`` of them; ``n_epochs`` is the bound, a ``target_kl`` stop
  runs fewer). Cost class: what the image branch does in the phase (off; frozen with its
  features computed once per step; frozen; trained), the vector size, batch and widths.
- **PPO collection step** — the policy's forward pass for one timestep, at the run's
  ``n_envs`` envs per forward, and SB3's per-step bookkeeping. Cost class: the same image
  mode and vector size, the widths and ``n_envs``.

Both PPO parts come from one short probe per class (the phase's own model on one env: one
rollout of ``batch_size`` steps and its update, after an untimed one; :func:`probe_ppo`).
Not counted: the pipes between the run and its env processes with ``vec_env = "subproc"``,
VecNormalize's arithmetic, and writing checkpoints.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

from tactile_rl.families.base import as_settings
from tactile_rl.families.costs import (
    CostPart,
    Measurement,
    canonical_json,
    cpu_seconds,
    meter_env_cpu,
    single_torch_thread,
)
from tactile_rl.families.curricula.settings import CurriculaSettings, Phase


def phase_timesteps(s: CurriculaSettings, phase: Phase) -> int:
    """Timesteps the phase trains: its timesteps rounded up to whole rollouts (as
    ``ppo.phase_timesteps``, without importing torch)."""
    rollout = s.n_steps * s.n_envs
    return max(1, math.ceil(s.timesteps[phase] / rollout)) * rollout


def evaluations(s: CurriculaSettings, phase: Phase) -> int:
    """Evaluations the phase runs: one per chunk (as ``len(ppo.chunk_rollouts)``)."""
    return min(s.evals_per_phase, phase_timesteps(s, phase) // (s.n_steps * s.n_envs))


def image_mode(s: CurriculaSettings, phase: Phase) -> str:
    """What the image branch does in ``phase``: ``off`` (the developed curriculum before the
    camera), ``trained``, ``frozen, cached`` (features once per collected step) or ``frozen``
    (as ``ppo.camera_always_off`` and ``ppo._cnn_trains``)."""
    from tactile_rl.families.curricula.sensors import DEVELOPED_MASKS

    if s.curriculum == "developed" and "rgbd" not in DEVELOPED_MASKS[phase]:
        return "off"
    if s.cnn_trainable[phase]:
        return "trained"
    return "frozen, cached" if s.cache_frozen_image_features else "frozen"


def vector_size(s: CurriculaSettings, phase: Phase) -> int:
    from tactile_rl.families.curricula.sensors import resolve_sensors

    return resolve_sensors(s.curriculum, phase, s.dropout_p).vector_size


def cost_parts(task: str, settings: Any) -> list[CostPart]:
    """The parts of one run of ``settings`` (its phases; ``task`` names the chain or the
    phase trained alone, which ``settings.phases`` already says)."""
    from tactile_rl.families.curricula.rewards import phase_spec

    s = as_settings(settings, CurriculaSettings)
    parts: list[CostPart] = []
    for phase in s.phases:
        timesteps = phase_timesteps(s, phase)
        env_key: dict[str, Any] = {"phase": phase, "curriculum": s.curriculum,
                                   "dropout_p": s.dropout_p if s.curriculum == "random" else None}
        if s.solver_iterations != CurriculaSettings.HASH_NEUTRAL["solver_iterations"]:
            env_key["solver_iterations"] = s.solver_iterations  # the default's classes keep their keys
        env_measure = functools.partial(measure_env_step, phase, s.curriculum, s.dropout_p,
                                        solver_iterations=s.solver_iterations)
        eval_steps = evaluations(s, phase) * s.eval_episodes * phase_spec(phase).max_episode_steps
        net = {"image": image_mode(s, phase), "vector": vector_size(s, phase), "vector_features": s.vector_features,
               "image_features": s.image_features, "head_width": s.head_width}
        parts += [
            CostPart("env step", env_key, float(timesteps), env_measure, parallel=s.vec_env == "subproc"),
            CostPart("env step", env_key, float(eval_steps), env_measure),
            CostPart("PPO epoch-step", {**net, "batch_size": s.batch_size}, float(timesteps * s.n_epochs[phase]),
                     functools.partial(measure_ppo, "epoch-step", s, phase)),
            CostPart("PPO collection step", {**net, "n_envs": s.n_envs}, float(timesteps),
                     functools.partial(measure_ppo, "collection step", s, phase)),
        ]
    return parts


def measure_env_step(phase: str, curriculum: str, dropout_p: float, steps: int = 400,
                     solver_iterations: int = 50) -> Measurement:
    """CPU-seconds of one step of one env of ``phase`` with ``curriculum``'s sensors, in a
    VecEnv (as a run steps them), resets included: half the steps driven by the phase's
    scripted controller (an arm doing the task, as a trained policy does: the camera sees
    the table and the cube), half by uniform random actions (an untrained policy: the camera
    often sees the sky, which renders faster). With the camera on the two differ by up to
    2.5× per step; a run's policy goes from the one to the other."""
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.curricula.ppo import make_env
    from tactile_rl.families.curricula.scripted import controller_for, read_state

    vec = DummyVecEnv([functools.partial(make_env, phase, curriculum, dropout_p,
                                         solver_iterations=solver_iterations)])
    env = vec.envs[0]
    controller = controller_for(env)
    rng = np.random.default_rng(0)
    shape = (1, *vec.action_space.shape)  # type: ignore[misc]
    seconds = {"scripted": 0.0, "random": 0.0}
    try:
        for seed, drive in enumerate(("scripted", "random")):
            vec.seed(seed)
            vec.reset()
            controller.reset()
            for i in range(10 + steps // 2):  # the first 10: warm-up, untimed
                if drive == "scripted":
                    action = controller.act(read_state(env)).astype(np.float32).reshape(shape)
                else:
                    action = rng.uniform(-1.0, 1.0, size=shape).astype(np.float32)
                t0 = cpu_seconds()
                _, _, dones, _ = vec.step(action)
                if i >= 10:
                    seconds[drive] += cpu_seconds() - t0
                if dones[0]:
                    controller.reset()
    finally:
        vec.close()
    half = steps // 2
    total = seconds["scripted"] + seconds["random"]
    return Measurement(total / (2 * half), (
        f"{phase}/{curriculum}: {half} scripted steps {seconds['scripted'] / half * 1e3:.2f} ms, "
        f"{half} random steps {seconds['random'] / half * 1e3:.2f} ms"))


_PROBES: dict[str, tuple[float, float, str]] = {}


def measure_ppo(which: str, s: CurriculaSettings, phase: Phase) -> Measurement:
    """``which``: ``epoch-step`` or ``collection step``, from :func:`probe_ppo` (run once per
    class in this process; the two parts of a class share it)."""
    epoch_step, collection_step, detail = probe_ppo(s, phase)
    return Measurement(epoch_step if which == "epoch-step" else collection_step, detail)


def probe_ppo(s: CurriculaSettings, phase: Phase, forwards: int = 5) -> tuple[float, float, str]:
    """CPU-seconds of a PPO epoch's share of one timestep and of collecting one timestep.

    The phase's model (``ppo.build_model``, its CNN frozen or trained as in the run, its
    VecNormalize) on one env collects one rollout of ``batch_size`` steps and updates on
    it (``learn``); the update's CPU time over (steps × epochs run) is an epoch-step. The
    collection's CPU time without the env steps and the forward passes is SB3's per-step
    bookkeeping; to it is added the forward pass at ``n_envs`` envs (the median of
    ``forwards`` passes on that many copies of an observation), over ``n_envs``.
    """
    key = canonical_json({"settings": dataclasses.asdict(s), "phase": phase})
    if key in _PROBES:
        return _PROBES[key]
    import numpy as np
    import torch as th
    from stable_baselines3.common.utils import obs_as_tensor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.costs import median_cpu_seconds
    from tactile_rl.families.curricula import policy as net
    from tactile_rl.families.curricula.ppo import (
        _cnn_trains,
        _wrap_normalize,
        build_model,
        make_env,
    )

    steps = s.batch_size  # one minibatch per epoch: the update is ``n_epochs`` gradient steps
    probe = dataclasses.replace(s, n_envs=1, vec_env="dummy", n_steps=steps, timesteps={**s.timesteps, phase: steps})
    raw = DummyVecEnv([functools.partial(make_env, phase, s.curriculum, s.dropout_p)])
    venv = _wrap_normalize(raw, probe, phase, None)
    env_cpu = meter_env_cpu(raw)
    try:
        with single_torch_thread():
            model = build_model(probe, phase, venv if venv is not None else raw, seed=0, chain_timesteps_before=0)
            net.set_cnn_trainable(model.policy, _cnn_trains(s, phase))
            train_cpu = [0.0]
            train = model.train

            def timed_train() -> None:
                t0 = cpu_seconds()
                try:
                    train()
                finally:
                    train_cpu[0] += cpu_seconds() - t0

            model.train = timed_train  # type: ignore[method-assign]
            model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)  # warm-up
            env_cpu[0], train_cpu[0], updates = 0.0, 0.0, model._n_updates
            t0 = cpu_seconds()
            model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
            learn_cpu = cpu_seconds() - t0
            epochs_run = max(1, model._n_updates - updates)
            assert isinstance(model._last_obs, dict)
            one = {k: np.asarray(v[:1]) for k, v in model._last_obs.items()}

            def forward(n: int) -> Any:
                obs = obs_as_tensor({k: np.repeat(v, n, axis=0) for k, v in one.items()}, model.device)

                def run() -> None:
                    with th.no_grad():
                        model.policy(obs)
                return run

            f1 = median_cpu_seconds(forward(1), forwards)
            fn = median_cpu_seconds(forward(s.n_envs), forwards)
    finally:
        venv_or_raw = venv if venv is not None else raw
        venv_or_raw.close()
    epoch_step = train_cpu[0] / (steps * epochs_run)
    bookkeeping = max(0.0, (learn_cpu - train_cpu[0] - env_cpu[0]) / steps - f1)
    collection_step = (bookkeeping + fn) / s.n_envs
    detail = (f"{phase}/{s.curriculum}: update of {steps} steps × {epochs_run} epoch(s) {train_cpu[0]:.2f} CPU-s; "
              f"forward at {s.n_envs} envs {fn * 1e3:.2f} ms, bookkeeping {bookkeeping * 1e3:.2f} ms per step")
    _PROBES[key] = (epoch_step, collection_step, detail)
    return _PROBES[key]
