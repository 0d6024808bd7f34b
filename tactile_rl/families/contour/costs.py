"""What a contour run costs, for ``trl plan`` (``families/costs.py``).

A run has one part, by its stage:

- **classifier** (the ``classifier`` run of a seed) — sampling the testbed's training and
  drift sets and training the state classifier. Cost class: the classifier's sizes. Timed
  as a few hundred SGD iterations (``classifier.sgd_loop``) and a few hundred testbed
  samples, scaled to the run's iterations and samples.
- **learning and trials** (a learning run) — its online learning and evaluation trials (seconds at
  the paper's settings), timed whole: ``experiment.learn`` and ``experiment.evaluate`` with
  the run's settings and a classifier of the run's size (untrained: its weights do not
  change what a step costs; its states change the policy, so trial lengths are those of
  another policy). Cost class: the learner, the action and trial counts, the classifier's
  sizes.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

from tactile_rl.families.base import as_settings
from tactile_rl.families.contour.settings import ContourSettings
from tactile_rl.families.costs import CostPart, Measurement, cpu_seconds, single_torch_thread

TIMED_ITERATIONS = 300
TIMED_SAMPLES = 1000


def _classifier_sizes(s: ContourSettings) -> dict[str, Any]:
    return {"hidden": s.classifier_hidden, "layers": s.classifier_layers, "batch_size": s.classifier_batch_size}


def cost_parts(task: str, settings: Any) -> list[CostPart]:
    s = as_settings(settings, ContourSettings)
    from tactile_rl.families.contour.experiment import TRIAL_CONTOURS

    trials = sum(int(getattr(s, field)) for _, field in TRIAL_CONTOURS)
    classifier_key = {**_classifier_sizes(s), "samples": s.classifier_samples, "iterations": s.classifier_iterations}
    run_key = {"learner": s.learner, "actions": s.learning_actions, "max_trial_actions": s.max_trial_actions,
               "trials": trials, "baseline_trials": 9 * s.baseline_repeats * len(s.baseline_contours),
               **_classifier_sizes(s)}
    if s.stage == "classifier":
        return [CostPart("classifier", classifier_key, 1.0, functools.partial(measure_classifier, s))]
    return [CostPart("learning and trials", run_key, 1.0, functools.partial(measure_learning_and_trials, s))]


def measure_classifier(s: ContourSettings) -> Measurement:
    """CPU-seconds of one classifier of ``s``: testbed samples and SGD iterations, each
    timed on a few hundred and scaled."""
    import numpy as np
    import torch

    from tactile_rl.families.contour.classifier import ClassifierSettings, build_network, sgd_loop
    from tactile_rl.families.contour.testbed import sample_dataset

    cs = ClassifierSettings(**s.classifier_kwargs())
    with single_torch_thread():
        t0 = cpu_seconds()
        X, y = sample_dataset(TIMED_SAMPLES, seed=0, day=0.0)
        per_sample = (cpu_seconds() - t0) / TIMED_SAMPLES
        Xt, yt = torch.from_numpy(np.asarray(X, dtype=np.float32)), torch.from_numpy(np.asarray(y, dtype=np.int64))
        network = build_network(cs, Xt.mean(dim=0), Xt.std(dim=0).clamp_min(1e-6))
        generator = torch.Generator().manual_seed(0)
        sgd_loop(network, Xt, yt, dataclasses.replace(cs, iterations=20), generator)  # warm-up
        t0 = cpu_seconds()
        sgd_loop(network, Xt, yt, dataclasses.replace(cs, iterations=TIMED_ITERATIONS), generator)
        per_iteration = (cpu_seconds() - t0) / TIMED_ITERATIONS
    samples = cs.samples + cs.drift_samples
    total = samples * per_sample + cs.iterations * per_iteration
    return Measurement(total, (f"{samples} testbed samples × {per_sample * 1e3:.3f} ms + {cs.iterations} SGD "
                               f"iterations × {per_iteration * 1e3:.2f} ms = {total:.1f} CPU-s"))


def measure_learning_and_trials(s: ContourSettings) -> Measurement:
    """CPU-seconds of one run's learning and trials at ``s`` (see the module docstring)."""
    import torch

    from tactile_rl.families.contour.classifier import (
        ClassifierSettings,
        TrainedClassifier,
        build_network,
    )
    from tactile_rl.families.contour.experiment import evaluate, learn, make_classify

    cs = ClassifierSettings(**s.classifier_kwargs())
    with single_torch_thread():
        torch.manual_seed(0)
        classify = make_classify(TrainedClassifier(build_network(cs), cs))
        t0 = cpu_seconds()
        result = learn(s, classify, seed=0)
        learn_s = cpu_seconds() - t0
        t0 = cpu_seconds()
        evaluate(s, result.learner.policy(), classify, seed=0)
        trials_s = cpu_seconds() - t0
    return Measurement(learn_s + trials_s, f"{s.learner}: {s.learning_actions} learning actions {learn_s:.2f} CPU-s, "
                                           f"trials {trials_s:.2f} CPU-s")
