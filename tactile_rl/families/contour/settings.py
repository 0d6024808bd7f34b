"""Settings of the contour-following study (Q-learning vs CLUP on a ziplock bag).

Paper: ``shared/papers/contour-following-cmab.txt``. Field names are the registry's
keys (``experiments.toml``, ``[families.contour]``); defaults are the paper's values
(§2.3 learners, §2.6 classifier, §3.4 and §4.3–4.4 trials). Import-light: no torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal, get_args

from tactile_rl.families.base import check_choices
from tactile_rl.families.contour.paper import ACTIONS_TAKEN, CONTROL_Z
from tactile_rl.families.ranges import Range, check_ranges

Stage = Literal["learning", "classifier"]
Learner = Literal["q", "clup"]
RewardSource = Literal["truth", "classifier"]
ContourName = Literal[
    "industrial_bag", "test_bag", "weighted_bag_even", "weighted_bag_end", "thick_wire", "thin_wire", "nylon_rope"
]
"""The contours of :data:`~tactile_rl.families.contour.contours.CONTOURS` (a test keeps them equal)."""
STAGES: tuple[Stage, ...] = get_args(Stage)
LEARNERS: tuple[Learner, ...] = get_args(Learner)
REWARD_SOURCES: tuple[RewardSource, ...] = get_args(RewardSource)


@dataclass(frozen=True)
class ContourSettings:
    # --- what the run does
    stage: Stage = "learning"
    """``learning``: online learning and the evaluation trials with the state classifier of
    the seed, which the run receives from the ``classifier`` run it needs (the registry's
    ``needs = "classifier"``); ``classifier``: train that classifier only (§2.6) and record
    it as the run's checkpoint (the ``classifier`` experiment: one per seed, shared by the
    learners as in the paper). The learner and trial fields do nothing in a classifier run."""

    # --- learner (§2.3)
    learner: Learner = "clup"
    """``q`` (Q-learning, §2.3.1) or ``clup`` (the CLUP contextual bandit, §2.3.2, Fig. 3)."""
    actions: Annotated[int | None, Range(ge=1)] = None
    """Learning actions, continuing across trials; None = the paper's count for this
    learner (``paper.ACTIONS_TAKEN``: 757 for Q, 758 for CLUP, Fig. 7)."""
    alpha: Annotated[float, Range(ge=0, le=1)] = 0.25
    """Q-learning learning rate α (§2.3.1)."""
    gamma: Annotated[float, Range(ge=0, le=1)] = 1.0
    """Q-learning discount γ (§2.3.1: 1, future rewards not discounted)."""
    epsilon: Annotated[float, Range(ge=0, le=1)] = 0.8
    """Q-learning exploration rate ε: probability of a uniformly random action (§2.3.1)."""
    epsilon_decay: Annotated[float, Range(ge=0)] = 0.0
    """Exponential ε decay per action toward ``epsilon_min``:
    ε_t = ε_min + (ε − ε_min)·exp(−epsilon_decay·t), t = updates so far; 0 keeps ε constant
    (the paper's runs; §2.3.1 names "an exponentially decaying exploration rate" as an option)."""
    epsilon_min: Annotated[float, Range(ge=0, le=1)] = 0.0
    """Floor that a decaying ε approaches (the ``Q-decay`` experiment: 0.1)."""
    z: Annotated[float, Range()] = CONTROL_Z
    """CLUP similarity exponent of the control function D(t) = t^z log t (Eq. 1)."""
    reward_source: RewardSource = "truth"
    """Reward during learning: ``truth`` (ground-truth label, as the paper's vision system)
    or ``classifier`` (+1 when the classifier says center)."""
    max_trial_actions: Annotated[int, Range(ge=1)] = 100
    """Cap on actions in one trial (learning and evaluation); a capped trial ends as if
    the grasp were lost. The paper's trials ended only by closure or loss."""
    learning_day: Annotated[float, Range(ge=0)] = 84.0
    """Day of the sensor-drift model on which learning and trials take place; the
    classifier is trained on day 0 data (paper: learning 84 days after training, §4.2)."""
    learning_contour: ContourName = "industrial_bag"
    """Contour used for learning (paper: the 1.7 mm industrial bag)."""

    # --- classifier (§2.6); None = the default of ``classifier.ClassifierSettings``
    classifier_samples: Annotated[int, Range(ge=10)] = 8000
    """Labelled samples from random exploration (paper: 8,000)."""
    classifier_val_fraction: Annotated[float, Range(gt=0, lt=1)] = 0.1
    """Validation fraction (paper: 90/10 split, 7,200 / 800)."""
    classifier_hidden: Annotated[int, Range(ge=1)] = 512
    """Nodes per hidden layer (paper: 512)."""
    classifier_layers: Annotated[int, Range(ge=1)] = 3
    """Hidden layers (paper: 3)."""
    classifier_dropout: Annotated[float, Range(ge=0, lt=1)] = 0.5
    """Dropout rate (paper: 50 %)."""
    classifier_iterations: Annotated[int, Range(ge=1)] = 15000
    """SGD iterations (paper: about 15,000)."""
    classifier_batch_size: Annotated[int | None, Range(ge=1)] = None
    """SGD minibatch size; None = the classifier module's default (the paper does not say)."""
    classifier_lr: Annotated[float | None, Range(gt=0)] = None
    """Initial SGD learning rate; None = the classifier module's default."""
    classifier_lr_decay: Annotated[float | None, Range(gt=0, le=1)] = None
    """Exponential learning-rate decay; None = the classifier module's default."""
    classifier_decay_steps: Annotated[int | None, Range(ge=1)] = None
    """Iterations per learning-rate decay step; None = the classifier module's default."""
    classifier_weight_decay: Annotated[float | None, Range(ge=0)] = None
    """L2 regularisation; None = the classifier module's default."""

    # --- evaluation trials with the learned policy, tactile feedback only (§3.4, §4.3.1, §4.4)
    test_bag_trials: Annotated[int, Range(ge=0)] = 10
    """Trials on the empty 1.4 mm test bag (paper: 10, all closed)."""
    industrial_bag_trials: Annotated[int, Range(ge=0)] = 10
    """Trials on the industrial bag that learning used (not in the paper: the learned policy
    on the baseline's bag, so that policy and baseline are compared like with like)."""
    weighted_bag_even_trials: Annotated[int, Range(ge=0)] = 2
    """Trials with 10 g spread evenly (paper: 7 weighted trials, 5 closed; 5 of them with the
    weight at the end, so 2 even — inferred, the paper gives only the totals)."""
    weighted_bag_end_trials: Annotated[int, Range(ge=0)] = 5
    """Trials with the weight pushed to the end (paper: 5, 3 closed)."""
    contour_trials: Annotated[int, Range(ge=0)] = 3
    """Trials on each of thick wire, thin wire and nylon rope (paper: not stated)."""
    baseline_repeats: Annotated[int, Range(ge=0)] = 2
    """Repeats of each of the 3 × 3 straight-line baseline combinations (paper: 2 → 18 trials)."""
    baseline_contours: tuple[ContourName, ...] = ("industrial_bag", "test_bag")
    """Contours the naive straight-line baseline runs on (paper: the industrial bag, the grasp
    as during learning; the test bag is ours, to compare it with the policy's test-bag
    trials like with like). Metrics: ``trial/baseline_<contour>/…``."""

    @property
    def learning_actions(self) -> int:
        """How many actions learning runs: ``actions``, or the paper's count for the learner."""
        return self.actions if self.actions is not None else ACTIONS_TAKEN[self.learner]

    def classifier_kwargs(self) -> dict[str, Any]:
        """The classifier fields as ``ClassifierSettings`` keyword arguments (None left out;
        ``drift_day`` = ``learning_day``)."""
        values: dict[str, Any] = {
            "samples": self.classifier_samples,
            "val_fraction": self.classifier_val_fraction,
            "hidden": self.classifier_hidden,
            "layers": self.classifier_layers,
            "dropout": self.classifier_dropout,
            "iterations": self.classifier_iterations,
            "batch_size": self.classifier_batch_size,
            "lr": self.classifier_lr,
            "lr_decay": self.classifier_lr_decay,
            "decay_steps": self.classifier_decay_steps,
            "weight_decay": self.classifier_weight_decay,
            # the classifier's drift accuracy is measured on the day learning happens
            "drift_day": self.learning_day,
        }
        return {k: v for k, v in values.items() if v is not None}

    def __post_init__(self) -> None:
        """Each choice (a ``Literal``) by ``base.check_choices``, each number against the
        ``Range`` its annotation declares by ``check_ranges``, then the rules across fields, as
        for every family (the registry also checks choices and ranges when it loads)."""
        check_choices(self)
        check_ranges(self)
        if self.epsilon_min > self.epsilon:
            raise ValueError(
                f"need epsilon_min ≤ epsilon (ε decays toward epsilon_min), got epsilon_min {self.epsilon_min}, "
                f"epsilon {self.epsilon}"
            )
