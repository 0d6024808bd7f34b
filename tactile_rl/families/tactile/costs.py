"""What a tactile run costs, part by part, for ``trl plan`` (``families/costs.py``).

A training run (E1–E10) is two parts:

- **env step** — one step of one hand env: MuJoCo, the upstream env's Python and the
  condition's wrapper, resets included. ``epochs × (cycles + test_rollouts) × workers ×
  rollouts_per_worker × T`` of them (training episodes and test episodes). Cost class: the
  task and the hand (92 sensors, or E6's dense hand), and T. Not the condition: the
  condition's wrapper costs −3 … +6 % of a step (``docs/results.md``,
  ``benchmarks/tactile_env_step.py``), so every condition on the 92-sensor hand is timed as
  E2 (the raw forces) and the dense hand as E6.
- **learner cycle** — what the agent does in one cycle besides stepping envs:
  ``batches_per_cycle`` gradient batches (HER sampling included), the actor, exploration and
  buffer writes of T vectorised steps, and the cycle's share of the epoch's test passes
  (actor and critic). ``epochs × cycles`` of them. Cost class: the observation size (what
  the networks read: 61 for E1, 153 for E2–E4 and E8–E10, 77 for E5, 983 for E6, 105 for
  E7), the network, the gradient batch, batches per cycle, envs, T and test rounds per cycle.

The peer task FetchPush (E1 only, the agent check of issue 15) has the same two parts; its
env step is one step of the Fetch arm (class: the task and T), its learner cycle's class
also names the goal and action sizes, which differ from the hand's (3 and 4, not 7 and 20).

E11 trains nothing: it runs ``probe_episodes`` episodes of the trained E4 agent on one env,
counted as env steps of the 92-sensor hand (loading the agent and the probe's critic passes
take seconds and are left out).

Not counted: writing the per-epoch checkpoint (mostly the replay buffer: I/O, which grows
with the buffer) and, with ``vec_env = "subproc"``, the pipes between the run and its env
processes.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
from collections.abc import Callable
from typing import Any

from tactile_rl.families.base import as_settings
from tactile_rl.families.costs import (
    CostPart,
    Measurement,
    cpu_seconds,
    median_cpu_seconds,
    meter_env_cpu,
    single_torch_thread,
)
from tactile_rl.families.tactile.settings import TactileSettings

PROBE = "E11"
PROBED = "E4"
"""E11 probes the trained agents of E4 (its registry ``needs``)."""
TIMED_CONDITION = {False: "E2", True: "E6"}
"""The condition each hand's env steps are timed with (dense hand → E6)."""
GOAL_SIZE = 7
ACTION_SIZE = 20
PEER_SIZES: dict[str, tuple[int, int, int]] = {"FetchPush": (25, 3, 4), "FetchReach": (10, 3, 4)}
"""A peer task's ``(observation, desired_goal, action)`` sizes (FetchPush-v4: gripper and
object state 25, object position 3, gripper motion and opening 4; FetchReach-v4: gripper state
10, target position 3, the same 4); checked against the built
env when its learner cycle is timed."""
PEER_BODY = "none (Fetch arm)"
"""The ``hand`` of a peer task's env-step class: it has none."""
COST_REVISION = 2
"""Part of every tactile cost class: raised when a change to the code makes its steps
cheaper or dearer, so that the plan measures again rather than reuse the store's
cost measurements of the older code. 2: issue 15's fused gradient step and sensors computed on
the last MuJoCo substep only (``agent.PaperDDPG.losses``, ``envs.SensorsOnLastSubstep``)."""


def hand(condition: str) -> str:
    """``"dense"`` (E6) or ``"92 sensors"``: the hand model a condition is built on."""
    from tactile_rl.families.tactile.conditions import get_condition

    return "dense" if get_condition(condition).dense else "92 sensors"


@functools.cache
def observation_size(condition: str) -> int:
    """Values of ``observation`` under ``condition`` (without the 7 of ``desired_goal``),
    from the condition's own transform, without building an env."""
    import numpy as np

    from tactile_rl.families.tactile import conditions as c

    spec = c.get_condition(condition)
    n_touch = c.N_SENSORS
    if spec.dense:
        import json

        from tactile_rl.families.tactile.dense import DENSE_MAP_PATH

        n_touch = int(json.loads(DENSE_MAP_PATH.read_text())["count"])
    transform: Callable[..., Any] = spec.touch
    touch = functools.partial(transform, sigma=0.0) if spec.noise else transform
    values = touch(np.zeros(n_touch), np.zeros(c.JOINT_VELOCITIES.stop), np.random.default_rng(0))
    head = c.TOUCH_START if spec.proprioception else c.OBJECT_STATE.stop - c.OBJECT_STATE.start
    return int(head + np.asarray(values).shape[0])


def task_observation_size(task: str, condition: str) -> int:
    """Values of ``observation`` of ``task`` under ``condition``: a peer task's own
    (:data:`PEER_SIZES`), else the hand's (:func:`observation_size`)."""
    return PEER_SIZES[task][0] if task in PEER_SIZES else observation_size(condition)


def gradient_batch(s: TactileSettings) -> int:
    """Transitions per gradient step (``agent.gradient_batch_size``, without importing torch)."""
    return s.batch_size * (s.workers if s.pool_worker_batches else 1)


def cost_parts(task: str, settings: Any) -> list[CostPart]:
    """The parts of one run of ``task`` with ``settings`` (see the module docstring)."""
    s = as_settings(settings, TactileSettings)
    T = s.max_episode_steps
    if s.condition == PROBE:
        return [_env_part(task, PROBED, s, s.probe_episodes * T, parallel=False)]
    n_envs = s.workers * s.rollouts_per_worker
    env_steps = s.epochs * (s.cycles + s.test_rollouts) * n_envs * T
    key = {
        "observation": task_observation_size(task, s.condition), "hidden": s.hidden, "layers": s.layers,
        "gradient_batch": gradient_batch(s), "batches_per_cycle": s.batches_per_cycle, "envs": n_envs,
        "episode_steps": T, "test_rounds_per_cycle": s.test_rollouts / s.cycles, "revision": COST_REVISION,
    }
    if task in PEER_SIZES:  # the hand's classes keep their keys: their stored cost measurements stay valid
        key.update(goal=PEER_SIZES[task][1], action=PEER_SIZES[task][2])
    learner = CostPart("learner cycle", key, float(s.epochs * s.cycles),
                       functools.partial(measure_learner_cycle, task, s))
    return [_env_part(task, s.condition, s, env_steps, parallel=s.vec_env == "subproc"), learner]


def _env_part(task: str, condition: str, s: TactileSettings, items: float, parallel: bool) -> CostPart:
    peer = task in PEER_SIZES
    body = PEER_BODY if peer else hand(condition)
    key = {"task": task, "hand": body, "episode_steps": s.max_episode_steps, "env_version": s.env_version,
           "revision": COST_REVISION}
    timed = condition if peer else TIMED_CONDITION[body == "dense"]
    return CostPart("env step", key, float(items),
                    functools.partial(measure_env_step, task, timed, s.env_version, s.max_episode_steps),
                    parallel=parallel)


def measure_env_step(task: str, condition: str, env_version: str, T: int, episodes: int = 3) -> Measurement:
    """CPU-seconds of one step of one env of ``condition`` in a VecEnv (as a run steps
    them), random actions, over ``episodes`` episodes of ``T`` steps, resets included."""
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.tactile.envs import make_env

    vec = DummyVecEnv([functools.partial(make_env, task, condition, env_version=env_version,
                                         max_episode_steps=T)])
    try:
        vec.seed(0)
        vec.reset()
        rng = np.random.default_rng(0)
        shape = (1, *vec.action_space.shape)  # type: ignore[misc]
        for _ in range(10):  # warm-up: first-call costs
            vec.step(rng.uniform(-1.0, 1.0, size=shape))
        steps = episodes * T
        t0 = cpu_seconds()
        for _ in range(steps):
            vec.step(rng.uniform(-1.0, 1.0, size=shape))
        seconds = cpu_seconds() - t0
    finally:
        vec.close()
    return Measurement(seconds / steps, f"{steps} steps of {task}/{condition}: {seconds:.2f} CPU-s")


def measure_learner_cycle(task: str, settings: TactileSettings, repeats: int = 5) -> Measurement:
    """CPU-seconds of one cycle's learner work at ``settings``' network and batch sizes.

    The agent is built on one env of the run's condition with the run's gradient batch
    (``workers × batch_size`` in one batch, as a run pools them); two episodes are collected
    through SB3's loop without gradient steps (the second one is timed: actor, exploration,
    buffer writes, minus the env steps), one test round is timed the same way, then
    ``repeats`` single gradient batches (median). A cycle is ``batches_per_cycle`` batches,
    T collection steps and ``test_rollouts / cycles`` test rounds of T steps.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.tactile.agent import evaluate, make_agent
    from tactile_rl.families.tactile.envs import make_env

    s = settings
    T, batch = s.max_episode_steps, gradient_batch(s)
    probe = dataclasses.replace(s, workers=1, rollouts_per_worker=1, batch_size=batch, pool_worker_batches=True,
                                replay="pooled", buffer_size=2 * T, batches_per_cycle=0, vec_env="dummy")
    vec = DummyVecEnv([functools.partial(make_env, task, s.condition, env_version=s.env_version,
                                         max_episode_steps=T)])
    env_cpu = meter_env_cpu(vec)
    gc.collect()
    gc.freeze()  # as agent.train does
    try:
        with single_torch_thread():
            model = make_agent(vec, probe, seed=0)
            expected = task_observation_size(task, s.condition)
            got = model.observation_space["observation"].shape[0]  # type: ignore[index]
            if got != expected:
                raise RuntimeError(f"{s.condition} on {task}: the env's observation has {got} values, "
                                   f"costs.task_observation_size says {expected}")
            if task in PEER_SIZES:
                sizes = (got, model.observation_space["desired_goal"].shape[0],  # type: ignore[index]
                         model.action_space.shape[0])  # type: ignore[index]
                if sizes != PEER_SIZES[task]:
                    raise RuntimeError(f"{task}: the env's (observation, goal, action) sizes are {sizes}, "
                                       f"costs.PEER_SIZES says {PEER_SIZES[task]}")

            def learner_cpu(fn: Any) -> float:
                env_cpu[0] = 0.0
                t0 = cpu_seconds()
                fn()
                return cpu_seconds() - t0 - env_cpu[0]

            def collect() -> None:
                model.learn(total_timesteps=T, reset_num_timesteps=False, log_interval=None)  # type: ignore[arg-type]

            collect()  # warm-up
            collect_s = learner_cpu(collect) / T
            test_s = learner_cpu(lambda: evaluate(model, vec, 1, T)) / T
            batch_s = median_cpu_seconds(lambda: model.train(gradient_steps=1, batch_size=batch), repeats)
    finally:
        gc.unfreeze()
        vec.close()
    test_steps = s.test_rollouts / s.cycles * T
    per_cycle = s.batches_per_cycle * batch_s + T * collect_s + test_steps * test_s
    return Measurement(per_cycle, (
        f"{s.condition} on {task}: {s.batches_per_cycle} gradient batches of {batch} × {batch_s:.3f} "
        f"+ {T} collection steps × {collect_s * 1e3:.2f} ms + {test_steps:g} test steps × {test_s * 1e3:.2f} ms "
        f"= {per_cycle:.2f} CPU-s"))
