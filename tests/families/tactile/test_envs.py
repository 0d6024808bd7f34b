"""The env factory: every (task, condition) builds, passes Gymnasium's checker, has the
paper's dimensions, keeps the goal-dict API HER needs, is deterministic from a seed, and
rejects bad input naming the valid choices."""

from __future__ import annotations

import warnings
from functools import cache

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tactile_rl.families import tactile
from tactile_rl.families.tactile import dense
from tactile_rl.families.tactile.conditions import CONDITIONS
from tactile_rl.families.tactile.envs import TASKS, make_env, paper_dim, upstream_id


@cache
def env_of(task: str, condition: str) -> gym.Env:
    """One env per (task, condition) for the whole module (a hand env costs ~0.3 s)."""
    return make_env(task, condition, seed=0)


def _rollout(env: gym.Env, seed: int, steps: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs["observation"]]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1.0, 1.0, size=20))
        out.append(obs["observation"])
    return out


def test_tasks_are_the_family_tasks() -> None:
    assert TASKS == tactile.TASKS == ("Egg", "BlockRotateXYZ", "PenRotate", "Block")
    assert upstream_id("Egg") == "HandManipulateEgg_ContinuousTouchSensors-v1"


# The checker on every condition of one task and on every task with the two base models
# (92-sensor E2 and dense E6) runs by default; the rest of the grid is marked slow.
CORE = {(t, c) for t in TASKS for c in ("E2", "E6")} | {("Egg", c) for c in CONDITIONS}
GRID = [
    pytest.param(t, c, marks=() if (t, c) in CORE else pytest.mark.slow)
    for t in TASKS for c in CONDITIONS
]


@pytest.mark.parametrize(("task", "condition"), GRID)
def test_env_checker(task: str, condition: str) -> None:
    env = env_of(task, condition)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # upstream's unbounded Box warnings
        check_env(env, skip_render_check=True)


@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_dimensions_are_the_papers(condition: str) -> None:
    env = env_of("Egg", condition)
    obs, _ = env.reset(seed=1)
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict)
    assert obs["observation"].shape == space["observation"].shape
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (7,)
    n_dense = len(dense.parent_index())
    expected = 68 + n_dense if condition == "E6" else CONDITIONS[condition].paper_dim
    assert paper_dim(env) == expected
    assert space["observation"].contains(obs["observation"])


def test_dense_dimension_is_near_the_papers_995() -> None:
    assert paper_dim(env_of("Egg", "E6")) == 990  # 68 + 922 sensors; the paper: 995
    assert abs(paper_dim(env_of("Egg", "E6")) - 995) / 995 < 0.01


@pytest.mark.parametrize("condition", ["E1", "E7", "E10"])
def test_compute_reward_is_upstreams_and_vectorised(condition: str) -> None:
    env = env_of("Egg", condition)
    obs, _ = env.reset(seed=2)
    achieved = np.stack([obs["achieved_goal"], obs["desired_goal"]])
    desired = np.stack([obs["desired_goal"], obs["desired_goal"]])
    reward = env.compute_reward(achieved, desired, [{}, {}])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(reward, [-1.0, 0.0])
    np.testing.assert_array_equal(
        reward, env.unwrapped.compute_reward(achieved, desired, [{}, {}]))  # type: ignore[attr-defined]
    assert env.get_wrapper_attr("compute_reward") is not None


def test_step_reward_matches_compute_reward() -> None:
    env = env_of("Block", "E2")
    env.reset(seed=3)
    obs, reward, _, _, info = env.step(env.action_space.sample())
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)  # type: ignore[attr-defined]
    assert "is_success" in info


@pytest.mark.parametrize("condition", ["E2", "E3", "E10"])
def test_same_seed_same_episodes(condition: str) -> None:
    first = _rollout(make_env("Egg", condition), seed=5, steps=15)
    second = _rollout(env_of("Egg", condition), seed=5, steps=15)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


def test_make_env_seed_fixes_first_episode() -> None:
    a = make_env("PenRotate", "E2", seed=11)
    b = make_env("PenRotate", "E2", seed=11)
    c = make_env("PenRotate", "E2", seed=12)
    obs_a, obs_b, obs_c = (e.reset()[0] for e in (a, b, c))  # second episode of each
    np.testing.assert_array_equal(obs_a["desired_goal"], obs_b["desired_goal"])
    assert not np.array_equal(obs_a["desired_goal"], obs_c["desired_goal"])
    np.testing.assert_array_equal(a.action_space.sample(), b.action_space.sample())


def test_conditions_share_the_upstream_stream() -> None:
    """The same seed gives every condition the same goals and poses (E10's noise has its
    own stream), so conditions differ only in what the agent observes."""
    e2 = _rollout(env_of("Egg", "E2"), seed=7, steps=5)
    e10 = _rollout(env_of("Egg", "E10"), seed=7, steps=5)
    for a, b in zip(e2, e10, strict=True):
        np.testing.assert_array_equal(a[:61], b[:61])


def test_max_episode_steps() -> None:
    env = make_env("Egg", "E1", max_episode_steps=3)
    env.reset(seed=0)
    truncated = [env.step(env.action_space.sample())[3] for _ in range(3)]
    assert truncated == [False, False, True]


def test_unknown_task_names_the_valid_tasks() -> None:
    with pytest.raises(ValueError, match="Egg, BlockRotateXYZ, PenRotate, Block"):
        make_env("Pen", "E2")


def test_unknown_condition_names_the_valid_conditions() -> None:
    with pytest.raises(ValueError, match="E1, E2, E3, E4, E5, E6, E7, E8, E9, E10"):
        make_env("Egg", "E11")


@pytest.mark.parametrize("version", ["v0", "v7"])
def test_unbuildable_version_names_the_valid_versions(version: str) -> None:
    with pytest.raises(ValueError, match=r"valid versions: v1"):
        make_env("Egg", "E2", env_version=version)


@pytest.mark.parametrize("task", ["Egg", "Block"])
def test_e1_is_the_sensorless_upstream_env(task: str) -> None:
    """E1 built on the touch env replays the original ``HandManipulate<Task>-v1`` (no touch
    sensors, the paper's E1 env) bit for bit: same observations, goals and rewards."""
    from tactile_rl.families.tactile.envs import UPSTREAM_TASKS

    ours, original = env_of(task, "E1"), gym.make(f"{UPSTREAM_TASKS[task]}-v1")
    a, _ = ours.reset(seed=2)
    b, _ = original.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(40):
        for key in ("observation", "achieved_goal", "desired_goal"):
            np.testing.assert_array_equal(a[key], b[key])
        action = rng.uniform(-1.0, 1.0, size=20)
        a, reward_a, *_ = ours.step(action)
        b, reward_b, *_ = original.step(action)
        assert reward_a == reward_b


def test_a_failing_build_names_the_pinned_pair(monkeypatch: pytest.MonkeyPatch) -> None:
    from tactile_rl.families.tactile import envs

    def broken(*args: object, **kwargs: object) -> gym.Env:
        raise AssertionError("Joint with name 'object:joint' is not part of the model!")

    monkeypatch.setattr(envs.gym, "make", broken)
    with pytest.raises(RuntimeError, match=r"HandManipulateEgg_ContinuousTouchSensors-v1.*"
                                           r"AssertionError.*mujoco==3\.3\.7"):
        envs.make_upstream("Egg")


def test_the_adroit_notice_is_silenced_and_only_it():
    import subprocess
    import sys

    from tactile_rl.families.tactile.envs import ADROIT_NOTICE, drop_adroit_notice

    code = ("from tactile_rl.families.tactile.envs import make_env; "
            "make_env('BlockRotateXYZ', 'E1').close(); print('built')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "built" in out.stdout and ADROIT_NOTICE not in out.stderr
    notices = {"gymnasium_robotics": {"1.4.2": ADROIT_NOTICE + " … were updated", "9.9": "other"},
               "gymnasium": {"1.2.0": ADROIT_NOTICE}}
    drop_adroit_notice(notices)
    assert notices == {"gymnasium_robotics": {"9.9": "other"}, "gymnasium": {"1.2.0": ADROIT_NOTICE}}


@pytest.mark.parametrize("dense", [False, True])
def test_the_fast_joint_reader_gives_the_upstream_observations_bit_for_bit(dense: bool) -> None:
    from tactile_rl.families.tactile.envs import FastRobotObs, make_upstream

    fast = make_upstream("Egg", dense=dense)
    slow = make_upstream("Egg", dense=dense, fast_obs=False)
    assert isinstance(getattr(fast.unwrapped, "_utils"), FastRobotObs)  # noqa: B009 — not in Env's type
    assert not isinstance(getattr(slow.unwrapped, "_utils"), FastRobotObs)  # noqa: B009
    actions = np.random.default_rng(3).uniform(-1, 1, size=(60, 20))
    for env_obs in zip(*(run_obs(env, actions) for env in (fast, slow)), strict=True):
        a, b = env_obs
        for key in ("observation", "achieved_goal", "desired_goal"):
            assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape
            np.testing.assert_array_equal(a[key], b[key])


def run_obs(env, actions):  # noqa: ANN001, ANN201
    obs, _ = env.reset(seed=11)
    out = [obs]
    for action in actions:
        obs, *_ = env.step(action)
        out.append(obs)
    return out


@pytest.mark.parametrize("dense", [False, True])
def test_sensors_on_the_last_substep_give_the_upstream_run_bit_for_bit(dense: bool) -> None:
    from tactile_rl.families.tactile.envs import SensorsOnLastSubstep, make_upstream

    fast = make_upstream("BlockRotateXYZ", dense=dense)
    slow = make_upstream("BlockRotateXYZ", dense=dense, fast_obs=False, fast_sensors=False)
    assert isinstance(getattr(fast.unwrapped, "_mujoco_step"), SensorsOnLastSubstep)  # noqa: B009
    assert not isinstance(getattr(slow.unwrapped, "_mujoco_step"), SensorsOnLastSubstep)  # noqa: B009
    # Two episodes: the reset between them must restore the sensors (mjDSBL_SENSOR off).
    actions = np.random.default_rng(5).uniform(-1, 1, size=(120, 20))
    runs = []
    for env in (fast, slow):
        obs = run_obs(env, actions[:60]) + run_obs(env, actions[60:])
        data = env.unwrapped.data  # type: ignore[attr-defined]
        runs.append((obs, data.qpos.copy(), data.qvel.copy(), data.sensordata.copy()))
    (obs_a, *state_a), (obs_b, *state_b) = runs
    touched = 0
    for a, b in zip(obs_a, obs_b, strict=True):
        for key in ("observation", "achieved_goal", "desired_goal"):
            np.testing.assert_array_equal(a[key], b[key])
        touched += int(np.count_nonzero(a["observation"][61:]))
    assert touched > 0, "the episodes should touch something for the comparison to mean anything"
    for x, y in zip(state_a, state_b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert int(fast.unwrapped.model.opt.disableflags) == int(slow.unwrapped.model.opt.disableflags)  # type: ignore[attr-defined]
