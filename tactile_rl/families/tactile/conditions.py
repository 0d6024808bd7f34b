"""The observation conditions E1–E10 of the tactile study, as one table and one wrapper.

Paper §3 (E1–E10), Tables 1–2. Every condition is built on the upstream
Gymnasium-Robotics touch environment (``HandManipulate<Task>_ContinuousTouchSensors``):
its ``observation`` is ``[joint angles (24), joint velocities (24), object velocities (6),
achieved goal (7), touch (92)]`` = 153 values, with touch the raw MuJoCo normal forces (N).
A condition replaces the touch slice by a function of it (or drops it), and may drop the
joint slices; ``achieved_goal`` / ``desired_goal`` and the reward stay the upstream ones,
so HER relabelling is unaffected.

Dimensions are counted as the paper does (``observation`` + ``desired_goal`` (7)):
E1 68 · E2 160 · E3 160 · E4 160 · E5 84 · E6 68 + dense sensors · E7 112 · E8–E10 160.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, get_args

import gymnasium as gym
import numpy as np

from tactile_rl.families.tactile import sensors
from tactile_rl.families.tactile.paper import LEGEND
from tactile_rl.families.tactile.settings import E3Noise

# Layout of the upstream touch environment's ``observation`` (manipulate_touch_sensors.py).
JOINT_ANGLES = slice(0, 24)
"""Joint angles of the 24 hand joints (rad)."""
JOINT_VELOCITIES = slice(24, 48)
"""Joint velocities of the 24 hand joints (rad/s)."""
OBJECT_STATE = slice(48, 61)
"""Object linear + angular velocity (6) and pose (position 3, quaternion 4)."""
TOUCH_START = 61
"""Index of the first touch value; touch runs to the end of ``observation``."""
GOAL_DIM = 7
"""``desired_goal``: object position (m) and unit quaternion."""
N_SENSORS = 92

TouchTransform = Callable[[np.ndarray, np.ndarray, np.random.Generator], np.ndarray]
"""``(touch, proprioception, rng) -> touch observation``: ``touch`` the raw forces (N),
``proprioception`` the 48 joint angles + velocities of the same step."""


# --- touch transforms: one per condition ------------------------------------------------


def no_touch(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """E1: the touch slice is removed."""
    return touch[:0]


def continuous(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """E2 (and E6, E7): the raw normal forces (N)."""
    return touch


def boolean(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """E4: 1 where a sensor reads a force greater than zero, else 0 (§2.4, ``-v0`` envs)."""
    return (touch > 0.0).astype(np.float64)


def groups_boolean(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """E5: 16 Boolean groups (one per phalanx of each digit plus the palm, Table 2);
    a group is 1 if any of its sensors reads more than zero."""
    return (sensors.group_matrix() @ (touch > 0.0).astype(np.float64) > 0.0).astype(np.float64)


NOISE_SPREAD = 0.2
"""E3: fraction of an active sensor's value shared equally among its neighbours (§3)."""
NOISE_SIGMA = 0.01
"""E3: Gaussian noise σ as a fraction of the median non-zero amplitude (§3)."""
NOISE_SIGMA_N: dict[str, float] = {
    "Egg": 0.03246507381833782,
    "BlockRotateXYZ": 0.023353975907382602,
    "PenRotate": 0.03208243503540892,
    "Block": 0.023353975907382602,
}
"""E3's σ per task, in newtons: ``NOISE_SIGMA`` × the median of the non-zero raw readings
of every sensor over 20 seeded episodes of uniformly random actions, measured by
``measure_noise_sigma`` in ``studies/tactile_e3_sigma.py`` (which prints this table). Fixed per task and
applied at every step, contact or not (``E3_NOISE``)."""
E3_NOISE: tuple[str, ...] = get_args(E3Noise)
"""Where E3's noise falls (setting ``e3_noise``): ``every`` sensor at every step, contact
or not (the default, the paper's reading: §3 puts the noise on the whole vector V, and its
"V values are always greater or equal to zero" bites mostly where noise meets a zero
reading — half of those, against 3–4.5 % of touched ones), or only the ``touched``
sensors, those whose value after the neighbour smoothing is greater than zero (a contact
of their own or a neighbour's share of one). Both draw the same 92 normal numbers per
step, so for one seed they agree on every touched sensor (docs/tactile.md, E3)."""


def spread_to_neighbours(touch: np.ndarray, spread: float = NOISE_SPREAD) -> np.ndarray:
    """E3 step 1: each sensor keeps ``1 - spread`` of its value and gives ``spread`` to its
    neighbours (``sensors.neighbour_matrix``) in equal parts. A sensor without neighbours
    keeps everything, so the total is preserved."""
    keep, source, target, share = sensors.spread_edges(spread)
    return keep * touch + np.bincount(target, weights=share * touch[source],
                                      minlength=touch.shape[0])


def noisy(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator,
          sigma: float = float("nan"), on: str = "every") -> np.ndarray:
    """E3: neighbour smoothing, then Gaussian noise of the task's fixed σ (newtons,
    :data:`NOISE_SIGMA_N`) on every sensor at every step (``on="every"``) or only where
    the smoothed value is > 0 (``on="touched"``; :data:`E3_NOISE`), clipped at 0 since
    forces are non-negative, then ``log(V + 1)`` (§3). One normal number per sensor is
    drawn either way."""
    if not sigma >= 0.0:
        raise ValueError(f"E3 needs a noise sigma >= 0 (newtons), got {sigma!r}")
    if on not in E3_NOISE:
        raise ValueError(f"E3 noise falls on one of {', '.join(E3_NOISE)}, got {on!r}")
    smoothed = spread_to_neighbours(touch)
    noise = rng.normal(0.0, sigma, size=smoothed.shape)
    if on == "touched":
        noise = np.where(smoothed > 0.0, noise, 0.0)
    return np.log1p(np.maximum(smoothed + noise, 0.0))


def zeros(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """E8: the 92 values replaced by zeros."""
    return np.zeros(N_SENSORS)


def copies(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """E9: the 92 values replaced by copies of the 24 joint angles and 24 velocities:
    ``[angles, velocities, angles, velocities[:20]]``."""
    return np.resize(proprio, N_SENSORS)


def uniform(touch: np.ndarray, proprio: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """E10: the 92 values replaced by fresh uniform numbers in [0, 1) at every step
    (the paper: ``numpy.random.rand(92)``), drawn from the env's seeded stream."""
    return rng.random(N_SENSORS)


# --- the table -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Condition:
    """One observation condition of §3."""

    id: str
    """``E1`` … ``E10``."""
    label: str
    """The paper's legend (Figures 4 and 6): ``paper.LEGEND``, the one source."""
    touch: TouchTransform
    """What replaces the 92 raw touch values."""
    proprioception: bool = True
    """Whether the 24 joint angles and 24 joint velocities stay in the observation."""
    dense: bool = False
    """Built on the dense-sensor hand (E6, ``dense.py``) instead of the 92-sensor one."""
    paper_dim: int = 160
    """Observation + desired goal, as the paper counts it (Table 1, §2.2)."""
    noise: bool = False
    """Its transform takes the task's noise ``sigma`` and where it falls, ``on`` (E3)."""


CONDITIONS: dict[str, Condition] = {
    c.id: c
    for c in (
        Condition("E1", LEGEND["E1"], no_touch, paper_dim=68),
        Condition("E2", LEGEND["E2"], continuous),
        Condition("E3", LEGEND["E3"], noisy, noise=True),
        Condition("E4", LEGEND["E4"], boolean),
        Condition("E5", LEGEND["E5"], groups_boolean, paper_dim=84),
        Condition("E6", LEGEND["E6"], continuous, dense=True, paper_dim=995),
        Condition("E7", LEGEND["E7"], continuous, proprioception=False,
                  paper_dim=112),
        Condition("E8", LEGEND["E8"], zeros),
        Condition("E9", LEGEND["E9"], copies),
        Condition("E10", LEGEND["E10"], uniform),
    )
}
"""Every observation condition, by id. E11 probes the trained E4 agent it needs and has no
observation of its own (``activations.py``)."""


def get_condition(condition: str) -> Condition:
    """The table entry for ``condition``; a clear error naming the valid ids otherwise."""
    try:
        return CONDITIONS[condition]
    except KeyError:
        raise ValueError(
            f"unknown tactile condition {condition!r}; valid conditions: "
            f"{', '.join(CONDITIONS)} (E11 is a probe of a trained agent, not an observation)"
        ) from None


# --- the wrapper ---------------------------------------------------------------------------


class TouchCondition(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Rewrites the upstream goal-dict observation into one condition's observation.

    ``observation`` becomes ``[joint angles, joint velocities]`` (unless the condition drops
    proprioception) + object state (13) + the condition's touch values; ``achieved_goal``
    and ``desired_goal`` pass through unchanged, and :meth:`compute_reward` is the upstream
    one, so HER can recompute rewards for relabelled goals.

    Random conditions (E3, E10) draw from a generator of their own, seeded from the seed
    given to :meth:`reset` (so the upstream env's own random stream — goals, initial
    poses — is the same in every condition for the same seed).
    """

    def __init__(self, env: gym.Env, condition: str, noise_sigma: float | None = None,
                 noise_on: str = "every") -> None:
        """``condition``: an id of :data:`CONDITIONS`; ``noise_sigma``: E3's σ in newtons
        (:data:`NOISE_SIGMA_N` of the task; required for E3, unused otherwise);
        ``noise_on``: where E3's noise falls (:data:`E3_NOISE`; unused by the other
        conditions). All are recorded in the env's spec, so ``env.spec.make()`` rebuilds
        the same env."""
        gym.utils.RecordConstructorArgs.__init__(self, condition=condition, noise_sigma=noise_sigma,
                                                 noise_on=noise_on)
        gym.ObservationWrapper.__init__(self, env)
        self.condition = get_condition(condition)
        self._touch: TouchTransform = self.condition.touch
        if noise_on not in E3_NOISE:
            raise ValueError(f"noise_on must be one of {', '.join(E3_NOISE)}, got {noise_on!r}")
        if self.condition.noise:
            if noise_sigma is None:
                raise ValueError(f"{condition} needs the task's noise_sigma (conditions.NOISE_SIGMA_N)")
            noise: Callable[..., np.ndarray] = self.condition.touch
            self._touch = functools.partial(noise, sigma=float(noise_sigma), on=noise_on)
        self._rng = np.random.default_rng()
        upstream = env.observation_space
        assert isinstance(upstream, gym.spaces.Dict)
        upstream_obs = upstream["observation"]
        assert isinstance(upstream_obs, gym.spaces.Box)
        probe = self._transform(np.zeros(upstream_obs.shape[0]))
        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-np.inf, np.inf, shape=probe.shape,
                                              dtype=np.float64),
                "achieved_goal": upstream["achieved_goal"],
                "desired_goal": upstream["desired_goal"],
            }
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if seed is not None:
            # A stream separate from the upstream env's, keyed to the condition's purpose.
            self._rng = np.random.default_rng([seed, 0x7AC])
        return super().reset(seed=seed, options=options)

    def _transform(self, upstream_obs: np.ndarray) -> np.ndarray:
        proprio = upstream_obs[: JOINT_VELOCITIES.stop]
        touch = self._touch(upstream_obs[TOUCH_START:], proprio, self._rng)
        head = upstream_obs[:TOUCH_START] if self.condition.proprioception \
            else upstream_obs[OBJECT_STATE]
        return np.concatenate([head, touch])

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            "observation": self._transform(observation["observation"]),
            "achieved_goal": observation["achieved_goal"],
            "desired_goal": observation["desired_goal"],
        }

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray:
        """The upstream sparse reward (0 at the goal within tolerance, −1 otherwise),
        vectorised over leading batch dimensions as HER needs."""
        return self.env.unwrapped.compute_reward(achieved_goal, desired_goal, info)  # type: ignore[attr-defined]
