"""What E3's two noise choices (setting ``e3_noise``) make of real touch readings.

Per task: the raw touch of 20 seeded episodes of uniformly random actions (the readings
``studies/tactile_e3_sigma.py`` measures σ on), passed through E3 once with noise on
``every`` sensor (the default) and once on ``touched`` sensors only (non-zero after the
neighbour smoothing), from the same noise stream. Printed as a markdown table:

- ``touched``: share of sensor-steps with a smoothed value > 0;
- ``untouched lit (every)``: share of the other sensor-steps that read > 0 with noise on
  every sensor (``touched``: 0 by construction, checked), their median and largest reading
  in observation units (``log(V + 1)``);
- ``touched median``: the median observation of the touched sensor-steps (signal level);
- ``touched clipped``: share of the touched sensor-steps that the noise pushes to 0 or below
  (read 0 after the clipping), against half of the untouched ones under ``every``;
- ``noise share of the total``: with ``every``, the part of the summed E3 observation that
  comes from untouched sensors;
- ``steps all-zero``: share of steps whose 92 observations are all 0 (``every`` | ``touched``).

    python studies/tactile_e3_noise.py [--episodes 20] [--seed 0] [--tasks Egg Block]
"""

from __future__ import annotations

import argparse

import numpy as np

from tactile_rl.families.tactile.conditions import (
    NOISE_SIGMA_N,
    TOUCH_START,
    noisy,
    spread_to_neighbours,
)
from tactile_rl.families.tactile.envs import TASKS, make_upstream


def raw_touch(task: str, episodes: int, seed: int) -> np.ndarray:
    """``(steps, 92)`` raw touch readings (N) of ``episodes`` random-action episodes."""
    env = make_upstream(task)
    env.action_space.seed(seed)
    rows: list[np.ndarray] = []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            done = False
            while not done:
                obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
                rows.append(np.asarray(obs["observation"][TOUCH_START:], dtype=float))
                done = bool(terminated or truncated)
    finally:
        env.close()
    return np.stack(rows)


def compare(task: str, episodes: int = 20, seed: int = 0) -> dict[str, float]:
    """The table's row for ``task`` (see the module docstring)."""
    touch = raw_touch(task, episodes, seed)
    sigma = NOISE_SIGMA_N[task]
    every_rng, touched_rng = np.random.default_rng([seed, 0x7AC]), np.random.default_rng([seed, 0x7AC])
    every = np.stack([noisy(t, t[:0], every_rng, sigma=sigma, on="every") for t in touch])
    touched = np.stack([noisy(t, t[:0], touched_rng, sigma=sigma, on="touched") for t in touch])
    smoothed = np.stack([spread_to_neighbours(t) for t in touch])
    on = smoothed > 0.0
    if (touched[~on] != 0.0).any() or not np.array_equal(touched[on], every[on]):
        raise AssertionError("touched noise differs from every's on touched sensors, or lit others")
    lit = every[~on][every[~on] > 0.0]
    return {
        "steps": float(len(touch)),
        "touched": float(on.mean()),
        "untouched_lit": float(lit.size / (~on).sum()),
        "lit_median": float(np.median(lit)),
        "lit_max": float(lit.max()),
        "touched_median": float(np.median(every[on])),
        "touched_clipped": float((every[on] == 0.0).mean()),
        "noise_share": float(every[~on].sum() / every.sum()),
        "zero_steps_every": float((every == 0.0).all(axis=1).mean()),
        "zero_steps_touched": float((touched == 0.0).all(axis=1).mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    args = parser.parse_args()
    print("| task | steps | touched | untouched lit (every) | lit median | lit max | touched median "
          "| touched clipped | noise share of the total (every) | steps all-zero (every \\| touched) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for task in args.tasks:
        r = compare(task, args.episodes, args.seed)
        print(f"| {task} | {r['steps']:,.0f} | {r['touched']:.3f} | {r['untouched_lit']:.3f} | "
              f"{r['lit_median']:.4f} | {r['lit_max']:.4f} | {r['touched_median']:.3f} | "
              f"{r['touched_clipped']:.3f} | "
              f"{r['noise_share']:.3f} | {r['zero_steps_every']:.3f} \\| {r['zero_steps_touched']:.3f} |",
              flush=True)


if __name__ == "__main__":
    main()
