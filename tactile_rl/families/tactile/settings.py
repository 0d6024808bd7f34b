"""Settings of the tactile study (DDPG + HER on the Shadow hand), paper §2.3 and Tables 1–3.

Field names are the registry's keys (``experiments.toml``, ``[families.tactile]``).
Defaults are the paper's values (which follow OpenAI baselines' HER).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from tactile_rl.families.base import check_choices
from tactile_rl.families.ranges import Range, check_ranges
from tactile_rl.families.tactile.paper import PEER_TASKS

ConditionId = Literal["E1", "E2", "E3", "E4", "E5", "E6", "E7", "E8", "E9", "E10", "E11"]
"""The observation conditions of :data:`~tactile_rl.families.tactile.conditions.CONDITIONS`
and the probe E11 (a test keeps them equal: the conditions are a data table)."""
EnvVersion = Literal["v1"]
"""The touch-env versions; :data:`~tactile_rl.families.tactile.envs.ENV_VERSIONS` is read from it."""
VecEnvKind = Literal["dummy", "subproc"]
ReplayKind = Literal["per_worker", "pooled"]
"""The replay layouts; :data:`~tactile_rl.families.tactile.her.REPLAYS` is read from it."""
E3Noise = Literal["every", "touched"]
"""Where E3's Gaussian noise falls; :data:`~tactile_rl.families.tactile.conditions.E3_NOISE` is read from it."""


@dataclass(frozen=True)
class TactileSettings:
    condition: ConditionId = "E1"
    """Observation condition E1–E10; ``E11`` probes trained agents of the experiment it needs."""
    env_version: EnvVersion = "v1"
    """Gymnasium-Robotics id suffix of the touch environments (``-v1``: mujoco bindings)."""
    epochs: Annotated[int, Range(ge=1)] = 1000
    """Training epochs (paper: Egg 1,000, BlockRotateXYZ 300, PenRotate 1,000, Block 2,000)."""
    workers: Annotated[int, Range(ge=1)] = 19
    """Parallel environments standing in for the paper's 19 MPI workers."""
    rollouts_per_worker: Annotated[int, Range(ge=1)] = 2
    """Episodes each worker collects per cycle."""
    cycles: Annotated[int, Range(ge=1)] = 50
    """Cycles per epoch."""
    batches_per_cycle: Annotated[int, Range(ge=0)] = 40
    """Gradient batches per cycle (0: collect without learning, as ``trl plan``'s learner probe does)."""
    test_rollouts: Annotated[int, Range(ge=1)] = 10
    """Rounds of deterministic test episodes after every epoch, each one episode on every one
    of the ``workers × rollouts_per_worker`` test envs (baselines' evaluator: 10 rounds × 2
    envs per worker = 380 episodes at 19 workers; the paper's text says 10 per worker)."""
    max_episode_steps: Annotated[int, Range(ge=1)] = 100
    """Episode length T (timesteps at 25 Hz)."""
    batch_size: Annotated[int, Range(ge=1)] = 256
    """Transitions per gradient batch."""
    buffer_size: Annotated[int, Range(ge=1)] = 1_000_000
    """Replay buffer capacity in transitions: per worker (``replay = "per_worker"``, as
    baselines) or in all (``pooled``). Stored as whole episodes in float32."""
    replay: ReplayKind = "per_worker"
    """Replay layout: ``per_worker`` keeps ``workers × buffer_size`` transitions and draws
    each worker's ``batch_size`` from its own episodes (baselines; 14.3 GB for E2 at the
    paper's 19 × 10⁶); ``pooled`` keeps ``buffer_size`` in all (small machines)."""
    hidden: Annotated[int, Range(ge=1)] = 256
    """Units per hidden layer of actor and critic."""
    layers: Annotated[int, Range(ge=1)] = 3
    """Hidden layers of actor and critic."""
    lr_actor: Annotated[float, Range(gt=0)] = 1e-3
    """Adam learning rate of the actor."""
    lr_critic: Annotated[float, Range(gt=0)] = 1e-3
    """Adam learning rate of the critic."""
    polyak: Annotated[float, Range(ge=0, le=1)] = 0.95
    """Target-network averaging coefficient, applied once per cycle."""
    gamma: Annotated[float, Range(ge=0, le=1)] = 0.99
    """Discount (baselines: 1 − 1/T)."""
    action_l2: Annotated[float, Range(ge=0)] = 1.0
    """L2 penalty on the actor's pre-scaled actions in its loss."""
    clip_obs: Annotated[float, Range(gt=0)] = 200.0
    """Observation clipping before normalisation."""
    clip_norm: Annotated[float, Range(gt=0)] = 5.0
    """Clipping of normalised observations and goals."""
    random_eps: Annotated[float, Range(ge=0, le=1)] = 0.3
    """Probability of a uniformly random action during training rollouts."""
    noise_eps: Annotated[float, Range(ge=0)] = 0.2
    """Scale of additive Gaussian action noise."""
    her_future_p: Annotated[float, Range(ge=0, le=1)] = 0.8
    """Probability that a sampled transition's goal is relabelled with a future achieved goal."""
    probe_episodes: Annotated[int, Range(ge=1)] = 20
    """E11: probe episodes per trained agent (one run = one seed's agent); the paper ran 100
    episodes per task spread over its five trained agents, 20 each. The activation counts
    and the Q-difference probe come from the same episodes."""
    pool_worker_batches: bool = True
    """One gradient step on the workers' pooled batches (workers × batch_size), as the average
    of the MPI workers' gradients in baselines; False: one batch of ``batch_size``."""
    vec_env: VecEnvKind = "dummy"
    """How the workers' environments are stepped: ``dummy`` (in process) or ``subproc``."""
    e3_noise: E3Noise = "every"
    """E3: noise on ``every`` sensor at every step (the paper's reading) or on ``touched`` ones (> 0 after smoothing)."""

    def __post_init__(self) -> None:
        """Raise ``ValueError`` naming the fault. Each choice (a ``Literal``) and each number's
        range (the ``Range`` in its annotation: sizes at least 1, rates > 0, probabilities and
        coefficients in [0, 1], never NaN or ±inf) are checked by the registry when it loads
        (``specs._check_settings``) and here first (``base.check_choices``, ``check_ranges``), as
        for every family; this family has no rules across fields."""
        check_choices(self)
        check_ranges(self)


PEER_CONDITION: ConditionId = "E1"
"""The one condition of a peer task (``paper.PEER_TASKS``): no touch sensors (a Fetch arm
has none)."""


def check_peer_condition(task: str, condition: str) -> None:
    """``ValueError`` in one line unless ``condition`` is E1 where ``task`` is a peer task."""
    if task in PEER_TASKS and condition != PEER_CONDITION:
        raise ValueError(f"{task} has no touch sensors, so {PEER_CONDITION} (no sensors) is its only "
                         f"condition; got {condition!r}")


def check_task(task: str, settings: TactileSettings) -> None:
    """The registry's check of each experiment's tasks (``Family.check_task``): a peer task
    runs under E1 only, so an experiment naming it with another condition fails at load."""
    check_peer_condition(task, settings.condition)


def run_resources(settings: TactileSettings) -> dict[str, float]:
    """CPUs a run keeps busy: one per environment process with ``vec_env = "subproc"`` (a
    paper run: the 19 workers), else one (every environment stepped in the run's process)."""
    return {"CPU": float(settings.workers if settings.vec_env == "subproc" else 1)}


def run_work(settings: TactileSettings) -> float:
    """Work units of a run for ``trl plan``: training cycles (``epochs × cycles``)."""
    return float(settings.epochs * settings.cycles)
