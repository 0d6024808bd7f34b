"""The PyBullet world of the sensor-curricula study: one object owns the physics client.

Paper: ``shared/papers/sensor-curricula.txt``, Methods → Simulation Setup and Scene
Layout. :class:`World` connects in DIRECT mode (no GUI, no GPU), steps at 240 Hz,
and holds every body by name: the floor, the arm (:mod:`.robot`), the source and
destination tables, the cube, and the intangible target sphere of the Reach phases.
Getters return NumPy arrays in the world frame (arm base at the origin, z up), in
metres and metres per second.

The cube and the target sphere exist only where the phase has them (``with_cube``,
``with_target``): a body that is not there costs no collision work.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence

import numpy as np

from tactile_rl.families.curricula.bullet import pb

SIM_HZ = 240
"""Physics rate f_sim (Hz)."""
SUBSTEPS = 10
"""Physics steps per agent action k (control at 24 Hz)."""
SOLVER_ITERATIONS = 50
"""Constraint-solver iterations per physics step: PyBullet's default, which the paper does
not state and every measured run used. Fewer make stepping cheaper and change every
trajectory (``docs/results/curricula-env.md``, "What cheaper physics would buy")."""

TABLE_RADIUS_M = 0.20
"""Distance r of both tables' centres from the arm's base axis (m)."""
CUBE_SIZE_M = 0.03
"""Cube edge length (m). Not in the paper; 3 cm fits the gripper's 10 cm opening."""
CUBE_MASS_KG = 0.05
"""Cube mass (kg). Not in the paper."""
CUBE_SPAWN_Z_M = 0.10
"""Cube centre height at spawn, resting on the source table (m)."""
CUBE_JITTER_M = 0.02
"""Cube spawn XY jitter: uniform in ±0.02 m around the source table's centre (m)."""
TABLE_HALF_SIZE_M = 0.045
"""Tables are blocks with a 0.09 m × 0.09 m top (half size in m), so a jittered cube sits on it."""
TABLE_TOP_Z_M = CUBE_SPAWN_Z_M - CUBE_SIZE_M / 2
"""Table top height (m): the cube's bottom face at spawn."""
TARGET_RADIUS_M = 0.02
"""Radius of the Reach target sphere (m); visual only, nothing collides with it."""

FRICTION_LATERAL = 2.0
"""μ_lat of the finger pads and the cube (paper)."""
FRICTION_SPINNING = 0.3
"""μ_spin of the finger pads and the cube (paper)."""
FRICTION_ROLLING = 0.05
"""μ_roll of the finger pads and the cube (paper)."""


class World:
    """Owns one PyBullet DIRECT client and the scene's bodies, by name.

    Bodies: ``floor``, ``arm``, ``source_table``, ``dest_table``, and, where asked,
    ``cube`` and ``target``. Call :meth:`snapshot` once after building, then
    :meth:`restore` at every reset: it returns the simulation to the same state
    (positions, velocities, contact caches) so that a seeded episode does not depend on
    the episodes before it.
    """

    def __init__(self, urdf_path: str, *, with_cube: bool, with_target: bool,
                 solver_iterations: int = SOLVER_ITERATIONS) -> None:
        self.client = pb.connect(pb.DIRECT)
        self.bodies: dict[str, int] = {}
        self._state_id: int | None = None
        c = self.client
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setTimeStep(1.0 / SIM_HZ, physicsClientId=c)
        # Deterministic broadphase pair order: same seed + same actions → same contacts.
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        if solver_iterations != SOLVER_ITERATIONS:  # the default is PyBullet's own
            pb.setPhysicsEngineParameter(numSolverIterations=solver_iterations, physicsClientId=c)
        with self.no_rendering():
            plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
            self.bodies["floor"] = pb.createMultiBody(0.0, plane, physicsClientId=c)
            self.bodies["arm"] = pb.loadURDF(
                urdf_path, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
            )
            half = [TABLE_HALF_SIZE_M, TABLE_HALF_SIZE_M, TABLE_TOP_Z_M / 2]
            for name, rgba in (("source_table", (0.55, 0.40, 0.25, 1)), ("dest_table", (0.25, 0.55, 0.30, 1))):
                col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
                vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
                self.bodies[name] = pb.createMultiBody(
                    0.0, col, vis, basePosition=[0.0, 0.0, TABLE_TOP_Z_M / 2], physicsClientId=c
                )
            if with_cube:
                h = CUBE_SIZE_M / 2
                col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[h, h, h], physicsClientId=c)
                vis = pb.createVisualShape(
                    pb.GEOM_BOX, halfExtents=[h, h, h], rgbaColor=(0.85, 0.15, 0.15, 1), physicsClientId=c
                )
                cube = pb.createMultiBody(
                    CUBE_MASS_KG, col, vis, basePosition=[TABLE_RADIUS_M, 0.0, CUBE_SPAWN_Z_M],
                    physicsClientId=c,
                )
                pb.changeDynamics(
                    cube, -1, lateralFriction=FRICTION_LATERAL, spinningFriction=FRICTION_SPINNING,
                    rollingFriction=FRICTION_ROLLING, physicsClientId=c,
                )
                self.bodies["cube"] = cube
            if with_target:
                vis = pb.createVisualShape(
                    pb.GEOM_SPHERE, radius=TARGET_RADIUS_M, rgbaColor=(0.95, 0.85, 0.10, 1),
                    physicsClientId=c,
                )
                # No collision shape: the sphere is intangible but the camera sees it.
                self.bodies["target"] = pb.createMultiBody(
                    0.0, -1, vis, basePosition=[TABLE_RADIUS_M, 0.0, 0.2], physicsClientId=c
                )

    # -- lifecycle -------------------------------------------------------------

    @contextlib.contextmanager
    def no_rendering(self) -> Iterator[None]:
        """Build bodies without the (GUI-only) renderer updating on every change."""
        pb.configureDebugVisualizer(pb.COV_ENABLE_RENDERING, 0, physicsClientId=self.client)
        try:
            yield
        finally:
            pb.configureDebugVisualizer(pb.COV_ENABLE_RENDERING, 1, physicsClientId=self.client)

    def snapshot(self) -> None:
        """Remember the current state as the one :meth:`restore` returns to."""
        self._state_id = pb.saveState(physicsClientId=self.client)

    def restore(self) -> None:
        """Return to the :meth:`snapshot` state (positions, velocities, contact caches)."""
        if self._state_id is None:
            raise RuntimeError("World.restore() before World.snapshot()")
        pb.restoreState(stateId=self._state_id, physicsClientId=self.client)

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if self.client >= 0:
            with contextlib.suppress(pb.error):
                pb.disconnect(physicsClientId=self.client)
            self.client = -1

    # -- stepping --------------------------------------------------------------

    def step(self, substeps: int = SUBSTEPS) -> None:
        """Advance ``substeps`` physics steps of 1/240 s (one control step by default)."""
        c = self.client
        for _ in range(substeps):
            pb.stepSimulation(physicsClientId=c)

    # -- bodies ----------------------------------------------------------------

    def has(self, body: str) -> bool:
        return body in self.bodies

    def set_base_pose(self, body: str, position: np.ndarray, yaw_rad: float = 0.0) -> None:
        """Place ``body`` at ``position`` (m, world) with a yaw about z (rad), at rest."""
        uid = self.bodies[body]
        quat = pb.getQuaternionFromEuler((0.0, 0.0, yaw_rad))
        pb.resetBasePositionAndOrientation(uid, list(map(float, position)), quat, physicsClientId=self.client)
        pb.resetBaseVelocity(uid, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=self.client)

    def base_position(self, body: str) -> np.ndarray:
        """Base position of ``body`` (m, world), shape (3,)."""
        pos, _ = pb.getBasePositionAndOrientation(self.bodies[body], physicsClientId=self.client)
        return np.array(pos)

    def base_velocity(self, body: str) -> np.ndarray:
        """Linear velocity of ``body``'s base (m/s, world), shape (3,)."""
        lin, _ = pb.getBaseVelocity(self.bodies[body], physicsClientId=self.client)
        return np.array(lin)

    def contact_points(self, body_a: str, body_b: str) -> tuple[tuple, ...]:
        """PyBullet contact points between two bodies (after the last step)."""
        return pb.getContactPoints(
            bodyA=self.bodies[body_a], bodyB=self.bodies[body_b], physicsClientId=self.client
        )

    def ray_fraction(self, start: Sequence[float], end: Sequence[float]) -> float:
        """Fraction in [0, 1] of the segment ``start → end`` (m, world) before the first hit; 1 = no hit."""
        hit = pb.rayTest(start, end, physicsClientId=self.client)[0]
        return 1.0 if hit[0] < 0 else float(hit[2])

    def disable_collisions(self, body_a: str, links_a: list[int], body_b: str) -> None:
        """Turn off collisions between ``links_a`` of ``body_a`` (-1 = base) and all of ``body_b``."""
        a, b = self.bodies[body_a], self.bodies[body_b]
        for link in links_a:
            pb.setCollisionFilterPair(a, b, link, -1, 0, physicsClientId=self.client)


def table_position(angle_rad: float) -> np.ndarray:
    """Centre of a table's block at azimuth ``angle_rad`` on the r = 0.20 m circle (m, world)."""
    return np.array(
        [TABLE_RADIUS_M * math.cos(angle_rad), TABLE_RADIUS_M * math.sin(angle_rad), TABLE_TOP_Z_M / 2]
    )


def resting_cube_centre(angle_rad: float) -> np.ndarray:
    """Where a cube's centre rests at the middle of a table at azimuth ``angle_rad`` (m, world):
    the destination point x_dest of Pick-and-Place."""
    return np.array(
        [TABLE_RADIUS_M * math.cos(angle_rad), TABLE_RADIUS_M * math.sin(angle_rad), CUBE_SPAWN_Z_M]
    )
