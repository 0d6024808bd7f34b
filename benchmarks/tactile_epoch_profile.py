"""Where one paper epoch of the tactile agent spends its time, per CPU-second of one core.

The paper's per-epoch work (§2.3, baselines' HER): 19 workers × 2 rollouts = 38 envs, 50
cycles of one episode (T = 100) on every env followed by one normaliser update and 40
gradient batches of 19 × 256 transitions, then 10 rounds of deterministic test episodes on
38 envs (380 episodes). This script runs that layout in one process with one torch thread
for ``--cycles`` cycles (default 4 of the 50) and ``--test-rounds`` test rounds (default 1
of 10), times every part with the process's CPU clock, and scales each part to a full
epoch (× 50 / cycles, × 10 / test rounds):

- ``env stepping``: inside the VecEnv's ``step`` (MuJoCo, the upstream env's Python, the
  condition wrapper) during training and test rollouts;
- ``rollout policy``: the rest of a training rollout (actor forward, exploration, buffer
  writes) and of a test rollout (actor and critic forward);
- ``normaliser``: the per-cycle update, its HER draw included;
- ``HER sampling``: drawing and relabelling the gradient batches (rewards recomputed);
- ``gradient steps``: losses, backward passes, Adam steps, target updates.

With ``--compare`` every condition of ``--conditions`` is profiled ``--repeats`` times on
the reference code path and on the current one, alternating in this one process (a load
spike on the shared machine hits both alike), and the medians are printed side by side with
their ratio and the projected CPU-minutes of one paper epoch. The reference path is the
code before issue 15's part 2, kept for this comparison: SB3's own actor/critic calls for
the losses (``PaperDDPG.reference_losses``), the normaliser out of place, the sensors on
every MuJoCo substep and the upstream joint look-ups by name (``envs.SensorsOnLastSubstep``,
``envs.FastRobotObs.get_joint_qpos``/``qvel`` switched off). Both paths compute the same
numbers bit for bit (``tests/families/tactile/test_fast_paths.py``).

    python benchmarks/tactile_epoch_profile.py                       # E2 on BlockRotateXYZ
    python benchmarks/tactile_epoch_profile.py --condition E1 --cycles 2
    python benchmarks/tactile_epoch_profile.py --compare --conditions E1 E2 E6 --repeats 3

One paper epoch in the baselines run took 3 minutes on 19 cores (57 core-minutes, §2.4).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import os
import platform
import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import torch as th

from tactile_rl.families.tactile import envs
from tactile_rl.families.tactile.agent import _vec_env, evaluate, gradient_batch_size, make_agent
from tactile_rl.families.tactile.envs import TASKS, make_env
from tactile_rl.families.tactile.normalizer import RunningNormalizer
from tactile_rl.families.tactile.settings import ConditionId, TactileSettings

PATHS = ("reference", "current")
"""The two code paths ``--compare`` times (see the module docstring)."""

BASELINES_EPOCH_CORE_MIN = 3.0 * 19
"""One paper epoch of the baselines run: 3 minutes on 19 cores (paper §2.4)."""

TOTALS: dict[str, float] = defaultdict(float)
FLOPS: dict[str, float] = {}


def gradient_step_flops(model: Any) -> float:
    """Floating-point operations of one gradient step (forward and backward passes, counted
    by torch's FlopCounterMode)."""
    from torch.utils.flop_counter import FlopCounterMode

    data = model.replay_buffer.sample(model.batch_size)
    counter = FlopCounterMode(display=False)
    with counter:
        critic_loss, actor_loss = model.losses(data)
        th.autograd.grad(actor_loss, list(model.actor.parameters()))
        critic_loss.backward()
    model.critic.optimizer.zero_grad()
    return float(counter.get_total_flops())


def matmul_gflops(rows: int = 4864, size: int = 256, repeats: int = 50) -> float:
    """What one core does on the gradient step's largest product alone (float32)."""
    a, b = th.randn(rows, size), th.randn(size, size)
    a @ b
    t0 = time.process_time()
    for _ in range(repeats):
        a @ b
    return 2.0 * rows * size * size * repeats / (time.process_time() - t0) / 1e9


def _reference_normalise(self: RunningNormalizer, x: th.Tensor) -> th.Tensor:
    """``RunningNormalizer.forward`` as it was before issue 15 (out of place)."""
    x = th.clamp(x, -self.clip_obs, self.clip_obs)
    return th.clamp((x - self.mean) / self.std, -self.clip_norm, self.clip_norm)


@contextlib.contextmanager
def code_path(path: str) -> Iterator[None]:
    """Within: envs built and agents trained on ``path`` (``reference`` or ``current``)."""
    if path == "current":
        yield
        return
    saved = {(envs.SensorsOnLastSubstep, "install"): envs.SensorsOnLastSubstep.__dict__["install"],
             (envs.FastRobotObs, "get_joint_qpos"): envs.FastRobotObs.__dict__["get_joint_qpos"],
             (envs.FastRobotObs, "get_joint_qvel"): envs.FastRobotObs.__dict__["get_joint_qvel"],
             (RunningNormalizer, "forward"): RunningNormalizer.__dict__["forward"]}
    envs.SensorsOnLastSubstep.install = classmethod(lambda cls, env: None)  # type: ignore[method-assign,assignment]
    envs.FastRobotObs.get_joint_qpos = lambda self, m, d, n: self._utils.get_joint_qpos(m, d, n)  # type: ignore[method-assign,assignment]
    envs.FastRobotObs.get_joint_qvel = lambda self, m, d, n: self._utils.get_joint_qvel(m, d, n)  # type: ignore[method-assign,assignment]
    RunningNormalizer.forward = _reference_normalise  # type: ignore[method-assign]
    try:
        yield
    finally:
        for (owner, name), value in saved.items():
            setattr(owner, name, value)


def timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` that adds its CPU seconds to ``TOTALS[name]``."""
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            TOTALS[name] += time.process_time() - t0
    return wrapper


def profile(task: str, condition: ConditionId, cycles: int, test_rounds: int,
            path: str = "current") -> dict[str, float]:
    """CPU seconds of each part, scaled to one paper epoch, on code ``path``."""
    with code_path(path):
        return _profile(task, condition, cycles, test_rounds, reference=path == "reference")


def _profile(task: str, condition: ConditionId, cycles: int, test_rounds: int,
             reference: bool) -> dict[str, float]:
    TOTALS.clear()
    # 10⁵ transitions per worker hold far more than the profile writes (only the rows written
    # are sampled, so the size sets no cost); the paper's 10⁶ would reserve 70 GB for E6.
    s = dataclasses.replace(TactileSettings(condition=condition), cycles=cycles,
                            buffer_size=10**5)
    n_envs, T = s.workers * s.rollouts_per_worker, s.max_episode_steps

    def env_fn() -> Any:
        return make_env(task, condition, max_episode_steps=T)

    train_env, test_env = _vec_env(env_fn, n_envs, "dummy"), _vec_env(env_fn, n_envs, "dummy")
    model = make_agent(train_env, s, seed=0)
    if reference:
        model.losses = model.reference_losses  # type: ignore[method-assign]
    # Instrument: env steps inside both VecEnvs; the normaliser; HER sampling; a cycle's train().
    for env, name in ((train_env, "env: train"), (test_env, "env: test")):
        env.step_wait = timed(name, env.step_wait)  # type: ignore[method-assign]
    model.update_normalizer = timed("normaliser", model.update_normalizer)  # type: ignore[method-assign]
    model.replay_buffer.sample = timed("HER sampling", model.replay_buffer.sample)  # type: ignore[method-assign]
    model.train = timed("train()", model.train)  # type: ignore[method-assign]
    gc.collect()
    gc.freeze()  # as agent.train does
    t0 = time.process_time()
    model.learn(total_timesteps=cycles * n_envs * T, reset_num_timesteps=False,
                log_interval=None)  # type: ignore[arg-type]
    learn_s = time.process_time() - t0
    t0 = time.process_time()
    evaluate(model, test_env, test_rounds, T)
    test_s = time.process_time() - t0
    if condition not in FLOPS:
        FLOPS[condition] = gradient_step_flops(model)
    gc.unfreeze()
    train_env.close()
    test_env.close()
    scale, test_scale = 50 / cycles, 10 / test_rounds
    train_s = TOTALS["train()"]
    grad_s = train_s - TOTALS["normaliser"] - TOTALS["HER sampling"]
    collect_s = learn_s - train_s
    return {
        "env stepping (training rollouts)": TOTALS["env: train"] * scale,
        "rollout policy, exploration, buffer writes": (collect_s - TOTALS["env: train"]) * scale,
        "env stepping (test rollouts)": TOTALS["env: test"] * test_scale,
        "test policy and critic": (test_s - TOTALS["env: test"]) * test_scale,
        "normaliser (with its HER draw)": TOTALS["normaliser"] * scale,
        "HER sampling (40 batches of 4,864 per cycle)": TOTALS["HER sampling"] * scale,
        "gradient steps (40 per cycle) and target updates": grad_s * scale,
    }


GRAD = "gradient steps (40 per cycle) and target updates"
ENV_TRAIN, ENV_TEST = "env stepping (training rollouts)", "env stepping (test rollouts)"


def compare(task: str, conditions: list[str], cycles: int, test_rounds: int, repeats: int) -> None:
    """Both code paths, alternating, ``repeats`` times per condition; medians side by side."""
    runs: dict[tuple[str, str], list[dict[str, float]]] = defaultdict(list)
    for repeat in range(repeats):
        for condition in conditions:
            order = PATHS if repeat % 2 == 0 else PATHS[::-1]
            for path in order:
                runs[condition, path].append(profile(task, condition, cycles, test_rounds, path))  # type: ignore[arg-type]
                last = runs[condition, path][-1]
                print(f"  repeat {repeat + 1}/{repeats} {condition} {path}: {sum(last.values()) / 60:.2f} CPU-min "
                      f"(gradient steps {last[GRAD] / 60:.2f}, env stepping "
                      f"{(last[ENV_TRAIN] + last[ENV_TEST]) / 60:.2f}), load {os.getloadavg()[0]:.1f}", flush=True)
    print()
    summary = []
    for condition in conditions:
        med = {path: {name: statistics.median(r[name] for r in runs[condition, path])
                      for name in runs[condition, path][0]} for path in PATHS}
        totals = {path: statistics.median(sum(r.values()) for r in runs[condition, path]) for path in PATHS}
        print(f"{condition} on {task}: medians of {repeats} (CPU-min per paper epoch; share of the epoch)\n")
        print("| part of one paper epoch | reference | share | current | share | current / reference |")
        print("|---|---|---|---|---|---|")
        for name in sorted(med["reference"], key=lambda n: -med["reference"][n]):
            ref, cur = med["reference"][name], med["current"][name]
            print(f"| {name} | {ref / 60:.2f} | {100 * ref / totals['reference']:.0f} % | {cur / 60:.2f} | "
                  f"{100 * cur / totals['current']:.0f} % | {cur / ref:.2f} |")
        print(f"| **one paper epoch, one core** | **{totals['reference'] / 60:.2f}** | | "
              f"**{totals['current'] / 60:.2f}** | | **{totals['current'] / totals['reference']:.2f}** |")
        grad = {path: med[path][GRAD] / 2000 for path in PATHS}
        flops = FLOPS[condition]
        print(f"\ngradient step: {flops / 1e9:.1f} GFLOP; reference {grad['reference']:.3f} CPU-s "
              f"({flops / grad['reference'] / 1e9:.0f} GFLOP/s), current {grad['current']:.3f} CPU-s "
              f"({flops / grad['current'] / 1e9:.0f} GFLOP/s)\n")
        summary.append((condition, totals))
    print("| condition | reference CPU-min per paper epoch | current | current / reference |")
    print("|---|---|---|---|")
    for condition, totals in summary:
        print(f"| {condition} | {totals['reference'] / 60:.2f} | {totals['current'] / 60:.2f} | "
              f"{totals['current'] / totals['reference']:.2f} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="BlockRotateXYZ", choices=TASKS)
    parser.add_argument("--condition", default="E2")
    parser.add_argument("--cycles", type=int, default=4, help="cycles timed (of the epoch's 50)")
    parser.add_argument("--test-rounds", type=int, default=1, help="test rounds timed (of 10)")
    parser.add_argument("--upstream-obs", action="store_true",
                        help="read joints with Gymnasium-Robotics' own robot_get_obs (before envs.FastRobotObs)")
    parser.add_argument("--compare", action="store_true",
                        help="profile the reference and the current code path, alternating, and compare")
    parser.add_argument("--conditions", nargs="+", default=["E2"],
                        help="with --compare: the conditions to profile (e.g. E1 E2 E6)")
    parser.add_argument("--repeats", type=int, default=3, help="with --compare: profiles per path and condition")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    if args.compare:
        print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch "
              f"{th.__version__}, 1 thread; {', '.join(args.conditions)} on {args.task}; {args.cycles} cycles and "
              f"{args.test_rounds} test round(s) per profile, CPU clock, scaled to one paper epoch; "
              f"reference and current code paths alternating; load average at start {os.getloadavg()[0]:.1f}",
              flush=True)
        compare(args.task, args.conditions, args.cycles, args.test_rounds, args.repeats)
        print(f"load average at end {os.getloadavg()[0]:.1f}")
        return
    if args.upstream_obs:
        from tactile_rl.families.tactile import envs

        envs.FastRobotObs.install = classmethod(lambda cls, env: None)  # type: ignore[method-assign,assignment]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch "
          f"{th.__version__}, 1 thread; {args.condition} on {args.task}; {args.cycles} cycles and "
          f"{args.test_rounds} test round(s) timed on the CPU clock, scaled to one paper epoch "
          f"(gradient batch {gradient_batch_size(TactileSettings())}); joint reader "
          f"{'upstream' if args.upstream_obs else 'envs.FastRobotObs'}; load average at start "
          f"{os.getloadavg()[0]:.1f}\n")
    parts = profile(args.task, args.condition, args.cycles, args.test_rounds)
    total = sum(parts.values())
    print("| part of one paper epoch | CPU min | share |")
    print("|---|---|---|")
    for name, seconds in sorted(parts.items(), key=lambda kv: -kv[1]):
        print(f"| {name} | {seconds / 60:.2f} | {100 * seconds / total:.0f} % |")
    print(f"| **one paper epoch, one core** | **{total / 60:.1f}** | |")
    print(f"\nbaselines: {BASELINES_EPOCH_CORE_MIN:.0f} core-minutes per epoch (3 min on 19 cores); "
          f"ours {total / 60:.1f} core-minutes: {BASELINES_EPOCH_CORE_MIN / (total / 60):.1f}× less CPU per epoch")
    grad_s = parts["gradient steps (40 per cycle) and target updates"] / 2000
    flops = FLOPS[args.condition]
    print(f"gradient step: {flops / 1e9:.1f} GFLOP (torch FlopCounterMode) in {grad_s:.3f} CPU-s = "
          f"{flops / grad_s / 1e9:.0f} GFLOP/s; a bare 4864 × 256 × 256 float32 matmul on this core: "
          f"{matmul_gflops():.0f} GFLOP/s")
    print(f"load average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
