"""The Gymnasium environment of every curriculum phase: one class, driven by phase tables.

Paper: ``shared/papers/sensor-curricula.txt``, Methods (Simulation Setup, Curriculum
Phases, Sensor Curricula, Reward Functions, Scene Layout).

``CurriculaEnv(phase, sensors)``: ``phase`` is one of ``reach``, ``reach_hold``, ``grasp``,
``pick_place``; ``sensors`` is ``"all"``, ``"developed"``, ``"random"``, a list of sensor
names, or 8 booleans (see :func:`.sensors.resolve_sensors`). Two tables drive it:

- :data:`SCENES` (here): what the world holds and how an episode is laid out;
- :data:`.rewards.PHASE_TABLE` (the rewards module): reward function, episode length and
  success rule. The env builds one :class:`.rewards.RewardInputs` per step from the
  simulation and hands it to a :class:`.rewards.PhaseTracker`; that call is the only
  place rewards enter.

Spaces: action ``Box(−1, 1, (5,), float32)`` (four arm joints, one gripper value);
observation ``Dict(vector=Box(−5, 5, (27,) or (33,) in random mode, float32),
image=Box(0, 255, (64, 64, 4), uint8))``, see :mod:`.sensors`.

``info`` at every step: ``reward_terms`` (every term of the phase's formula by name),
``is_success`` (the phase's success criterion has held at some step of this episode —
what evaluation callbacks read at the episode's end), ``success_now`` (it holds at this
step), ``success_streak``, and ``sensors_on`` (the sensors this episode computes).
Episodes truncate at the phase's length here, so the class needs no TimeLimit wrapper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tactile_rl.families.curricula import rewards
from tactile_rl.families.curricula.bullet import pb
from tactile_rl.families.curricula.robot import (
    ACTION_HALF_RANGE_RAD,
    ACTION_MID_RAD,
    DEFAULT_URDF,
    GRIPPER_CONTACT_RAD,
    GRIPPER_OPEN_RAD,
    HOME_Q_RAD,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    WARM_START_Q234_RAD,
    Arm,
)
from tactile_rl.families.curricula.sensors import (
    DROPOUT_P,
    DROPPABLE,
    IMAGE_SHAPE,
    POSITION_CLIP,
    ULTRASONIC_RANGE_M,
    VECTOR_SIZE,
    VECTOR_SLICES,
    ProprioceptiveScale,
    SensorSelection,
    WristCamera,
    position_values,
    resolve_sensors,
    touch_values,
)
from tactile_rl.families.curricula.world import (
    CUBE_JITTER_M,
    CUBE_SPAWN_Z_M,
    SOLVER_ITERATIONS,
    World,
    resting_cube_centre,
    table_position,
)

# ---------------------------------------------------------------------------
# Scene table
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneSpec:
    """How one phase's world is built and laid out (paper: Scene Layout)."""

    source_angle_max_rad: float
    """α1 ~ U[0, this): the source table's azimuth."""
    with_cube: bool
    """The world has the cube."""
    with_target: bool
    """The world has the intangible target sphere."""
    target: str
    """What the target sensors point at: ``sphere``, ``cube`` or ``destination``."""
    warm_start_p: float = 0.0
    """Probability of the Grasp warm start."""


SCENES: dict[str, SceneSpec] = {
    "reach": SceneSpec(2 * math.pi, False, True, "sphere"),
    "reach_hold": SceneSpec(2 * math.pi, False, True, "sphere"),
    "grasp": SceneSpec(math.pi / 2, True, False, "cube", warm_start_p=0.25),
    "pick_place": SceneSpec(2 * math.pi / 3, True, False, "destination"),
}
"""Phase id → scene. α1 ranges: [0, 2π) in Reach, [0, π/2] in Grasp, [0, 2π/3] in
Pick-and-Place (paper). Both tables are in every phase; the Reach sphere floats over the
source table's jittered spawn point at a height drawn from :data:`TARGET_HEIGHT_M`."""

DEST_OFFSET_RAD = (math.radians(60.0), math.radians(120.0))
"""β ~ U(60°, 120°): the destination table sits at α2 = α1 + β."""
TARGET_HEIGHT_M = (0.10, 0.25)
"""Reach target sphere centre height ~ U(0.10, 0.25) m (not in the paper: from the cube's
spawn height up into the workspace box)."""

def _scene(phase: str) -> SceneSpec:
    try:
        return SCENES[phase]
    except KeyError:
        raise ValueError(f"unknown phase {phase!r}; valid phases: {', '.join(SCENES)}") from None


class CurriculaEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """The 4-DoF arm in one curriculum phase with a chosen set of Table-2 sensors.

    ``phase``: ``reach``, ``reach_hold``, ``grasp``, ``pick_place``. ``sensors``: see the
    module docstring. ``dropout_p``: random mode's per-episode drop probability.
    ``render_mode="rgb_array"``: :meth:`render` returns a 320 × 240 third-person view.
    ``hold_penalty``: how Reach-Hold reads ‖Δx_EE‖ (:data:`.rewards.HOLD_PENALTY_SCALE`).
    ``solver_iterations``: PyBullet's constraint-solver iterations per physics step
    (:data:`.world.SOLVER_ITERATIONS`, PyBullet's default of 50).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 24}

    def __init__(
        self,
        phase: str = "reach",
        sensors: str | Sequence[str] | Sequence[bool] | Mapping[str, bool] | SensorSelection | None = "all",
        dropout_p: float = DROPOUT_P,
        render_mode: str | None = None,
        urdf_path: str | None = None,
        hold_penalty: str = "displacement",
        solver_iterations: int = SOLVER_ITERATIONS,
    ) -> None:
        if solver_iterations < 1:
            raise ValueError(f"solver_iterations = {solver_iterations}: must be at least 1")
        self.scene = _scene(phase)
        self.spec_phase = rewards.phase_spec(phase)
        self.phase = phase
        self.selection = resolve_sensors(sensors, phase, dropout_p)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: rgb_array or None")
        self.render_mode = render_mode
        self.max_episode_steps = self.spec_phase.max_episode_steps

        self.urdf_path = urdf_path or DEFAULT_URDF
        self.world = World(self.urdf_path, with_cube=self.scene.with_cube,
                           with_target=self.scene.with_target, solver_iterations=solver_iterations)
        self.arm = Arm(self.world)
        self.world.snapshot()
        # What a step reads, bound once: PyBullet ids and the joint scaling.
        self._uid, self._client, self._joints = self.arm.uid, self.world.client, self.arm.joints
        self._cube_uid = self.world.bodies.get("cube", -1)
        self._proprio = ProprioceptiveScale(JOINT_LOWER_RAD, JOINT_UPPER_RAD)
        self.camera = WristCamera(self.world.client) if "rgbd" in self.selection.on else None
        self._camera_link = self.arm.link_index["camera_link"]
        self._us_link = self.arm.link_index["ultrasonic_link"]

        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        self.observation_space = spaces.Dict({  # type: ignore[assignment]
            "vector": spaces.Box(-POSITION_CLIP, POSITION_CLIP, shape=(self.selection.vector_size,),
                                 dtype=np.float32),
            "image": spaces.Box(0, 255, shape=IMAGE_SHAPE, dtype=np.uint8),
        })
        self.tracker = rewards.PhaseTracker(phase, hold_penalty)
        self._on: frozenset[str] = self.selection.on
        self._steps = 0
        self._prev_action = np.zeros(5)
        # Points read every step are tuples of floats (m, world); the public properties
        # hand out arrays.
        self._grasp: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._prev_grasp: tuple[float, ...] = self._grasp
        self._target: Sequence[float] = (0.0, 0.0, 0.0)
        self._cube: Sequence[float] = (0.0, 0.0, 0.0)
        self._cube_spawn = np.zeros(3)
        self._spawn_xyz: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._dest = np.zeros(3)
        self._dest_xyz: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._q: list[float] | None = None
        self._qd: list[float] | None = None
        self._warm_start = False
        self._configure_reads()

    # -- episode layout ------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Lay out a new episode. ``options``: ``{"warm_start": bool}`` forces (or forbids)
        the Grasp warm start."""
        super().reset(seed=seed)
        rng = self.np_random
        scene = self.scene
        w, arm = self.world, self.arm
        w.restore()

        alpha1 = float(rng.uniform(0.0, scene.source_angle_max_rad))
        alpha2 = alpha1 + float(rng.uniform(*DEST_OFFSET_RAD))
        jitter = rng.uniform(-CUBE_JITTER_M, CUBE_JITTER_M, size=2)
        w.set_base_pose("source_table", table_position(alpha1), alpha1)
        w.set_base_pose("dest_table", table_position(alpha2), alpha2)
        spawn = resting_cube_centre(alpha1)
        spawn[:2] += jitter
        self._dest = resting_cube_centre(alpha2)

        warm = scene.warm_start_p > 0.0 and bool(rng.random() < scene.warm_start_p)
        if options and "warm_start" in options:
            warm = bool(options["warm_start"]) and scene.with_cube
        self._warm_start = warm
        if warm:
            # Paper: arm in the reaching pose, gripper open, cube where closing touches it.
            azimuth = math.atan2(spawn[1], spawn[0])
            pose = np.array([azimuth, *WARM_START_Q234_RAD, GRIPPER_CONTACT_RAD])
            arm.reset_joints(pose)
            grasp = arm.grasp_point_fk()
            spawn = np.array([grasp[0], grasp[1], CUBE_SPAWN_Z_M])
            pose[4] = GRIPPER_OPEN_RAD
            arm.reset_joints(pose)
        else:
            arm.reset_joints(HOME_Q_RAD)
        self._cube_spawn = spawn
        self._spawn_xyz = tuple(spawn.tolist())
        self._dest_xyz = tuple(self._dest.tolist())
        if scene.with_cube:
            # The cube faces the arm so the tangential jaws meet two of its faces.
            w.set_base_pose("cube", spawn, math.atan2(spawn[1], spawn[0]))
        if scene.with_target:
            target = spawn.copy()
            target[2] = float(rng.uniform(*TARGET_HEIGHT_M))
            w.set_base_pose("target", target)
            self._target = tuple(target.tolist())
        elif scene.target == "destination":
            self._target = self._dest_xyz

        self._on = self.selection.sample(rng)
        self._configure_reads()
        self._steps = 0
        self._prev_action = np.zeros(5)
        self.tracker.reset(cube_to_dest_m=float(np.linalg.norm(spawn - self._dest)))
        pb.performCollisionDetection(physicsClientId=w.client)
        self._read_links(fk=True)
        self._prev_grasp = self._grasp
        obs = self._observe(fk=True)
        info = {"sensors_on": tuple(sorted(self._on)), "warm_start": warm, "is_success": False}
        return obs, info

    # -- stepping ------------------------------------------------------------

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        # The paper's rescaling (robot.action_to_joint_targets) on the action clipped above.
        self.arm.set_joint_targets(ACTION_MID_RAD + a * ACTION_HALF_RANGE_RAD)
        self.world.step()
        self._steps += 1

        grasp = self._read_links()
        inputs = self._reward_inputs(a, grasp)
        tracked = self.tracker.step(inputs)
        obs = self._observe()
        self._prev_action = a
        self._prev_grasp = grasp
        truncated = self._steps >= self.max_episode_steps and not tracked.terminated
        info = {
            "reward_terms": tracked.terms,
            "is_success": self.tracker.ever_succeeded,
            "success_now": tracked.success,
            "success_streak": tracked.success_streak,
            "sensors_on": self._sensors_on_names,
        }
        return obs, float(tracked.reward), bool(tracked.terminated), truncated, info

    # -- the reward seam -----------------------------------------------------

    def _configure_reads(self) -> None:
        """Decide once per episode which simulator queries a step needs (sensors on + reward)."""
        on = self._on
        phase = self.phase
        manip = phase in ("grasp", "pick_place")
        self._read_joints = manip or "proprioceptive" in on
        self._read_contacts = self.scene.with_cube and (manip or "touch" in on)
        self._read_cube_velocity = phase == "pick_place"
        # One getLinkStates per step: the two pads, then the camera and ultrasonic frames if on.
        links = list(self.arm.pads)
        self._cam_at = self._us_at = -1
        if "rgbd" in on:
            self._cam_at = len(links)
            links.append(self._camera_link)
        if "ultrasonic" in on:
            self._us_at = len(links)
            links.append(self._us_link)
        self._links = links
        self._sensors_on_names = tuple(sorted(on))
        self._vec_on = {name: name in on for name in VECTOR_SLICES}
        self._status = [1.0 if name in on else 0.0 for name in DROPPABLE]

    def _read_links(self, fk: bool = False) -> tuple[float, ...]:
        """Read the pad, camera and ultrasonic frames in one call; returns x_grasp (m, world)."""
        states = pb.getLinkStates(self._uid, self._links, computeForwardKinematics=int(fk),
                                  physicsClientId=self._client)
        a, b = states[0][4], states[1][4]
        self._link_states = states
        self._grasp = ((a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5, (a[2] + b[2]) * 0.5)
        return self._grasp

    def _read_joints_now(self) -> None:
        """q1 … q6 (rad) and their velocities (rad/s) as lists, one query."""
        states = pb.getJointStates(self._uid, self._joints, physicsClientId=self._client)
        self._q = [s[0] for s in states]
        self._qd = [s[1] for s in states]

    def _reward_inputs(self, a: np.ndarray, grasp: tuple[float, ...]) -> rewards.RewardInputs:
        """Measure what the phase's reward reads (one query per quantity) and keep it for
        :meth:`_observe`."""
        self._q = self._qd = None
        self._contacts: tuple[int, int, float, float] = (0, 0, 0.0, 0.0)
        if self._read_joints:
            self._read_joints_now()
        if self._read_contacts:
            self._contacts = self.arm.finger_contacts("cube")
        phase = self.phase
        if phase == "reach":
            return rewards.RewardInputs(
                action=a, prev_action=self._prev_action,
                grasp_to_target_m=_dist(grasp, self._target),
            )
        if phase == "reach_hold":
            return rewards.RewardInputs(
                action=a, prev_action=self._prev_action,
                grasp_to_target_m=_dist(grasp, self._target),
                ee_displacement_m=_dist(grasp, self._prev_grasp),
            )
        client = self._client
        cube = pb.getBasePositionAndOrientation(self._cube_uid, physicsClientId=client)[0]
        self._cube = cube
        if phase == "grasp":
            self._target = cube
        q = self._q
        assert q is not None
        n_left, n_right = self._contacts[0], self._contacts[1]
        common: dict[str, Any] = {
            "action": a, "prev_action": self._prev_action, "gripper_angle_rad": q[4],
            "grasp_to_cube_m": _dist(grasp, cube), "contacts_left": n_left,
            "contacts_right": n_right, "cube_lift_m": cube[2] - self._spawn_xyz[2],
        }
        if phase == "grasp":
            return rewards.RewardInputs(grasp_to_spawn_m=_dist(grasp, self._spawn_xyz), **common)
        # v·v as NumPy's dot product computes it (its summation, not three Python products).
        v = np.array(pb.getBaseVelocity(self._cube_uid, physicsClientId=client)[0])
        dest = self._dest_xyz
        return rewards.RewardInputs(
            cube_speed_m_s=math.sqrt(float(v @ v)), cube_to_dest_m=_dist(cube, dest),
            dest_x_m=dest[0], dest_y_m=dest[1], q1_rad=q[0], q4_rad=q[3], **common,
        )

    # -- observation ---------------------------------------------------------

    def _observe(self, fk: bool = False) -> dict[str, np.ndarray]:
        """The observation after a step (or after a reset with ``fk``): only sensors on are read."""
        on = self._vec_on
        grasp = self._grasp
        if fk:  # after a reset nothing has stepped: read from the new pose
            self._read_joints_now()
            self._contacts = self.arm.finger_contacts("cube") if self.scene.with_cube else (0, 0, 0.0, 0.0)
            if self.scene.with_cube:
                self._cube = pb.getBasePositionAndOrientation(
                    self._cube_uid, physicsClientId=self._client)[0]
                if self.scene.target == "cube":
                    self._target = self._cube
        # The vector is filled as floats and converted to float32 once (the same rounding
        # as writing each value into a float32 array).
        values = [0.0] * VECTOR_SIZE
        if on["proprioceptive"]:
            assert self._q is not None and self._qd is not None
            values[0:12] = self._proprio.values(self._q, self._qd)
        if on["ee_position"]:
            values[12:15] = position_values(grasp)
        if on["target_position"]:
            values[15:18] = position_values(self._target)
        if on["distance"]:
            values[18] = min(_dist(grasp, self._target), POSITION_CLIP)
        if on["touch"]:
            values[19:23] = touch_values(*self._contacts)
        if on["ultrasonic"]:
            values[23] = self._ultrasonic()
        if on["object_position"] and self.scene.with_cube:
            values[24:27] = position_values(self._cube)
        if self.selection.random:
            values += self._status
        vec = np.array(values, dtype=np.float32)
        if self._cam_at >= 0:
            image = self._camera_image()
        else:
            image = np.zeros(IMAGE_SHAPE, dtype=np.uint8)
        return {"vector": vec, "image": image}

    def _ultrasonic(self) -> float:
        state = self._link_states[self._us_at]
        origin = state[4]
        rot = pb.getMatrixFromQuaternion(state[5])
        end = (origin[0] + ULTRASONIC_RANGE_M * rot[2], origin[1] + ULTRASONIC_RANGE_M * rot[5],
               origin[2] + ULTRASONIC_RANGE_M * rot[8])
        return self.world.ray_fraction(origin, end)

    def _camera_image(self) -> np.ndarray:
        assert self.camera is not None
        state = self._link_states[self._cam_at]
        eye = state[4]
        r = pb.getMatrixFromQuaternion(state[5])
        # Look along the link's z axis, image up along its x axis.
        view = pb.computeViewMatrix(
            eye, (eye[0] + r[2], eye[1] + r[5], eye[2] + r[8]), (r[0], r[3], r[6]),
            physicsClientId=self.world.client,
        )
        return self.camera.render(view)

    # -- rendering and lifecycle ---------------------------------------------

    def render(self) -> np.ndarray | None:
        """``rgb_array``: a 320 × 240 × 3 uint8 view of the scene from the front-left, above."""
        if self.render_mode != "rgb_array":
            return None
        return render_scene(self.world.client, width=320, height=240)

    def close(self) -> None:
        self.world.close()

    @property
    def cube_spawn(self) -> np.ndarray:
        """Where the cube spawned this episode (m, world)."""
        return self._cube_spawn.copy()

    @property
    def destination(self) -> np.ndarray:
        """x_dest: the cube centre's resting point at the destination table's middle (m, world)."""
        return self._dest.copy()

    @property
    def target(self) -> np.ndarray:
        """What the target sensors point at now (m, world)."""
        return np.array(self._target, dtype=np.float64)


def render_scene(
    client: int, width: int = 320, height: int = 240, eye: Sequence[float] = (0.45, -0.45, 0.42),
    look_at: Sequence[float] = (0.0, 0.0, 0.12), fov_deg: float = 50.0,
) -> np.ndarray:
    """A third-person RGB view (uint8, (height, width, 3)) with ``ER_TINY_RENDERER``."""
    view = pb.computeViewMatrix(eye, look_at, (0, 0, 1), physicsClientId=client)
    proj = pb.computeProjectionMatrixFOV(fov_deg, width / height, 0.02, 5.0, physicsClientId=client)
    _, _, rgba, _, _ = pb.getCameraImage(
        width, height, view, proj, renderer=pb.ER_TINY_RENDERER, flags=pb.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()


def _dist(a: Sequence[float], b: Sequence[float]) -> float:
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)
