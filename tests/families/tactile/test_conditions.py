"""Each condition's values, checked against the raw upstream observation of the same state:
E4 is the Boolean of E2, E5 pools E4 by group, E7 drops exactly the joint slices, E8
zeros, E9 copies, E3 preserves the total before noise, E10 range and freshness."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from tactile_rl.families.tactile import sensors
from tactile_rl.families.tactile.conditions import (
    CONDITIONS,
    NOISE_SIGMA,
    NOISE_SIGMA_N,
    NOISE_SPREAD,
    TouchCondition,
    get_condition,
    spread_to_neighbours,
)
from tactile_rl.families.tactile.envs import make_upstream
from tests.scripts import load_study

STEPS = 120


@cache
def raw_trajectory(task: str = "Block") -> list[dict[str, np.ndarray]]:
    """Upstream observations of one random-action rollout (Block: many contacts)."""
    env = make_upstream(task)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(4)
    out = [obs]
    for _ in range(STEPS):
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, size=20))
        out.append(obs)
    return out


@cache
def wrapper(condition: str, seed: int = 0, noise_on: str = "every") -> TouchCondition:
    """A condition wrapper over a raw env, its noise stream seeded; applied to the recorded
    trajectory through ``observation()`` so every condition sees the same states."""
    env = TouchCondition(make_upstream("Block"), condition,
                         noise_sigma=NOISE_SIGMA_N["Block"] if condition == "E3" else None,
                         noise_on=noise_on)
    env.reset(seed=seed)
    return env


@cache
def seen(condition: str, noise_on: str = "every") -> np.ndarray:
    env = wrapper(condition, noise_on=noise_on)
    return np.stack([env.observation(o)["observation"] for o in raw_trajectory()])


def raw() -> np.ndarray:
    return np.stack([o["observation"] for o in raw_trajectory()])


def test_the_trajectory_has_contacts() -> None:
    touch = raw()[:, 61:]
    assert (touch > 0).any(axis=1).mean() > 0.5
    assert (touch > 0).sum() > 200


def test_table_is_one_wrapper_over_one_table() -> None:
    assert list(CONDITIONS) == [f"E{i}" for i in range(1, 11)]
    assert {type(wrapper(c)) for c in CONDITIONS if c != "E6"} == {TouchCondition}
    assert get_condition("E7").proprioception is False
    assert [c for c, spec in CONDITIONS.items() if spec.dense] == ["E6"]


def test_goals_pass_through() -> None:
    env = wrapper("E5")
    for obs in raw_trajectory()[:5]:
        out = env.observation(obs)
        np.testing.assert_array_equal(out["achieved_goal"], obs["achieved_goal"])
        np.testing.assert_array_equal(out["desired_goal"], obs["desired_goal"])


def test_e1_drops_the_touch_values() -> None:
    np.testing.assert_array_equal(seen("E1"), raw()[:, :61])


def test_e2_is_the_raw_forces() -> None:
    np.testing.assert_array_equal(seen("E2"), raw())


def test_e4_is_the_boolean_of_e2() -> None:
    e2, e4 = seen("E2"), seen("E4")
    np.testing.assert_array_equal(e4[:, :61], e2[:, :61])
    np.testing.assert_array_equal(e4[:, 61:], (e2[:, 61:] > 0).astype(float))


def test_e4_matches_the_upstream_boolean_env() -> None:
    """Cross-check with Gymnasium-Robotics' own ``_BooleanTouchSensors`` env in lockstep."""
    import gymnasium as gym

    ours = TouchCondition(make_upstream("Block"), "E4")
    theirs = gym.make("HandManipulateBlock_BooleanTouchSensors-v1")
    a, _ = ours.reset(seed=9)
    b, _ = theirs.reset(seed=9)
    rng = np.random.default_rng(9)
    for _ in range(40):
        np.testing.assert_array_equal(a["observation"], b["observation"])
        action = rng.uniform(-1.0, 1.0, size=20)
        a, *_ = ours.step(action)
        b, *_ = theirs.step(action)


def test_e5_pools_e4_by_group() -> None:
    e4, e5 = seen("E4")[:, 61:], seen("E5")[:, 61:]
    assert e5.shape[1] == 16
    group_of = np.array(sensors.sensor_map().group_of)
    for g in range(16):
        np.testing.assert_array_equal(e5[:, g], e4[:, group_of == g].max(axis=1))
    assert e5.sum() > 0 and set(np.unique(e5)) <= {0.0, 1.0}


def test_e7_drops_exactly_the_joint_slices() -> None:
    e7 = seen("E7")
    assert e7.shape[1] == 105  # 153 - 24 angles - 24 velocities
    np.testing.assert_array_equal(e7, raw()[:, 48:])


def test_e8_zeros() -> None:
    e8 = seen("E8")
    np.testing.assert_array_equal(e8[:, :61], raw()[:, :61])
    np.testing.assert_array_equal(e8[:, 61:], np.zeros((STEPS + 1, 92)))


def test_e9_copies_joint_angles_and_velocities() -> None:
    e9, r = seen("E9"), raw()
    np.testing.assert_array_equal(e9[:, :61], r[:, :61])
    np.testing.assert_array_equal(e9[:, 61:61 + 48], r[:, :48])
    np.testing.assert_array_equal(e9[:, 61 + 48:], r[:, :44])


def test_e10_range_and_freshness() -> None:
    e10 = seen("E10")
    np.testing.assert_array_equal(e10[:, :61], raw()[:, :61])
    noise = e10[:, 61:]
    assert noise.shape == (STEPS + 1, 92)
    assert noise.min() >= 0.0 and noise.max() < 1.0
    assert abs(noise.mean() - 0.5) < 0.02
    assert not np.any(np.all(noise[1:] == noise[:-1], axis=1))  # new numbers every step
    # seeded: the same seed replays the same numbers, another seed does not
    again = TouchCondition(make_upstream("Block"), "E10")
    again.reset(seed=0)
    np.testing.assert_array_equal(
        np.stack([again.observation(o)["observation"][61:] for o in raw_trajectory()]), noise)
    other = TouchCondition(make_upstream("Block"), "E10")
    other.reset(seed=1)
    assert not np.array_equal(other.observation(raw_trajectory()[0])["observation"][61:],
                              noise[0])


def test_e3_spread_preserves_the_total() -> None:
    touch = raw()[:, 61:]
    spread = np.stack([spread_to_neighbours(t) for t in touch])
    np.testing.assert_allclose(spread.sum(axis=1), touch.sum(axis=1), rtol=1e-12)
    assert (spread >= 0).all()
    assert not np.allclose(spread, touch)


def test_e3_spread_rule_on_one_sensor() -> None:
    """One active sensor with n neighbours: it keeps 80 %, each neighbour gets 20 %/n."""
    smap = sensors.sensor_map()
    i = smap.paper_names.index("IF DP Tip")
    neighbours = list(smap.neighbours[i])
    v = np.zeros(92)
    v[i] = 10.0
    out = spread_to_neighbours(v)
    assert out[i] == pytest.approx(10.0 * (1 - NOISE_SPREAD))
    np.testing.assert_allclose(out[neighbours], 10.0 * NOISE_SPREAD / len(neighbours))
    assert np.count_nonzero(out) == 1 + len(neighbours)


def test_e3_is_log_of_smoothed_plus_fixed_noise_at_every_step() -> None:
    e3, touch = seen("E3")[:, 61:], raw()[:, 61:]
    assert (e3 >= 0).all()
    sigma = NOISE_SIGMA_N["Block"]
    values = np.expm1(e3)  # back to V
    residuals = []
    for v, t in zip(values, touch, strict=True):
        smoothed = spread_to_neighbours(t)
        residual = v - smoothed
        # noise is clipped where the smoothed value is near zero; elsewhere it is N(0, σ)
        assert np.abs(residual).max() <= 6 * sigma + 1e-12
        residuals.append(residual[smoothed > 6 * sigma])
        if not (t > 0).any():
            # a contact-free step gets noise too: the same σ, clipped at 0 (half the sensors)
            assert 20 <= np.count_nonzero(v) <= 72
    free = np.concatenate(residuals)
    assert free.std() == pytest.approx(sigma, rel=0.15)
    assert not np.allclose(e3, np.log1p(np.stack([spread_to_neighbours(t) for t in touch])))


def test_e3_sigma_is_measured_per_task_from_non_zero_readings() -> None:
    """``NOISE_SIGMA_N`` is what ``studies/tactile_e3_sigma.py`` measures."""
    from tactile_rl.families.tactile.envs import make_env

    module = load_study("tactile_e3_sigma")
    c = module.measure_noise_sigma("PenRotate", episodes=20)
    assert c["sigma"] == pytest.approx(NOISE_SIGMA_N["PenRotate"]) == NOISE_SIGMA * c["median"]
    assert make_env("Egg", "E3").get_wrapper_attr("_touch").keywords == {
        "sigma": NOISE_SIGMA_N["Egg"], "on": "every"}
    with pytest.raises(ValueError, match="noise_sigma"):
        TouchCondition(make_upstream("Egg"), "E3")


def test_e3_noise_on_every_sensor_lights_half_the_untouched_ones() -> None:
    """The default (``every``) on real readings: a sensor with nothing on it after the
    smoothing reads log(1 + max(N(0, σ), 0)), i.e. 0 half the time and up to a few σ else."""
    e3, touch = seen("E3")[:, 61:], raw()[:, 61:]
    smoothed = np.stack([spread_to_neighbours(t) for t in touch])
    untouched = e3[smoothed == 0.0]
    assert untouched.size > 5_000  # most sensor-steps carry no force (Block, random actions)
    lit = untouched[untouched > 0.0]
    assert lit.size / untouched.size == pytest.approx(0.5, abs=0.03)
    sigma = NOISE_SIGMA_N["Block"]
    # a half-normal: median 0.674 σ (0.016 N on Block), none beyond 6 σ
    assert np.median(np.expm1(lit)) == pytest.approx(0.674 * sigma, rel=0.1)
    assert lit.max() <= np.log1p(6 * sigma)


def test_e3_noise_on_touched_sensors_only_leaves_the_rest_at_zero() -> None:
    """``touched`` on the same readings and the same noise stream: zero wherever the smoothed
    value is zero (every contact-free step reads all zeros), and on touched sensors exactly
    the values of ``every``."""
    every, touched, touch = seen("E3")[:, 61:], seen("E3", "touched")[:, 61:], raw()[:, 61:]
    smoothed = np.stack([spread_to_neighbours(t) for t in touch])
    on = smoothed > 0.0
    assert on.any() and (~on).any()
    np.testing.assert_array_equal(touched[~on], 0.0)
    np.testing.assert_array_equal(touched[on], every[on])
    free = ~(touch > 0).any(axis=1)
    assert free.any() and (touched[free] == 0.0).all() and (every[free] > 0.0).any()
    # the rest of the observation is the same
    np.testing.assert_array_equal(seen("E3", "touched")[:, :61], seen("E3")[:, :61])
    # on touched sensors the noise is still N(0, σ) where clipping cannot bite
    residual = (np.expm1(touched) - smoothed)[smoothed > 6 * NOISE_SIGMA_N["Block"]]
    assert residual.std() == pytest.approx(NOISE_SIGMA_N["Block"], rel=0.15)


def test_e3_noise_choice_is_checked_and_reaches_the_env() -> None:
    from tactile_rl.families.tactile.conditions import E3_NOISE, noisy
    from tactile_rl.families.tactile.envs import make_env

    assert E3_NOISE == ("every", "touched")
    env = make_env("Egg", "E3", e3_noise="touched")
    assert env.get_wrapper_attr("_touch").keywords == {"sigma": NOISE_SIGMA_N["Egg"], "on": "touched"}
    assert env.spec is not None and env.spec.make().get_wrapper_attr("_touch").keywords["on"] == "touched"
    with pytest.raises(ValueError, match="every, touched"):
        TouchCondition(make_upstream("Egg"), "E3", noise_sigma=0.03, noise_on="contact")
    with pytest.raises(ValueError, match="every, touched"):
        noisy(np.zeros(92), np.zeros(48), np.random.default_rng(0), sigma=0.03, on="contact")


def test_e3_spread_equals_the_matrix_form() -> None:
    rng = np.random.default_rng(0)
    matrix = sensors.spread_matrix(NOISE_SPREAD)
    for _ in range(20):
        v = np.where(rng.random(92) < 0.1, rng.random(92) * 5.0, 0.0)
        np.testing.assert_allclose(spread_to_neighbours(v), matrix @ v, rtol=1e-12, atol=1e-15)


def test_condition_titles_and_tasks_have_one_source() -> None:
    from tactile_rl.families.tactile import TASKS, envs, paper

    assert {c.id: c.label for c in CONDITIONS.values()} == paper.LEGEND
    assert TASKS is paper.TASKS and envs.TASKS is paper.TASKS
    assert list(envs.UPSTREAM_TASKS.values()) == [
        "HandManipulateEgg", "HandManipulateBlockRotateXYZ", "HandManipulatePenRotate", "HandManipulateBlock"]
