"""Trust check of the tactile study's agent: DDPG + HER learns FetchReach (issue #4).

FetchReach (Gymnasium-Robotics ``FetchReach-v4``, T = 50) is the task HER solves fastest;
an agent with the paper's settings that does not reach ≥ 90 % test success on it within a
few small epochs is broken. Network, optimiser, normaliser, exploration, HER and the
target rules are the paper's (``TactileSettings`` defaults), γ = 1 − 1/T = 0.98 (baselines
derives γ from the horizon; the default 0.99 is the hand's T = 100); only the scale is small:
2 workers × 2 rollouts, 10 cycles per epoch, 40 batches per cycle, 5 test rollouts per
worker (10 test episodes per epoch), a 10⁵-transition buffer.

    python scripts/tactile_fetchreach.py              # seed 0, 5 epochs
    python scripts/tactile_fetchreach.py --seeds 0 1 2 --epochs 5

Prints one row per epoch and a verdict; exits 1 when a seed's best test success is < 0.9.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import pandas as pd

from tactile_rl.families.base import MemoryRecorder
from tactile_rl.families.tactile.agent import train
from tactile_rl.families.tactile.settings import TactileSettings

T = 50
"""FetchReach's own episode limit."""
FETCH_REACH = TactileSettings(
    epochs=5, workers=2, rollouts_per_worker=2, cycles=10, batches_per_cycle=40,
    test_rollouts=5, max_episode_steps=T, buffer_size=100_000, gamma=1.0 - 1.0 / T,
)
"""The paper's agent settings at FetchReach scale, with γ = 1 − 1/T = 0.98 as baselines
derives it from the horizon (the settings' default 0.99 is the hand's, T = 100)."""
THRESHOLD = 0.9


def fetch_reach() -> gym.Env:
    from tactile_rl.families.tactile.envs import import_robotics

    gym.register_envs(import_robotics())
    return gym.make("FetchReach-v4", max_episode_steps=FETCH_REACH.max_episode_steps)


def run(seed: int, epochs: int = FETCH_REACH.epochs) -> pd.DataFrame:
    """Train one seed; one row per epoch: ``epoch, test/success_rate, test/mean_q, …``."""
    import dataclasses

    settings = dataclasses.replace(FETCH_REACH, epochs=epochs)
    recorder = MemoryRecorder()
    with tempfile.TemporaryDirectory() as run_dir:
        train(fetch_reach, settings, seed, recorder, Path(run_dir))
    frame = recorder.frame().pivot(index="step", columns="key", values="value")
    frame.index.name = "epoch"
    return frame.reset_index()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--epochs", type=int, default=FETCH_REACH.epochs)
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (1: small nets, and a shared machine stays usable)")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    columns = ["epoch", "test/success_rate", "test/mean_q", "train/success_rate",
               "train/episodes", "time/epoch_s"]
    ok = True
    for seed in args.seeds:
        t0 = time.perf_counter()
        frame = run(seed, args.epochs)
        best = float(frame["test/success_rate"].max())
        first = frame.loc[frame["test/success_rate"] >= THRESHOLD, "epoch"]
        print(f"\n## seed {seed} ({time.perf_counter() - t0:.0f} s wall, load average "
              f"{os.getloadavg()[0]:.1f})")
        print(frame[columns].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        reached = f"epoch {int(first.iloc[0])}" if len(first) else "never"
        print(f"best test success {best:.2f}; first ≥ {THRESHOLD:.0%}: {reached}", flush=True)
        ok &= best >= THRESHOLD
    print("\nPASS" if ok else "\nFAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
