"""The contour study's run: classifier → online learning → evaluation trials (paper §2–§4).

A run is one stage on one seed (``settings.stage``):

- ``classifier`` (the registry's ``classifier`` experiment): train the seed's DNN state
  classifier on day-0 random exploration (``classifier.train_seed_classifier``), log its
  metrics (``classifier/train_accuracy``, ``val_accuracy``, ``drift_accuracy``,
  ``train_seconds`` …, and ``classifier/settings/*``) and record it as the run's checkpoint.
- ``learning`` (``Q``, ``CLUP``, ``Q-decay``): the registry's ``needs = "classifier"`` makes
  the runner finish the classifier run of the same seed and budget first and hand over its
  checkpoint (``Job.needs``), so one classifier serves every learner of a seed, as in the
  paper. Then:

  1. Learn online for ``settings.learning_actions`` actions on the learning contour,
     continuing across trials: after a closure or a loss of grasp the next trial starts
     with a new grasp and the 180° move (``env.reset``). The learner sees the classifier's
     state; the reward is +1 for the ground-truth center label (``reward_source =
     "truth"``, the paper's vision system) or for the classifier's center
     (``"classifier"``).
  2. Evaluate the learned greedy policy with tactile feedback only (``trials``).

Metrics of a learning run (the step is the action index, 0-based, for per-action rows;
``settings.learning_actions`` for the rows written once at the end):

- per action: ``reward``, ``cumulative_reward``, ``state`` (classifier state index of the
  context the action was chosen in), ``label`` (its ground-truth index), ``action`` (°);
- end of learning: ``quarter/<1–4>`` (Table 1), ``expected_reward/<state>/<angle>``,
  ``count/<state>/<angle>``, ``arrivals/<state>``, ``policy/<state>`` (°),
  ``classifier/learning_accuracy`` (classifier vs truth on the learning contexts),
  ``learning/*`` (trials, closures, explored, cumulative_reward);
- trials: ``trial/<name>/<trials|closures|closure_rate|actions_before_loss|actions|
  progress_mm|center_fraction>`` for the learned policy on ``test_bag``,
  ``industrial_bag``, ``weighted_bag_even``, ``weighted_bag_end``, ``thick_wire``,
  ``thin_wire``, ``nylon_rope``, and for the straight-line baseline on each of
  ``settings.baseline_contours`` as ``baseline_<contour>`` (plus
  ``trial/baseline_<contour>/aligned_closures``: trials whose trajectory matched the zipper).

Resume: a learning run takes seconds, so a resumed attempt starts again from the first
action; it records no checkpoint (``job.resume_from`` is None for it), and the runner drops
every row an interrupted attempt logged before the next attempt (``Store.rewind_metrics``),
so the redone run has no duplicates. A classifier run whose checkpoint was recorded is
done when resumed (its metrics were stored before the checkpoint); one interrupted while
training trains again from the start (the same classifier: training is deterministic).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tactile_rl.analysis.curves import segment_sums
from tactile_rl.families.base import Job, Recorder, as_settings
from tactile_rl.families.contour.learners import CLUPLearner, QLearner, make_learner
from tactile_rl.families.contour.paper import ACTIONS_DEG, STATES
from tactile_rl.families.contour.settings import ContourSettings
from tactile_rl.families.contour.trials import (
    Classify,
    StraightLine,
    TrialResult,
    baseline_cases,
    policy_chooser,
    run_trial,
    run_trials,
    summarize,
)

if TYPE_CHECKING:  # torch loads only when a run is made
    from tactile_rl.families.contour.classifier import ClassifierSettings

CENTER = STATES.index("center")
CLASSIFIER = "classifier"
"""The registry id of the experiment that trains each seed's classifier, as learning runs
find it in ``Job.needs``."""
TRIAL_CONTOURS = (
    ("test_bag", "test_bag_trials"),
    ("industrial_bag", "industrial_bag_trials"),
    ("weighted_bag_even", "weighted_bag_even_trials"),
    ("weighted_bag_end", "weighted_bag_end_trials"),
    ("thick_wire", "contour_trials"),
    ("thin_wire", "contour_trials"),
    ("nylon_rope", "contour_trials"),
)
"""(contour, settings field with its trial count) of the policy evaluation (§3.4, §4.4)."""

Log = Callable[[int, Mapping[str, float]], None]


@dataclass
class LearningResult:
    """What online learning produced."""

    learner: QLearner | CLUPLearner
    rewards: np.ndarray
    """[actions] reward of every action."""
    states: np.ndarray
    """[actions] classifier state the action was chosen in."""
    labels: np.ndarray
    """[actions] ground-truth label of that state."""
    actions: np.ndarray
    """[actions] action index taken."""
    trials: int
    """Trials started (the last one may be unfinished)."""
    closures: int
    """Trials that ended with the zipper closed."""


def make_classify(classifier: Any) -> Classify:
    """A function from one 19-vector observation to the classifier's state index."""

    def classify(obs: np.ndarray) -> int:
        return int(classifier.predict(np.asarray(obs, dtype=np.float32).reshape(1, -1))[0])

    return classify


def _label(info: Mapping[str, Any]) -> int:
    if "label" in info:
        return int(info["label"])
    from tactile_rl.families.contour.testbed import label_from_offset

    return label_from_offset(float(info["offset_mm"]))


def learn(
    settings: ContourSettings,
    classify: Classify,
    seed: int,
    log: Log | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> LearningResult:
    """Online learning for ``settings.learning_actions`` actions, continuing across trials (§2.3, §3.2)."""
    from tactile_rl.families.contour.testbed import ContourFollowingEnv

    learner_seq, env_seq = np.random.SeedSequence([seed, 1]).spawn(2)
    learner = make_learner(
        settings.learner,
        np.random.default_rng(learner_seq),
        alpha=settings.alpha,
        gamma=settings.gamma,
        epsilon=settings.epsilon,
        epsilon_decay=settings.epsilon_decay,
        epsilon_min=settings.epsilon_min,
        z=settings.z,
    )
    env = ContourFollowingEnv(contour=settings.learning_contour, day=settings.learning_day)
    n = settings.learning_actions
    rewards = np.zeros(n)
    states = np.zeros(n, dtype=np.int64)
    labels = np.zeros(n, dtype=np.int64)
    taken = np.zeros(n, dtype=np.int64)

    obs, info = env.reset(seed=int(env_seq.generate_state(1)[0]))
    state, label = classify(obs), _label(info)
    trials, closures, trial_actions, total = 1, 0, 0, 0.0
    for i in range(n):
        action = learner.select(state)
        obs, truth_reward, terminated, truncated, info = env.step(action)
        trial_actions += 1
        next_state = classify(obs)
        reward = float(truth_reward) if settings.reward_source == "truth" else float(
            next_state == CENTER
        )
        # A capped trial is cut short, not ended by the task: Q still bootstraps from it.
        learner.update(state, action, reward, None if terminated else next_state)
        total += reward
        rewards[i], states[i], labels[i], taken[i] = reward, state, label, action
        if log is not None:
            log(
                i,
                {
                    "reward": reward,
                    "cumulative_reward": total,
                    "state": float(state),
                    "label": float(label),
                    "action": float(ACTIONS_DEG[action]),
                },
            )
        if progress is not None:
            progress(i + 1, total)
        if terminated or truncated or trial_actions >= settings.max_trial_actions:
            closures += int(bool(info.get("closed", False)))
            if i + 1 < n:
                obs, info = env.reset()
                trials += 1
                trial_actions = 0
        state, label = classify(obs), _label(info)
    return LearningResult(learner, rewards, states, labels, taken, trials, closures)


def learning_summary(result: LearningResult, policy: np.ndarray) -> dict[str, float]:
    """The end-of-learning metrics (Table 1 quarters, Fig. 7, the greedy ``policy`` [3]
    (action index per state, from ``learner.policy()``), learning accuracy)."""
    learner = result.learner
    out: dict[str, float] = {}
    for q, value in enumerate(segment_sums(result.rewards, 4), start=1):
        out[f"quarter/{q}"] = float(value)
    expected, counts = learner.expected_reward(), learner.counts()
    for s, state in enumerate(STATES):
        for a, angle in enumerate(ACTIONS_DEG):
            out[f"expected_reward/{state}/{angle}"] = float(expected[s, a])
            out[f"count/{state}/{angle}"] = float(counts[s, a])
        out[f"arrivals/{state}"] = float(learner.arrivals()[s])
        out[f"policy/{state}"] = float(ACTIONS_DEG[int(policy[s])])
    out["classifier/learning_accuracy"] = float(np.mean(result.states == result.labels))
    out["learning/trials"] = float(result.trials)
    out["learning/closures"] = float(result.closures)
    out["learning/explored"] = float(learner.explored)
    out["learning/cumulative_reward"] = float(result.rewards.sum())
    return out


def evaluate(
    settings: ContourSettings,
    policy: np.ndarray,
    classify: Classify,
    seed: int,
    progress: Callable[[str, int], None] | None = None,
) -> dict[str, float]:
    """Trials of the learned greedy ``policy`` ([3] action index per state) with tactile
    feedback only, and the naive straight-line baseline (§3.4, §4.3.1, §4.4).
    ``progress(name, trials_done)`` is called before each group of trials."""
    from tactile_rl.families.contour.testbed import ContourFollowingEnv

    day = settings.learning_day
    choose = policy_chooser(policy, classify)
    seeds = iter(np.random.SeedSequence([seed, 2]).generate_state(4096).tolist())
    out: dict[str, float] = {}
    done = 0
    for contour, count_field in TRIAL_CONTOURS:
        n = int(getattr(settings, count_field))
        if n <= 0:
            continue
        if progress is not None:
            progress(contour, done)
        done += n
        results = run_trials(
            functools.partial(ContourFollowingEnv, contour=contour, day=day),
            choose,
            n=n,
            seeds=seeds,
            max_actions=settings.max_trial_actions,
        )
        out.update({f"trial/{contour}/{k}": v for k, v in summarize(results).items()})

    for contour in settings.baseline_contours if settings.baseline_repeats > 0 else ():
        name = f"baseline_{contour}"
        if progress is not None:
            progress(name, done)
        done += 9 * settings.baseline_repeats
        baseline: list[TrialResult] = []
        aligned = 0
        for trajectory, zipper in baseline_cases(settings.baseline_repeats):
            env = ContourFollowingEnv(contour=contour, day=day, zipper_angle_deg=zipper)
            result = run_trial(
                StraightLine(env, trajectory),
                lambda _obs: 0,
                seed=next(seeds),
                max_actions=settings.max_trial_actions,
            )
            baseline.append(result)
            aligned += int(result.closed and trajectory == zipper)
        out.update({f"trial/{name}/{k}": v for k, v in summarize(baseline).items()})
        out[f"trial/{name}/aligned_closures"] = float(aligned)
    return out


def run(job: Job, recorder: Recorder) -> None:
    """One contour run: the seed's classifier (``stage = "classifier"``) or online learning
    and the evaluation trials with it (``stage = "learning"``); module docstring."""
    from tactile_rl.families.contour.classifier import ClassifierSettings

    settings = as_settings(job.settings, ContourSettings)
    classifier_settings = ClassifierSettings(**settings.classifier_kwargs())
    if settings.stage == "classifier":
        train_and_record_classifier(job, recorder, classifier_settings)
    else:
        learn_and_test(job, recorder, settings, classifier_settings)


def train_and_record_classifier(job: Job, recorder: Recorder, classifier_settings: ClassifierSettings) -> None:
    """The ``classifier`` run: train the seed's state classifier, log its metrics
    (``classifier/*`` at step 0) and record it as the run's checkpoint, which the runner
    hands to the learning runs that need this one. A resumed attempt whose checkpoint was
    recorded has nothing left to do (its metrics were logged before it)."""
    from tactile_rl.families.base import checkpoint_path
    from tactile_rl.families.contour.classifier import TrainedClassifier, train_seed_classifier

    iterations = classifier_settings.iterations
    if job.resume_from is not None:
        clf, _ = TrainedClassifier.load(job.resume_from)  # a damaged file fails here, named
    else:
        recorder.progress(0, iterations, "classifier")
        clf = train_seed_classifier(
            job.seed, classifier_settings, lambda done: recorder.progress(done, iterations, "classifier")
        )
        recorder.log(0, {f"classifier/{k}": float(v) for k, v in clf.metrics.items()})
        recorder.log(
            0,
            {
                f"classifier/settings/{k}": float(v)
                for k, v in dataclasses.asdict(classifier_settings).items()
                if isinstance(v, int | float)
            },
        )
        recorder.artifact("checkpoint", clf.save(checkpoint_path(job.run_dir, 0), job.seed))
    recorder.progress(iterations, iterations, "done", val_accuracy=clf.val_accuracy)


def learn_and_test(
    job: Job, recorder: Recorder, settings: ContourSettings, classifier_settings: ClassifierSettings
) -> None:
    """A learning run: online learning with the classifier of the ``classifier`` run this
    one needs, then the evaluation trials of the learned policy."""
    from tactile_rl.families.contour.classifier import load_for

    n = settings.learning_actions
    n_trials = sum(int(getattr(settings, f)) for _, f in TRIAL_CONTOURS)
    total_steps = n + n_trials + 9 * settings.baseline_repeats * len(settings.baseline_contours)
    # The classifier is the final checkpoint of the run this one needs (by its id where a
    # run needs several).
    needed = next(iter(job.needs.values())) if len(job.needs) == 1 else job.needs.get(CLASSIFIER)
    classify = make_classify(load_for(needed, job.seed, classifier_settings))

    label = f"learning {settings.learner}"
    result = learn(
        settings,
        classify,
        job.seed,
        log=recorder.log,
        progress=lambda i, total: recorder.progress(i, total_steps, label, reward=total),
    )
    # drawn once (ties at random, as in select): the policy recorded is the policy tested
    policy = result.learner.policy()
    summary = learning_summary(result, policy)
    recorder.log(n, summary)

    def trial_progress(name: str, trials_done: int) -> None:
        recorder.progress(n + trials_done, total_steps, f"trials {name}")

    trials = evaluate(settings, policy, classify, job.seed, trial_progress)
    recorder.log(n, trials)
    recorder.progress(
        total_steps, total_steps, "done", reward=summary["learning/cumulative_reward"]
    )
