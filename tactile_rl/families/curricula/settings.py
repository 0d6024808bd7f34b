"""Settings of the sensor-curricula study (PPO on a 4-DoF PyBullet arm), paper Methods, Table 4.

Per-phase values are tables keyed by phase id: ``reach``, ``reach_hold``, ``grasp``,
``pick_place``. Defaults are the paper's values; where the paper leaves a choice open the
default is ours and its docstring says so (``docs/curricula.md``, "Open choices").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal, get_args

from tactile_rl.families.base import check_choices
from tactile_rl.families.ranges import Range, check_ranges

Phase = Literal["reach", "reach_hold", "grasp", "pick_place"]
PHASES: tuple[Phase, ...] = get_args(Phase)
"""The transfer chain's order: π_reach → π_reach-hold → π_grasp → π_pick-place."""

Curriculum = Literal["all", "random", "developed"]
"""The sensor curricula (sensors.py builds their masks). Scratch is not a curriculum: it is
``all`` with ``phases = ["pick_place"]``."""
CURRICULA: tuple[Curriculum, ...] = get_args(Curriculum)
"""The sensor curricula, in the paper's order (written once: the ``Literal`` above)."""
HeadReset = Literal["none", "value", "both"]
"""What a phase resets on entry: nothing, the value head, or both heads (and log σ := 0)."""
DROPOUT_P = 0.15
"""Random curriculum: per-episode probability that a droppable sensor is off (paper)."""
PHASE_TABLES = ("timesteps", "learning_rate", "ent_coef", "vf_coef", "n_epochs", "target_kl",
                "lr_warmup", "normalize", "cnn_trainable", "head_reset")
"""The settings that hold one value per phase (tables keyed by phase id): a phase's training
reads only its own entry."""


@dataclass(frozen=True)
class CurriculaSettings:
    curriculum: Curriculum = "all"
    """Sensor curriculum: ``all``, ``random``, ``developed`` (scratch is ``all`` on ``phases = [pick_place]``)."""
    phases: tuple[Phase, ...] = PHASES
    """Phases trained in order, each fine-tuning from the previous one (a subsequence of the chain)."""
    n_envs: Annotated[int, Range(gt=0)] = 96
    """Parallel training environments (paper: 96 SubprocVecEnv workers)."""
    vec_env: Literal["subproc", "dummy"] = "subproc"
    """``subproc``: one process per env (paper); ``dummy``: all envs in the run's process."""
    n_eval_envs: Annotated[int, Range(gt=0)] = 30
    """Evaluation environments (paper: 30)."""
    eval_episodes: Annotated[int, Range(gt=0)] = 30
    """Deterministic evaluation episodes per evaluation (not in the paper: one per eval env)."""
    evals_per_phase: Annotated[int, Range(gt=0)] = 25
    """Evaluations per phase, evenly spaced; each is followed by a checkpoint (not in the paper)."""
    n_steps: Annotated[int, Range(gt=0)] = 512
    """PPO rollout length per environment."""
    batch_size: Annotated[int, Range(gt=1, why="SB3 normalises advantages per minibatch")] = 256
    """PPO minibatch size."""
    gamma: Annotated[float, Range(ge=0, le=1)] = 0.99
    """Discount."""
    gae_lambda: Annotated[float, Range(ge=0, le=1)] = 0.95
    """GAE λ."""
    clip_range: Annotated[float, Range(gt=0)] = 0.2
    """PPO clip ε."""
    max_grad_norm: Annotated[float, Range(gt=0)] = 0.5
    """Gradient-norm clip."""
    dropout_p: Annotated[float, Range(ge=0, le=1)] = DROPOUT_P
    """Random curriculum: per-episode probability that a sensor is off."""
    vector_features: Annotated[int, Range(ge=1)] = 64
    """Vector branch width: Linear(27 → 64) + ReLU (random mode: 33 → 64, status flags included)."""
    image_features: Annotated[int, Range(ge=1)] = 32
    """NatureCNN output features on the 64 × 64 × 4 RGB-D image."""
    head_width: Annotated[int, Range(ge=1)] = 256
    """Width of each of the two tanh layers of the policy and the value head."""
    timesteps: Annotated[dict[Phase, int], Range(ge=0)] = field(
        default_factory=lambda: {
            "reach": 500_000, "reach_hold": 1_000_000, "grasp": 5_000_000, "pick_place": 10_000_000
        }
    )
    """Training timesteps per phase (Table 4, 'Default timesteps'); rounded up to whole rollouts."""
    learning_rate: Annotated[dict[Phase, float], Range(gt=0)] = field(
        default_factory=lambda: {"reach": 3e-4, "reach_hold": 1e-4, "grasp": 5e-5, "pick_place": 1e-4}
    )
    """Initial learning rate η0 per phase."""
    lr_warmup: Annotated[dict[Phase, float], Range(ge=0, le=1)] = field(
        default_factory=lambda: {"reach": 0.0, "reach_hold": 0.0, "grasp": 0.1, "pick_place": 0.1}
    )
    """Fraction of the phase over which the learning rate rises linearly from η0/20 to η0 (Table 4)."""
    ent_coef: Annotated[dict[Phase, float], Range(ge=0)] = field(
        default_factory=lambda: {"reach": 0.0, "reach_hold": 0.0, "grasp": 0.005, "pick_place": 0.03}
    )
    """Entropy coefficient per phase (random: grasp 0.015, pick-and-place 0.02)."""
    ent_decay_phase: Phase | None = "pick_place"
    """The phase whose entropy coefficient decays linearly to 0 over ``ent_decay_steps`` (Table 4)."""
    ent_decay_steps: Annotated[tuple[int, int], Range(ge=0)] = (7_500_000, 12_500_000)
    """Start and end (timesteps) of the entropy decay (Table 4: 7.5M → 12.5M)."""
    ent_decay_clock: Literal["phase", "chain"] = "phase"
    """Whether ``ent_decay_steps`` count the phase's own timesteps or the chain's cumulative ones
    (the paper does not say; default: the phase's, SB3's counter in a fresh phase model)."""
    vf_coef: Annotated[dict[Phase, float], Range(ge=0)] = field(
        default_factory=lambda: {"reach": 1.0, "reach_hold": 0.5, "grasp": 0.5, "pick_place": 0.5}
    )
    """Value-loss coefficient per phase."""
    n_epochs: Annotated[dict[Phase, int], Range(ge=1)] = field(
        default_factory=lambda: {"reach": 5, "reach_hold": 5, "grasp": 3, "pick_place": 5}
    )
    """PPO epochs per update, per phase."""
    target_kl: Annotated[dict[Phase, float], Range(gt=0, why="SB3 stops an update's epochs once approx_kl > 1.5 × target_kl: 0 would stop every update after its first minibatch, a negative value before it")] = field(
        default_factory=lambda: {"reach": 0.05, "reach_hold": 0.15, "grasp": 0.15, "pick_place": 0.15}
    )
    """Target KL per phase (random pick-and-place: 0.05); SB3 stops an update's epochs at 1.5 × this."""
    kl_early_stop: bool = True
    """Whether an update stops its epochs once approx_kl > 1.5 × ``target_kl`` (SB3's rule, the
    paper's setting). ``false`` runs every epoch of every update (a diagnosis of Reach)."""
    normalize: dict[Phase, Literal["none", "new", "seed_obs"]] = field(
        default_factory=lambda: {"reach": "none", "reach_hold": "none", "grasp": "new", "pick_place": "seed_obs"}
    )
    """VecNormalize per phase (Table 4): ``none``; ``new`` (fresh obs + reward statistics);
    ``seed_obs`` (observation statistics carried from the previous phase, reward statistics reset)."""
    normalize_keys: tuple[Literal["vector", "image"], ...] = ("vector",)
    """Observation keys VecNormalize touches (not in the paper). Normalising maps a dropped
    sensor's zeros to −mean/std, no longer zero; the image is scaled to [0, 1] by the CNN instead."""
    normalize_clip: Annotated[float, Range(gt=0)] = 10.0
    """VecNormalize clip for observations and rewards (Table 4: 10)."""
    cnn_trainable: dict[Phase, bool] = field(
        default_factory=lambda: {"reach": False, "reach_hold": False, "grasp": True, "pick_place": True}
    )
    """Whether the CNN trains in a phase (Table 4; the developed curriculum keeps it frozen
    until the phase that switches the camera on)."""
    head_reset: dict[Phase, HeadReset] = field(
        default_factory=lambda: {"reach": "none", "reach_hold": "value", "grasp": "both", "pick_place": "value"}
    )
    """What entering a phase resets. Reach-Hold: the text says the value head resets at every
    transfer, Table 4 says N/A; default ``value`` (the text)."""
    zero_init_new_inputs: bool = True
    """Developed: zero the weights that read inputs the phase switches on (vector 19:27 at
    Grasp; the heads' image-feature columns at Pick-and-Place, bias-compensated)."""
    cache_frozen_image_features: bool = True
    """While the CNN is frozen and the camera on, the rollout buffer keeps the CNN features
    the policy computed for each collected step instead of the images, and PPO's epochs
    read them instead of running the CNN in every minibatch: the same values up to float
    rounding, one CNN pass per step, and 6 MB instead of 0.8 GB of images at ``paper``."""
    hold_penalty: Literal["displacement", "velocity"] = "displacement"
    """How Reach-Hold's ``−w_v‖Δx_EE‖`` reads ``Δx_EE`` (the paper prints a displacement but
    calls it a "velocity penalty"): ``displacement``, metres moved in one control step (the
    formula as printed, default); ``velocity``, m/s at the 24 Hz control rate (24 × stronger)."""
    carry_optimizer: bool = False
    """Whether Adam's moments carry across phases (not in the paper; default: a fresh
    optimiser per phase, as a new SB3 model per phase has)."""
    solver_iterations: Annotated[int, Range(gt=0)] = 50
    """PyBullet's constraint-solver iterations per 1/240 s physics step (not in the paper,
    which gives 240 Hz and 10 sub-steps). Default 50, PyBullet's own and every measured run's.
    Fewer step the world faster and change every trajectory; what 20 and 10 buy, and what
    they do to the scripted controller, is in ``docs/results/curricula-env.md`` ("What
    cheaper physics would buy"). No training run has been measured at another value."""

    HASH_NEUTRAL: ClassVar[dict[str, object]] = {"solver_iterations": 50}
    """Fields added after runs were stored, with the value that reproduces the behaviour
    before they existed: at that value a field stays out of the settings hash, so the
    store's earlier runs keep their keys (``specs.settings_hash``)."""

    def __post_init__(self) -> None:
        """Raise ``ValueError`` naming the fault: phases out of the chain's order, an unknown
        phase, a trained phase with timesteps 0, a rollout (``n_steps × n_envs``) that
        ``batch_size`` does not divide (SB3 would warn and train on a truncated last minibatch
        every epoch), an entropy decay that ends before it starts. Each choice (a ``Literal``) and
        each number's range (the ``Range`` in its annotation: a non-positive size, a
        ``target_kl`` ≤ 0, NaN …) are checked by the registry when it loads
        (``specs._check_settings``) and here first (``base.check_choices``, ``check_ranges``), as
        for every family."""
        check_choices(self)
        check_ranges(self)
        s = self
        if not s.phases:
            raise ValueError("phases is empty; name at least one of " + ", ".join(PHASES))
        unknown = [p for p in s.phases if p not in PHASES]
        if unknown:
            raise ValueError(f"unknown phase {unknown[0]!r} in phases; valid phases: {', '.join(PHASES)}")
        order = [PHASES.index(p) for p in s.phases]
        if any(b <= a for a, b in zip(order, order[1:], strict=False)):
            raise ValueError(
                f"phases {list(s.phases)} are out of the chain's order; list them in the order "
                f"{', '.join(PHASES)} (each phase at most once)"
            )
        for table_name in PHASE_TABLES:
            table = getattr(s, table_name)
            bad = [k for k in table if k not in PHASES]
            if bad:
                raise ValueError(f"{table_name}: unknown phase {bad[0]!r}; valid phases: {', '.join(PHASES)}")
            missing = [p for p in s.phases if p not in table]
            if missing:
                raise ValueError(f"{table_name}: no value for phase {missing[0]!r}")
        for p in s.phases:
            if s.timesteps[p] <= 0:
                raise ValueError(f"timesteps.{p} = {s.timesteps[p]}: a trained phase needs timesteps > 0")
        rollout = s.n_steps * s.n_envs
        if rollout % s.batch_size:
            raise ValueError(
                f"the rollout n_steps × n_envs = {s.n_steps} × {s.n_envs} = {rollout} "
                f"is not a multiple of batch_size = {s.batch_size} (every epoch would end on a truncated "
                f"minibatch of {rollout % s.batch_size}); choose n_envs, n_steps or batch_size so that it is"
            )
        lo, hi = s.ent_decay_steps
        if not lo <= hi:
            raise ValueError(f"ent_decay_steps = {s.ent_decay_steps}: need start ≤ end")


def check_task(task: str, s: CurriculaSettings) -> None:
    """A run's task and its phases agree: ``chain`` trains the phases listed, a phase's own
    task (``pick_place``: scratch) trains that phase alone. The registry calls this when it
    loads (``Family.check_task``), the run again before it trains."""
    if task != "chain" and tuple(s.phases) != (task,):
        raise ValueError(
            f"task {task!r} trains that phase alone, but phases = {list(s.phases)}; "
            f"set phases = [{task!r}] or use task 'chain' (phases: {', '.join(PHASES)})"
        )


CONTINUATION_FREE: dict[str, str] = {
    "phases": "each run lists the phases it trains; the two lists together must be in the chain's order",
    "vec_env": "where the envs step (in the run's process or one process each), not what they return: "
               "the same env function and seeds build them either way (ppo.make_vec_env), and an env "
               "draws only from its own seeded generator",
}
"""The fields in which a run that continues another run's chain (the registry's ``needs``:
``phase23-*`` after ``phase1-*``) may differ from the run it needs, and why that changes no
learning. Besides these, the per-phase entries (:data:`PHASE_TABLES`) of phases the needed run
did not train, and the entropy decay (``ent_decay_*``) where neither run's ``ent_decay_phase``
is one of them: the needed run's training never reads them."""

_ENT_DECAY = ("ent_decay_phase", "ent_decay_steps", "ent_decay_clock")


def continuation_difference(needed: CurriculaSettings | Mapping[str, Any],
                            settings: CurriculaSettings | Mapping[str, Any],
                            before: Sequence[str] = ()) -> str | None:
    """Where a run of ``settings`` may not continue the chain of a run of ``needed`` (both
    settings objects or their JSON dicts, as a checkpoint stores them): the first difference as
    ``"field = theirs there, ours here"`` (``"learning_rate.reach = …"`` for a per-phase entry),
    or None where the needed run trained its phases exactly as a run of ``settings`` with its
    phases in front would have. ``before``: phases the needed run itself continued from.

    Every field must be equal but :data:`CONTINUATION_FREE`; per-phase tables are compared on
    the needed run's phases, the entropy decay only where its phase is one of them. A field a
    checkpoint written before it existed lacks reads as its ``HASH_NEUTRAL`` value."""
    theirs, ours = _plain(needed), _plain(settings)
    their_phases, our_phases = list(theirs.get("phases", [])), list(ours.get("phases", []))
    chain = [*before, *their_phases, *our_phases]
    order = [PHASES.index(p) if p in PHASES else -1 for p in chain]
    if min(order, default=0) < 0 or any(b <= a for a, b in zip(order, order[1:], strict=False)):
        return (f"phases = {[*before, *their_phases]} there, {our_phases} here: the phases a run continues "
                f"must all come before its own, in the chain's order ({', '.join(PHASES)})")
    neutral = CurriculaSettings.HASH_NEUTRAL
    names = [f.name for f in dataclasses.fields(CurriculaSettings)]
    absent = object()
    decay_matters = any(side.get("ent_decay_phase") in their_phases for side in (theirs, ours))
    for name in [*names, *sorted(set(theirs) - set(names))]:
        if name in CONTINUATION_FREE or (name in _ENT_DECAY and not decay_matters):
            continue
        a, b = theirs.get(name, neutral.get(name, absent)), ours.get(name, neutral.get(name, absent))
        if name in PHASE_TABLES and isinstance(a, dict) and isinstance(b, dict):
            for p in their_phases:
                if a.get(p) != b.get(p):
                    return f"{name}.{p} = {a.get(p)!r} there, {b.get(p)!r} here"
        elif a != b:
            return f"{name} = {'(none)' if a is absent else repr(a)} there, {'(none)' if b is absent else repr(b)} here"
    return None


def check_continues(needed: CurriculaSettings | Mapping[str, Any], settings: CurriculaSettings | Mapping[str, Any],
                    *, before: Sequence[str] = (), needed_name: str = "the needed run") -> None:
    """Raise ``ValueError`` in one line naming the first difference where a run of
    ``settings`` may not continue the chain of ``needed_name``, a run of ``needed``
    (:func:`continuation_difference`)."""
    difference = continuation_difference(needed, settings, before)
    if difference is not None:
        free = ", ".join(CONTINUATION_FREE)
        raise ValueError(
            f"{needed_name} did not train its phases as this chain would have: {difference}; a run continues "
            f"only a chain trained with its own settings (they may differ in {free}, and in the per-phase "
            f"values of phases the needed run does not train)"
        )


def check_needs(task: str, settings: CurriculaSettings, needed: Mapping[str, CurriculaSettings]) -> None:
    """The registry's check of a run and the runs it needs (``needs``; the settings of each
    needed experiment resolved for the same task and budget): a curricula run continues the
    chain of at most one run, whose settings :func:`check_continues` accepts. The registry
    calls it at load (``Family.check_needs``); the run checks the same
    against the needed run's checkpoint (``ppo.read_continuation``)."""
    if len(needed) > 1:
        raise ValueError(f"a curricula run continues the chain of one run it needs, not {len(needed)} "
                         f"({', '.join(needed)})")
    for name, other in needed.items():
        check_continues(other, settings, needed_name=name)


def _plain(settings: CurriculaSettings | Mapping[str, Any]) -> dict[str, Any]:
    """Settings as JSON values (tuples as lists), as a checkpoint's metadata holds them."""
    raw = dataclasses.asdict(settings) if dataclasses.is_dataclass(settings) else dict(settings)

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return value

    return {k: plain(v) for k, v in raw.items()}


def run_resources(settings: CurriculaSettings) -> dict[str, float]:
    """CPUs a run keeps busy: one per training environment process with ``vec_env =
    "subproc"`` (a paper run: 96), else one."""
    return {"CPU": float(settings.n_envs if settings.vec_env == "subproc" else 1)}


def run_work(settings: CurriculaSettings) -> float:
    """Work units of a run for ``trl plan``: training timesteps over its phases."""
    return float(sum(settings.timesteps[p] for p in settings.phases))
