"""Kinematics of the 4-DoF arm: analytic inverse kinematics and the action rescaling.

Kinematics. The arm is a yaw joint q_1 about the vertical base axis followed by three
pitch joints q_2, q_3, q_4 whose axes are parallel and horizontal, so every link beyond
the base moves in one vertical plane that q_1 turns. :class:`ArmGeometry` describes that
plane (shoulder position, link vectors at q = 0, the sign of each joint axis) and is read
from the robot itself (:meth:`ArmGeometry.from_points`, fed by the URDF's joint frames at
q = 0, :func:`arm_geometry_from_urdf`), so the IK makes no assumption about the URDF's
zero pose or axis signs. Given a grasp-point target and a tool pitch ψ (the angle of the
wrist → grasp-point vector in the arm's plane, −π/2 pointing straight down),
:func:`solve_ik` solves the two-link shoulder / elbow triangle in closed form and leaves
q_4 to set ψ.

Actions. :func:`action_from_targets` inverts the paper's rescaling
``q_tgt = ½(q_hi + q_lo) + a·½(q_hi − q_lo)`` to the action a ∈ [−1, 1]^5.

Pure geometry (NumPy; PyBullet only inside :func:`arm_geometry_from_urdf`); the scripted
controller (``scripted``) drives the arm with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ARM_JOINTS = 4
"""q_1 … q_4; the fifth action drives the gripper."""

Vector = Sequence[float] | np.ndarray
"""A point, direction or joint vector (floats)."""


def wrap(angle: float) -> float:
    """Wrap an angle to [−π, π)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class ArmGeometry:
    """The arm as the IK sees it: a base yaw and a planar three-link pitch chain.

    Plane coordinates are ``(r, h)``: r along the arm's radial direction, h up, both in
    metres, measured from the base axis at world height 0. Link angles are absolute
    in-plane angles (0 along +r, +π/2 up).
    """

    shoulder_rh: tuple[float, float]
    """q_2's axis position in plane coordinates (m)."""
    link_lengths: tuple[float, float, float]
    """L_2 (shoulder → elbow), L_3 (elbow → wrist), L_4 (wrist → grasp point), in m."""
    link_angles0: tuple[float, float, float]
    """Absolute in-plane angle of each of those three links at q = 0 (rad)."""
    pitch_signs: tuple[float, float, float]
    """+1 where raising q_2, q_3, q_4 turns the link towards +h from +r, −1 otherwise."""
    yaw_sign: float
    """+1 if q_1 turns counter-clockwise seen from above, −1 otherwise."""
    yaw0: float
    """World azimuth of the arm's +r direction at q_1 = 0 (rad)."""
    lateral_m: float
    """Sideways offset of the pitch plane from the base axis (m), positive to the left of +r."""
    lower: tuple[float, float, float, float, float]
    """Lower limits of q_1 … q_4 and the gripper (rad)."""
    upper: tuple[float, float, float, float, float]
    """Upper limits of q_1 … q_4 and the gripper (rad)."""

    @staticmethod
    def from_points(
        base_axis_point: Vector,
        base_axis: Vector,
        joint_points: Sequence[Vector],
        joint_axes: Sequence[Vector],
        grasp_point: Vector,
        lower: Vector,
        upper: Vector,
    ) -> ArmGeometry:
        """Build the geometry from world-frame points measured with every joint at 0.

        ``base_axis_point``/``base_axis``: a point on q_1's axis and its direction.
        ``joint_points``/``joint_axes``: a point on each of q_2, q_3, q_4's axes and their
        directions (the three must be parallel and horizontal). ``grasp_point``: the middle
        of the finger pads. ``lower``/``upper``: five limits (q_1 … q_4, gripper).
        """
        z_axis = np.asarray(base_axis, dtype=float)
        z_axis = z_axis / np.linalg.norm(z_axis)
        if abs(z_axis[2]) < 0.99:
            raise ValueError("q_1's axis must be vertical for the planar IK")
        yaw_sign = 1.0 if z_axis[2] > 0 else -1.0
        n = np.asarray(joint_axes[0], dtype=float)
        n = n / np.linalg.norm(n)
        for axis in joint_axes[1:]:
            a = np.asarray(axis, dtype=float)
            if abs(abs(float(a @ n)) / np.linalg.norm(a) - 1.0) > 1e-3:
                raise ValueError("q_2, q_3, q_4 axes must be parallel for the planar IK")
        if abs(n[2]) > 1e-3:
            raise ValueError("pitch axes must be horizontal")
        up = np.array([0.0, 0.0, 1.0])
        base = np.asarray(base_axis_point, dtype=float)
        g = np.asarray(grasp_point, dtype=float)
        # +r: horizontal, perpendicular to the pitch axes. Either of the two choices gives
        # a consistent model, since the signs and zero angles are measured against it.
        radial = np.cross(up, n)
        normal = np.cross(radial, up)  # rotation about +normal turns +r towards +h

        def plane(p: Vector) -> tuple[float, float]:
            d = np.asarray(p, dtype=float) - base
            return float(d @ radial), float(np.asarray(p, dtype=float)[2])

        pts = [plane(p) for p in joint_points] + [plane(grasp_point)]
        lengths = []
        angles = []
        for (r0, h0), (r1, h1) in zip(pts[:-1], pts[1:], strict=True):
            lengths.append(math.hypot(r1 - r0, h1 - h0))
            angles.append(math.atan2(h1 - h0, r1 - r0))
        signs = tuple(1.0 if float(np.asarray(a, dtype=float) @ normal) > 0 else -1.0
                      for a in joint_axes)
        left = np.cross(up, radial)
        lateral = float((g - base) @ left)
        return ArmGeometry(
            shoulder_rh=pts[0],
            link_lengths=(lengths[0], lengths[1], lengths[2]),
            link_angles0=(angles[0], angles[1], angles[2]),
            pitch_signs=(signs[0], signs[1], signs[2]),
            yaw_sign=yaw_sign,
            yaw0=math.atan2(radial[1], radial[0]),
            lateral_m=lateral,
            lower=tuple(float(v) for v in lower),  # type: ignore[arg-type]
            upper=tuple(float(v) for v in upper),  # type: ignore[arg-type]
        )

    # -- forward kinematics ---------------------------------------------------------

    def link_angles(self, q: Vector) -> tuple[float, float, float]:
        """Absolute in-plane angles of links 2, 3, 4 at joint angles ``q`` (q_1 … q_4)."""
        s2, s3, s4 = self.pitch_signs
        a2 = self.link_angles0[0] + s2 * q[1]
        a3 = self.link_angles0[1] + s2 * q[1] + s3 * q[2]
        a4 = self.link_angles0[2] + s2 * q[1] + s3 * q[2] + s4 * q[3]
        return a2, a3, a4

    def forward(self, q: Vector) -> np.ndarray:
        """Grasp-point world position (m), shape (3,), at joint angles q_1 … q_4."""
        r, h = self.shoulder_rh
        for length, angle in zip(self.link_lengths, self.link_angles(q), strict=True):
            r += length * math.cos(angle)
            h += length * math.sin(angle)
        yaw = self.yaw0 + self.yaw_sign * q[0]
        c, s = math.cos(yaw), math.sin(yaw)
        # +r and "left" directions in the world after the base turned by q_1
        return np.array([r * c - self.lateral_m * s, r * s + self.lateral_m * c, h])

    def in_limits(self, q: Vector, margin: float = 0.0) -> bool:
        """Whether q_1 … q_4 lie inside their limits shrunk by ``margin`` (rad)."""
        return all(
            self.lower[i] + margin <= q[i] <= self.upper[i] - margin for i in range(ARM_JOINTS)
        )


def _fit_limits(angle: float, lo: float, hi: float) -> float | None:
    """``angle`` or a 2π-equivalent of it inside [lo, hi], else None."""
    for k in (0.0, -2 * math.pi, 2 * math.pi):
        a = angle + k
        if lo - 1e-6 <= a <= hi + 1e-6:
            return min(max(a, lo), hi)
    return None


def solve_ik(
    geom: ArmGeometry,
    target: Vector,
    tool_pitch: float,
    elbow_up: bool = True,
    back: bool = False,
) -> np.ndarray | None:
    """Joint angles q_1 … q_4 (rad, shape (4,)) that put the grasp point at ``target``
    (world, m) with the wrist → grasp-point link at in-plane angle ``tool_pitch`` (rad);
    None if unreachable or outside the joint limits. Tries the requested elbow branch
    first, then the other.

    ``back``: reach over the shoulder — the base turns to face away from the target
    (q_1 differs by π) and the arm leans backwards, ``tool_pitch`` then being measured in
    the turned plane (−π/2 is still straight down). Both reach every azimuth; they differ
    in which way q_1 has to turn, which matters because q_1 stops at ±π.
    """
    x, y, z = (float(v) for v in target)
    horiz = math.hypot(x, y)
    if horiz <= abs(geom.lateral_m):
        return None
    r = math.sqrt(horiz * horiz - geom.lateral_m * geom.lateral_m)
    if back:
        r = -r
        tool_pitch = math.pi - tool_pitch
    yaw = math.atan2(y, x) - math.atan2(geom.lateral_m, r)
    q1 = _fit_limits(geom.yaw_sign * wrap(yaw - geom.yaw0), geom.lower[0], geom.upper[0])
    if q1 is None:
        return None
    l2, l3, l4 = geom.link_lengths
    wr = r - l4 * math.cos(tool_pitch) - geom.shoulder_rh[0]
    wh = z - l4 * math.sin(tool_pitch) - geom.shoulder_rh[1]
    dist2 = wr * wr + wh * wh
    cos_b = (dist2 - l2 * l2 - l3 * l3) / (2 * l2 * l3)
    if abs(cos_b) > 1.0:
        return None
    s2, s3, s4 = geom.pitch_signs
    a20, a30, a40 = geom.link_angles0
    # elbow up: the elbow lies above the shoulder → wrist line (its side flips when the
    # line points backwards, r < 0)
    up_sign = -1.0 if wr >= 0 else 1.0
    for up in (elbow_up, not elbow_up):
        beta = up_sign * math.acos(cos_b) if up else -up_sign * math.acos(cos_b)
        a2 = math.atan2(wh, wr) - math.atan2(l3 * math.sin(beta), l2 + l3 * math.cos(beta))
        a3 = a2 + beta
        q2 = _fit_limits(s2 * (a2 - a20), geom.lower[1], geom.upper[1])
        if q2 is None:
            continue
        q3 = _fit_limits(s3 * (a3 - a30 - s2 * q2), geom.lower[2], geom.upper[2])
        if q3 is None:
            continue
        q4 = _fit_limits(s4 * (tool_pitch - a40 - s2 * q2 - s3 * q3), geom.lower[3], geom.upper[3])
        if q4 is None:
            continue
        return np.array([q1, q2, q3, q4])
    return None


def solve_ik_any_pitch(
    geom: ArmGeometry,
    target: Vector,
    preferred_pitch: float,
    pitch_range: tuple[float, float] = (-math.pi / 2, math.pi / 4),
    step: float = math.radians(2.5),
    back: bool = False,
) -> tuple[np.ndarray, float] | None:
    """:func:`solve_ik` at the reachable tool pitch closest to ``preferred_pitch``
    within ``pitch_range`` (searched in ``step`` increments); ``(q, pitch)`` or None."""
    lo, hi = pitch_range
    n = int(round((hi - lo) / step))
    candidates = sorted((lo + i * step for i in range(n + 1)),
                        key=lambda p: abs(p - preferred_pitch))
    for pitch in [preferred_pitch, *candidates]:
        q = solve_ik(geom, target, pitch, back=back)
        if q is not None:
            return q, pitch
    return None


def action_from_targets(
    q_targets: Vector, lower: Vector, upper: Vector
) -> np.ndarray:
    """Invert the paper's rescaling q_tgt = ½(q_hi + q_lo) + a·½(q_hi − q_lo):
    a = (q_tgt − ½(q_hi + q_lo)) / (½(q_hi − q_lo)), clipped to [−1, 1]. Shapes (5,)."""
    q = np.asarray(q_targets, dtype=float)
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    return np.clip((q - 0.5 * (hi + lo)) / (0.5 * (hi - lo)), -1.0, 1.0)


# ---------------------------------------------------------------------------
# Reading the geometry from the URDF
# ---------------------------------------------------------------------------

ARM_JOINT_NAMES = ("q1_base_yaw", "q2_shoulder", "q3_elbow", "q4_wrist")
"""The URDF's arm joints, in action order."""
GRIPPER_JOINT_NAMES = ("q5_gripper", "q6_gripper_mimic")
"""The finger joint and its mimic (driven to minus the gripper angle)."""
PAD_LINK_NAMES = ("pad_left", "pad_right")
"""Finger-pad links; the grasp point is the middle of their frames (the pads' inner faces)."""
GRASP_CLOSE_ANGLE_RAD = 0.35
"""Gripper angle at which the pads stand parallel on the 3 cm cube (URDF comment); the IK
places the grasp point as it will be once the fingers close there."""


def arm_geometry_from_urdf(
    urdf_path: str, gripper_angle_rad: float = GRASP_CLOSE_ANGLE_RAD
) -> ArmGeometry:
    """Measure :class:`ArmGeometry` from the URDF in a private PyBullet DIRECT client, with
    q = 0 and the fingers at ``gripper_angle_rad`` (the grasp point moves as they close)."""
    from tactile_rl.families.curricula.bullet import pb

    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(urdf_path, useFixedBase=True, physicsClientId=client)
        joints: dict[str, int] = {}
        links: dict[str, int] = {}
        lower: dict[str, float] = {}
        upper: dict[str, float] = {}
        for j in range(pb.getNumJoints(body, physicsClientId=client)):
            info = pb.getJointInfo(body, j, physicsClientId=client)
            name = info[1].decode()
            joints[name] = j
            links[info[12].decode()] = j
            lower[name], upper[name] = float(info[8]), float(info[9])
        pb.resetJointState(body, joints[GRIPPER_JOINT_NAMES[0]], gripper_angle_rad,
                           physicsClientId=client)
        pb.resetJointState(body, joints[GRIPPER_JOINT_NAMES[1]], -gripper_angle_rad,
                           physicsClientId=client)

        def frame(name: str) -> tuple[np.ndarray, np.ndarray]:
            state = pb.getLinkState(body, joints[name], physicsClientId=client)
            rot = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            axis = np.array(pb.getJointInfo(body, joints[name], physicsClientId=client)[13])
            return np.array(state[4]), rot @ axis

        frames = [frame(n) for n in ARM_JOINT_NAMES]
        pads = [np.array(pb.getLinkState(body, links[n], physicsClientId=client)[4])
                for n in PAD_LINK_NAMES]
        names = (*ARM_JOINT_NAMES, GRIPPER_JOINT_NAMES[0])
        return ArmGeometry.from_points(
            frames[0][0], frames[0][1], [f[0] for f in frames[1:]], [f[1] for f in frames[1:]],
            (pads[0] + pads[1]) / 2, [lower[n] for n in names], [upper[n] for n in names],
        )
    finally:
        pb.disconnect(client)
