"""Evaluation trials and the straight-line baseline on the real testbed."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from tactile_rl.families.contour.testbed import ACTIONS_DEG, CONTOURS, ContourFollowingEnv
from tactile_rl.families.contour.trials import (
    StraightLine,
    TrialResult,
    baseline_cases,
    policy_chooser,
    run_trial,
    run_trials,
    summarize,
)

STRAIGHT = ACTIONS_DEG.index(180)


def test_baseline_cases_are_the_papers_18() -> None:
    cases = baseline_cases(2)
    assert len(cases) == 18
    counts = Counter(cases)
    assert set(counts.values()) == {2}
    assert {t for t, _ in counts} == {5.0, 0.0, -5.0} == {z for _, z in counts}


def test_summarize_hand_computed() -> None:
    results = [
        TrialResult(closed=True, lost=False, actions=20, progress_mm=150.0, center_fraction=0.5),
        TrialResult(closed=False, lost=True, actions=3, progress_mm=20.0, center_fraction=0.0),
        TrialResult(closed=False, lost=True, actions=5, progress_mm=30.0, center_fraction=0.2),
    ]
    s = summarize(results)
    assert s["trials"] == 3 and s["closures"] == 1
    assert s["closure_rate"] == pytest.approx(1 / 3)
    assert s["actions_before_loss"] == pytest.approx(4.0)
    assert s["actions"] == pytest.approx(28 / 3)
    assert s["progress_mm"] == pytest.approx(200 / 3)
    assert np.isnan(summarize(results[:1])["actions_before_loss"])


def test_a_trial_ends_by_closure_or_loss() -> None:
    env = ContourFollowingEnv("industrial_bag")
    length_mm = CONTOURS["industrial_bag"].length_mm
    for seed in range(5):
        r = run_trial(env, lambda _obs: STRAIGHT, seed=seed, max_actions=200)
        assert r.closed != r.lost
        assert 1 <= r.actions <= 200
        if r.closed:
            # 7.5 mm moves at 180°: closure needs at least length / 7.5 of them
            assert r.progress_mm >= length_mm
            assert r.actions >= int(length_mm / 7.5)


def test_the_action_cap_ends_a_trial_as_a_failure() -> None:
    env = ContourFollowingEnv("industrial_bag")
    r = run_trial(env, lambda _obs: STRAIGHT, seed=0, max_actions=1)
    assert r.actions == 1
    assert r.lost and not r.closed


def test_policy_chooser_uses_the_classifier_state() -> None:
    seen = []

    def classify(obs: np.ndarray) -> int:
        seen.append(obs.shape)
        return int(obs[0] > 0.5)

    choose = policy_chooser(np.array([1, 3, 4]), classify)
    assert choose(np.array([0.9, 0.0])) == 3
    assert choose(np.array([0.1, 0.0])) == 1
    assert seen == [(2,), (2,)]


def test_run_trials_is_reproducible_from_seeds() -> None:
    def make() -> ContourFollowingEnv:
        return ContourFollowingEnv("test_bag", day=84.0)

    a = run_trials(make, lambda _obs: STRAIGHT, n=3, seeds=[1, 2, 3], max_actions=60)
    b = run_trials(make, lambda _obs: STRAIGHT, n=3, seeds=[1, 2, 3], max_actions=60)
    assert a == b and len(a) == 3


def test_straight_line_moves_at_its_own_absolute_angle() -> None:
    # a trajectory rising 5° is a 175° move: it lifts the fingertip 7.5·sin 5° per move
    line = StraightLine(ContourFollowingEnv("industrial_bag", zipper_angle_deg=5.0), 5.0)
    _, info = line.reset(seed=3)
    _, _, _, _, info = line.step(0)  # the action asked for is ignored
    assert info["angle_deg"] == pytest.approx(175.0)
    # a move at one of the five angles through step_angle is the same move as through step
    a, b = ContourFollowingEnv("test_bag"), ContourFollowingEnv("test_bag")
    a.reset(seed=11)
    b.reset(seed=11)
    for index in (0, 1, 2, 3, 4):
        obs_a, r_a, t_a, _, info_a = a.step(index)
        obs_b, r_b, t_b, _, info_b = b.step_angle(float(ACTIONS_DEG[index]))
        np.testing.assert_array_equal(obs_a, obs_b)
        assert (r_a, t_a, info_a["offset_mm"]) == (r_b, t_b, info_b["offset_mm"])
        if t_a:
            break


def test_basis_names_what_the_testbed_was_tuned_on() -> None:
    from tactile_rl.families.contour.calibration import CALIBRATED, basis

    assert basis("trial/test_bag/closures") == "calibrated"
    assert basis("trial/baseline_industrial_bag/aligned_closures") == "calibrated"
    assert basis("classifier/learning_accuracy") == "calibrated"
    # the learning results were not tuned on, nor the like-with-like cells the paper lacks
    for key in ("quarter/1", "cumulative_reward", "policy/high", "count/low/225",
                "trial/industrial_bag/closures", "trial/baseline_test_bag/closures"):
        assert basis(key) == "emergent", key
    assert all(reason for reason in CALIBRATED.values())

