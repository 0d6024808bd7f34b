"""The DDPG + HER agent: the paper's settings, one cycle's arithmetic, and exact resume."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv
from torch import nn

from tactile_rl.families.base import MemoryRecorder
from tactile_rl.families.checkpoint import CheckpointError, read_checkpoint
from tactile_rl.families.tactile.agent import (
    GoalObsExtractor,
    gradient_batch_size,
    load_checkpoint,
    load_weights,
    make_agent,
    save_checkpoint,
    train,
)
from tactile_rl.families.tactile.settings import TactileSettings

T = 10
TINY = TactileSettings(epochs=3, workers=1, rollouts_per_worker=2, cycles=2, batches_per_cycle=3,
                       test_rollouts=1, max_episode_steps=T, batch_size=32, buffer_size=10_000,
                       hidden=16)


def fetch_reach(max_episode_steps: int = T) -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return gym.make("FetchReach-v4", max_episode_steps=max_episode_steps)


def tiny_agent(settings: TactileSettings = TINY, seed: int = 0):
    env = DummyVecEnv([fetch_reach] * (settings.workers * settings.rollouts_per_worker))
    return make_agent(env, settings, seed)


def collect_one_cycle(model) -> None:
    """One cycle of rollouts, no learning (what ``learn`` does before ``train``)."""
    _, callback = model._setup_learn(T * model.n_envs, reset_num_timesteps=False)
    model.collect_rollouts(model.env, callback, model.train_freq, model.replay_buffer, learning_starts=0)


def test_networks_are_the_papers():
    s = dataclasses.replace(TINY, hidden=256, layers=3)
    model = tiny_agent(s)
    linear = [m for m in model.actor.mu if isinstance(m, nn.Linear)]
    relus = [m for m in model.actor.mu if isinstance(m, nn.ReLU)]
    # FetchReach: observation 10 + desired goal 3 in, 4 actions out.
    assert [(m.in_features, m.out_features) for m in linear] == [(13, 256), (256, 256), (256, 256), (256, 4)]
    assert len(relus) == 3 and isinstance(model.actor.mu[-1], nn.Tanh)
    q_linear = [m for m in model.critic.q_networks[0] if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in q_linear] == [(17, 256), (256, 256), (256, 256), (256, 1)]
    assert len(model.critic.q_networks) == 1
    assert isinstance(model.actor.features_extractor, GoalObsExtractor)
    assert model.critic.features_extractor is model.actor.features_extractor
    assert all(float(m.bias.detach().abs().max()) == 0.0 for m in linear)
    assert [g["lr"] for g in model.actor.optimizer.param_groups] == [1e-3]
    assert [g["lr"] for g in model.critic.optimizer.param_groups] == [1e-3]
    assert model.tau == pytest.approx(0.05) and model.clip_return == pytest.approx(100.0)
    assert model.replay_buffer.obs.dtype == np.float32 and model.replay_buffer.replay == "per_worker"
    assert model.replay_buffer.future_p == 0.8


def test_gradient_batch_pools_the_workers():
    assert gradient_batch_size(TactileSettings()) == 19 * 256
    assert gradient_batch_size(TactileSettings(), pool_worker_batches=False) == 256


def test_exploration_noise_and_random_actions():
    model = tiny_agent()
    obs = model.env.reset()
    model._last_obs = obs
    policy = model.policy_action(obs)
    model.noise_eps, model.random_eps = 0.0, 0.0
    _, scaled = model._sample_action(0, n_envs=2)
    np.testing.assert_allclose(scaled, policy, atol=1e-6)
    model.noise_eps = 0.2
    draws = np.concatenate([model._sample_action(0, n_envs=2)[1] - policy for _ in range(300)])
    assert np.std(draws) == pytest.approx(0.2, rel=0.1)  # policy output ≈ 0: clipping is rare
    model.noise_eps, model.random_eps = 0.0, 1.0
    rand = np.concatenate([model._sample_action(0, n_envs=2)[1] for _ in range(300)])
    assert rand.min() < -0.9 and rand.max() > 0.9 and abs(rand.mean()) < 0.1
    model.random_eps = 0.3
    picks = np.array([np.any(model._sample_action(0, n_envs=2)[1] != policy.astype(np.float32), axis=1)
                      for _ in range(500)])
    assert picks.mean() == pytest.approx(0.3, abs=0.05)


def test_losses_clip_target_and_penalise_actions():
    model = tiny_agent()
    collect_one_cycle(model)
    data = model.replay_buffer.sample(64)
    # A target critic that predicts +1000 everywhere: the target is clipped to 0 at most.
    last = [m for m in model.critic_target.q_networks[0] if isinstance(m, nn.Linear)][-1]
    with th.no_grad():
        last.bias.fill_(1000.0)
    assert float(model.critic_target_values(data).max()) == 0.0
    with th.no_grad():
        last.bias.fill_(-1e6)
    assert float(model.critic_target_values(data).min()) == pytest.approx(-100.0)
    critic_loss, actor_loss = model.losses(data)
    with th.no_grad():
        pi = model.actor(data.observations)
        q_pi = model.critic(data.observations, pi)[0]
        q = model.critic(data.observations, data.actions)[0]
    assert actor_loss.item() == pytest.approx(float(-q_pi.mean() + 1.0 * pi.square().mean()), rel=1e-6)
    assert critic_loss.item() == pytest.approx(float((q - model.critic_target_values(data)).square().mean()), rel=1e-6)


def test_one_cycle_updates_normaliser_then_targets_once():
    model = tiny_agent()
    collect_one_cycle(model)
    ext = model.actor.features_extractor
    assert float(ext.obs_norm.count) == 1.0 and float(ext.obs_norm.std.min()) == 1.0
    target_before = [p.clone() for p in model.critic_target.parameters()]
    model.train(gradient_steps=3, batch_size=32)
    # Normaliser: one update with T × n_envs transitions (plus the initial count of 1).
    assert float(ext.obs_norm.count) == 1.0 + T * 2
    assert float(ext.goal_norm.count) == 1.0 + T * 2
    assert model.actor_target.features_extractor is not ext
    th.testing.assert_close(model.actor_target.features_extractor.obs_norm.mean, ext.obs_norm.mean)
    # Targets moved once by polyak 0.95 towards the trained critic.
    for before, main, target in zip(target_before, model.critic.parameters(), model.critic_target.parameters(), strict=True):
        th.testing.assert_close(target, 0.95 * before + 0.05 * main)
    assert model._n_updates == 3


def test_episode_length_must_match_settings():
    env = DummyVecEnv([lambda: fetch_reach(50)] * 2)  # the env runs 50 steps, settings say 10
    model = make_agent(env, TINY, 0)
    with pytest.raises(RuntimeError, match="max_episode_steps"):
        model.learn(T * 2, reset_num_timesteps=False)


def test_learning_leaves_no_sb3_log_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    model = tiny_agent()
    model.learn(T * 2, reset_num_timesteps=False)
    model.learn(T * 2, reset_num_timesteps=False)
    assert model.num_timesteps == 2 * T * 2 and list(tmp_path.glob("SB3-*")) == []


def _metrics(rec: MemoryRecorder):
    frame = rec.frame()
    frame = frame[~frame["key"].str.startswith("time/")]
    return frame.sort_values(["step", "key"])[["step", "key", "value"]].reset_index(drop=True)


def test_resume_after_an_epoch_is_bit_identical(tmp_path: Path):
    whole = MemoryRecorder()
    full = train(fetch_reach, TINY, 3, whole, tmp_path / "whole")
    first, second = MemoryRecorder(), MemoryRecorder()
    train(fetch_reach, TINY, 3, first, tmp_path / "split", stop_after_epochs=2)
    checkpoint = first.artifacts[-1][1]
    assert first.artifacts[-1][0] == "checkpoint" and checkpoint.is_file() and checkpoint.suffix == ".ckpt"
    assert "replay/obs" in read_checkpoint(checkpoint).arrays  # the replay buffer, as plain arrays
    resumed = train(fetch_reach, TINY, 3, second, tmp_path / "split", resume_from=checkpoint)
    split = MemoryRecorder()
    split.rows = first.rows + second.rows
    assert sorted(_metrics(second)["step"].unique()) == [2]
    assert _metrics(split).equals(_metrics(whole))
    for (name, a), (_, b) in zip(full.policy.state_dict().items(), resumed.policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name
    for a, b in zip(full.actor.optimizer.state_dict()["state"].values(),
                    resumed.actor.optimizer.state_dict()["state"].values(), strict=True):
        assert th.equal(a["exp_avg"], b["exp_avg"])
    assert np.array_equal(full.replay_buffer.obs,
                          resumed.replay_buffer.obs)
    assert whole.frame().query("key == 'train/timesteps'")["value"].tolist() == [40.0, 80.0, 120.0]
    # The last checkpoint's weights alone, into an agent with a small buffer (E11's use).
    probe = tiny_agent(dataclasses.replace(TINY, buffer_size=100))
    last = second.artifacts[-1][1]  # each epoch's checkpoint is a new file (the runner prunes)
    assert last != checkpoint and last.name == "checkpoint-00000003.ckpt"
    assert load_weights(probe, last)["epochs_done"] == 3
    obs = probe.env.reset()
    assert isinstance(obs, dict)
    np.testing.assert_array_equal(probe.q_value(obs, probe.policy_action(obs)),
                                  resumed.q_value(obs, resumed.policy_action(obs)))


def test_load_checkpoint_rejects_a_plain_folder(tmp_path: Path):
    with pytest.raises(CheckpointError, match="is a folder, not a checkpoint file"):
        load_checkpoint(tiny_agent(), tmp_path)


def test_a_checkpoint_restores_an_agent_from_one_file(tmp_path: Path):
    model = tiny_agent()
    collect_one_cycle(model)
    path = save_checkpoint(model, tmp_path / "checkpoint-00000004.ckpt", 4, {"note": "x"})
    assert path.is_file() and not list(tmp_path.glob("*.tmp"))
    other = tiny_agent(seed=1)
    state = load_checkpoint(other, path)
    assert state["epochs_done"] == 4 and state["extra"] == {"note": "x"}
    assert np.array_equal(other.replay_buffer.obs, model.replay_buffer.obs)
    assert other.explore_rng.random() == model.explore_rng.random()
    with pytest.raises(CheckpointError, match="replay buffer has rows"):
        load_checkpoint(tiny_agent(dataclasses.replace(TINY, buffer_size=10 * T)), path)
    assert other.num_timesteps == model.num_timesteps == 2 * T
    for a, b in zip(model.policy.state_dict().values(), other.policy.state_dict().values(), strict=True):
        assert th.equal(a, b)


def test_subprocess_envs_give_the_same_run(tmp_path: Path):
    import functools

    settings = dataclasses.replace(TINY, epochs=1)
    # Subprocesses cannot import this test module: build the env from importable names.
    env_fn = functools.partial(gym.make, "gymnasium_robotics:FetchReach-v4", max_episode_steps=T)
    runs = {}
    for kind in ("dummy", "subproc"):
        rec = MemoryRecorder()
        train(env_fn, dataclasses.replace(settings, vec_env=kind), 5, rec, tmp_path / kind)
        runs[kind] = _metrics(rec)
    assert runs["dummy"].equals(runs["subproc"])


def test_train_takes_vec_env_and_pooling_from_the_settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    import functools

    from tactile_rl.families.tactile import agent

    kinds, batches = [], []
    real_vec_env, real_make_agent = agent._vec_env, agent.make_agent

    def spy_vec_env(env_fn, n, kind):  # noqa: ANN001, ANN202
        kinds.append(kind)
        return real_vec_env(env_fn, n, kind)

    def spy_make_agent(env, settings, seed, **kwargs):  # noqa: ANN001, ANN202
        model = real_make_agent(env, settings, seed, **kwargs)
        batches.append(model.batch_size)
        return model

    monkeypatch.setattr(agent, "_vec_env", spy_vec_env)
    monkeypatch.setattr(agent, "make_agent", spy_make_agent)
    env_fn = functools.partial(gym.make, "gymnasium_robotics:FetchReach-v4", max_episode_steps=T)
    settings = dataclasses.replace(TINY, epochs=1, workers=2, rollouts_per_worker=1,
                                   vec_env="subproc", pool_worker_batches=False)
    train(env_fn, settings, 0, MemoryRecorder(), tmp_path)
    assert kinds == ["subproc", "subproc"] and batches == [settings.batch_size]
