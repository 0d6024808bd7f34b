"""The peer side of the agent check (issue 15 part 1): Stable-Baselines3's own ``DDPG`` with
its ``HerReplayBuffer`` on FetchPush-v4, at the layout of our ``fetchpush`` runs, as far as
SB3's API allows. Beside ours (the report's ``fetchpush`` analysis, which reads this CSV:
``trl report figures --only fetchpush``), it tells whether a gap to baselines' curve is ours or
the layout's.

An epoch is what a ``fetchpush`` run's epoch is (``TactileSettings`` at the paper's values,
T = 50, γ = 1 − 1/T = 0.98):

- 19 envs (``workers``) stepped together, 2 episodes each per cycle (``train_freq`` 100 env
  steps), 50 cycles;
- after each cycle 40 gradient steps on one batch of 19 × 256 = 4,864 transitions (baselines
  averages 19 workers' gradients of 256 each: the gradient of the mean loss over 4,864);
- HER ``future`` with ``n_sampled_goal`` 4 (p = 0.8), Adam at 10⁻³ for actor and critic,
  3 × 256 ReLU layers, Gaussian exploration noise σ 0.2 clipped to the action bounds;
- then 380 deterministic test episodes (20 on each of the 19 test envs; ours: 10 rounds on
  2 envs per worker) scored by ``is_success`` at the last step.

What SB3's API cannot match (each would take a subclass, so none is done):

- no ``random_eps`` (baselines and ours take a uniformly random action 30 % of the time);
- no action L2 penalty in the actor loss (``action_l2`` 1.0) and no clipping of the target
  Q to [−1/(1 − γ), 0];
- the target networks move after every gradient step (``tau``), not once per cycle
  (``polyak`` 0.95); ``tau`` = 1 − 0.95^(1/40) ≈ 0.00128 gives the same decay per cycle;
- observations are normalised by ``VecNormalize`` (clip 5, as baselines' ``clip_norm``), its
  statistics taken from the observations as they arrive, not from HER-relabelled samples,
  with an ε of 10⁻⁸ on the variance where baselines floors the std at 10⁻²; the achieved
  goal keeps statistics of its own, and the actor and critic see it (SB3 flattens every key of
  the observation; baselines feeds observation and desired goal only);
- one replay buffer for all envs, sampled as one batch (baselines: one per worker, 256 from
  each). Its capacity, 19 × 10⁵ transitions, holds 20 epochs, as 10⁶ per worker does;
- HER relabels a fixed 80 % of each batch (baselines: each transition with p = 0.8).

One seed per invocation; each epoch's row is appended to ``--csv`` as it ends (columns:
``implementation, seed, epoch, test_success_rate, epoch_cpu_s, epoch_wall_s, cpu_s,
wall_s``; CPU of this process, training and test), so a run stopped early keeps every epoch
it finished. It does not resume: a seed starts again from epoch 1 (rows of that seed already
in the CSV make it refuse unless ``--replace``).

    OMP_NUM_THREADS=1 python scripts/tactile_fetchpush_sb3.py --seed 0 --epochs 10 \\
        --csv docs/results/tactile-fetchpush-sb3.csv
    trl report figures --only fetchpush --include-unfinished   # draws this CSV beside ours at paper
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tactile_rl.families.tactile import paper
from tactile_rl.families.tactile.settings import TactileSettings

TASK = "FetchPush"
IMPLEMENTATION = "sb3-ddpg-her"
COLUMNS = ["implementation", "seed", "epoch", "test_success_rate", "epoch_cpu_s", "epoch_wall_s",
           "cpu_s", "wall_s"]
"""The CSV's columns, one row per epoch."""


@dataclass(frozen=True)
class Layout:
    """One epoch's shape; the defaults are the ``fetchpush`` runs' (``TactileSettings``)."""

    envs: int = 19
    rollouts_per_env: int = 2
    cycles: int = 50
    batches: int = 40
    batch_per_env: int = 256
    test_episodes_per_env: int = 20
    hidden: int = 256
    layers: int = 3

    @classmethod
    def paper(cls) -> Layout:
        s = TactileSettings()
        return cls(envs=s.workers, rollouts_per_env=s.rollouts_per_worker, cycles=s.cycles,
                   batches=s.batches_per_cycle, batch_per_env=s.batch_size,
                   test_episodes_per_env=s.test_rollouts * s.rollouts_per_worker, hidden=s.hidden,
                   layers=s.layers)


def per_step_tau(polyak: float, steps_per_update: int) -> float:
    """The ``tau`` whose ``steps_per_update`` soft updates decay the old target as much as one
    update at ``polyak`` does: 1 − polyak^(1/steps)."""
    return 1.0 - polyak ** (1.0 / steps_per_update)


def build(layout: Layout, seed: int, max_episode_steps: int):  # noqa: ANN201 (SB3 types)
    """The SB3 model on a ``VecNormalize``-wrapped vector of FetchPush envs, and the raw test
    vector."""
    import torch
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from tactile_rl.families.tactile.envs import make_peer

    torch.set_num_threads(1)
    s = TactileSettings()
    gamma = 1.0 - 1.0 / max_episode_steps

    def factory():  # noqa: ANN202
        return make_peer(TASK, "E1", max_episode_steps)

    raw = DummyVecEnv([factory] * layout.envs)
    raw.seed(seed)
    train = VecNormalize(raw, norm_obs=True, norm_reward=False, clip_obs=s.clip_norm, gamma=gamma)
    test = DummyVecEnv([factory] * layout.envs)
    test.seed(seed + 10_000)
    shape = train.action_space.shape
    assert shape is not None
    n_actions = int(np.prod(shape))
    steps_per_cycle = layout.rollouts_per_env * max_episode_steps
    net = [layout.hidden] * layout.layers
    model = DDPG(
        "MultiInputPolicy", train, learning_rate=s.lr_actor, gamma=gamma,
        buffer_size=layout.envs * 100_000, learning_starts=0,
        batch_size=layout.envs * layout.batch_per_env, tau=per_step_tau(s.polyak, layout.batches),
        train_freq=(steps_per_cycle, "step"), gradient_steps=layout.batches,
        action_noise=NormalActionNoise(np.zeros(n_actions), s.noise_eps * np.ones(n_actions)),
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": round(s.her_future_p / (1.0 - s.her_future_p)),
                              "goal_selection_strategy": "future"},
        policy_kwargs={"net_arch": {"pi": net, "qf": net}}, seed=seed, device="cpu", verbose=0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # else every learn() leaves a /tmp/SB3-* folder
    return model, train, test


def evaluate(model, normalizer, test, episodes_per_env: int, max_episode_steps: int) -> float:  # noqa: ANN001
    """Success rate of ``episodes_per_env`` deterministic episodes on every env of ``test``,
    observations normalised by the training env's statistics; scored at the last step."""
    successes: list[float] = []
    for _ in range(episodes_per_env):
        obs = test.reset()
        for t in range(max_episode_steps):
            action, _ = model.predict(normalizer.normalize_obs(obs), deterministic=True)
            obs, _, dones, infos = test.step(action)
            if t == max_episode_steps - 1:
                if not np.all(dones):
                    raise RuntimeError("test episodes did not end after max_episode_steps steps")
                successes.extend(float(info.get("is_success", 0.0)) for info in infos)
    return float(np.mean(successes))


def seeds_in(path: Path) -> set[int]:
    """The seeds that already have rows in the CSV at ``path`` (none if it does not exist)."""
    if not path.exists():
        return set()
    with path.open(newline="") as handle:
        return {int(row["seed"]) for row in csv.DictReader(handle)}


def drop_seed(path: Path, seed: int) -> None:
    """Remove ``seed``'s rows from the CSV at ``path``, keeping every other row."""
    with path.open(newline="") as handle:
        rows = [row for row in csv.DictReader(handle) if int(row["seed"]) != seed]
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def append_row(path: Path, row: dict[str, object]) -> None:
    """Append one epoch's row, writing the header first if the file is new."""
    new = not path.exists()
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(row)


def run(layout: Layout, seed: int, epochs: int, out: Path, max_episode_steps: int) -> list[dict[str, object]]:
    """Train ``epochs`` epochs of ``seed``, appending each epoch's row to ``out``; returns the rows."""
    model, train, test = build(layout, seed, max_episode_steps)
    per_epoch = layout.cycles * layout.rollouts_per_env * max_episode_steps * layout.envs
    rows: list[dict[str, object]] = []
    cpu_total = wall_total = 0.0
    for epoch in range(1, epochs + 1):
        cpu0, wall0 = time.process_time(), time.perf_counter()
        model.learn(total_timesteps=per_epoch, reset_num_timesteps=epoch == 1, progress_bar=False)
        success = evaluate(model, train, test, layout.test_episodes_per_env, max_episode_steps)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        cpu_total, wall_total = cpu_total + cpu, wall_total + wall
        row: dict[str, object] = {"implementation": IMPLEMENTATION, "seed": seed, "epoch": epoch,
                                  "test_success_rate": success, "epoch_cpu_s": cpu, "epoch_wall_s": wall,
                                  "cpu_s": cpu_total, "wall_s": wall_total}
        append_row(out, row)
        rows.append(row)
        print(f"seed {seed} epoch {epoch}: test success {success:.3f}, {cpu / 60:.1f} CPU-min, "
              f"{wall / 60:.1f} min", flush=True)
    train.close()
    test.close()
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--csv", type=Path, default=Path("docs/results/tactile-fetchpush-sb3.csv"))
    parser.add_argument("--replace", action="store_true", help="drop the seed's rows already in --csv first")
    parser.add_argument("--envs", type=int, default=Layout.paper().envs, help="envs stepped together (19)")
    parser.add_argument("--cycles", type=int, default=Layout.paper().cycles, help="cycles per epoch (50)")
    parser.add_argument("--batches", type=int, default=Layout.paper().batches, help="gradient steps per cycle (40)")
    parser.add_argument("--test-episodes", type=int, default=Layout.paper().test_episodes_per_env,
                        help="test episodes per env (20: 380 in all at 19 envs)")
    parser.add_argument("--hidden", type=int, default=Layout.paper().hidden, help="units per layer (256)")
    args = parser.parse_args(argv)
    if args.epochs < 1 or args.envs < 1 or args.cycles < 1 or args.batches < 1 or args.test_episodes < 1:
        print("error: --epochs, --envs, --cycles, --batches and --test-episodes must be ≥ 1", file=sys.stderr)
        return 2
    if args.seed in seeds_in(args.csv):
        if not args.replace:
            print(f"error: {args.csv} already has rows of seed {args.seed}; pass --replace to run it again "
                  "or choose another --seed", file=sys.stderr)
            return 2
        drop_seed(args.csv, args.seed)
    base = Layout.paper()
    layout = Layout(envs=args.envs, rollouts_per_env=base.rollouts_per_env, cycles=args.cycles,
                    batches=args.batches, batch_per_env=base.batch_per_env,
                    test_episodes_per_env=args.test_episodes, hidden=args.hidden, layers=base.layers)
    rows = run(layout, args.seed, args.epochs, args.csv, paper.PEER_EPISODE_STEPS[TASK])
    best = max(float(str(r["test_success_rate"])) for r in rows)
    print(f"wrote {len(rows)} epochs to {args.csv}; best test success {best:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
