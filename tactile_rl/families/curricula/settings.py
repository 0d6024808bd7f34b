"""Settings of the sensor-curricula study (PPO on a 4-DoF PyBullet arm), paper Methods, Table 4.

Per-phase values are tables keyed by phase id: ``reach``, ``reach_hold``, ``grasp``,
``pick_place``. Defaults are the paper's values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

Phase = Literal["reach", "reach_hold", "grasp", "pick_place"]
PHASES: tuple[Phase, ...] = get_args(Phase)
Curriculum = Literal["all", "random", "developed", "scratch"]
"""The sensor curricula of :data:`~tactile_rl.families.curricula.sensors.CURRICULA` and
``scratch`` (a test keeps them equal)."""


@dataclass(frozen=True)
class CurriculaSettings:
    curriculum: Curriculum = "all"
    """Sensor curriculum: ``all``, ``random``, ``developed``; ``scratch`` trains pick-and-place alone."""
    phases: tuple[Phase, ...] = PHASES
    """Phases trained in order, each fine-tuning from the previous checkpoint."""
    n_envs: int = 96
    """Parallel training environments (paper: 96 SubprocVecEnv workers)."""
    n_eval_envs: int = 30
    """Evaluation environments."""
    n_steps: int = 512
    """PPO rollout length per environment."""
    batch_size: int = 256
    """PPO minibatch size."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE λ."""
    clip_range: float = 0.2
    """PPO clip ε."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip."""
    dropout_p: float = 0.15
    """Random curriculum: per-episode probability that a sensor is off."""
    timesteps: dict[Phase, int] = field(
        default_factory=lambda: {
            "reach": 500_000, "reach_hold": 1_000_000, "grasp": 5_000_000, "pick_place": 10_000_000
        }
    )
    """Training timesteps per phase (Table 4, 'Default timesteps')."""
    learning_rate: dict[Phase, float] = field(
        default_factory=lambda: {"reach": 3e-4, "reach_hold": 1e-4, "grasp": 5e-5, "pick_place": 1e-4}
    )
    """Initial learning rate η0 per phase; grasp and pick-and-place warm up from η0/20 over 10 %."""
    ent_coef: dict[Phase, float] = field(
        default_factory=lambda: {"reach": 0.0, "reach_hold": 0.0, "grasp": 0.005, "pick_place": 0.03}
    )
    """Entropy coefficient per phase (random: grasp 0.015, pick-and-place 0.02, decayed to 0)."""
    vf_coef: dict[Phase, float] = field(
        default_factory=lambda: {"reach": 1.0, "reach_hold": 0.5, "grasp": 0.5, "pick_place": 0.5}
    )
    """Value-loss coefficient per phase."""
    n_epochs: dict[Phase, int] = field(
        default_factory=lambda: {"reach": 5, "reach_hold": 5, "grasp": 3, "pick_place": 5}
    )
    """PPO epochs per update, per phase."""
    target_kl: dict[Phase, float] = field(
        default_factory=lambda: {"reach": 0.05, "reach_hold": 0.15, "grasp": 0.15, "pick_place": 0.15}
    )
    """Target KL per phase (random pick-and-place: 0.05)."""
