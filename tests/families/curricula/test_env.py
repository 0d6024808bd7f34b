"""The Gymnasium env: registration and the env checker, determinism, masks (off sensors are
zeros and are not computed), random mode, scene layout, warm start, info, bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env

import tactile_rl.families.curricula  # noqa: F401  registers the ids
from tactile_rl.families.curricula import env as env_module
from tactile_rl.families.curricula.env import CurriculaEnv
from tactile_rl.families.curricula.registration import GYM_IDS
from tactile_rl.families.curricula.rewards import GRASP_TERMS, PICK_PLACE_TERMS
from tactile_rl.families.curricula.sensors import DROPPABLE, SENSOR_NAMES, VECTOR_SLICES
from tactile_rl.families.curricula.world import CUBE_SPAWN_Z_M, TABLE_RADIUS_M


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, 5)).astype(np.float32)


@pytest.mark.parametrize("phase", list(GYM_IDS))
def test_make_and_env_checker(phase: str) -> None:
    env = gymnasium.make(GYM_IDS[phase])
    try:
        assert isinstance(env.unwrapped, CurriculaEnv) and env.unwrapped.phase == phase
        check_env(env.unwrapped, skip_render_check=True)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_make_passes_keywords_and_renders() -> None:
    env = gymnasium.make("TactileRL/Curricula-Grasp-v0", sensors="random", render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=1)
        assert obs["vector"].shape == (33,)
        frame = env.render()
        assert isinstance(frame, np.ndarray)
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 10
    finally:
        env.close()


@pytest.mark.parametrize("phase", ["reach_hold", "pick_place"])
def test_same_seed_same_actions_same_observations(phase: str) -> None:
    a, b = CurriculaEnv(phase, sensors="all"), CurriculaEnv(phase, sensors="all")
    try:
        actions = _actions(40)
        runs = []
        for env in (a, b, a):  # two envs, and the first again after an episode
            obs, _ = env.reset(seed=7)
            seq = [obs]
            for act in actions:
                obs, reward, _, _, info = env.step(act)
                seq.append(obs)
                seq.append({"vector": np.array([reward, *info["reward_terms"].values()])})
            runs.append(seq)
        for other in runs[1:]:
            for x, y in zip(runs[0], other, strict=True):
                for key in x:
                    np.testing.assert_array_equal(x[key], y[key])
        assert runs[0][-2]["image"].any()  # the camera really rendered something
    finally:
        a.close()
        b.close()


def test_fewer_solver_iterations_step_another_world_and_the_default_the_same_one() -> None:
    """The default is PyBullet's own 50: an env told 50 steps exactly as one told nothing;
    10 iterations move the arm differently from the first steps on."""
    envs = [CurriculaEnv("reach", sensors="developed"), CurriculaEnv("reach", sensors="developed", solver_iterations=50),
            CurriculaEnv("reach", sensors="developed", solver_iterations=10)]
    try:
        actions = _actions(20)
        vectors = []
        for env in envs:
            obs, _ = env.reset(seed=3)
            vectors.append(np.stack([obs["vector"], *(env.step(a)[0]["vector"] for a in actions)]))
        np.testing.assert_array_equal(vectors[0], vectors[1])
        assert np.array_equal(vectors[0][0], vectors[2][0])  # the same scene at reset
        assert np.abs(vectors[0] - vectors[2]).max() > 1e-4  # then other physics
    finally:
        for env in envs:
            env.close()


def test_different_seeds_give_different_scenes() -> None:
    env = CurriculaEnv("reach", sensors="all")
    try:
        first = env.reset(seed=0)[0]["vector"]
        second = env.reset(seed=1)[0]["vector"]
        assert not np.array_equal(first[15:18], second[15:18])  # target position
    finally:
        env.close()


def test_off_sensors_read_zeros_and_the_camera_never_renders(monkeypatch: pytest.MonkeyPatch) -> None:
    env = CurriculaEnv("grasp", sensors="developed")  # Phase-2 mask: no camera
    assert env.camera is None

    def no_render(*args: object, **kwargs: object) -> None:
        raise AssertionError("getCameraImage called with the camera off")

    monkeypatch.setattr(env_module.pb, "getCameraImage", no_render)
    monkeypatch.setattr(pb, "getCameraImage", no_render)
    try:
        obs, _ = env.reset(seed=0)
        for act in _actions(5):
            obs, *_ = env.step(act)
        assert not obs["image"].any()
        assert obs["vector"][VECTOR_SLICES["proprioceptive"]].any()
    finally:
        env.close()
    env = CurriculaEnv("reach", sensors=["touch", "object_position"])
    try:
        obs, _ = env.reset(seed=0)
        for act in _actions(5):
            obs, *_ = env.step(act)
        assert not obs["vector"].any()  # touch and object read zeros: Reach has no cube
    finally:
        env.close()


def test_masked_vector_equals_full_vector_where_on() -> None:
    full, part = CurriculaEnv("pick_place", sensors="all"), CurriculaEnv(
        "pick_place", sensors=["ee_position", "touch", "ultrasonic"]
    )
    try:
        o1, _ = full.reset(seed=3)
        o2, _ = part.reset(seed=3)
        for act in _actions(30, seed=3):
            o1, *_ = full.step(act)
            o2, *_ = part.step(act)
        for name, sl in VECTOR_SLICES.items():
            if name in ("ee_position", "touch", "ultrasonic"):
                np.testing.assert_array_equal(o1["vector"][sl], o2["vector"][sl])
            else:
                assert not o2["vector"][sl].any(), name
    finally:
        full.close()
        part.close()


def test_random_mode_flags_match_the_dropped_sensors() -> None:
    env = CurriculaEnv("grasp", sensors="random")
    try:
        dropped_seen = 0
        for seed in range(60):
            obs, info = env.reset(seed=seed)
            obs, *_ = env.step(np.zeros(5, dtype=np.float32))
            flags = obs["vector"][27:]
            on = set(info["sensors_on"])
            for flag, name in zip(flags, DROPPABLE, strict=True):
                assert flag == (1.0 if name in on else 0.0)
                if name != "rgbd" and name not in on:
                    dropped_seen += 1
                    assert not obs["vector"][VECTOR_SLICES[name]].any(), name
            if "rgbd" not in on:
                assert not obs["image"].any()
        # 60 episodes × 5 vector sensors × p = 0.15 ≈ 45 drops expected
        assert 20 < dropped_seen < 75
    finally:
        env.close()


@pytest.mark.parametrize(
    ("phase", "alpha_max"), [("reach", 2 * math.pi), ("grasp", math.pi / 2), ("pick_place", 2 * math.pi / 3)]
)
def test_scene_layout(phase: str, alpha_max: float) -> None:
    env = CurriculaEnv(phase, sensors=["ee_position"])
    try:
        w = env.world
        for seed in range(25):
            env.reset(seed=seed, options={"warm_start": False})
            src = w.base_position("source_table")
            dst = w.base_position("dest_table")
            a1 = math.atan2(src[1], src[0]) % (2 * math.pi)
            a2 = math.atan2(dst[1], dst[0]) % (2 * math.pi)
            assert math.hypot(src[0], src[1]) == pytest.approx(TABLE_RADIUS_M)
            assert math.hypot(dst[0], dst[1]) == pytest.approx(TABLE_RADIUS_M)
            assert a1 <= alpha_max + 1e-9
            beta = (a2 - a1) % (2 * math.pi)
            assert math.radians(60) - 1e-9 <= beta <= math.radians(120) + 1e-9
            spawn = env.cube_spawn
            assert np.all(np.abs(spawn[:2] - src[:2]) <= 0.02 + 1e-12)
            assert spawn[2] == pytest.approx(CUBE_SPAWN_Z_M)
            np.testing.assert_allclose(env.destination, [dst[0], dst[1], CUBE_SPAWN_Z_M])
            if phase == "reach":
                assert 0.10 <= env.target[2] <= 0.25
            else:
                np.testing.assert_allclose(w.base_position("cube"), spawn, atol=1e-9)
    finally:
        env.close()


def test_reach_target_sphere_is_intangible_and_phase_has_no_cube() -> None:
    env = CurriculaEnv("reach")
    try:
        assert not env.world.has("cube")
        target = env.world.bodies["target"]
        assert pb.getCollisionShapeData(target, -1, physicsClientId=env.world.client) == ()
    finally:
        env.close()


def test_warm_start_rate_and_pose() -> None:
    env = CurriculaEnv("grasp", sensors=["proprioceptive"])
    try:
        warm = [env.reset(seed=s)[1]["warm_start"] for s in range(200)]
        assert 0.17 < np.mean(warm) < 0.33
        obs, info = env.reset(seed=5, options={"warm_start": True})
        assert info["warm_start"]
        q, _ = env.arm.joint_states()
        np.testing.assert_allclose(q[1:4], [-0.5, -0.7, 1.9], atol=1e-9)
        assert q[4] == pytest.approx(math.pi / 2)  # gripper fully open
        # closing the gripper grasps the cube within a second
        close = np.zeros(5, dtype=np.float32)
        close[:4] = obs["vector"][:4]  # hold the arm where it is (normalised q = action)
        close[4] = -1.0
        for _ in range(24):
            _, _, _, _, info = env.step(close)
        assert info["reward_terms"]["grasp"] == 5.0  # G = 1
    finally:
        env.close()


def test_info_carries_every_term_and_success() -> None:
    for phase, terms in (("grasp", GRASP_TERMS), ("pick_place", PICK_PLACE_TERMS)):
        env = CurriculaEnv(phase, sensors=["proprioceptive"])
        try:
            env.reset(seed=0)
            _, reward, _, _, info = env.step(np.zeros(5, dtype=np.float32))
            assert tuple(info["reward_terms"]) == terms
            assert reward == pytest.approx(sum(info["reward_terms"].values()))
            assert info["is_success"] is False and info["success_now"] is False
        finally:
            env.close()


def test_reach_episode_truncates_at_200_and_success_is_latched() -> None:
    env = CurriculaEnv("reach", sensors=["distance"])
    try:
        env.reset(seed=0)
        steps = 0
        truncated = terminated = False
        while not (truncated or terminated):
            _, _, terminated, truncated, info = env.step(np.zeros(5, dtype=np.float32))
            steps += 1
        assert steps == 200 and truncated and not terminated
        assert info["is_success"] is False  # the upright arm never comes near the target
    finally:
        env.close()


def test_grasp_drop_terminates() -> None:
    env = CurriculaEnv("grasp", sensors=["proprioceptive"])
    try:
        env.reset(seed=0, options={"warm_start": False})
        spawn = env.cube_spawn
        env.world.set_base_pose("cube", np.array([spawn[0] + 0.3, spawn[1], 0.015]))  # on the floor
        _, _, terminated, truncated, info = env.step(np.zeros(5, dtype=np.float32))
        assert terminated and not truncated
        assert info["reward_terms"]["drop_spawn_distance"] < 0
    finally:
        env.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"phase": "lift"}, "unknown phase 'lift'; valid phases: reach, reach_hold, grasp, pick_place"),
        ({"phase": "reach", "sensors": ["lidar"]}, "valid sensors: " + ", ".join(SENSOR_NAMES)),
        ({"phase": "reach", "sensors": [True] * 7}, "needs 8 values"),
        ({"phase": "reach", "render_mode": "human"}, "unknown render_mode 'human'"),
        ({"phase": "reach", "solver_iterations": 0}, "solver_iterations = 0: must be at least 1"),
    ],
)
def test_bad_input_names_the_valid_choices(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError) as err:
        CurriculaEnv(**kwargs)  # type: ignore[arg-type]
    assert message in str(err.value)


def test_importing_the_package_registers_without_pybullet() -> None:
    code = (
        "import sys, gymnasium, tactile_rl.families.curricula\n"
        "assert 'pybullet' not in sys.modules, 'registration imported pybullet'\n"
        f"assert all(i in gymnasium.registry for i in {list(GYM_IDS.values())!r})\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_make_with_unknown_phase_id_fails_clearly() -> None:
    with pytest.raises(gymnasium.error.Error):
        gymnasium.make("TactileRL/Curricula-Lift-v0")
