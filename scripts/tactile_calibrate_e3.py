"""Calibrate E3's noise σ once per task and print the table for ``conditions.NOISE_SIGMA_N``.

σ = 1 % of the median non-zero raw touch reading (newtons) over 20 seeded episodes of
uniformly random actions per task (paper §3: "standard deviation equal to 1 % of the median
amplitude of nonzero continuous-value sensor readings").

    python scripts/tactile_calibrate_e3.py [--episodes 20] [--seed 0]
"""

from __future__ import annotations

import argparse

from tactile_rl.families.tactile.envs import TASKS, calibrate_noise_sigma


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print("| task | steps | non-zero readings | median (N) | σ (N) |")
    print("|---|---|---|---|---|")
    table = {}
    for task in TASKS:
        c = calibrate_noise_sigma(task, episodes=args.episodes, seed=args.seed)
        table[task] = c["sigma"]
        print(f"| {task} | {c['steps']:.0f} | {c['readings']:.0f} | {c['median']:.6g} | {c['sigma']:.6g} |")
    print()
    print("NOISE_SIGMA_N = {")
    for task, sigma in table.items():
        print(f'    "{task}": {sigma!r},')
    print("}")


if __name__ == "__main__":
    main()
