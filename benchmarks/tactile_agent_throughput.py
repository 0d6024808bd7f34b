"""Throughput of the tactile study's agent on this machine, and what a paper run would take.

For each task in the E2 condition (92 continuous sensors, the paper's 160-dim input):

- ``raw env steps/s``: the upstream Gymnasium-Robotics env alone, random actions;
- ``collect steps/s``: env steps of the agent's training rollouts (SB3 ``collect_rollouts``
  on a vectorised env: policy forward, baselines' exploration, HER buffer writes);
- ``test steps/s``: env steps of the deterministic test rollouts (policy + critic per step);
- ``grad steps/s``: gradient batches of the paper's size (19 workers × 256 = 4,864
  transitions pooled, 3 × 256 networks), each with HER sampling from the buffer.

Each figure is the median of ``--repeats`` rounds in this one process, a round timing the
four in turn; ``collect / raw`` (the median of the rounds' ratios) is the agent's cost per
env step relative to the simulator alone. The projection of one paper epoch
is ``190,000 / collect + 38,000 / test + 2,000 / grad`` seconds (1,900 training episodes,
380 test episodes of 100 steps as baselines' evaluator runs, 50 cycles × 40 batches), one
process as here; a paper run is
epochs × that (Egg 1,000, BlockRotateXYZ 300, PenRotate 1,000, Block 2,000).

    python benchmarks/tactile_agent_throughput.py                 # all four tasks, 3 repeats
    python benchmarks/tactile_agent_throughput.py --tasks Egg --repeats 5
    python benchmarks/tactile_agent_throughput.py --clock cpu --threads 1   # per CPU-second, one thread
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from tactile_rl.families.tactile.agent import evaluate, gradient_batch_size, make_agent
from tactile_rl.families.tactile.envs import TASKS, make_env, make_upstream
from tactile_rl.families.tactile.settings import TactileSettings

PAPER = TactileSettings(condition="E2")
PAPER_EPOCHS = {"Egg": 1000, "BlockRotateXYZ": 300, "PenRotate": 1000, "Block": 2000}
T = PAPER.max_episode_steps
EPOCH_TRAIN_STEPS = PAPER.cycles * PAPER.workers * PAPER.rollouts_per_worker * T  # 190,000
EPOCH_TEST_STEPS = PAPER.workers * PAPER.rollouts_per_worker * PAPER.test_rollouts * T  # 38,000
EPOCH_GRAD_STEPS = PAPER.cycles * PAPER.batches_per_cycle  # 2,000


CLOCK: Callable[[], float] = time.perf_counter
"""Wall-clock by default, or this process's CPU seconds (all its threads) with ``--clock cpu``,
a figure that other load on a shared machine does not deflate."""


def timed_rate(work: Callable[[], int]) -> float:
    """``units done / seconds`` of one call of ``work``."""
    t0 = CLOCK()
    units = work()
    return units / (CLOCK() - t0)


def task_rates(task: str, n_envs: int, repeats: int, grad_steps: int) -> dict[str, float]:
    """Medians over ``repeats`` rounds; each round times raw, collect, test and grad in turn,
    so slow phases of a shared machine hit all four, and ``collect / raw`` is the median of
    the rounds' own ratios."""
    raw_env = make_upstream(task, max_episode_steps=T)
    raw_env.reset(seed=0)
    raw_steps = n_envs * T
    action_shape = raw_env.action_space.shape
    assert action_shape is not None
    raw_actions = np.random.default_rng(0).uniform(-1, 1, size=(raw_steps, *action_shape))

    def raw() -> int:
        for a in raw_actions:
            _, _, terminated, truncated, _ = raw_env.step(a)
            if terminated or truncated:
                raw_env.reset()
        return raw_steps

    settings = dataclasses.replace(PAPER, workers=n_envs, rollouts_per_worker=1,
                                   buffer_size=max(20 * n_envs * T, 10_000))
    env = DummyVecEnv([lambda: make_env(task, "E2", max_episode_steps=T)] * n_envs)
    test_env = DummyVecEnv([lambda: make_env(task, "E2", max_episode_steps=T)] * n_envs)
    model = make_agent(env, settings, seed=0)
    _, callback = model._setup_learn(10**9, reset_num_timesteps=False)

    def collect() -> int:
        model.collect_rollouts(env, callback, model.train_freq,  # type: ignore[arg-type]  # a TrainFreq once set up
                               model.replay_buffer, learning_starts=0)  # type: ignore[arg-type]  # HER's buffer
        return n_envs * T

    def test() -> int:
        evaluate(model, test_env, 1, T)
        return n_envs * T

    def grad() -> int:
        model.train(gradient_steps=grad_steps, batch_size=gradient_batch_size(PAPER))
        return grad_steps

    gc.collect()
    gc.freeze()  # as train() does
    collect()  # one episode in the buffer before the first gradient batch
    model.train(gradient_steps=1, batch_size=gradient_batch_size(PAPER))  # warm-up
    rounds: dict[str, list[float]] = {"raw": [], "collect": [], "test": [], "grad": [], "ratio": []}
    for _ in range(repeats):
        for name, work in (("raw", raw), ("collect", collect), ("test", test), ("grad", grad)):
            rounds[name].append(timed_rate(work))
        rounds["ratio"].append(rounds["collect"][-1] / rounds["raw"][-1])
    gc.unfreeze()
    env.close()
    test_env.close()
    raw_env.close()
    return {name: statistics.median(values) for name, values in rounds.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--envs", type=int, default=4, help="vectorised envs while collecting")
    parser.add_argument("--grad-steps", type=int, default=5, help="gradient batches per timing")
    parser.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                        help="wall-clock seconds, or this process's CPU seconds")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)
    if args.threads:
        th.set_num_threads(args.threads)
    global CLOCK
    CLOCK = time.perf_counter if args.clock == "wall" else time.process_time
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"torch {th.__version__} with {th.get_num_threads()} threads; one process, "
          f"{args.envs} envs in a DummyVecEnv; medians of {args.repeats} timings; "
          f"{args.clock} clock; load average at start {os.getloadavg()[0]:.1f}\n")
    print(f"gradient batch {gradient_batch_size(PAPER)} transitions (19 × 256), "
          f"networks {PAPER.layers} × {PAPER.hidden}\n")
    print("| task | raw env steps/s | collect steps/s | collect / raw | test steps/s | "
          "grad steps/s | paper epoch (min) | of it: env % | paper run (days) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for task in args.tasks:
        rates = task_rates(task, args.envs, args.repeats, args.grad_steps)
        raw = rates["raw"]
        env_s = EPOCH_TRAIN_STEPS / rates["collect"] + EPOCH_TEST_STEPS / rates["test"]
        epoch_s = env_s + EPOCH_GRAD_STEPS / rates["grad"]
        run_days = epoch_s * PAPER_EPOCHS[task] / 86_400
        print(f"| {task} | {raw:.0f} | {rates['collect']:.0f} | {rates['ratio']:.2f} | "
              f"{rates['test']:.0f} | {rates['grad']:.2f} | {epoch_s / 60:.1f} | "
              f"{100 * env_s / epoch_s:.0f} | {run_days:.1f} |", flush=True)
    print(f"\nload average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
