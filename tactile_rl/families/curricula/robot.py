"""The 4-DoF arm with its mimic-coupled parallel-jaw gripper (``assets/arm4dof.urdf``).

Paper: ``shared/papers/sensor-curricula.txt``, Methods → Simulation Setup, Table 1.
:class:`Arm` talks to the physics only through :class:`~.world.World`'s client. Joint
vectors are in the URDF order ``q1 … q6`` (base yaw, shoulder, elbow, wrist, gripper,
gripper mimic), radians and radians per second; positions are in the world frame, in
metres.

Action: a ∈ [−1, 1]^5 — four arm joints and one gripper value — rescaled to joint
position targets by the paper's formula q_tgt = ½(q_hi + q_lo) + a·½(q_hi − q_lo).
The gripper value drives both fingers: finger 2 gets −q5 (the URDF's mimic).
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np

from tactile_rl.families.curricula.bullet import pb
from tactile_rl.families.curricula.world import (
    FRICTION_LATERAL,
    FRICTION_ROLLING,
    FRICTION_SPINNING,
    World,
)

JOINT_NAMES = ("q1_base_yaw", "q2_shoulder", "q3_elbow", "q4_wrist", "q5_gripper", "q6_gripper_mimic")
"""The six movable joints, in the order of every joint vector here."""
JOINT_LOWER_RAD = np.array([-math.pi, -2.182, -1.920, -2.094, 0.0, -math.pi / 2])
"""Lower joint limits (rad), Table 1."""
JOINT_UPPER_RAD = np.array([math.pi, 2.182, 1.571, 2.094, math.pi / 2, 0.0])
"""Upper joint limits (rad), Table 1."""
ACTION_LOWER_RAD = JOINT_LOWER_RAD[:5]
ACTION_UPPER_RAD = JOINT_UPPER_RAD[:5]
ACTION_MID_RAD = 0.5 * (ACTION_UPPER_RAD + ACTION_LOWER_RAD)
ACTION_HALF_RANGE_RAD = 0.5 * (ACTION_UPPER_RAD - ACTION_LOWER_RAD)
MAX_JOINT_VELOCITY_RAD_S = 1.5
"""ω_max: per-joint velocity cap (paper; the manufacturer's no-load 2π rad/s is not used)."""
JOINT_DAMPING = 0.5
"""ζ: joint damping of every movable joint (paper)."""
ARM_MOTOR_TORQUE_NM = 5.0
"""Maximum motor torque of the four arm joints (N·m). Not in the paper."""
GRIPPER_MOTOR_TORQUE_NM = 0.3
"""Maximum motor torque of each finger joint (N·m): about 7 N of pad force on a 3 cm cube.
Not in the paper."""
MIMIC_MAX_FORCE = 20.0
"""Strength of the gear constraint that couples the two fingers (Bullet units, N·m)."""
HOME_Q_RAD = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
"""Start pose (q1 … q4, gripper) outside warm starts: the URDF zero pose, arm upright, gripper closed."""
WARM_START_Q234_RAD = (-0.5, -0.7, 1.9)
"""The Grasp warm-start reaching pose (q2, q3, q4) of the paper's Scene Layout."""
GRIPPER_OPEN_RAD = math.pi / 2
"""θ_g of a fully open gripper."""
GRIPPER_CONTACT_RAD = 0.35
"""Finger angle at which the pads stand parallel and touch a 3 cm cube (the URDF's pad mount)."""

DEFAULT_URDF = str(resources.files("tactile_rl.families.curricula") / "assets" / "arm4dof.urdf")


def action_to_joint_targets(action: np.ndarray) -> np.ndarray:
    """Paper's rescaling, shape (5,) → (5,) joint targets (rad); the action is clipped to [−1, 1]."""
    a = np.asarray(action, dtype=np.float64)
    a = np.minimum(np.maximum(a, -1.0), 1.0)
    return ACTION_MID_RAD + a * ACTION_HALF_RANGE_RAD


class Arm:
    """The arm inside a :class:`World` (body name ``arm``): commands, joint and link readings.

    Link names: ``turntable, upper_arm, forearm, palm, finger_left, pad_left,
    finger_right, pad_right, camera_link, ultrasonic_link``.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        self.client = world.client
        self.uid = world.bodies["arm"]
        c = self.client
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {"base_link": -1}
        for j in range(pb.getNumJoints(self.uid, physicsClientId=c)):
            info = pb.getJointInfo(self.uid, j, physicsClientId=c)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
        self.joints = [self.joint_index[n] for n in JOINT_NAMES]
        self.pads = [self.link_index["pad_left"], self.link_index["pad_right"]]
        self.left_links = frozenset((self.link_index["finger_left"], self.link_index["pad_left"]))
        self.right_links = frozenset((self.link_index["finger_right"], self.link_index["pad_right"]))
        for j in self.joints:
            pb.changeDynamics(
                self.uid, j, jointDamping=JOINT_DAMPING, maxJointVelocity=MAX_JOINT_VELOCITY_RAD_S,
                linearDamping=0.0, angularDamping=0.0, physicsClientId=c,
            )
        for link in self.pads:
            pb.changeDynamics(
                self.uid, link, lateralFriction=FRICTION_LATERAL, spinningFriction=FRICTION_SPINNING,
                rollingFriction=FRICTION_ROLLING, physicsClientId=c,
            )
        if world.has("cube"):
            # Paper: only the fingers may touch the cube.
            finger_links = self.left_links | self.right_links
            others = [link for link in self.link_index.values() if link not in finger_links]
            world.disable_collisions("arm", others, "cube")
        # The mimic coupling: PyBullet ignores <mimic>, so a gear constraint ties q6 to −q5
        # (gear ratio 1 in Bullet's convention enforces q5 + q6 = 0), as the real arm's gears do.
        gear = pb.createConstraint(
            self.uid, self.joints[4], self.uid, self.joints[5], pb.JOINT_GEAR, [1, 0, 0],
            [0, 0, 0], [0, 0, 0], physicsClientId=c,
        )
        pb.changeConstraint(gear, gearRatio=1.0, maxForce=MIMIC_MAX_FORCE, erp=0.2, physicsClientId=c)
        self._forces = [ARM_MOTOR_TORQUE_NM] * 4 + [GRIPPER_MOTOR_TORQUE_NM] * 2

    # -- commands --------------------------------------------------------------

    def set_joint_targets(self, q_rad: np.ndarray) -> None:
        """Position targets (q1 … q4, gripper) in rad, shape (5,); the mimic finger gets −gripper.
        Each motor runs at most ω_max = 1.5 rad/s."""
        c, uid = self.client, self.uid
        q = np.asarray(q_rad, dtype=np.float64).tolist()
        q.append(-q[4])
        for j, target, force in zip(self.joints, q, self._forces, strict=True):
            pb.setJointMotorControl2(
                uid, j, pb.POSITION_CONTROL, targetPosition=target, force=force,
                maxVelocity=MAX_JOINT_VELOCITY_RAD_S, physicsClientId=c,
            )

    def reset_joints(self, q_rad: np.ndarray) -> None:
        """Teleport to (q1 … q4, gripper) in rad at rest, and hold that pose as the motor target."""
        q = [float(v) for v in q_rad]
        q.append(-q[4])
        for j, value in zip(self.joints, q, strict=True):
            pb.resetJointState(self.uid, j, value, 0.0, physicsClientId=self.client)
        self.set_joint_targets(np.asarray(q_rad))

    # -- readings --------------------------------------------------------------

    def joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (rad) and velocities (rad/s) of q1 … q6, each shape (6,)."""
        states = pb.getJointStates(self.uid, self.joints, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def grasp_point(self) -> np.ndarray:
        """x_grasp: the middle of the two finger pads (m, world), shape (3,). The
        end-effector position of every sensor and reward."""
        left, right = pb.getLinkStates(self.uid, self.pads, physicsClientId=self.client)
        a, b = left[4], right[4]
        return np.array([(a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5, (a[2] + b[2]) * 0.5])

    def grasp_point_fk(self) -> np.ndarray:
        """x_grasp recomputed from the current joint positions (after a reset, before any step)."""
        states = pb.getLinkStates(self.uid, self.pads, computeForwardKinematics=1, physicsClientId=self.client)
        return 0.5 * (np.array(states[0][4]) + np.array(states[1][4]))

    def finger_contacts(self, other: str) -> tuple[int, int, float, float]:
        """Contact points with body ``other``: (c_L, c_R, normal force left N, right N)."""
        n_left = n_right = 0
        f_left = f_right = 0.0
        for point in self.world.contact_points("arm", other):
            link = point[3]
            if link in self.left_links:
                n_left += 1
                f_left += point[9]
            elif link in self.right_links:
                n_right += 1
                f_right += point[9]
        return n_left, n_right, f_left, f_right
