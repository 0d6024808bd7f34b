"""The arm and its world: Table 1 joint ranges, damping, velocity cap, mimic coupling,
friction, the cube-collision filter, the action rescaling, and the Grasp warm-start geometry."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as pb
import pytest

from tactile_rl.families.curricula.robot import (
    DEFAULT_URDF,
    GRIPPER_CONTACT_RAD,
    JOINT_NAMES,
    WARM_START_Q234_RAD,
    Arm,
    action_to_joint_targets,
)
from tactile_rl.families.curricula.world import (
    CUBE_SPAWN_Z_M,
    SIM_HZ,
    World,
    resting_cube_centre,
    table_position,
)

TABLE_1 = {
    "q1_base_yaw": (-math.pi, math.pi),
    "q2_shoulder": (-2.182, 2.182),
    "q3_elbow": (-1.920, 1.571),
    "q4_wrist": (-2.094, 2.094),
    "q5_gripper": (0.0, math.pi / 2),
    "q6_gripper_mimic": (-math.pi / 2, 0.0),
}


@pytest.fixture()
def world() -> Iterator[World]:
    w = World(DEFAULT_URDF, with_cube=True, with_target=False)
    yield w
    w.close()


@pytest.fixture()
def arm(world: World) -> Arm:
    a = Arm(world)
    world.set_base_pose("source_table", table_position(0.0))
    world.set_base_pose("dest_table", table_position(1.5))
    return a


def test_joint_ranges_damping_and_velocity_are_table_1(arm: Arm) -> None:
    for name in JOINT_NAMES:
        info = pb.getJointInfo(arm.uid, arm.joint_index[name], physicsClientId=arm.client)
        lo, hi = TABLE_1[name]
        assert info[8] == pytest.approx(lo, abs=1e-6) and info[9] == pytest.approx(hi, abs=1e-6), name
        assert info[6] == pytest.approx(0.5), name  # joint damping ζ
        assert info[11] == pytest.approx(1.5), name  # max velocity (rad/s)


def test_physics_rate_is_240_hz(world: World) -> None:
    params = pb.getPhysicsEngineParameters(physicsClientId=world.client)
    assert params["fixedTimeStep"] == pytest.approx(1.0 / SIM_HZ)


def test_the_solver_keeps_pybullet_s_50_iterations_unless_told_otherwise(world: World) -> None:
    assert pb.getPhysicsEngineParameters(physicsClientId=world.client)["numSolverIterations"] == 50
    cheaper = World(DEFAULT_URDF, with_cube=True, with_target=False, solver_iterations=10)
    try:
        assert pb.getPhysicsEngineParameters(physicsClientId=cheaper.client)["numSolverIterations"] == 10
    finally:
        cheaper.close()


def test_pads_and_cube_friction(arm: Arm, world: World) -> None:
    for link in arm.pads:
        info = pb.getDynamicsInfo(arm.uid, link, physicsClientId=arm.client)
        assert (info[1], info[6], info[7]) == pytest.approx((2.0, 0.05, 0.3))  # lateral, rolling, spinning
    info = pb.getDynamicsInfo(world.bodies["cube"], -1, physicsClientId=world.client)
    assert (info[1], info[6], info[7]) == pytest.approx((2.0, 0.05, 0.3))


def test_action_rescaling_is_the_papers_formula() -> None:
    lo = np.array([TABLE_1[n][0] for n in JOINT_NAMES[:5]])
    hi = np.array([TABLE_1[n][1] for n in JOINT_NAMES[:5]])
    np.testing.assert_allclose(action_to_joint_targets(-np.ones(5)), lo)
    np.testing.assert_allclose(action_to_joint_targets(np.ones(5)), hi)
    np.testing.assert_allclose(action_to_joint_targets(np.zeros(5)), 0.5 * (lo + hi))
    a = np.array([0.3, -0.2, 0.9, -1.0, 0.5])
    np.testing.assert_allclose(action_to_joint_targets(a), lo + 0.5 * (a + 1.0) * (hi - lo))
    # out-of-range actions are clipped to the joint limits
    np.testing.assert_allclose(action_to_joint_targets(np.full(5, 3.0)), hi)


def test_velocity_cap_and_ten_substeps(arm: Arm, world: World) -> None:
    arm.reset_joints(np.zeros(5))
    arm.set_joint_targets(np.array([3.0, 0.0, 0.0, 0.0, 0.0]))  # far away: the motor runs at its cap
    positions = []
    speeds = []
    for _ in range(12):
        world.step()  # one control step = 10 × 1/240 s
        q, qd = arm.joint_states()
        positions.append(q[0])
        speeds.append(abs(qd[0]))
    assert max(speeds) <= 1.5 + 1e-3
    # at the cap a control step of 1/24 s moves q1 by 1.5/24 rad
    assert positions[-1] - positions[-2] == pytest.approx(1.5 / 24, rel=0.02)


def test_one_value_drives_both_fingers(arm: Arm, world: World) -> None:
    arm.reset_joints(np.zeros(5))
    for target in (1.2, 0.4):
        arm.set_joint_targets(np.array([0.0, 0.0, 0.0, 0.0, target]))
        for _ in range(30):
            world.step()
        q, _ = arm.joint_states()
        assert q[4] == pytest.approx(target, abs=0.01)
        assert q[5] == pytest.approx(-q[4], abs=0.005)


def test_only_fingers_collide_with_the_cube(arm: Arm, world: World) -> None:
    arm.reset_joints(np.zeros(5))
    # Put the cube inside the upright upper arm and forearm: no contact may be generated.
    for z in (0.12, 0.20, 0.30):
        world.set_base_pose("cube", np.array([0.0, 0.0, z]))
        pb.performCollisionDetection(physicsClientId=world.client)
        assert world.contact_points("arm", "cube") == ()
    # Between the closing pads it is touched, by finger links only.
    finger = arm.left_links | arm.right_links
    pose = np.array([0.0, *WARM_START_Q234_RAD, GRIPPER_CONTACT_RAD])
    arm.reset_joints(pose)
    g = arm.grasp_point_fk()
    pose[4] = math.pi / 2
    arm.reset_joints(pose)
    world.set_base_pose("cube", np.array([g[0], g[1], CUBE_SPAWN_Z_M]))
    arm.set_joint_targets(np.array([0.0, *WARM_START_Q234_RAD, 0.0]))
    for _ in range(25):
        world.step()
    points = world.contact_points("arm", "cube")
    assert points and {p[3] for p in points} <= finger
    n_left, n_right, f_left, f_right = arm.finger_contacts("cube")
    assert n_left > 0 and n_right > 0 and f_left > 1.0 and f_right > 1.0


def test_warm_start_pose_puts_the_grasp_point_over_the_cube(arm: Arm) -> None:
    arm.reset_joints(np.array([0.0, *WARM_START_Q234_RAD, GRIPPER_CONTACT_RAD]))
    g = arm.grasp_point_fk()
    assert math.hypot(g[0], g[1]) == pytest.approx(0.20, abs=0.005)
    assert g[2] == pytest.approx(CUBE_SPAWN_Z_M, abs=0.005)


def test_closed_grip_lifts_the_cube(arm: Arm, world: World) -> None:
    pose = np.array([0.0, *WARM_START_Q234_RAD, GRIPPER_CONTACT_RAD])
    arm.reset_joints(pose)
    g = arm.grasp_point_fk()
    pose[4] = math.pi / 2
    arm.reset_joints(pose)
    world.set_base_pose("cube", np.array([g[0], g[1], CUBE_SPAWN_Z_M]))
    arm.set_joint_targets(np.array([0.0, *WARM_START_Q234_RAD, 0.0]))
    for _ in range(25):
        world.step()
    arm.set_joint_targets(np.array([0.0, -0.3, -0.5, 1.5, 0.0]))
    for _ in range(30):
        world.step()
    assert world.base_position("cube")[2] > CUBE_SPAWN_Z_M + 0.05
    q, _ = arm.joint_states()
    assert q[4] < 1.0  # θ_g < θ_close: a valid grasp
    n_left, n_right, _, _ = arm.finger_contacts("cube")
    assert n_left > 0 and n_right > 0


def test_restore_returns_to_the_snapshot(arm: Arm, world: World) -> None:
    world.snapshot()
    arm.set_joint_targets(np.array([1.0, -0.5, 0.5, 0.5, 1.0]))
    for _ in range(10):
        world.step()
    world.restore()
    q, qd = arm.joint_states()
    np.testing.assert_allclose(q, 0.0, atol=1e-9)
    np.testing.assert_allclose(qd, 0.0, atol=1e-9)


def test_table_and_destination_positions() -> None:
    p = table_position(math.pi / 2)
    assert p[0] == pytest.approx(0.0, abs=1e-12) and p[1] == pytest.approx(0.20)
    d = resting_cube_centre(0.0)
    np.testing.assert_allclose(d, [0.20, 0.0, CUBE_SPAWN_Z_M])
