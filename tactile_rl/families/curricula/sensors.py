"""The sensors of the paper's Table 2, sensor masks, and the random-dropout mode.

Paper: ``shared/papers/sensor-curricula.txt``, Methods → Sensor Curricula, Table 2.

Observation (a ``gymnasium.spaces.Dict``):

- ``vector``: float32, the 27 non-image values in Table 2's order (slices in
  :data:`VECTOR_SLICES`), then — in random mode only — one status flag per droppable
  sensor (:data:`DROPPABLE`): 1.0 = the sensor is on this episode, 0.0 = dropped.
- ``image``: uint8, shape (64, 64, 4), channels last: R, G, B (0–255) and depth,
  the linear distance along the camera axis scaled so 0 = 0 m and 255 = 1.0 m (the
  far plane; anything farther reads 255), truncated to whole steps of 1/255 m.

A sensor that is off reads zeros and is not computed at all; with the camera off
nothing is rendered. Units before normalisation: metres, radians, newtons.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

# The random curriculum's drop probability (paper) is a setting; one value, read here.
from tactile_rl.families.curricula.settings import CURRICULA, DROPOUT_P

# ---------------------------------------------------------------------------
# Table 2
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorSpec:
    """One row of Table 2."""

    name: str
    """Our id of the sensor (what masks name)."""
    paper_name: str
    """The paper's class name."""
    size: int
    """Number of values (the camera: 64·64·4)."""
    kind: str
    """The paper's assigned type."""
    introduced: str
    """Phase in which the developed curriculum switches it on."""
    description: str


SENSORS: tuple[SensorSpec, ...] = (
    SensorSpec("proprioceptive", "ProprioceptiveSensor", 12, "tactile/proprioceptive", "reach",
               "q1…q6 scaled to [−1, 1] by their Table-1 ranges, then q̇1…q̇6 / 1.5 rad/s clipped to [−1, 1]"),
    SensorSpec("ee_position", "EEPositionSensor", 3, "spatial/vestibular", "reach",
               "grasp point (middle of the pads) XYZ, normalised to the workspace box"),
    SensorSpec("target_position", "TargetPositionSensor", 3, "spatial/vestibular", "reach",
               "target XYZ normalised to the workspace box: the sphere (Reach), the cube (Grasp), "
               "the destination point (Pick-and-Place)"),
    SensorSpec("distance", "DistanceSensor", 1, "spatial/vestibular", "reach",
               "‖x_grasp − x_target‖ in metres"),
    SensorSpec("touch", "TouchSensor", 4, "tactile/proprioceptive", "grasp",
               "left contact flag, left normal force / 10 N (clipped to 1), right flag, right force"),
    SensorSpec("ultrasonic", "UltrasonicSensor", 1, "proximity/auditory", "grasp",
               "first hit along the gripper's approach axis from the palm, as a fraction of 0.5 m (1 = nothing)"),
    SensorSpec("object_position", "ObjectPositionSensor", 3, "visual (proto)", "grasp",
               "cube centre XYZ normalised to the workspace box; zeros when the phase has no cube"),
    SensorSpec("rgbd", "RGBDSensor", 64 * 64 * 4, "visual", "pick_place",
               "wrist camera, 64 × 64 RGB + depth, uint8"),
)
"""Table 2, in its order. The first seven fill ``vector``; ``rgbd`` fills ``image``."""

SENSOR_NAMES: tuple[str, ...] = tuple(s.name for s in SENSORS)
VECTOR_SENSORS: tuple[str, ...] = SENSOR_NAMES[:7]
VECTOR_SIZE = 27
"""Non-image values (Table 2: 12 + 3 + 3 + 1 + 4 + 1 + 3)."""


def _slices() -> dict[str, slice]:
    out, start = {}, 0
    for spec in SENSORS[:7]:
        out[spec.name] = slice(start, start + spec.size)
        start += spec.size
    assert start == VECTOR_SIZE
    return out


VECTOR_SLICES: dict[str, slice] = _slices()
"""Where each non-image sensor sits in ``vector``."""

IMAGE_SHAPE = (64, 64, 4)

DROPPABLE: tuple[str, ...] = (
    "target_position", "distance", "touch", "ultrasonic", "object_position", "rgbd",
)
"""Sensors the random curriculum may drop, one status flag each. The paper gives its
status "sensor" six values without listing them; we keep the arm's sense of its own body
(proprioception, end-effector position) always on and drop the six others."""


DEVELOPED_MASKS: dict[str, frozenset[str]] = {
    "reach": frozenset(s.name for s in SENSORS if s.introduced == "reach"),
    "reach_hold": frozenset(s.name for s in SENSORS if s.introduced == "reach"),
    "grasp": frozenset(s.name for s in SENSORS if s.introduced in ("reach", "grasp")),
    "pick_place": frozenset(SENSOR_NAMES),
}
"""The developed curriculum's sensors per phase (Table 2, 'Phase Introduced'); Reach-Hold
inherits Reach's (Table 4 note)."""


# ---------------------------------------------------------------------------
# Masks
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorSelection:
    """Which sensors an env computes: a base mask and whether random dropout acts on it."""

    on: frozenset[str]
    """Sensors on before dropout."""
    random: bool = False
    """Random mode: each droppable sensor is dropped with ``dropout_p`` per episode and the
    ``vector`` carries status flags."""
    dropout_p: float = DROPOUT_P

    @property
    def vector_size(self) -> int:
        return VECTOR_SIZE + (len(DROPPABLE) if self.random else 0)

    def mask(self) -> tuple[bool, ...]:
        """The base mask in Table 2's order."""
        return tuple(name in self.on for name in SENSOR_NAMES)

    def sample(self, rng: np.random.Generator) -> frozenset[str]:
        """Sensors on for one episode (draws from ``rng`` in random mode only)."""
        if not self.random:
            return self.on
        drop = rng.random(len(DROPPABLE)) < self.dropout_p
        return self.on - {name for name, d in zip(DROPPABLE, drop, strict=True) if d}


def resolve_sensors(
    sensors: str | Sequence[str] | Sequence[bool] | Mapping[str, bool] | SensorSelection | None,
    phase: str,
    dropout_p: float = DROPOUT_P,
) -> SensorSelection:
    """Turn what a user passes as ``sensors`` into a :class:`SensorSelection`.

    Accepted: ``None`` or ``"all"``; ``"developed"`` (the developed curriculum's mask for
    ``phase``); ``"random"`` (all on, random dropout); a sequence of sensor names; a
    sequence of 8 booleans in Table 2's order; a mapping name → bool. Anything else raises
    ``ValueError`` naming the valid choices.
    """
    if isinstance(sensors, SensorSelection):
        return sensors
    if sensors is None or sensors == "all":
        return SensorSelection(frozenset(SENSOR_NAMES))
    if isinstance(sensors, str):
        if sensors == "random":
            if not 0.0 <= dropout_p <= 1.0:
                raise ValueError(f"dropout_p must be in [0, 1], got {dropout_p}")
            return SensorSelection(frozenset(SENSOR_NAMES), random=True, dropout_p=dropout_p)
        if sensors == "developed":
            if phase not in DEVELOPED_MASKS:
                raise ValueError(f"unknown phase {phase!r}; valid phases: {', '.join(DEVELOPED_MASKS)}")
            return SensorSelection(DEVELOPED_MASKS[phase])
        if sensors in SENSOR_NAMES:
            return SensorSelection(frozenset((sensors,)))
        raise ValueError(
            f"unknown sensor mask {sensors!r}; use a curriculum ({', '.join(CURRICULA)}), "
            f"a list of sensor names ({', '.join(SENSOR_NAMES)}) or {len(SENSOR_NAMES)} booleans "
            "in that order"
        )
    if isinstance(sensors, Mapping):
        _check_names(list(sensors))
        return SensorSelection(frozenset(name for name, on in sensors.items() if on))
    items = list(sensors)
    if items and all(isinstance(v, bool | np.bool_) for v in items):
        if len(items) != len(SENSOR_NAMES):
            raise ValueError(
                f"a boolean sensor mask needs {len(SENSOR_NAMES)} values, one per sensor in this "
                f"order: {', '.join(SENSOR_NAMES)}; got {len(items)}"
            )
        return SensorSelection(frozenset(n for n, on in zip(SENSOR_NAMES, items, strict=True) if on))
    _check_names(items)
    return SensorSelection(frozenset(str(n) for n in items))


def _check_names(names: list[object]) -> None:
    unknown = [n for n in names if n not in SENSOR_NAMES]
    if unknown:
        raise ValueError(
            f"unknown sensor(s) {', '.join(map(repr, unknown))} in the mask; valid sensors: "
            f"{', '.join(SENSOR_NAMES)}"
        )


# ---------------------------------------------------------------------------
# Value conversions (pure)
# ---------------------------------------------------------------------------

WORKSPACE_LOW_M = np.array([-0.15, -0.15, 0.10])
"""Workspace box lower corner (m), paper Simulation Setup."""
WORKSPACE_HIGH_M = np.array([0.15, 0.15, 0.35])
"""Workspace box upper corner (m)."""
_WS_SCALE = 2.0 / (WORKSPACE_HIGH_M - WORKSPACE_LOW_M)
POSITION_CLIP = 5.0
"""Normalised positions are clipped to ±5 (the box maps to ±1; tables at r = 0.2 m read ±1.33)."""
VELOCITY_SCALE_RAD_S = 1.5
"""Joint velocities are divided by ω_max."""
TOUCH_FORCE_SCALE_N = 10.0
"""Touch force is reported as F / 10 N, clipped to 1 (a firm grip reads about 0.85)."""
ULTRASONIC_RANGE_M = 0.5
"""Range of the ultrasonic ray (m)."""


def normalise_position(x_m: np.ndarray) -> np.ndarray:
    """World XYZ (m) → workspace-normalised, the box [−0.15, −0.15, 0.10]–[0.15, 0.15, 0.35] m
    mapped to [−1, 1]^3, clipped to ±5."""
    out = (np.asarray(x_m, dtype=np.float64) - WORKSPACE_LOW_M) * _WS_SCALE - 1.0
    return np.minimum(np.maximum(out, -POSITION_CLIP, out=out), POSITION_CLIP, out=out)


def proprioceptive_values(
    q_rad: np.ndarray, qd_rad_s: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """12 values: joint positions scaled to [−1, 1] by their ranges, velocities / 1.5 rad/s,
    both clipped to [−1, 1]."""
    out = np.empty(12)
    out[:6] = (q_rad - lower) * (2.0 / (upper - lower)) - 1.0
    out[6:] = qd_rad_s * (1.0 / VELOCITY_SCALE_RAD_S)
    return np.minimum(np.maximum(out, -1.0, out=out), 1.0, out=out)


# The env builds one observation per control step from a handful of floats: the same
# formulas on Python floats (one rounding per operation, in the same order, as NumPy's
# element-wise ufuncs), without a NumPy temporary per term.
_WS_LOW = tuple(WORKSPACE_LOW_M.tolist())
_WS_SCALE_F = tuple(_WS_SCALE.tolist())


def position_values(x_m: Sequence[float]) -> list[float]:
    """:func:`normalise_position` of one XYZ point (m) on Python floats: the same values."""
    (lx, ly, lz), (sx, sy, sz) = _WS_LOW, _WS_SCALE_F
    clip = POSITION_CLIP
    return [min(max((x_m[0] - lx) * sx - 1.0, -clip), clip),
            min(max((x_m[1] - ly) * sy - 1.0, -clip), clip),
            min(max((x_m[2] - lz) * sz - 1.0, -clip), clip)]


class ProprioceptiveScale:
    """:func:`proprioceptive_values` for fixed joint limits on Python floats: the same values,
    the per-joint factors computed once."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray) -> None:
        self._lower = tuple(np.asarray(lower, dtype=np.float64).tolist())
        self._scale = tuple((2.0 / (np.asarray(upper, dtype=np.float64) - lower)).tolist())
        self._inv_v = 1.0 / VELOCITY_SCALE_RAD_S

    def values(self, q_rad: Sequence[float], qd_rad_s: Sequence[float]) -> list[float]:
        """12 values (6 positions, 6 velocities), each clipped to [−1, 1]."""
        out = [min(max((q - lo) * s - 1.0, -1.0), 1.0)
               for q, lo, s in zip(q_rad, self._lower, self._scale, strict=True)]
        inv_v = self._inv_v
        out += [min(max(v * inv_v, -1.0), 1.0) for v in qd_rad_s]
        return out


def touch_values(n_left: int, n_right: int, force_left_n: float, force_right_n: float) -> list[float]:
    """4 values: [contact_left, force_left/10 N, contact_right, force_right/10 N], flags 0/1, forces ≤ 1."""
    return [
        1.0 if n_left else 0.0, min(force_left_n / TOUCH_FORCE_SCALE_N, 1.0),
        1.0 if n_right else 0.0, min(force_right_n / TOUCH_FORCE_SCALE_N, 1.0),
    ]


# ---------------------------------------------------------------------------
# Wrist camera
# ---------------------------------------------------------------------------

CAMERA_FOV_DEG = 70.0
"""Vertical field of view of the wrist camera (degrees)."""
CAMERA_NEAR_M = 0.01
CAMERA_FAR_M = 1.0


class WristCamera:
    """The RGB-D sensor: 64 × 64 from the URDF's ``camera_link`` on the palm, looking along the
    gripper's approach axis (between the fingers), image 'up' along the palm's x axis.

    Renders with PyBullet's ``getCameraImage`` and ``ER_TINY_RENDERER`` (CPU; DIRECT mode has
    no OpenGL), segmentation mask off.
    """

    def __init__(self, client: int, width: int = IMAGE_SHAPE[1], height: int = IMAGE_SHAPE[0]) -> None:
        # the camera is the only part of this module that needs PyBullet
        from tactile_rl.families.curricula.bullet import pb

        self._pb = pb
        self.client = client
        self.width, self.height = width, height
        self.projection = pb.computeProjectionMatrixFOV(
            CAMERA_FOV_DEG, width / height, CAMERA_NEAR_M, CAMERA_FAR_M, physicsClientId=client
        )
        near, far = CAMERA_NEAR_M, CAMERA_FAR_M
        # linear depth / far = (near/far) / (1 − ((far − near)/far)·z) for depth-buffer value z
        self._depth_a = near / far
        self._depth_b = (far - near) / far

    def view_matrix(self, eye_m: np.ndarray, rotation: np.ndarray) -> tuple[float, ...]:
        """View matrix for a camera at ``eye_m`` whose frame is ``rotation`` (columns x, y, z; z = look)."""
        look = rotation[:, 2]
        up = rotation[:, 0]
        return self._pb.computeViewMatrix(eye_m, eye_m + look, up, physicsClientId=self.client)

    def render(self, view: tuple[float, ...]) -> np.ndarray:
        """One 64 × 64 × 4 uint8 image (RGB, depth as 0–255 over 0–1 m)."""
        pb = self._pb
        _, _, rgba, zbuf, _ = pb.getCameraImage(
            self.width, self.height, view, self.projection, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client,
        )
        # PyBullet hands back fresh NumPy arrays: reuse the RGBA one, its alpha channel
        # (always 255) becomes depth. OpenGL depth buffer z → linear depth / far.
        out = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        z = np.asarray(zbuf, dtype=np.float32).reshape(self.height, self.width)
        # 255·(near/far)/(1 − z·(far − near)/far) is at most 255 (z = 1, the far plane), so the
        # cast cannot overflow; it truncates (depth resolution 1/255 of 1 m).
        d = np.multiply(z, -self._depth_b)
        d += 1.0
        np.divide(self._depth_a * 255.0, d, out=d)
        out[..., 3] = d
        return out


def depth_to_metres(depth_u8: np.ndarray) -> np.ndarray:
    """Invert the image's depth channel: uint8 → metres (resolution 1/255 m ≈ 3.9 mm)."""
    return depth_u8.astype(np.float64) * (CAMERA_FAR_M / 255.0)

