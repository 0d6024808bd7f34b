"""Step time of the hand envs with Gymnasium-Robotics' joint reader and with ours.

Upstream ``robot_get_obs`` reads 24 joint angles and 24 velocities one joint at a time with
a name lookup each; ``envs.FastRobotObs`` gathers the same entries through addresses looked
up once (bit-identical observations, ``test_envs.py``). Both envs replay one fixed action
sequence from one seed, alternating in short blocks so that load on this shared machine
hits both alike; the figure per task is the median over blocks of (fast step time / upstream
step time), CPU clock of this process.

    python benchmarks/tactile_obs_read.py                 # all four tasks, 40 blocks of 25 steps
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from tactile_rl.families.tactile.envs import TASKS, make_upstream


def block_seconds(env, actions: np.ndarray) -> float:  # noqa: ANN001
    total = 0.0
    for action in actions:
        start = time.process_time()
        _, _, terminated, truncated, _ = env.step(action)
        total += time.process_time() - start
        if terminated or truncated:
            env.reset()
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--block", type=int, default=25)
    parser.add_argument("--blocks", type=int, default=40)
    args = parser.parse_args()
    print(f"CPU clock; {args.blocks} blocks of {args.block} steps per env; load average "
          f"{os.getloadavg()[0]:.1f}\n")
    print("| task | upstream ms/step | fast ms/step | fast / upstream (median of blocks) |")
    print("|---|---:|---:|---:|")
    for task in args.tasks:
        envs = {"upstream": make_upstream(task, fast_obs=False), "fast": make_upstream(task)}
        for env in envs.values():
            env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, size=(args.blocks, args.block, 20))
        times: dict[str, list[float]] = {k: [] for k in envs}
        for b, block in enumerate(actions):
            order = list(envs) if b % 2 == 0 else list(reversed(envs))
            for name in order:
                times[name].append(block_seconds(envs[name], block))
        ratio = statistics.median(f / u for f, u in zip(times["fast"], times["upstream"], strict=True))
        per = {k: 1e3 * statistics.median(v) / args.block for k, v in times.items()}
        print(f"| {task} | {per['upstream']:.3f} | {per['fast']:.3f} | {ratio:.3f} |", flush=True)
    print(f"\nload average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
