"""Measure E3's noise σ once per task and print the table for ``conditions.NOISE_SIGMA_N``.

σ = 1 % of the median non-zero raw touch reading (newtons) over 20 seeded episodes of
uniformly random actions per task (paper §3: "standard deviation equal to 1 % of the median
amplitude of nonzero continuous-value sensor readings").

    python studies/tactile_e3_sigma.py [--episodes 20] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

from tactile_rl.families.tactile.conditions import NOISE_SIGMA, TOUCH_START
from tactile_rl.families.tactile.envs import TASKS, make_upstream


def measure_noise_sigma(task: str, episodes: int = 20, seed: int = 0,
                          env_version: str = "v1", max_episode_steps: int = 100) -> dict[str, float]:
    """E3's σ for ``task``, measured once: ``NOISE_SIGMA`` × the median of every non-zero raw
    touch reading over ``episodes`` episodes of uniformly random actions (seeded), the
    hand's contacts before any learning. Returns ``sigma`` (N), ``median`` (N), ``readings``
    (non-zero values seen) and ``steps``."""
    env = make_upstream(task, env_version, max_episode_steps)
    env.action_space.seed(seed)
    readings: list[np.ndarray] = []
    steps = 0
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            done = False
            while not done:
                obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
                touch = np.asarray(obs["observation"][TOUCH_START:])
                readings.append(touch[touch > 0.0])
                steps += 1
                done = bool(terminated or truncated)
    finally:
        env.close()
    values = np.concatenate(readings)
    median = float(np.median(values)) if values.size else float("nan")
    return {"sigma": NOISE_SIGMA * median, "median": median, "readings": float(values.size),
            "steps": float(steps)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print("| task | steps | non-zero readings | median (N) | σ (N) |")
    print("|---|---|---|---|---|")
    table = {}
    for task in TASKS:
        c = measure_noise_sigma(task, episodes=args.episodes, seed=args.seed)
        table[task] = c["sigma"]
        print(f"| {task} | {c['steps']:.0f} | {c['readings']:.0f} | {c['median']:.6g} | {c['sigma']:.6g} |")
    print()
    print("NOISE_SIGMA_N = {")
    for task, sigma in table.items():
        print(f'    "{task}": {sigma!r},')
    print("}")


if __name__ == "__main__":
    main()
