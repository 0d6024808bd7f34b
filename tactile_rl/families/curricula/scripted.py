"""A scripted controller for the 4-DoF arm: a grasp state machine on top of the analytic IK.

Its job is trust: if it solves Reach, Grasp and Pick-and-Place in this simulator, the
fingers can hold, lift and place the cube, and a learner that fails cannot blame the
world. Success rates over 50 seeded episodes per phase: ``studies/curricula_scripted.py``.
The inverse kinematics and the action rescaling it uses are in ``kinematics``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tactile_rl.families.curricula.kinematics import (
    ARM_JOINTS,
    ArmGeometry,
    action_from_targets,
    arm_geometry_from_urdf,
    solve_ik,
    solve_ik_any_pitch,
    wrap,
)

# ---------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------

TOP_DOWN = -math.pi / 2
"""Tool pitch of a gripper pointing straight down."""
GRIPPER_OPEN_CMD_RAD = 0.8
"""Gripper target while approaching (rad): a 6.4 cm gap between the pads, wide enough for
the cube's 4.2 cm diagonal, and only 7 control steps from closing on it."""
GRIPPER_CLOSED_CMD_RAD = 0.0
"""Gripper target while holding (rad): the motor squeezes at its full torque."""
APPROACH_HEIGHT_M = 0.06
"""Height above the cube centre from which the gripper descends (m)."""
LIFT_HEIGHT_M = 0.08
"""How high the cube is carried above where it rested (m); clears Grasp's 5 cm."""
PLACE_CLEARANCE_M = 0.004
"""Cube-centre height above its resting height at release (m)."""
CARTESIAN_STEP_M = 0.004
"""Grasp-point travel per control step on vertical moves (m; ≈ 0.1 m/s at 24 Hz)."""
TRANSPORT_RATE_RAD = 0.03
"""Largest change of a joint target per control step while carrying the cube (rad;
0.72 rad/s, half of ω_max, so the swing does not shake the cube loose)."""
YAW_MARGIN_RAD = 0.1
"""Pick-and-Place grasps facing the cube only if q_1's turn to the destination then ends at
least this far inside its ±π stops (rad); otherwise over the shoulder."""
SETTLED_RAD = 0.03
"""Largest joint error (rad) at which a joint-space move counts as arrived."""


@dataclass(frozen=True)
class ControllerInput:
    """What the controller reads each step (privileged state, world frame, m and rad)."""

    q: np.ndarray
    """q_1 … q_4 and the gripper angle θ_g, shape (5,)."""
    grasp_point: np.ndarray
    """x_grasp, shape (3,)."""
    target: np.ndarray | None = None
    """Reach target centre, shape (3,); None without one."""
    cube: np.ndarray | None = None
    """Cube centre, shape (3,); None without a cube."""
    destination: np.ndarray | None = None
    """x_dest: cube centre resting at the middle of the destination table, shape (3,)."""
    contacts: tuple[int, int] = (0, 0)
    """(c_L, c_R): finger contact points with the cube."""


class ScriptedController:
    """IK plus a grasp state machine for one phase; ``reset()`` per episode, then
    ``act(state) -> a`` each step.

    Reach phases go straight to the target. Grasp: approach above → descend → close
    → lift → hold. Pick-and-Place continues: transport → lower → open → retreat.
    A grasp that comes up empty, or a cube lost in transport, restarts the approach.
    ``stage`` names the current step of the machine (for logs and tests).
    """

    def __init__(self, geom: ArmGeometry, phase: str) -> None:
        if phase not in ("reach", "reach_hold", "grasp", "pick_place"):
            raise ValueError(f"unknown phase {phase!r}; valid: reach, reach_hold, grasp, pick_place")
        self.geom = geom
        self.phase = phase
        self.reset()

    @property
    def over_shoulder(self) -> bool:
        """Whether this episode's grasp reaches over the shoulder."""
        return self._back

    def reset(self) -> None:
        self.stage = "approach"
        self._waypoints: list[np.ndarray] = []
        self._q_cmd: np.ndarray | None = None
        self._gripper = GRIPPER_OPEN_CMD_RAD
        self._timer = 0
        self._pitch = TOP_DOWN
        self._grasp_z = 0.0
        self._back = False
        self._last_gripper = math.nan

    # -- helpers ------------------------------------------------------------------

    def _ik(self, point: np.ndarray) -> np.ndarray | None:
        q = solve_ik(self.geom, point, self._pitch, back=self._back)
        if q is None:
            found = solve_ik_any_pitch(self.geom, point, self._pitch, back=self._back)
            if found is None:
                return None
            q, self._pitch = found
        return q

    def _line(self, start: np.ndarray, end: np.ndarray, step: float = CARTESIAN_STEP_M) -> None:
        """Queue Cartesian waypoints from ``start`` to ``end`` (grasp point, m), one per step.
        The tool pitch is chosen at ``end`` (the tighter point) and kept on the way."""
        found = solve_ik_any_pitch(self.geom, end, TOP_DOWN, back=self._back)
        if found is not None:
            self._pitch = found[1]
        n = max(1, int(math.ceil(float(np.linalg.norm(end - start)) / step)))
        self._waypoints = [start + (end - start) * (i / n) for i in range(1, n + 1)]

    def _follow(self) -> bool:
        """Command the next queued waypoint; True once the queue is empty."""
        if self._waypoints:
            q = self._ik(self._waypoints.pop(0))
            if q is not None:
                self._q_cmd = q
        return not self._waypoints

    def _action(self) -> np.ndarray:
        q = self._q_cmd if self._q_cmd is not None else np.zeros(ARM_JOINTS)
        return action_from_targets(np.r_[q, self._gripper], self.geom.lower, self.geom.upper)

    def _goto(self, s: ControllerInput, point: np.ndarray, rate: float | None = None) -> bool:
        """Joint-space move towards the IK of ``point``; with ``rate`` the command advances at
        most that much per step. True once the joints are within :data:`SETTLED_RAD`."""
        goal = self._ik(point)
        if goal is None:
            return True
        current = self._q_cmd
        if current is not None:
            # of q_1's 2π-equivalents inside its limits take the one nearest the command, so a
            # goal on the ±π stop does not flip sides from one step to the next
            options = [goal[0] + k for k in (0.0, -2 * math.pi, 2 * math.pi)
                       if self.geom.lower[0] - 1e-6 <= goal[0] + k <= self.geom.upper[0] + 1e-6]
            goal[0] = min(options, key=lambda v: abs(v - float(current[0])))
        if rate is None or self._q_cmd is None:
            self._q_cmd = goal
        else:
            # no wrapping of q_1: it stops at ±π, so the way round is the direct one
            self._q_cmd = self._q_cmd + np.clip(goal - self._q_cmd, -rate, rate)
        return bool(np.max(np.abs(s.q[:ARM_JOINTS] - goal)) < SETTLED_RAD)

    # -- the machine --------------------------------------------------------------

    def act(self, s: ControllerInput) -> np.ndarray:
        """The action a ∈ [−1, 1]^5 for this step."""
        if self._q_cmd is None:
            self._q_cmd = np.array(s.q[:ARM_JOINTS], dtype=float)
        if self.phase in ("reach", "reach_hold"):
            assert s.target is not None, "reach phases need the target position"
            self._pitch = TOP_DOWN
            found = solve_ik_any_pitch(self.geom, s.target, -math.pi / 4,
                                       pitch_range=(-math.pi / 2, math.pi / 2))
            if found is not None:
                self._q_cmd = found[0]
            self._gripper = GRIPPER_CLOSED_CMD_RAD
            self.stage = "reach"
            return self._action()
        getattr(self, "_" + self.stage)(s)
        return self._action()

    @staticmethod
    def _cube(s: ControllerInput) -> np.ndarray:
        if s.cube is None:
            raise ValueError("grasp phases need the cube position in ControllerInput")
        return s.cube

    def _choose_reach_side(self, s: ControllerInput) -> None:
        """Pick-and-Place: grasp facing the cube, or over the shoulder, whichever lets q_1
        turn from the cube to the destination without running into its ±π stop."""
        self._back = False
        if self.phase != "pick_place" or s.destination is None:
            return
        turn = wrap(math.atan2(s.destination[1], s.destination[0])
                    - math.atan2(self._cube(s)[1], self._cube(s)[0]))
        margins: dict[bool, float] = {}
        for back in (False, True):
            found = solve_ik_any_pitch(self.geom, self._cube(s), TOP_DOWN, back=back)
            if found is not None:
                q1_end = found[0][0] + self.geom.yaw_sign * turn
                # how far inside q_1's limits the turn to the destination ends (rad)
                margins[back] = min(q1_end - self.geom.lower[0], self.geom.upper[0] - q1_end)
        if margins.get(False, -math.inf) >= YAW_MARGIN_RAD:
            self._back = False
        elif margins:
            self._back = max(margins, key=lambda k: margins[k])

    def _approach(self, s: ControllerInput) -> None:
        if self._timer == 0:
            self._choose_reach_side(s)
            offset = s.grasp_point - self._cube(s)
            if math.hypot(offset[0], offset[1]) < 0.01 and -0.005 < offset[2] < 0.04:
                # the Grasp warm start: the open fingers already straddle the cube
                self._grasp_z = float(self._cube(s)[2])
                self.stage = "close"
                self._close(s)
                return
        self._gripper = GRIPPER_OPEN_CMD_RAD
        above = self._cube(s) + np.array([0.0, 0.0, APPROACH_HEIGHT_M])
        self._timer += 1
        if self._goto(s, above) or self._timer > 80:
            self._timer = 0
            self._grasp_z = float(self._cube(s)[2])
            self._line(above, self._cube(s).copy())
            self.stage = "descend"

    def _descend(self, s: ControllerInput) -> None:
        if self._follow():
            self._timer += 1
            if self._timer >= 3:
                self._timer = 0
                self.stage = "close"

    def _close(self, s: ControllerInput) -> None:
        """Squeeze until both fingers touch and the gripper has stopped moving."""
        self._gripper = GRIPPER_CLOSED_CMD_RAD
        self._timer += 1
        theta = float(s.q[4])
        stopped = abs(theta - self._last_gripper) < 0.005
        self._last_gripper = theta
        if (min(s.contacts) > 0 and stopped and self._timer >= 3) or self._timer >= 25:
            self._timer = 0
            self._last_gripper = math.nan
            if min(s.contacts) > 0:
                start = s.grasp_point.copy()
                self._line(start, start + np.array([0.0, 0.0, LIFT_HEIGHT_M]))
                self.stage = "lift"
            else:
                self.stage = "approach"

    def _lift(self, s: ControllerInput) -> None:
        if self._follow():
            lifted = float(self._cube(s)[2]) - self._grasp_z
            if lifted < 0.5 * LIFT_HEIGHT_M or min(s.contacts) == 0:
                self.stage = "approach"
            elif self.phase == "grasp":
                self.stage = "hold"
            else:
                self.stage = "transport"

    def _hold(self, s: ControllerInput) -> None:
        if min(s.contacts) == 0 and float(self._cube(s)[2]) - self._grasp_z < 0.02:
            self.stage = "approach"

    def _transport(self, s: ControllerInput) -> None:
        assert s.destination is not None, "pick-and-place needs the destination"
        if min(s.contacts) == 0:
            self.stage = "approach"
            return
        # carry the grasp point to above the destination, keeping the cube's lift
        offset = s.grasp_point - self._cube(s)
        over = s.destination + offset + np.array([0.0, 0.0, LIFT_HEIGHT_M])
        if self._goto(s, over, rate=TRANSPORT_RATE_RAD):
            low = s.destination + offset + np.array([0.0, 0.0, PLACE_CLEARANCE_M])
            self._line(s.grasp_point.copy(), low, step=0.6 * CARTESIAN_STEP_M)
            self.stage = "lower"

    def _lower(self, s: ControllerInput) -> None:
        if self._follow():
            self._timer += 1
            if self._timer >= 3:
                self._timer = 0
                self.stage = "release"

    def _release(self, s: ControllerInput) -> None:
        self._gripper = GRIPPER_OPEN_CMD_RAD
        self._timer += 1
        if self._timer >= 8:
            self._timer = 0
            start = s.grasp_point.copy()
            self._line(start, start + np.array([0.0, 0.0, APPROACH_HEIGHT_M]))
            self.stage = "retreat"

    def _retreat(self, s: ControllerInput) -> None:
        self._follow()


# ---------------------------------------------------------------------------
# Driving the env
# ---------------------------------------------------------------------------


def read_state(env: object) -> ControllerInput:
    """The controller's privileged view of a :class:`~.env.CurriculaEnv` (or a wrapper of one)."""
    u = env.unwrapped  # type: ignore[attr-defined]
    q, _ = u.arm.joint_states()
    has_cube = u.world.has("cube")
    cube = u.world.base_position("cube") if has_cube else None
    contacts = u.arm.finger_contacts("cube")[:2] if has_cube else (0, 0)
    return ControllerInput(
        q=q[:5],
        grasp_point=u.arm.grasp_point_fk(),
        target=u.target if u.phase in ("reach", "reach_hold") else None,
        cube=cube,
        destination=u.destination if u.phase == "pick_place" else None,
        contacts=(int(contacts[0]), int(contacts[1])),
    )


@dataclass(frozen=True)
class EpisodeResult:
    """One scripted episode."""

    seed: int
    success: bool
    """``info["is_success"]`` at the episode's end: the phase's criterion held at some step."""
    steps: int
    """Control steps taken (the episode ended: success in Pick-and-Place, a drop, or its length)."""
    ret: float
    """Undiscounted return."""
    warm_start: bool
    """Grasp: the episode began in the warm-start pose."""
    stages: tuple[str, ...]
    """The controller's stages, in the order entered."""
    over_shoulder: bool = False
    """Pick-and-Place: the cube was grasped reaching over the shoulder (q_1 turned by π)."""


def run_episode(
    env: object,
    controller: ScriptedController,
    seed: int,
    options: dict[str, object] | None = None,
    stop_on_success: bool = False,
) -> EpisodeResult:
    """Reset ``env`` with ``seed`` (and reset ``options``) and let ``controller`` act until
    the episode ends, or, with ``stop_on_success``, until the success criterion first holds."""
    _, info = env.reset(seed=seed, options=options)  # type: ignore[attr-defined]
    controller.reset()
    warm = bool(info.get("warm_start", False))
    stages: list[str] = []
    ret = 0.0
    steps = 0
    while True:
        action = controller.act(read_state(env)).astype(np.float32)
        if not stages or stages[-1] != controller.stage:
            stages.append(controller.stage)
        _, reward, terminated, truncated, info = env.step(action)  # type: ignore[attr-defined]
        ret += float(reward)
        steps += 1
        if terminated or truncated or (stop_on_success and info["is_success"]):
            break
    return EpisodeResult(seed, bool(info["is_success"]), steps, ret, warm, tuple(stages),
                         controller.over_shoulder)


def controller_for(env: object) -> ScriptedController:
    """A controller for the env's phase, its geometry read from the env's URDF."""
    from tactile_rl.families.curricula.robot import DEFAULT_URDF

    u = env.unwrapped  # type: ignore[attr-defined]
    return ScriptedController(_geometry(getattr(u, "urdf_path", None) or DEFAULT_URDF), u.phase)


_GEOMETRY_CACHE: dict[str, ArmGeometry] = {}


def _geometry(urdf_path: str) -> ArmGeometry:
    if urdf_path not in _GEOMETRY_CACHE:
        _GEOMETRY_CACHE[urdf_path] = arm_geometry_from_urdf(urdf_path)
    return _GEOMETRY_CACHE[urdf_path]
