"""HER relabelling as baselines does it: probability, future goals, recomputed rewards."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from tactile_rl.families.tactile.her import EpisodeReplayBuffer, bytes_per_transition, capacity_rows

T, N_ENVS, EPISODES = 5, 2, 4
FAR = 99.0  # the stored desired goal, far from every achieved goal


def fetch_reach() -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return gym.make("FetchReach-v4")


def filled_buffer(future_p: float = 0.8, episodes: int = EPISODES, *, buffer_size: int = 200,
                  replay: str = "pooled", workers: int = 1) -> EpisodeReplayBuffer:
    """Episodes whose achieved goal at step t of episode k on env e is ``[t, k, e]``."""
    env = DummyVecEnv([fetch_reach] * N_ENVS)
    assert isinstance(env.observation_space, gym.spaces.Dict)
    buffer = EpisodeReplayBuffer(buffer_size, env.observation_space, env.action_space,
                                 device="cpu", n_envs=N_ENVS, episode_length=T, workers=workers,
                                 replay=replay, future_p=future_p, env=env)
    e = np.arange(N_ENVS, dtype=np.float64)

    def obs_at(step: int, k: int) -> dict[str, np.ndarray]:
        ag = np.stack([np.full(N_ENVS, step), np.full(N_ENVS, k), e], axis=1)
        observation = np.zeros((N_ENVS, 10))
        observation[:, :3] = ag
        return {"observation": observation, "achieved_goal": ag,
                "desired_goal": np.full((N_ENVS, 3), FAR)}

    for k in range(episodes):
        for t in range(T):
            action = np.stack([np.full(N_ENVS, t / 10), np.full(N_ENVS, k / 10), e / 10,
                               np.zeros(N_ENVS)], axis=1)
            done = np.full(N_ENVS, t == T - 1)
            infos = [{"TimeLimit.truncated": bool(t == T - 1)} for _ in range(N_ENVS)]
            buffer.add(obs_at(t, k), obs_at(t + 1, k), action, np.full(N_ENVS, -1.0), done, infos)
    return buffer


def draw(buffer: EpisodeReplayBuffer, n: int = 4000):
    batch, relabelled = buffer.sample_with_mask(n)
    obs = batch.observations["observation"].numpy()
    goal = batch.observations["desired_goal"].numpy()
    assert np.array_equal(relabelled, goal[:, 0] != FAR)
    return batch, obs, goal, relabelled


def test_storage_is_compact_float32_episodes():
    buffer = filled_buffer()
    assert all(a.dtype == np.float32 for a in (buffer.obs, buffer.ag, buffer.g, buffer.actions))
    # 200 transitions pooled over 2 envs of T = 5: 20 rows; each stores T + 1 states once.
    assert buffer.obs.shape == (20, N_ENVS, T + 1, 10) and buffer.actions.shape == (20, N_ENVS, T, 4)
    assert buffer.size() == EPISODES * N_ENVS * T
    assert buffer.nbytes == pytest.approx(buffer.capacity * bytes_per_transition(10, 3, 4, T))


def test_per_worker_capacity_is_buffer_size_per_worker():
    # The paper: 19 workers × 2 envs, 10⁶ transitions each, T = 100 → 5,000 rows (cycles).
    assert capacity_rows(1_000_000, "per_worker", 38, 19, 100) == 5_000
    assert capacity_rows(1_000_000, "pooled", 38, 19, 100) == 263
    # E2 on the hand: observation 153, goals 7, actions 20 → 754.4 B per transition.
    assert bytes_per_transition(153, 7, 20, 100) == pytest.approx(754.4)
    with pytest.raises(ValueError, match="at least 200"):
        capacity_rows(199, "per_worker", 38, 19, 100)
    with pytest.raises(ValueError, match="unknown replay"):
        capacity_rows(10**6, "mpi", 38, 19, 100)


def test_per_worker_batches_take_each_workers_share():
    np.random.seed(4)
    buffer = filled_buffer(workers=2, replay="per_worker", buffer_size=100)
    obs = buffer.sample(400).observations["observation"].numpy()
    # Env e is worker e here; sample i comes from worker i mod 2.
    np.testing.assert_array_equal(obs[:, 2], np.arange(400) % 2)


def test_old_rows_leave_first_and_checkpoints_keep_only_what_was_written():
    buffer = filled_buffer(episodes=6, buffer_size=40)  # 4 rows: episodes 2–5 remain
    assert buffer.filled == 4 and buffer.full
    np.random.seed(5)
    seen = set(buffer.sample(2000).observations["observation"].numpy()[:, 1])
    assert seen == {2.0, 3.0, 4.0, 5.0}
    partial = filled_buffer(episodes=2)  # 2 of 20 rows written
    meta, arrays = partial.to_arrays()
    assert sum(a.nbytes for a in arrays.values()) == partial.nbytes // 10
    clone = filled_buffer(episodes=0)
    clone.load_arrays(meta, arrays)
    np.testing.assert_array_equal(clone.obs, partial.obs)
    assert (clone.filled, clone.pos, clone.rows_written) == (2, 2, 2)
    with pytest.raises(ValueError, match="replay array obs"):
        clone.load_arrays(meta, {**arrays, "obs": arrays["obs"][:1]})


def test_relabel_probability_and_future_goals():
    np.random.seed(0)
    batch, obs, goal, relabelled = draw(filled_buffer(0.8))
    assert relabelled.mean() == pytest.approx(0.8, abs=0.02)
    t, k, e = obs[:, 0], obs[:, 1], obs[:, 2]
    # A relabelled goal is an achieved goal of the same episode, after step t: t' ∈ [t+1, T].
    assert np.array_equal(goal[relabelled, 1], k[relabelled])
    assert np.array_equal(goal[relabelled, 2], e[relabelled])
    assert (goal[relabelled, 0] >= t[relabelled] + 1).all() and (goal[relabelled, 0] <= T).all()
    # Uniform over the future: from t = 0 every t' ∈ {1, …, 5} is equally likely.
    first = goal[relabelled & (t == 0), 0]
    counts = np.bincount(first.astype(int), minlength=T + 1)[1:]
    assert counts.min() > 0.6 * counts.mean()
    # Each sample keeps its own action and next observation (rows are not shuffled apart).
    actions = batch.actions.numpy()
    np.testing.assert_allclose(actions[:, :3] * 10, obs[:, :3], atol=1e-5)
    np.testing.assert_array_equal(batch.next_observations["observation"].numpy()[:, 0], t + 1)
    np.testing.assert_array_equal(batch.next_observations["desired_goal"].numpy(), goal)


def test_rewards_are_recomputed_for_the_new_goal():
    np.random.seed(1)
    batch, obs, goal, relabelled = draw(filled_buffer(0.8))
    rewards = batch.rewards.numpy().ravel()
    # FetchReach: 0 within 5 cm of the goal, else −1; next achieved goal is [t+1, k, e].
    hit = relabelled & (goal[:, 0] == obs[:, 0] + 1)
    assert hit.any() and (rewards[hit] == 0.0).all()
    assert (rewards[~hit] == -1.0).all()
    # Time-limit ends are not terminal: HER bootstraps through them like baselines.
    assert (batch.dones.numpy() == 0).all()


@pytest.mark.parametrize(("future_p", "share"), [(0.0, 0.0), (1.0, 1.0)])
def test_relabel_extremes(future_p: float, share: float):
    np.random.seed(2)
    _, _, _, relabelled = draw(filled_buffer(future_p), 500)
    assert relabelled.mean() == share


def test_sample_recent_draws_only_those_rows():
    np.random.seed(3)
    buffer = filled_buffer()
    batch = buffer.sample_recent(1, 300)  # the last episode of every env
    assert (batch.observations["observation"].numpy()[:, 1] == 3).all()
    assert set(batch.observations["observation"].numpy()[:, 2]) == {0.0, 1.0}


def test_bad_input():
    with pytest.raises(ValueError, match="probability"):
        filled_buffer(future_p=1.5)
    with pytest.raises(RuntimeError, match="complete episode"):
        filled_buffer(episodes=0).sample(4)
    buffer = filled_buffer(episodes=0)
    obs = {"observation": np.zeros((N_ENVS, 10)), "achieved_goal": np.zeros((N_ENVS, 3)),
           "desired_goal": np.zeros((N_ENVS, 3))}
    with pytest.raises(RuntimeError, match="time limit"):
        buffer.add(obs, obs, np.zeros((N_ENVS, 4)), np.zeros(N_ENVS), np.array([True, False]), [{}, {}])
