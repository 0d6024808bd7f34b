"""E11 Q-difference probe: exact values on a critic we can compute by hand, and on the agent."""

from __future__ import annotations

import numpy as np
import pytest

from tactile_rl.families.tactile.probes import QDifference, q_difference, touch_index


def linear_critic(weights: np.ndarray):
    """Q(s, a) = w · observation + sum(a): ΔQ of zeroing sensor i is |w_i · s_i|."""

    def critic(obs: dict[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
        return obs["observation"] @ weights + actions.sum(axis=1)

    return critic


def test_touch_index_is_the_tail():
    assert touch_index(153).tolist() == list(range(61, 153))
    assert touch_index(10, 3).tolist() == [7, 8, 9]
    with pytest.raises(ValueError, match="cannot take"):
        touch_index(5, 6)


def test_q_difference_of_a_linear_critic():
    rng = np.random.default_rng(0)
    n, dim = 50, 8
    obs = rng.normal(size=(n, dim))
    obs[:, 5:] = np.where(rng.random((n, 3)) < 0.4, rng.random((n, 3)), 0.0)  # sparse touch
    obs[:, 7] = 0.0  # a sensor never active
    weights = rng.normal(size=dim)
    actions = rng.uniform(-1, 1, size=(n, 2))
    result = q_difference(linear_critic(weights), {"observation": obs, "desired_goal": obs[:, :2]},
                          actions, touch_index(dim, 3), chunk=7)
    touch = obs[:, 5:]
    assert result.states == n
    np.testing.assert_array_equal(result.active_steps, (touch != 0).sum(axis=0))
    expected = np.abs(weights[5:] * touch).sum(axis=0)
    np.testing.assert_allclose(result.total_abs_dq, expected, rtol=1e-12)
    mean = result.mean_abs_dq
    assert np.isnan(mean[2]) and result.active_steps[2] == 0
    np.testing.assert_allclose(mean[:2], expected[:2] / result.active_steps[:2])


def test_only_the_probed_sensor_changes() -> None:
    seen: list[np.ndarray] = []

    def critic(obs: dict[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
        seen.append(obs["observation"].copy())
        return np.zeros(len(actions))

    obs = np.array([[3.0, 1.0, 2.0]])
    q_difference(critic, {"observation": obs}, np.zeros((1, 1)), np.array([1, 2]))
    assert [s.tolist() for s in seen] == [[[3.0, 1.0, 2.0]], [[3.0, 0.0, 2.0], [3.0, 1.0, 0.0]]]
    assert obs.tolist() == [[3.0, 1.0, 2.0]]  # the caller's states are untouched


def test_pooling_probes():
    a = QDifference(10, np.array([1, 0]), np.array([0.5, 0.0]))
    b = QDifference(5, np.array([3, 0]), np.array([1.5, 0.0]))
    pooled = a + b
    assert pooled.states == 15 and pooled.active_steps.tolist() == [4, 0]
    assert pooled.mean_abs_dq[0] == pytest.approx(0.5) and np.isnan(pooled.mean_abs_dq[1])


def test_probe_of_an_agent_on_the_touch_hand():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.tactile.agent import make_agent
    from tactile_rl.families.tactile.envs import make_env
    from tactile_rl.families.tactile.probes import policy_episodes, probe_agent
    from tactile_rl.families.tactile.settings import TactileSettings

    T = 5
    settings = TactileSettings(workers=1, rollouts_per_worker=1, max_episode_steps=T, hidden=16,
                               buffer_size=1000, batch_size=8)
    env = DummyVecEnv([lambda: make_env("Egg", "E2", max_episode_steps=T)] * 2)
    model = make_agent(env, settings, seed=0)
    env.seed(1)
    obs, actions = policy_episodes(model, env, episodes=3, max_episode_steps=T)
    assert obs["observation"].shape == (3 * T, 153) and actions.shape == (3 * T, 20)
    env.seed(1)
    result = probe_agent(model, env, episodes=3, max_episode_steps=T)
    assert result.states == 3 * T and result.active_steps.shape == (92,)
    # Same episodes (same seed): the probe's count is the touch values that are non-zero.
    np.testing.assert_array_equal(result.active_steps, (obs["observation"][:, 61:] != 0).sum(axis=0))
    assert result.active_steps.sum() > 0  # the hand holds the egg from the first step
    # One (state, sensor) pair recomputed through the agent's critic.
    row, sensor = map(int, np.argwhere(obs["observation"][:, 61:] != 0)[0])
    one = {k: v[row:row + 1].copy() for k, v in obs.items()}
    q0 = model.q_value(one, actions[row:row + 1])[0]
    one["observation"][0, 61 + sensor] = 0.0
    q1 = model.q_value(one, actions[row:row + 1])[0]
    single = q_difference(model.q_value, {k: v[row:row + 1] for k, v in obs.items()},
                          actions[row:row + 1], touch_index(153))
    assert single.total_abs_dq[sensor] == pytest.approx(abs(q0 - q1), rel=1e-6)


def test_q_difference_frame_lays_out_table_8():
    from tactile_rl.families.tactile.activations import activation_frame, apply_nan_rule
    from tactile_rl.families.tactile.probes import q_difference_frame

    egg_steps = np.zeros(92, np.int64)
    egg_steps[[0, 1]] = [40, 2]
    pen_steps = np.zeros(92, np.int64)
    pen_steps[0] = 10
    egg = QDifference(500, egg_steps, np.where(egg_steps > 0, egg_steps * 0.5, 0.0))
    pen = QDifference(500, pen_steps, np.where(pen_steps > 0, pen_steps * 2.0, 0.0))
    frame = q_difference_frame({"Egg": egg, "PenRotate": pen})
    counts = activation_frame({"Egg": egg_steps, "PenRotate": pen_steps})
    assert list(frame.columns) == ["all", "Egg", "PenRotate"] and frame.index.equals(counts.index)
    first = frame.iloc[0]
    assert first["Egg"] == 0.5 and first["PenRotate"] == 2.0
    assert first["all"] == pytest.approx((40 * 0.5 + 10 * 2.0) / 50)
    assert np.isnan(frame.iloc[2]["all"])
    # 100 episodes per task: Egg's sensor 0 (40 ≥ 25) stays, sensor 1 (2 < 25) is blanked.
    blanked = apply_nan_rule(frame, counts, 100)
    assert blanked.iloc[0]["Egg"] == 0.5 and np.isnan(blanked.iloc[1]["Egg"])


def test_policy_episodes_follow_the_vec_env_episode_after_episode():
    """No goal is skipped between rounds: round 2 starts where the VecEnv auto-reset."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.tactile.agent import make_agent
    from tactile_rl.families.tactile.envs import make_env
    from tactile_rl.families.tactile.probes import policy_episodes
    from tactile_rl.families.tactile.settings import TactileSettings

    T = 3
    settings = TactileSettings(workers=1, rollouts_per_worker=1, max_episode_steps=T, hidden=16,
                               buffer_size=1000, batch_size=8)
    env = DummyVecEnv([lambda: make_env("Egg", "E2", max_episode_steps=T)])
    model = make_agent(env, settings, seed=0)
    env.seed(3)
    obs, _ = policy_episodes(model, env, episodes=2, max_episode_steps=T)
    # The same env, stepped by hand with the same policy: the goal after the first
    # episode's last step is the second episode's goal.
    env.seed(3)
    o = env.reset()
    for _ in range(T):
        o, _, _, _ = env.step(model.policy.unscale_action(model.policy_action(o)))
    np.testing.assert_array_equal(obs["desired_goal"][T], o["desired_goal"][0])
    assert not np.array_equal(obs["desired_goal"][0], obs["desired_goal"][T])
