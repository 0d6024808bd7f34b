"""The paper's network on SB3's policy: shapes, heads, frozen CNN, transfers, zero-init."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv
from torch import nn

from tactile_rl.families.curricula import policy as net
from tactile_rl.families.curricula.ppo import CurriculaPPO, make_env


def model(curriculum: str = "all", phase: str = "reach", image_off: bool = False, seed: int = 0,
          **kw: int) -> CurriculaPPO:
    venv = DummyVecEnv([lambda: make_env(phase, curriculum, 0.15)])
    return CurriculaPPO(net.CurriculaPolicy, venv, phase_timesteps=64, ent_coef0=0.0, ent_window=None,
                        n_steps=16, batch_size=16, seed=seed,
                        policy_kwargs=net.policy_kwargs(image_off=image_off, **kw))


def obs_batch(m: CurriculaPPO, n: int = 3, seed: int = 0) -> dict[str, th.Tensor]:
    rng = np.random.default_rng(seed)
    space = m.observation_space
    vec = rng.uniform(-1, 1, size=(n, *space["vector"].shape)).astype(np.float32)
    img = rng.integers(0, 256, size=(n, *space["image"].shape)).astype(np.uint8)
    tensor, _ = m.policy.obs_to_tensor({"vector": vec, "image": img})
    return tensor  # type: ignore[return-value]


def test_the_papers_network() -> None:
    m = model()
    fe = net.extractor(m.policy)
    assert fe.features_dim == 96
    first = fe.vector[0]
    assert isinstance(first, nn.Linear) and (first.in_features, first.out_features) == (27, 64)
    assert isinstance(fe.vector[1], nn.ReLU)
    assert fe.cnn.features_dim == 32 and fe.cnn.linear[0].out_features == 32
    for head in (m.policy.mlp_extractor.policy_net, m.policy.mlp_extractor.value_net):
        kinds = [type(layer) for layer in head]
        assert kinds == [nn.Linear, nn.Tanh, nn.Linear, nn.Tanh]
        assert (head[0].in_features, head[0].out_features, head[2].out_features) == (96, 256, 256)
    assert m.policy.action_net.out_features == 5 and m.policy.value_net.out_features == 1
    # one state-independent log σ per action dimension, initialised to 0
    assert m.policy.log_std.shape == (5,) and float(m.policy.log_std.detach().abs().sum()) == 0.0
    # shared extractor: both heads read the same 96 features
    assert m.policy.pi_features_extractor is m.policy.vf_features_extractor


def test_random_mode_widens_the_vector_branch_to_take_the_status_flags() -> None:
    fe = net.extractor(model("random").policy)
    assert fe.vector_dim == 33 and fe.vector[0].in_features == 33 and fe.features_dim == 96


def test_image_off_gives_the_same_features_as_blank_images() -> None:
    on, off = model(seed=3), model(image_off=True, seed=3)
    off.policy.load_state_dict(on.policy.state_dict())
    obs = obs_batch(on)
    obs["image"] = th.zeros_like(obs["image"])
    with th.no_grad():
        a = on.policy.extract_features(obs, on.policy.features_extractor)
        b = off.policy.extract_features(obs, off.policy.features_extractor)
        assert th.equal(a, b)
        # the cached blank features follow any change of the CNN's weights
        off.policy.load_state_dict(model(seed=4).policy.state_dict())
        on.policy.load_state_dict(off.policy.state_dict())
        a = on.policy.extract_features(obs, on.policy.features_extractor)
        b = off.policy.extract_features(obs, off.policy.features_extractor)
    assert th.equal(a, b)
    # with gradients on and a trainable CNN, the blank image's features carry gradients
    net.set_cnn_trainable(off.policy, True)
    out = off.policy.extract_features(obs, off.policy.features_extractor)
    assert isinstance(out, th.Tensor) and out.requires_grad


def test_frozen_cnn_does_not_change_while_the_rest_learns() -> None:
    m = model(phase="reach")
    net.set_cnn_trainable(m.policy, False)
    before = {k: v.clone() for k, v in m.policy.state_dict().items()}
    m.learn(32)
    after = m.policy.state_dict()
    cnn = [k for k in before if k.startswith("features_extractor.cnn.")]
    assert cnn and all(th.equal(before[k], after[k]) for k in cnn)
    assert not th.equal(before["features_extractor.vector.0.weight"], after["features_extractor.vector.0.weight"])
    net.set_cnn_trainable(m.policy, True)
    m.learn(32)
    assert any(not th.equal(before[k], m.policy.state_dict()[k]) for k in cnn)


@pytest.mark.parametrize("reset", ["none", "value", "both"])
def test_transfer_keeps_the_extractor_and_resets_the_named_heads(reset: str) -> None:
    old, new = model(seed=1), model(seed=2)
    with th.no_grad():
        old.policy.log_std.fill_(-1.5)
    fresh = {k: v.clone() for k, v in new.policy.state_dict().items()}
    previous = old.policy.state_dict()
    net.transfer(new.policy, previous, reset)
    got = new.policy.state_dict()
    for key in got:
        if key.startswith(("features_extractor.", "pi_features_extractor.", "vf_features_extractor.")):
            expect = previous[key]
        elif key.startswith(net.VF_KEYS):
            expect = previous[key] if reset == "none" else fresh[key]
        elif key.startswith(net.PI_KEYS):
            expect = fresh[key] if reset == "both" else previous[key]
        else:
            raise AssertionError(f"unclassified parameter {key}")
        assert th.equal(got[key], expect), key
    assert float(new.policy.log_std.detach()[0]) == (0.0 if reset == "both" else -1.5)


def test_newly_on_sensors_of_the_developed_curriculum() -> None:
    assert net.newly_on(None, "reach") == frozenset()
    assert net.newly_on("reach", "reach_hold") == frozenset()
    assert net.newly_on("reach_hold", "grasp") == {"touch", "ultrasonic", "object_position"}
    assert net.newly_on("grasp", "pick_place") == {"rgbd"}


def test_zero_init_of_grasp_inputs_zeroes_vector_columns_19_to_27() -> None:
    m = model("developed", "grasp")
    done = net.zero_init_new_inputs(m.policy, net.newly_on("reach_hold", "grasp"))
    w = net.extractor(m.policy).vector[0].weight
    assert float(w[:, 19:27].detach().abs().sum()) == 0.0
    assert float(w[:, :19].detach().abs().sum()) > 0.0
    assert len(done) == 3


def test_zero_init_of_the_camera_keeps_every_output_on_a_blank_image() -> None:
    m = model("developed", "pick_place")
    obs = obs_batch(m)
    obs["image"] = th.zeros_like(obs["image"])
    with th.no_grad():
        dist0 = m.policy.get_distribution(obs).distribution.mean.clone()
        v0 = m.policy.predict_values(obs).clone()
    net.zero_init_new_inputs(m.policy, frozenset({"rgbd"}))
    with th.no_grad():
        dist1 = m.policy.get_distribution(obs).distribution.mean
        v1 = m.policy.predict_values(obs)
        real = obs_batch(m, seed=5)
        real["vector"] = obs["vector"]
        dist_real = m.policy.get_distribution(real).distribution.mean
    assert th.allclose(dist0, dist1, atol=1e-6) and th.allclose(v0, v1, atol=1e-6)
    # the image no longer moves the action at all until the new weights grow
    assert th.allclose(dist_real, dist1, atol=1e-6)
    for head in (m.policy.mlp_extractor.policy_net, m.policy.mlp_extractor.value_net):
        assert float(head[0].weight[:, 64:].detach().abs().sum()) == 0.0
