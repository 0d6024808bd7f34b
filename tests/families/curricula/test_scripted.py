"""The scripted controller and its kinematics: IK against PyBullet's own kinematics, the action rescaling,
and a few seeded episodes per phase that must succeed."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest

from tactile_rl.families.curricula import kinematics as K
from tactile_rl.families.curricula import scripted as S

URDF = str(Path(S.__file__).parent / "assets" / "arm4dof.urdf")


@pytest.fixture(scope="module")
def geom() -> K.ArmGeometry:
    return K.arm_geometry_from_urdf(URDF)


@pytest.fixture(scope="module")
def arm() -> Iterator[tuple[int, int, dict[str, int]]]:
    client = pb.connect(pb.DIRECT)
    body = pb.loadURDF(URDF, useFixedBase=True, physicsClientId=client)
    index = {}
    for j in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, j, physicsClientId=client)
        index[info[1].decode()] = j
        index[info[12].decode()] = j
    yield client, body, index
    pb.disconnect(client)


def pad_midpoint(arm: tuple[int, int, dict[str, int]], q: np.ndarray) -> np.ndarray:
    client, body, index = arm
    for name, value in zip(K.ARM_JOINT_NAMES, q, strict=True):
        pb.resetJointState(body, index[name], float(value), physicsClientId=client)
    pb.resetJointState(body, index["q5_gripper"], K.GRASP_CLOSE_ANGLE_RAD, physicsClientId=client)
    pb.resetJointState(body, index["q6_gripper_mimic"], -K.GRASP_CLOSE_ANGLE_RAD,
                       physicsClientId=client)
    pads = [np.array(pb.getLinkState(body, index[n], physicsClientId=client)[4])
            for n in K.PAD_LINK_NAMES]
    return (pads[0] + pads[1]) / 2


def test_geometry_matches_urdf_dimensions(geom: K.ArmGeometry) -> None:
    # URDF: shoulder axis 0.055 m above the floor, upper arm 0.120, forearm 0.145
    assert geom.shoulder_rh == pytest.approx((0.0, 0.055), abs=1e-6)
    assert geom.link_lengths[:2] == pytest.approx((0.120, 0.145), abs=1e-6)
    assert geom.lateral_m == pytest.approx(0.0, abs=1e-9)


def test_forward_kinematics_matches_pybullet(geom: K.ArmGeometry, arm) -> None:
    rng = np.random.default_rng(0)
    lo = np.array(geom.lower[:4])
    hi = np.array(geom.upper[:4])
    for _ in range(25):
        q = rng.uniform(lo, hi)
        assert np.linalg.norm(geom.forward(q) - pad_midpoint(arm, q)) < 1e-6


@pytest.mark.parametrize("target", [
    (0.20, 0.0, 0.10), (0.22, 0.0, 0.10), (0.0, 0.20, 0.13), (-0.12, -0.16, 0.10),
    (0.10, 0.05, 0.30), (-0.15, 0.15, 0.20),
])
def test_ik_reaches_targets_in_pybullet(geom: K.ArmGeometry, arm, target) -> None:
    solved = K.solve_ik_any_pitch(geom, target, -math.pi / 2)
    assert solved is not None
    q, _ = solved
    assert geom.in_limits(q)
    assert np.linalg.norm(pad_midpoint(arm, q) - np.array(target)) < 1e-6


def test_ik_top_down_at_the_warm_start_pose(geom: K.ArmGeometry) -> None:
    # The paper's warm-start pose points the gripper down over r ≈ 0.197 m, z ≈ 0.102 m
    q = np.array([0.0, -0.5, -0.7, 1.9])
    p = geom.forward(q)
    back = K.solve_ik(geom, p, geom.link_angles(q)[2])
    assert back is not None
    assert np.allclose(geom.forward(back), p, atol=1e-9)


def test_ik_unreachable_is_none(geom: K.ArmGeometry) -> None:
    assert K.solve_ik(geom, (0.6, 0.0, 0.1), -math.pi / 2) is None
    assert K.solve_ik_any_pitch(geom, (0.0, 0.0, 0.9), 0.0) is None


def test_action_from_targets_inverts_the_paper_rescaling() -> None:
    lo = np.array([-math.pi, -2.182, -1.920, -2.094, 0.0])
    hi = np.array([math.pi, 2.182, 1.571, 2.094, math.pi / 2])
    a = np.array([0.3, -0.7, 0.1, 0.9, -1.0])
    q = 0.5 * (hi + lo) + a * 0.5 * (hi - lo)
    assert np.allclose(K.action_from_targets(q, lo, hi), a)
    assert K.action_from_targets(hi + 1.0, lo, hi) == pytest.approx(np.ones(5))


def test_ik_over_the_shoulder_turns_the_base_by_pi(geom: K.ArmGeometry, arm) -> None:
    target = (-0.18, -0.08, 0.10)
    front = K.solve_ik(geom, target, -math.pi / 2)
    back = K.solve_ik(geom, target, -math.pi / 2, back=True)
    assert front is not None and back is not None
    assert abs(K.wrap(float(front[0] - back[0]))) == pytest.approx(math.pi)
    assert back[1] > 0  # leaning backwards
    assert np.linalg.norm(pad_midpoint(arm, back) - np.array(target)) < 1e-6


# --- seeded episodes in the real env -------------------------------------------------

VECTOR_SENSORS = ["proprioceptive", "ee_position", "target_position", "distance", "touch",
                  "ultrasonic", "object_position"]


def run(phase: str, seeds: list[int], **options: object) -> list[S.EpisodeResult]:
    import gymnasium as gym

    import tactile_rl.families.curricula  # noqa: F401
    from tactile_rl.families.curricula.registration import GYM_IDS

    env = gym.make(GYM_IDS[phase], sensors=VECTOR_SENSORS)
    try:
        controller = S.controller_for(env)
        return [S.run_episode(env, controller, seed, options=dict(options) or None,
                              stop_on_success=True) for seed in seeds]
    finally:
        env.close()


@pytest.mark.parametrize("phase", ["reach", "reach_hold"])
def test_scripted_reach_succeeds(phase: str) -> None:
    results = run(phase, [0, 1, 2])
    assert all(r.success for r in results), results


def test_scripted_grasp_lifts_the_cube() -> None:
    results = run("grasp", [0, 1], warm_start=False)
    assert all(r.success for r in results), results
    assert all(r.stages[:5] == ("approach", "descend", "close", "lift", "hold") for r in results)
    # 10 consecutive lifted steps can only come after the approach, descent and close
    assert all(r.steps > 40 for r in results)


def test_scripted_grasp_from_the_warm_start() -> None:
    (result,) = run("grasp", [3], warm_start=True)
    assert result.success and result.warm_start
    assert result.stages[0] == "close"


def test_scripted_pick_and_place_places_the_cube() -> None:
    # seed 4's destination lies past q_1's ±π stop from the cube: the over-the-shoulder grasp
    results = run("pick_place", [0, 4])
    assert all(r.success for r in results), results
    assert all("release" in r.stages for r in results)
    assert [r.over_shoulder for r in results] == [False, True]


def test_farthest_cube_needs_a_slight_tilt(geom: K.ArmGeometry) -> None:
    # the cube's farthest jittered spawn, the jitter square's far corner at
    # r = 0.20 + 0.02·√2 m, is out of straight-down reach
    far = (0.20 + 0.02 * math.sqrt(2), 0.0, 0.10)
    assert K.solve_ik(geom, far, -math.pi / 2) is None
    solved = K.solve_ik_any_pitch(geom, far, -math.pi / 2)
    assert solved is not None
    assert 0.0 < solved[1] + math.pi / 2 <= math.radians(10.0)


def test_scripted_pick_and_place_reward_terms_in_the_env() -> None:
    """The Table-3 terms as the env reports them on a solved episode: the lift bonus once,
    the placement bonus on the 5 still steps that end it, no fling, terms summing to the reward."""
    import gymnasium as gym

    import tactile_rl.families.curricula  # noqa: F401

    env = gym.make("TactileRL/Curricula-PickPlace-v0", sensors=["touch"])
    try:
        controller = S.controller_for(env)
        env.reset(seed=0)
        controller.reset()
        steps: list[tuple[float, dict[str, float]]] = []
        while True:
            action = controller.act(S.read_state(env)).astype(np.float32)
            _, reward, terminated, truncated, info = env.step(action)
            steps.append((float(reward), dict(info["reward_terms"])))
            if terminated or truncated:
                break
    finally:
        env.close()
    assert terminated and info["is_success"]
    for reward, terms in steps:
        assert sum(terms.values()) == pytest.approx(reward)
    bonus = [terms["lift_bonus"] for _, terms in steps]
    assert sum(bonus) == 100.0 and sum(b > 0 for b in bonus) == 1
    placement = [terms["placement"] for _, terms in steps]
    assert placement[-5:] == [1500.0] * 5
    assert all(terms["fling"] == 0.0 for _, terms in steps)
    assert sum(terms["transport"] for _, terms in steps) > 0.0  # the cube came closer
