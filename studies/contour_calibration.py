"""What the contour testbed's calibration targets, measured on the calibration seeds only
(``tactile_rl.families.contour.calibration``: ``CALIBRATION_SEEDS``, ``CALIBRATED``).

    python studies/contour_calibration.py                 # truth states only
    python studies/contour_calibration.py --classifier    # + classifier states
    python studies/contour_calibration.py --speed         # env steps per second
    python studies/contour_calibration.py --reward-table  # E[reward | state, move]
    python studies/contour_calibration.py --high-state    # 135° vs 155° in high
    python studies/contour_calibration.py --baseline      # the straight line

Per contour, the paper's learned policy (high → 155°, center → 180°, low → 225° or 270°)
acting on the ground-truth label and, with ``--classifier``, on a classifier trained at
the paper's settings (calibration seed ``CALIBRATION_SEEDS[0]``, day-0 data) while the
sensor is at day 84: closure rate, mean actions per trial, center fraction (the learning
reward rate), classifier accuracy on the visited states. Then a uniformly random policy,
and the straight-line baseline (paper §4.3.1: trajectories and zippers at 5°, 0°, −5°).
``studies/contour_proximal_sweep.py`` imports :func:`reward_table` and :func:`policy_stats`.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tactile_rl.families.contour.calibration import CALIBRATION_SEEDS
from tactile_rl.families.contour.contours import CONTOURS
from tactile_rl.families.contour.testbed import (
    ACTIONS_DEG,
    STATE_NAMES,
    ContourFollowingEnv,
    sample_dataset,
)
from tactile_rl.families.contour.trials import StraightLine, baseline_cases, run_trial

Classify = Callable[[np.ndarray], int]


def calibration_seed(i: int, purpose: int = 3) -> int:
    """The ``i``-th environment seed of the calibration: drawn from the calibration seeds in
    turn, never from a reported seed's streams."""
    base = CALIBRATION_SEEDS[i % len(CALIBRATION_SEEDS)]
    return int(np.random.SeedSequence([base, purpose, i]).generate_state(1)[0])


def policy_stats(
    contour: str,
    table: tuple[int, int, int] | None,
    *,
    trials: int,
    day: float = 84.0,
    zipper_angle_deg: float = 0.0,
    classify: Classify | None = None,
    cap: int = 100,
    purpose: int = 3,
) -> dict[str, float]:
    """Run ``trials`` trials of a state → action ``table`` (None: uniformly random) acting on
    ``classify(obs)`` or, when None, on the ground-truth label; trial i is seeded by
    ``calibration_seed(i, purpose)``."""
    env = ContourFollowingEnv(contour, day=day, zipper_angle_deg=zipper_angle_deg)
    rng = np.random.default_rng(calibration_seed(0, purpose + 100))
    closed = actions = steps = correct = 0
    rewards = 0.0
    for i in range(trials):
        obs, info = env.reset(seed=calibration_seed(i, purpose))
        for _ in range(cap):
            state = classify(obs) if classify is not None else info["label"]
            correct += int(state == info["label"])
            action = int(rng.integers(5)) if table is None else table[state]
            obs, reward, terminated, _, info = env.step(action)
            rewards += reward
            steps += 1
            if terminated:
                break
        closed += int(info["closed"])
        actions += info["actions"]
    return {
        "closure_rate": closed / trials,
        "actions": actions / trials,
        "center_fraction": rewards / max(steps, 1),
        "state_accuracy": correct / max(steps, 1),
    }


def reward_table(
    contour: str = "industrial_bag", steps: int = 20_000, day: float = 84.0
) -> tuple[np.ndarray, np.ndarray]:
    """Mean immediate reward ([3, 5]) and counts per (ground-truth state, move) under
    uniformly random moves: the expected-reward structure a bandit estimates (Fig. 7),
    on the states random exploration visits (calibration seeds only)."""
    env = ContourFollowingEnv(contour, day=day)
    rng = np.random.default_rng(calibration_seed(0, 4))
    total = np.zeros((3, 5))
    count = np.zeros((3, 5))
    _, info = env.reset(seed=calibration_seed(0, 5))
    for _ in range(steps):
        label, action = info["label"], int(rng.integers(5))
        _, reward, terminated, _, info = env.step(action)
        total[label, action] += reward
        count[label, action] += 1
        if terminated:
            _, info = env.reset()
    return total / np.maximum(count, 1), count


def baseline_stats(contour: str, trials: int, day: float = 84.0) -> dict[tuple[float, float], float]:
    """Closure rate of the straight-line baseline (§4.3.1) per (trajectory°, zipper°), over
    ``trials`` trials each, as the study runs it (``trials.StraightLine``: absolute angles)."""
    rates: dict[tuple[float, float], float] = {}
    for k, (trajectory, zipper) in enumerate(baseline_cases(1)):
        env = StraightLine(
            ContourFollowingEnv(contour, day=day, zipper_angle_deg=zipper), trajectory
        )
        closed = sum(
            run_trial(env, lambda _obs: 0, seed=calibration_seed(i, 8 + k), max_actions=100).closed
            for i in range(trials)
        )
        rates[(trajectory, zipper)] = closed / trials
    return rates


def print_baseline(trials: int) -> None:
    """The baseline's closure rates on both bags and the expected closures in 18 trials."""
    for contour in ("industrial_bag", "test_bag"):
        rates = baseline_stats(contour, trials)
        print(f"straight line on {contour} ({trials} trials per cell): closure rate")
        zippers = sorted({z for _, z in rates}, reverse=True)
        print("trajectory \\ zipper " + "".join(f"{z:>8.0f}°" for z in zippers))
        for traj in sorted({t for t, _ in rates}, reverse=True):
            print(f"{traj:>18.0f}° " + "".join(f"{rates[(traj, z)]:9.2f}" for z in zippers))
        aligned = sum(rates[(t, t)] for t in zippers)
        print(
            f"  expected closures in the paper's 18 trials (2 per cell): {2 * sum(rates.values()):.1f}"
            f", of them aligned (trajectory = zipper): {2 * aligned:.1f}"
        )


HIGH_BINS_MM = (0.0, 1.0, 2.0, 3.0, 5.0, 7.0)
"""Edges of the offset bins of ``high_state_table`` (high: offset > 0; the pad ends at 7)."""


def high_state_table(
    contour: str = "industrial_bag", steps: int = 40_000, day: float = 84.0
) -> list[dict[str, float]]:
    """Why a bandit prefers 135° or 155° in "high": under uniformly random moves, per bin of
    the high offset (``HIGH_BINS_MM``), the share of high contexts in the bin and the mean
    immediate reward of 135° and of 155° there (ground-truth states, calibration seeds)."""
    env = ContourFollowingEnv(contour, day=day)
    rng = np.random.default_rng(calibration_seed(0, 6))
    edges = np.asarray(HIGH_BINS_MM)
    n_bins = len(edges) - 1
    seen = np.zeros(n_bins)
    total = np.zeros((n_bins, 2))
    count = np.zeros((n_bins, 2))
    _, info = env.reset(seed=calibration_seed(0, 7))
    for _ in range(steps):
        offset, action = float(info["offset_mm"]), int(rng.integers(5))
        b = int(np.searchsorted(edges, offset, side="left")) - 1
        _, reward, terminated, _, info = env.step(action)
        if 0 <= b < n_bins and offset > 0:
            seen[b] += 1
            if action in (0, 1):
                total[b, action] += reward
                count[b, action] += 1
        if terminated:
            _, info = env.reset()
    mean = total / np.maximum(count, 1)
    return [
        {
            "lo_mm": float(edges[b]),
            "hi_mm": float(edges[b + 1]),
            "share": float(seen[b] / max(seen.sum(), 1)),
            "reward_135": float(mean[b, 0]),
            "reward_155": float(mean[b, 1]),
            "moves_135": float(count[b, 0]),
            "moves_155": float(count[b, 1]),
        }
        for b in range(n_bins)
    ]


def speed(repeats: int = 5, steps: int = 3000) -> None:
    """Median over ``repeats`` of env steps/s (random moves, resets included) and of
    ``sample_dataset`` samples/s (8,000 samples)."""
    env_rates, data_rates = [], []
    for r in range(repeats):
        env = ContourFollowingEnv()
        rng = np.random.default_rng(r)
        env.reset(seed=r)
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, _, _ = env.step(int(rng.integers(5)))
            if terminated:
                env.reset()
        env_rates.append(steps / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        sample_dataset(8000, seed=r)
        data_rates.append(8000 / (time.perf_counter() - t0))
    print(
        f"env: {statistics.median(env_rates):.0f} steps/s (median of {repeats}, "
        f"{steps} random moves each, resets included)"
    )
    print(f"sample_dataset: {statistics.median(data_rates):.0f} samples/s (8,000 per repeat)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100, help="trials per row")
    parser.add_argument(
        "--classifier", action="store_true", help="also act on a paper-setting classifier"
    )
    parser.add_argument("--cache", type=Path, default=None, help="keep the trained classifier in this directory and reuse it next time")
    parser.add_argument("--speed", action="store_true", help="only measure steps per second")
    parser.add_argument(
        "--reward-table", action="store_true", help="only E[reward | state, move], random moves"
    )
    parser.add_argument(
        "--high-state",
        action="store_true",
        help="only 135° vs 155° in 'high', by how high the contour sits (random moves)",
    )
    parser.add_argument(
        "--baseline", action="store_true", help="only the straight-line baseline, both bags"
    )
    args = parser.parse_args()
    if args.baseline:
        print_baseline(args.trials)
        return
    if args.high_state:
        print("industrial bag, day 84, 40,000 random moves: high contexts by offset")
        print("offset (mm)   share   reward 135°   reward 155°   (moves 135° / 155°)")
        for row in high_state_table():
            print(
                f"({row['lo_mm']:.0f}, {row['hi_mm']:.0f}]    {row['share']:6.3f}   "
                f"{row['reward_135']:10.3f}   {row['reward_155']:10.3f}   "
                f"({row['moves_135']:.0f} / {row['moves_155']:.0f})"
            )
        return
    if args.speed:
        speed()
        return
    if args.reward_table:
        mean, count = reward_table()
        print(
            "industrial bag, day 84, 20,000 random moves (calibration seeds): mean reward (count)"
        )
        print("state   " + "".join(f"{a:>14d}°" for a in ACTIONS_DEG))
        for i, name in enumerate(STATE_NAMES):
            cells = "".join(f"{mean[i, a]:8.3f} ({int(count[i, a]):4d})" for a in range(5))
            print(f"{name:7s} {cells}")
        return

    classifiers: list[tuple[str, Classify | None]] = [("truth", None)]
    if args.classifier:
        from tactile_rl.families.contour.classifier import (
            ClassifierSettings,
            load_for,
            train_seed_classifier,
        )

        clf_seed, clf_settings = CALIBRATION_SEEDS[0], ClassifierSettings()
        saved = args.cache / f"classifier-seed{clf_seed}.ckpt" if args.cache else None
        if saved is not None and saved.exists():  # trained by an earlier call with this --cache
            clf = load_for(saved, clf_seed, clf_settings)
        else:
            clf = train_seed_classifier(clf_seed, clf_settings)
            if saved is not None:
                clf.save(saved, clf_seed)
        metrics = clf.metrics
        print(
            f"classifier seed {clf_seed}: train {metrics['train_accuracy']:.3f}, "
            f"val {metrics['val_accuracy']:.3f}, day-84 {metrics['drift_accuracy']:.3f}"
        )
        classifiers.append(("classifier", lambda obs: int(clf.predict(obs)[0])))

    print(f"{'contour':18s} {'states':10s} {'low→':5s} closed  actions  center  state-acc")
    for name in CONTOURS:
        for label, classify in classifiers:
            for low in (3, 4):
                s = policy_stats(name, (1, 2, low), trials=args.trials, classify=classify)
                print(
                    f"{name:18s} {label:10s} {'225' if low == 3 else '270':5s} "
                    f"{s['closure_rate']:6.2f} {s['actions']:8.1f} {s['center_fraction']:7.3f} "
                    f"{s['state_accuracy']:8.3f}"
                )
    s = policy_stats("industrial_bag", None, trials=args.trials)
    print(f"random policy, industrial bag: center fraction {s['center_fraction']:.3f}")
    print_baseline(args.trials)


if __name__ == "__main__":
    main()
