"""The contour runs at the tiny budget, through MemoryRecorder (real testbed and classifier):
the classifier run of a seed, and the learning runs handed its checkpoint."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.families.base import Job, MemoryRecorder, checkpoint_path
from tactile_rl.families.contour import FAMILY, experiment
from tactile_rl.families.contour.classifier import TrainedClassifier
from tactile_rl.families.contour.learners import control_function
from tactile_rl.families.contour.report import REPORT_KEYS
from tactile_rl.families.contour.settings import ContourSettings
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry

# The tiny budget exactly as the registry defines it (what `trl run contour --budget tiny` runs).
_REGISTRY = load_registry(PACKAGED_REGISTRY)
TINY: ContourSettings = _REGISTRY.resolve_settings(_REGISTRY.experiments["Q"], "bag", "tiny")
ACTIONS_DEG = (135, 155, 180, 225, 270)
STATES = ("high", "center", "low")
assert TINY.actions is not None
TINY_ACTIONS: int = TINY.actions


def make_job(tmp: Path, experiment_id: str, seed: int, **changes: object) -> Job:
    """A learning run of ``seed``, handed that seed's classifier as the runner hands it."""
    learner = "q" if experiment_id == "Q" else "clup"
    settings = dataclasses.replace(TINY, learner=learner, **changes)  # type: ignore[arg-type]
    run_dir = tmp / f"{experiment_id}-{seed}-{len(changes)}"
    run_dir.mkdir(parents=True, exist_ok=True)
    return Job(
        experiment=experiment_id, family="contour", task="bag", seed=seed, budget="tiny",
        settings=settings, run_dir=run_dir, cache_dir=tmp / "cache",
        needs={"classifier": classifier_of(tmp, seed)[0].artifacts[0][1]},
    )


def classifier_job(tmp: Path, seed: int, name: str = "") -> Job:
    settings = _REGISTRY.resolve_settings(_REGISTRY.experiments["classifier"], "bag", "tiny")
    run_dir = tmp / f"classifier-{seed}{name}"
    run_dir.mkdir(parents=True, exist_ok=True)
    return Job(experiment="classifier", family="contour", task="bag", seed=seed, budget="tiny",
               settings=settings, run_dir=run_dir, cache_dir=tmp / "cache")


@functools.cache
def classifier_of(tmp: Path, seed: int) -> tuple[MemoryRecorder, pd.DataFrame]:
    """The classifier run of ``seed`` (trained once per module's folder and seed)."""
    return run(classifier_job(tmp, seed))


def run(job: Job) -> tuple[MemoryRecorder, pd.DataFrame]:
    recorder = MemoryRecorder()
    FAMILY.run(job, recorder)
    return recorder, recorder.frame()


def values(frame: pd.DataFrame, key: str) -> np.ndarray:
    return frame[frame["key"] == key].sort_values("step")["value"].to_numpy()


def last(frame: pd.DataFrame, key: str) -> float:
    return float(values(frame, key)[-1])


@pytest.fixture(scope="module")
def tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("contour")


@pytest.fixture(scope="module")
def q_run(tmp: Path) -> tuple[MemoryRecorder, pd.DataFrame]:
    return run(make_job(tmp, "Q", 0))


@pytest.fixture(scope="module")
def clup_run(tmp: Path, q_run: tuple[MemoryRecorder, pd.DataFrame]) -> tuple[MemoryRecorder, pd.DataFrame]:
    return run(make_job(tmp, "CLUP", 0))


def test_per_action_rows(q_run: tuple[MemoryRecorder, pd.DataFrame]) -> None:
    _, frame = q_run
    reward = values(frame, "reward")
    assert len(reward) == TINY_ACTIONS
    assert set(np.unique(reward)) <= {0.0, 1.0}
    np.testing.assert_allclose(values(frame, "cumulative_reward"), np.cumsum(reward))
    assert set(values(frame, "action")) <= set(ACTIONS_DEG)
    assert set(values(frame, "state")) <= {0.0, 1.0, 2.0}
    assert set(values(frame, "label")) <= {0.0, 1.0, 2.0}
    steps = frame[frame["key"] == "reward"]["step"].to_numpy()
    assert steps.tolist() == list(range(TINY_ACTIONS))


def test_end_of_learning_summary(q_run: tuple[MemoryRecorder, pd.DataFrame]) -> None:
    _, frame = q_run
    reward = values(frame, "reward")
    quarters = [last(frame, f"quarter/{q}") for q in range(1, 5)]
    assert quarters == [float(s.sum()) for s in np.array_split(reward, 4)]
    assert last(frame, "learning/cumulative_reward") == reward.sum()
    counts = np.array([[last(frame, f"count/{s}/{a}") for a in ACTIONS_DEG] for s in STATES])
    assert counts.sum() == TINY_ACTIONS
    arrivals = [last(frame, f"arrivals/{s}") for s in STATES]
    assert arrivals == counts.sum(axis=1).tolist()
    # arrivals per state are the decision contexts the classifier reported
    state = values(frame, "state")
    assert arrivals == [float((state == i).sum()) for i in range(3)]
    for s in STATES:
        assert last(frame, f"policy/{s}") in ACTIONS_DEG
        for a in ACTIONS_DEG:
            assert np.isfinite(last(frame, f"expected_reward/{s}/{a}"))
    accuracy = last(frame, "classifier/learning_accuracy")
    assert accuracy == pytest.approx(float(np.mean(state == values(frame, "label"))))
    assert last(frame, "learning/trials") >= 1


def test_the_classifier_run_records_its_metrics_and_checkpoint(tmp: Path) -> None:
    recorder, frame = classifier_of(tmp, 0)
    for key in ("train_accuracy", "val_accuracy", "drift_accuracy"):
        acc = last(frame, f"classifier/{key}")
        assert 0.0 <= acc <= 1.0
    assert last(frame, "classifier/settings/iterations") == TINY.classifier_iterations
    assert last(frame, "classifier/train_samples") + last(frame, "classifier/val_samples") == TINY.classifier_samples
    assert set(frame["step"]) == {0}
    kinds = [k for k, _ in recorder.artifacts]
    assert kinds == ["checkpoint"]
    path = recorder.artifacts[0][1]
    assert path == checkpoint_path(tmp / "classifier-0", 0) and path.exists()
    assert recorder.last_progress == (TINY.classifier_iterations, TINY.classifier_iterations, "done",
                                      {"val_accuracy": last(frame, "classifier/val_accuracy")})


def test_a_learning_run_uses_the_classifier_it_is_handed(
    tmp: Path, q_run: tuple[MemoryRecorder, pd.DataFrame], clup_run: tuple[MemoryRecorder, pd.DataFrame]
) -> None:
    clf, _ = TrainedClassifier.load(classifier_of(tmp, 0)[0].artifacts[0][1])
    for recorder, frame in (q_run, clup_run):
        # the states it acted on are that classifier's: its accuracy during learning is what
        # the classifier scores on the logged labels, and it logs none of the classifier's
        # own metrics (those are the classifier run's) nor any artifact
        assert not recorder.artifacts
        assert {k for k in frame["key"] if k.startswith("classifier/")} == {"classifier/learning_accuracy"}
        state, label = values(frame, "state"), values(frame, "label")
        assert last(frame, "classifier/learning_accuracy") == pytest.approx(float(np.mean(state == label)))
    assert clf.settings.iterations == TINY.classifier_iterations


def test_a_learning_run_refuses_a_missing_or_wrong_classifier(tmp: Path) -> None:
    job = make_job(tmp, "Q", 0)
    with pytest.raises(ValueError, match='needs = "classifier"'):
        run(dataclasses.replace(job, needs={}))
    with pytest.raises(ValueError, match="is seed 1's, this run is seed 0's; redo the classifier run"):
        run(dataclasses.replace(job, needs={"classifier": classifier_of(tmp, 1)[0].artifacts[0][1]}))
    other = dataclasses.replace(job, settings=dataclasses.replace(TINY, learner="q", classifier_hidden=8))
    with pytest.raises(ValueError, match=r"other settings: hidden 32 \(this run: 8\)"):
        run(other)


def test_a_resumed_classifier_run_with_its_checkpoint_trains_nothing(
    tmp: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    done = classifier_of(tmp, 0)[0].artifacts[0][1]
    from tactile_rl.families.contour import classifier

    def no_training(*args: object, **kw: object) -> None:
        raise AssertionError("retrained")

    monkeypatch.setattr(classifier, "train_seed_classifier", no_training)
    recorder, frame = run(dataclasses.replace(classifier_job(tmp, 0, "-resumed"), resume_from=done))
    # the first attempt's rows stay in the store (they precede the checkpoint): none again
    assert frame.empty and not recorder.artifacts
    assert recorder.last_progress is not None and recorder.last_progress[2] == "done"


def test_every_learner_needs_the_classifier_of_its_own_settings() -> None:
    learners = [e for e in _REGISTRY.experiments.values() if e.family == "contour" and e.id != "classifier"]
    assert sorted(e.id for e in learners) == ["CLUP", "Q", "Q-decay"]
    assert "classifier" in _REGISTRY.groups()["contour"]
    for exp in learners:
        assert exp.needs == ("classifier",)
        for budget in _REGISTRY.budgets:
            ours = _REGISTRY.resolve_settings(exp, "bag", budget)
            theirs = _REGISTRY.resolve_settings(_REGISTRY.experiments["classifier"], "bag", budget)
            assert (ours.stage, theirs.stage) == ("learning", "classifier")
            assert ours.classifier_kwargs() == theirs.classifier_kwargs(), (exp.id, budget)


def test_clup_explores_throughout_a_tiny_run(clup_run: tuple[MemoryRecorder, pd.DataFrame]) -> None:
    # D(40) ≈ 5.05 and 40 arrivals over 15 arms: no arm can exceed D, every action explores
    assert control_function(TINY_ACTIONS) > TINY_ACTIONS / 15
    assert last(clup_run[1], "learning/explored") == TINY_ACTIONS


def test_trial_metrics(clup_run: tuple[MemoryRecorder, pd.DataFrame]) -> None:
    _, frame = clup_run
    for contour, n in (("test_bag", 2), ("industrial_bag", 1), ("weighted_bag_even", 1),
                       ("weighted_bag_end", 1), ("thick_wire", 1), ("thin_wire", 1),
                       ("nylon_rope", 1), ("baseline_industrial_bag", 9), ("baseline_test_bag", 9)):
        assert last(frame, f"trial/{contour}/trials") == n
        closures = last(frame, f"trial/{contour}/closures")
        assert 0 <= closures <= n
        assert 1 <= last(frame, f"trial/{contour}/actions") <= TINY.max_trial_actions
    for bag in TINY.baseline_contours:
        aligned = last(frame, f"trial/baseline_{bag}/aligned_closures")
        assert 0 <= aligned <= min(3, last(frame, f"trial/baseline_{bag}/closures"))


def test_policy_recorded_is_the_policy_tested(tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    tested: list[np.ndarray] = []
    evaluate = experiment.evaluate

    def spy(settings: ContourSettings, policy: np.ndarray, *args: object, **kw: object) -> dict[str, float]:
        tested.append(np.asarray(policy).copy())
        return evaluate(settings, policy, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(experiment, "evaluate", spy)
    _, frame = run(make_job(tmp, "Q", 1))
    recorded = [last(frame, f"policy/{s}") for s in STATES]
    assert recorded == [float(ACTIONS_DEG[a]) for a in tested[0]]


def test_q_decay_runs_its_own_schedule(tmp: Path) -> None:
    spec = _REGISTRY.experiments["Q-decay"]
    settings = _REGISTRY.resolve_settings(spec, "bag", "paper")
    assert (settings.learner, settings.epsilon, settings.epsilon_min) == ("q", 0.8, 0.1)
    assert settings.epsilon_decay > 0 and settings.learning_actions == 757
    # fewer random moves than constant ε over the same actions and seed
    _, constant = run(make_job(tmp, "Q", 2, actions=200))
    _, decaying = run(make_job(tmp, "Q", 2, actions=200, epsilon_decay=0.01, epsilon_min=0.1))
    assert last(decaying, "learning/explored") < last(constant, "learning/explored")


def test_progress_reports_the_end(clup_run: tuple[MemoryRecorder, pd.DataFrame]) -> None:
    recorder, _ = clup_run
    assert recorder.last_progress is not None
    step, total, label, show = recorder.last_progress
    assert step == total and label == "done"
    assert "reward" in show


def test_same_seed_same_run(tmp: Path, q_run: tuple[MemoryRecorder, pd.DataFrame]) -> None:
    _, again = run(make_job(tmp, "Q", 0))
    for key in ("reward", "action", "state", "label"):
        np.testing.assert_array_equal(values(again, key), values(q_run[1], key))


def test_reward_from_the_classifier(tmp: Path) -> None:
    _, frame = run(make_job(tmp, "CLUP", 0, reward_source="classifier"))
    reward, state = values(frame, "reward"), values(frame, "state")
    # reward i is +1 when the classifier calls the state after action i center; that state
    # is the next decision context except where a trial ended and a new grasp began.
    mismatches = int((reward[:-1] != (state[1:] == 1)).sum())
    assert mismatches <= last(frame, "learning/trials") - 1


def test_report_keys_cover_what_is_logged(clup_run: tuple[MemoryRecorder, pd.DataFrame]) -> None:
    keys = set(clup_run[1]["key"])
    prefixes = [k[:-1] for k in REPORT_KEYS if k.endswith("*")]
    exact = {k for k in REPORT_KEYS if not k.endswith("*")}
    needed = {k for k in keys if k in exact or any(k.startswith(p) for p in prefixes)}
    # per action only the cumulative reward is read by the reports
    assert {k for k in needed if k in {"reward", "state", "label", "action"}} == set()
    assert "cumulative_reward" in needed and "quarter/1" in needed


