"""Evaluation trials of a learned policy, tactile feedback only (paper §3.4, §4.3.1, §4.4).

A trial is one grasp (``env.reset``: the grasp and the first 180° move) followed by
actions until closure (the end of the zipper reached), loss of grasp, or a cap on the
number of actions (counted as a failure). With a learned policy every state comes from
the classifier, never from the ground-truth label: the paper tested "without computer
vision, and with tactile and proprioceptive feedback only".

The naive straight-line baseline (§4.3.1) moves the fingertip along a straight line at a
planned angle θ_f (5°, 0°, −5° to the horizontal), without feedback, on a zipper placed at
its own angle θ_z (5°, 0°, −5°). Both angles are absolute: the zipper is placed at θ_z in
the bag frame (``zipper_angle_deg``) and every move is a 7.5 mm step at 180° − θ_f
(``ContourFollowingEnv.step_angle``, outside the five-move action space), so a rising
trajectory also lifts the fingertip 7.5 sin θ_f mm per move, with the drag, force and
slip that a perpendicular component brings.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

ZIPPER_ANGLES_DEG = (5.0, 0.0, -5.0)
"""§4.3.1: zipper orientations of the baseline, relative to the horizontal."""
TRAJECTORY_ANGLES_DEG = (5.0, 0.0, -5.0)
"""§4.3.1: planned fingertip trajectories of the baseline, relative to the horizontal."""

Classify = Callable[[np.ndarray], int]
"""Maps the classifier's 19-vector observation to a state index (high, center, low)."""


@dataclass(frozen=True)
class TrialResult:
    """How one trial ended."""

    closed: bool
    """The end of the zipper was reached."""
    lost: bool
    """The contour left the pad (or the action cap was hit)."""
    actions: int
    """Actions taken after the grasp and the first 180° move."""
    progress_mm: float
    """Distance travelled along the contour when the trial ended."""
    center_fraction: float
    """Fraction of the trial's actions that ended with the contour in the center state
    (ground truth) — what the reward measured during learning."""


class TrialEnv(Protocol):
    """What a trial needs of the testbed: ``ContourFollowingEnv``'s reset and step."""

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]: ...

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]: ...


def run_trial(
    env: TrialEnv,
    choose: Callable[[np.ndarray], int],
    *,
    seed: int | None,
    max_actions: int,
) -> TrialResult:
    """One trial on ``env``: ``choose(obs)`` gives the action index after every observation."""
    obs, info = env.reset(seed=seed)
    closed = lost = False
    actions = 0
    centered = 0
    progress = float(info.get("progress_mm", 0.0))
    while actions < max_actions:
        obs, reward, terminated, truncated, info = env.step(choose(obs))
        actions += 1
        centered += int(reward > 0)
        progress = float(info["progress_mm"])
        closed = bool(info["closed"])
        lost = bool(info["lost"])
        if terminated or truncated:
            break
    if not closed and not lost:  # hit the cap (or the env truncated): a failed trial
        lost = True
    return TrialResult(
        closed=closed,
        lost=lost,
        actions=actions,
        progress_mm=progress,
        center_fraction=centered / max(actions, 1),
    )


class StraightLine:
    """The baseline's fingertip: every step is a 7.5 mm move at 180° − ``trajectory_deg``
    on ``env`` (a :class:`ContourFollowingEnv`), whatever action is asked for."""

    def __init__(self, env: Any, trajectory_deg: float) -> None:
        self.env = env
        self.angle_deg = 180.0 - float(trajectory_deg)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        return self.env.reset(seed=seed, options=options)

    def step(self, action: int) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        return self.env.step_angle(self.angle_deg)


def policy_chooser(policy: np.ndarray, classify: Classify) -> Callable[[np.ndarray], int]:
    """Greedy action of the learned ``policy`` ([3] action index per state) in the
    classifier's state."""
    table = [int(a) for a in policy]
    return lambda obs: table[classify(obs)]


def run_trials(
    make_env: Callable[[], TrialEnv],
    choose: Callable[[np.ndarray], int],
    *,
    n: int,
    seeds: Iterable[int],
    max_actions: int,
) -> list[TrialResult]:
    """``n`` trials on one environment, the first reset with each seed of ``seeds``."""
    env = make_env()
    return [
        run_trial(env, choose, seed=s, max_actions=max_actions)
        for s, _ in zip(seeds, range(n), strict=False)
    ]


def summarize(results: list[TrialResult]) -> dict[str, float]:
    """``trials``, ``closures``, ``closure_rate``, ``actions_before_loss`` (mean actions of
    the trials that lost the contour; nan when none did), ``actions`` (mean) and
    ``progress_mm`` (mean)."""
    if not results:
        return {"trials": 0.0}
    lost = [r.actions for r in results if r.lost]
    closures = sum(r.closed for r in results)
    return {
        "trials": float(len(results)),
        "closures": float(closures),
        "closure_rate": closures / len(results),
        "actions_before_loss": float(np.mean(lost)) if lost else float("nan"),
        "actions": float(np.mean([r.actions for r in results])),
        "progress_mm": float(np.mean([r.progress_mm for r in results])),
        "center_fraction": float(np.mean([r.center_fraction for r in results])),
    }


def baseline_cases(repeats: int) -> list[tuple[float, float]]:
    """(trajectory°, zipper°) for every combination, ``repeats`` times each (§4.3.1: 2 → 18)."""
    return [
        (traj, zipper)
        for traj in TRAJECTORY_ANGLES_DEG
        for zipper in ZIPPER_ANGLES_DEG
        for _ in range(repeats)
    ]
