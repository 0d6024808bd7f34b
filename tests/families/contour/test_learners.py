"""Learners of the contour study against hand-computed cases (paper §2.3, Eq. 1–4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tactile_rl.families.contour.learners import (
    CLUPLearner,
    QLearner,
    control_function,
    make_learner,
)


def test_control_function_values() -> None:
    assert control_function(1) == 0.0
    # e^0.086 · ln e = e^0.086
    assert control_function(math.e) == pytest.approx(math.exp(0.086))
    # 100^0.086 · ln 100 = 1.48578… · 4.60517… = 6.8430…
    assert control_function(100) == pytest.approx(100**0.086 * math.log(100))
    assert control_function(100) == pytest.approx(6.8430, abs=1e-3)
    assert control_function(758) == pytest.approx(11.7276, abs=1e-3)
    arr = control_function(np.array([1, 100, 758]))
    assert isinstance(arr, np.ndarray)
    np.testing.assert_allclose(arr, [0.0, 6.8430, 11.7276], atol=1e-3)
    # increasing, with slowing growth (Fig. 2)
    d = np.diff(control_function(np.arange(2, 2000)))
    assert (d > 0).all() and d[-1] < d[0]


def test_control_function_z_zero_is_log() -> None:
    assert control_function(50, z=0.0) == pytest.approx(math.log(50))


def test_clup_first_arrivals_explore_every_arm_uniformly() -> None:
    # t = 1: D = 0 and every N = 0 ≤ 0 → all five arms under-explored, chosen uniformly.
    picks = []
    for seed in range(500):
        learner = CLUPLearner(np.random.default_rng(seed))
        picks.append(learner.select(0))
        assert learner.last_explored
    freq = np.bincount(picks, minlength=5) / len(picks)
    np.testing.assert_allclose(freq, 0.2, atol=0.05)


def test_clup_explores_only_arms_at_or_below_the_control_function() -> None:
    learner = CLUPLearner(np.random.default_rng(0))
    # state 1: arms 0–3 taken 20 times, arm 4 never; at t = 100, D ≈ 6.84
    learner.n[1] = [20, 20, 20, 20, 0]
    learner.mean[1] = [0.9, 0.8, 0.7, 0.6, 0.0]
    learner.t = 99
    assert list(learner.under_explored(1, 100)) == [4]
    assert learner.select(1) == 4 and learner.last_explored
    # N exactly at ⌊D⌋ = 6 is still ≤ D: under-explored
    learner.n[1, 4] = 6
    assert list(learner.under_explored(1, 101)) == [4]
    # N = 7 > D(102) ≈ 6.88: nothing under-explored → exploit the best mean
    learner.n[1, 4] = 7
    learner.t = 101
    assert learner.select(1) == 0
    assert not learner.last_explored


def test_clup_exploration_among_under_explored_arms_is_uniform() -> None:
    counts = np.zeros(5, dtype=int)
    for seed in range(600):
        learner = CLUPLearner(np.random.default_rng(seed))
        learner.n[2] = [50, 0, 50, 0, 0]
        learner.t = 99
        counts[learner.select(2)] += 1
    assert counts[0] == 0 and counts[2] == 0
    np.testing.assert_allclose(counts[[1, 3, 4]] / 600, 1 / 3, atol=0.06)


def test_clup_exploit_breaks_ties_at_random() -> None:
    picks = set()
    for seed in range(50):
        learner = CLUPLearner(np.random.default_rng(seed))
        learner.n[0] = 100
        learner.mean[0] = [0.2, 0.5, 0.5, 0.1, 0.0]
        learner.t = 10
        picks.add(learner.select(0))
    assert picks == {1, 2}


def test_clup_incremental_mean_eq4() -> None:
    learner = CLUPLearner(np.random.default_rng(0))
    for r in (1.0, 0.0, 1.0, 1.0):
        learner.update(2, 3, r, None)
    assert learner.mean[2, 3] == pytest.approx(0.75)
    assert learner.n[2, 3] == 4
    # Eq. 4 by hand from (0.75, 4) and r = 0: (0.75·4 + 0)/5 = 0.6
    learner.update(2, 3, 0.0, 1)
    assert learner.mean[2, 3] == pytest.approx(0.6)
    assert learner.arrivals().tolist() == [0, 0, 5]
    assert learner.counts()[2, 3] == 5
    assert learner.policy()[2] == 3


def test_clup_time_counts_every_arrival_across_states() -> None:
    learner = CLUPLearner(np.random.default_rng(0))
    for s in (0, 1, 2, 0):
        learner.select(s)
    assert learner.t == 4 and learner.explored == 4


def test_q_update_hand_worked_transition() -> None:
    q = QLearner(np.random.default_rng(0), alpha=0.25, gamma=1.0, epsilon=0.8)
    q.q[1] = [0.0, 0.4, 0.2, 0.0, 0.0]
    # Q(0,2) = 0 + 0.25·(1 + 1·max Q(1) − 0) = 0.25·1.4 = 0.35
    q.update(0, 2, 1.0, 1)
    assert q.q[0, 2] == pytest.approx(0.35)
    # again: 0.35 + 0.25·(0 + 0.4 − 0.35) = 0.3625
    q.update(0, 2, 0.0, 1)
    assert q.q[0, 2] == pytest.approx(0.3625)
    # terminal transition (trial ended): no bootstrap: 0.3625 + 0.25·(1 − 0.3625)
    q.update(0, 2, 1.0, None)
    assert q.q[0, 2] == pytest.approx(0.3625 + 0.25 * (1 - 0.3625))
    assert q.counts()[0, 2] == 3 and q.arrivals().tolist() == [3, 0, 0]
    assert q.policy()[0] == 2


def test_q_discount_applies() -> None:
    q = QLearner(np.random.default_rng(0), alpha=0.5, gamma=0.5)
    q.q[2, 4] = 1.0
    q.update(1, 0, 0.0, 2)
    assert q.q[1, 0] == pytest.approx(0.5 * 0.5 * 1.0)


def test_q_epsilon_greedy_rate() -> None:
    q = QLearner(np.random.default_rng(1), epsilon=0.8)
    q.q[0] = [0, 0, 1, 0, 0]
    picks = np.array([q.select(0) for _ in range(5000)])
    # greedy with 0.2, plus 0.8/5 of the random draws
    assert (picks == 2).mean() == pytest.approx(0.2 + 0.8 / 5, abs=0.03)
    greedy = QLearner(np.random.default_rng(1), epsilon=0.0)
    greedy.q[0] = [0, 0, 1, 0, 0]
    assert all(greedy.select(0) == 2 for _ in range(100))


def test_q_epsilon_decay_option() -> None:
    q = QLearner(np.random.default_rng(0), epsilon=0.8, epsilon_decay=0.01)
    assert q.epsilon == pytest.approx(0.8)
    for _ in range(100):
        q.update(0, 0, 0.0, 0)
    assert q.epsilon == pytest.approx(0.8 * math.exp(-1.0))
    constant = QLearner(np.random.default_rng(0), epsilon=0.8)
    for _ in range(100):
        constant.update(0, 0, 0.0, 0)
    assert constant.epsilon == pytest.approx(0.8)


def test_q_epsilon_decays_toward_its_floor() -> None:
    q = QLearner(np.random.default_rng(0), epsilon=0.8, epsilon_decay=0.005, epsilon_min=0.1)
    for _ in range(379):
        q.update(0, 0, 0.0, None)
    assert q.epsilon == pytest.approx(0.1 + 0.7 * math.exp(-0.005 * 379))
    for _ in range(10_000):
        q.update(0, 0, 0.0, None)
    assert q.epsilon == pytest.approx(0.1, abs=1e-9)


def test_policy_breaks_ties_at_random_as_select_does() -> None:
    # all values equal: every arm is a best arm, so the policy must not always say 135°
    q_picks = {int(QLearner(np.random.default_rng(i)).policy()[0]) for i in range(40)}
    c_picks = {int(CLUPLearner(np.random.default_rng(i)).policy()[0]) for i in range(40)}
    assert q_picks == c_picks == set(range(5))
    q = QLearner(np.random.default_rng(0))
    q.q[1, 3] = 0.5
    assert q.policy()[1] == 3  # no tie: the best arm


def test_make_learner() -> None:
    rng = np.random.default_rng(0)
    assert isinstance(make_learner("q", rng), QLearner)
    assert isinstance(make_learner("clup", rng, z=0.1), CLUPLearner)
    with pytest.raises(ValueError, match="unknown learner"):
        make_learner("sarsa", rng)


def test_clup_learns_best_arm_of_a_known_bandit() -> None:
    # A synthetic 3-context bandit whose best arms are 1, 3, 4.
    rng = np.random.default_rng(3)
    p = np.full((3, 5), 0.2)
    p[0, 1] = p[1, 3] = p[2, 4] = 0.8
    learner = CLUPLearner(np.random.default_rng(4))
    for _ in range(1500):
        s = int(rng.integers(3))
        a = learner.select(s)
        learner.update(s, a, float(rng.random() < p[s, a]), None)
    assert learner.policy().tolist() == [1, 3, 4]
    # exploration stops being the rule once N > D(t) for every arm
    assert learner.explored < 1500 * 0.5


def test_clup_explored_replays_the_learners_own_decisions() -> None:
    from tactile_rl.families.contour.learners import clup_explored

    rng = np.random.default_rng(3)
    clup = CLUPLearner(np.random.default_rng(4))
    states, actions, flags = [], [], []
    for _ in range(600):
        s = int(rng.integers(3))
        a = clup.select(s)
        flags.append(clup.last_explored)
        clup.update(s, a, float(rng.random() < 0.2 * (a + 1)), None)
        states.append(s)
        actions.append(a)
    replay = clup_explored(np.array(states), np.array(actions))
    assert replay.tolist() == flags and replay.sum() == clup.explored
    assert 0 < replay[300:].sum() < 300  # exploits by then, and still explores now and then

