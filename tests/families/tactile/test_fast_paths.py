"""Issue 15 part 2: the faster gradient step and env step compute the old numbers bit for bit.

The reference path is the code before the change, kept importable for this comparison and
for ``benchmarks/tactile_epoch_profile.py --compare``: ``PaperDDPG.reference_losses`` (SB3's
own actor and critic calls), the out-of-place normaliser, and the envs without
``SensorsOnLastSubstep`` (``test_envs.py`` compares those step by step). Runs are compared
side by side, and against values the old code printed for the same tiny runs.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from tactile_rl.families.base import MemoryRecorder
from tactile_rl.families.tactile.agent import PaperDDPG, make_agent, train
from tactile_rl.families.tactile.normalizer import RunningNormalizer
from tactile_rl.families.tactile.settings import TactileSettings

T = 10
TINY = TactileSettings(epochs=2, workers=1, rollouts_per_worker=2, cycles=2, batches_per_cycle=3,
                       test_rollouts=1, max_episode_steps=T, batch_size=32, buffer_size=10_000, hidden=16)

OLD_CODE_METRICS = {
    # Printed by the code before the change (git 4ee970e) for the runs of
    # test_a_tiny_run_gives_the_old_codes_numbers, on the machine that wrote this test.
    "fetch": {(0, "test/mean_q"): -0.1811922937631607, (0, "train/actor_loss"): 0.10191790635387102,
              (0, "train/critic_loss"): 0.2979468579093615, (1, "test/mean_q"): -0.1895529329776764,
              (1, "train/actor_loss"): 0.17257839441299438, (1, "train/critic_loss"): 0.2939978539943695},
    "hand": {(0, "test/mean_q"): -0.519060492515564, (0, "train/actor_loss"): 0.6307526131470997,
             (0, "train/critic_loss"): 0.43031083047389984, (1, "test/mean_q"): -0.4177784323692322,
             (1, "train/actor_loss"): 0.7236573199431102, (1, "train/critic_loss"): 0.38687601685523987},
}


def fetch_reach() -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return gym.make("FetchReach-v4", max_episode_steps=T)


def hand() -> gym.Env:
    from tactile_rl.families.tactile.envs import make_env

    return make_env("BlockRotateXYZ", "E2", max_episode_steps=T)


def _reference_normalise(self: RunningNormalizer, x: th.Tensor) -> th.Tensor:
    x = th.clamp(x, -self.clip_obs, self.clip_obs)
    return th.clamp((x - self.mean) / self.std, -self.clip_norm, self.clip_norm)


@pytest.fixture
def reference_path(monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201
    """Within: every agent trains through the reference losses and normaliser."""

    def use() -> None:
        monkeypatch.setattr(PaperDDPG, "losses", PaperDDPG.reference_losses)
        monkeypatch.setattr(RunningNormalizer, "forward", _reference_normalise)

    return use


def _metrics(rec: MemoryRecorder):  # noqa: ANN202
    frame = rec.frame()
    frame = frame[~frame["key"].str.startswith("time/")]
    return frame.sort_values(["step", "key"])[["step", "key", "value"]].reset_index(drop=True)


def test_fused_losses_and_gradients_equal_sb3s_calls_bit_for_bit() -> None:
    # Paper-like layer widths and a batch large enough for the blocked matrix kernels.
    s = dataclasses.replace(TINY, hidden=256, batch_size=512, buffer_size=20_000)
    model = make_agent(DummyVecEnv([fetch_reach] * 2), s, 0)
    model.learn(total_timesteps=4 * T * 2, reset_num_timesteps=False)  # 4 cycles of 3 steps
    data = model.replay_buffer.sample(512)
    grads = {}
    for name, losses in (("fused", model.losses), ("reference", model.reference_losses)):
        critic_loss, actor_loss = losses(data)
        actor = th.autograd.grad(actor_loss, list(model.actor.parameters()))
        critic = th.autograd.grad(critic_loss, list(model.critic.parameters()))
        grads[name] = (critic_loss.detach(), actor_loss.detach(), *actor, *critic)
    for a, b in zip(grads["fused"], grads["reference"], strict=True):
        assert th.equal(a, b)
    assert model._n_updates == 12  # the normaliser and both optimisers have moved


@pytest.mark.parametrize("env_name", ["fetch", "hand"])
def test_a_tiny_run_gives_the_old_codes_numbers(env_name: str, tmp_path: Path, reference_path) -> None:  # noqa: ANN001
    env_fn, s = (fetch_reach, TINY) if env_name == "fetch" else (hand, dataclasses.replace(TINY, hidden=64, batch_size=64))
    runs, models = {}, {}
    for path in ("current", "reference"):
        if path == "reference":
            reference_path()
        rec = MemoryRecorder()
        models[path] = train(env_fn, s, 3, rec, tmp_path / path)
        runs[path] = _metrics(rec)
    assert runs["current"].equals(runs["reference"])
    for (name, a), (_, b) in zip(models["current"].policy.state_dict().items(),
                                models["reference"].policy.state_dict().items(), strict=True):
        assert th.equal(a, b), name
    assert np.array_equal(models["current"].replay_buffer.obs, models["reference"].replay_buffer.obs)
    got = {(int(r.step), r.key): float(r.value) for r in runs["current"].itertuples()}
    for step_key, value in OLD_CODE_METRICS[env_name].items():
        # Equal on the machine that printed them; other CPUs' kernels may round differently.
        assert got[step_key] == pytest.approx(value, rel=1e-5), step_key
