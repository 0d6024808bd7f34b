"""The DNN state classifier: architecture, training, prediction, its checkpoint file."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from tactile_rl.families.checkpoint import CheckpointError, write_checkpoint
from tactile_rl.families.contour import classifier as classifier_module
from tactile_rl.families.contour.classifier import (
    ClassifierSettings,
    TrainedClassifier,
    build_network,
    evaluate,
    load_for,
    lr_schedule,
    train_classifier,
    train_seed_classifier,
)
from tactile_rl.families.contour.testbed import sample_dataset

SMALL = ClassifierSettings(samples=300, hidden=16, iterations=60, batch_size=16, drift_samples=100)


def test_paper_network_is_19_to_3x512_to_3_with_dropout() -> None:
    settings = ClassifierSettings()
    assert (settings.samples, settings.val_fraction, settings.iterations) == (8000, 0.1, 15000)
    net = build_network(settings)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [
        (19, 512),
        (512, 512),
        (512, 512),
        (512, 3),
    ]
    dropouts = [m for m in net if isinstance(m, nn.Dropout)]
    assert len(dropouts) == 3 and all(m.p == 0.5 for m in dropouts)
    assert sum(isinstance(m, nn.ReLU) for m in net) == 3


def test_learning_rate_decays_exponentially() -> None:
    rates = lr_schedule(ClassifierSettings(lr=0.1, lr_decay=0.5, decay_steps=100, iterations=201))
    assert rates[0] == pytest.approx(0.1)
    assert rates[100] == pytest.approx(0.05)
    assert rates[200] == pytest.approx(0.025)


@pytest.fixture(scope="module")
def trained() -> tuple[TrainedClassifier, np.ndarray, np.ndarray]:
    X, y = sample_dataset(1500, seed=0)
    settings = ClassifierSettings(samples=1500, hidden=64, iterations=1500, batch_size=32)
    return train_classifier(X, y, settings, seed=0), X, y


def test_training_learns_and_drift_lowers_accuracy(trained) -> None:
    clf, _, _ = trained
    assert clf.val_accuracy > 0.7  # chance is about 0.35
    assert clf.train_accuracy > 0.7
    X0, y0 = sample_dataset(1500, seed=7, day=0.0)
    X84, y84 = sample_dataset(1500, seed=7, day=84.0)
    fresh, drifted = evaluate(clf, X0, y0), evaluate(clf, X84, y84)
    assert fresh > 0.7
    assert drifted < fresh - 0.05


def test_predict_matches_torch_for_one_vector_and_a_batch(trained) -> None:
    clf, X, _ = trained
    with torch.no_grad():
        expected = clf.network(torch.from_numpy(X[:50])).argmax(dim=1).numpy()
    np.testing.assert_array_equal(clf.predict(X[:50]), expected)
    one = clf.predict(X[3])
    assert one.shape == (1,) and one.dtype == np.int64 and one[0] == expected[3]


def test_save_and_load_round_trip(trained, tmp_path: Path) -> None:
    clf, X, _ = trained
    path = clf.save(tmp_path / "c", seed=5)
    assert path == tmp_path / "c.ckpt"
    again, meta = TrainedClassifier.load(path)
    np.testing.assert_array_equal(again.predict(X), clf.predict(X))
    assert again.val_accuracy == clf.val_accuracy
    assert again.settings == clf.settings
    assert meta["seed"] == 5 and meta["model_version"] == classifier_module.MODEL_VERSION


def test_a_checkpoint_that_is_no_classifier_is_refused(tmp_path: Path) -> None:
    path = write_checkpoint(tmp_path / "other.ckpt", {"epochs_done": 3})
    with pytest.raises(CheckpointError, match="is not a contour state classifier"):
        TrainedClassifier.load(path)


def test_training_is_deterministic_per_seed() -> None:
    X, y = sample_dataset(300, seed=1)
    a = train_classifier(X, y, SMALL, seed=4)
    b = train_classifier(X, y, SMALL, seed=4)
    np.testing.assert_array_equal(a.logits(X), b.logits(X))
    assert torch.get_num_threads() >= 1


def test_a_seed_classifier_is_the_same_every_time_and_scored_on_drift() -> None:
    clf = train_seed_classifier(3, SMALL)
    again = train_seed_classifier(3, SMALL)
    X, _ = sample_dataset(50, seed=9)
    np.testing.assert_array_equal(clf.logits(X), again.logits(X))
    for key in ("train_accuracy", "val_accuracy", "drift_accuracy"):
        assert 0.0 <= clf.metrics[key] <= 1.0
        assert clf.metrics[key] == again.metrics[key]
    assert (clf.metrics["drift_day"], clf.metrics["drift_samples"]) == (84.0, 100.0)
    assert clf.metrics["train_samples"] + clf.metrics["val_samples"] == 300
    other = train_seed_classifier(4, SMALL)
    assert not np.array_equal(other.logits(X), clf.logits(X))


def test_progress_does_not_change_training() -> None:
    seen: list[int] = []
    settings = dataclasses.replace(SMALL, iterations=600)
    with_progress = train_seed_classifier(3, settings, seen.append)
    without = train_seed_classifier(3, settings)
    assert seen == [250, 500, 600]
    X, _ = sample_dataset(50, seed=9)
    np.testing.assert_array_equal(with_progress.logits(X), without.logits(X))


def test_load_for_checks_seed_settings_and_versions(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = train_seed_classifier(3, SMALL).save(tmp_path / "c", seed=3)
    assert load_for(path, 3, SMALL).settings == SMALL
    with pytest.raises(ValueError, match="is seed 3's, this run is seed 4's"):
        load_for(path, 4, SMALL)
    with pytest.raises(ValueError, match=r"other settings: hidden 16 \(this run: 8\)"):
        load_for(path, 3, dataclasses.replace(SMALL, hidden=8))
    with pytest.raises(ValueError, match='needs = "classifier"'):
        load_for(None, 3, SMALL)
    monkeypatch.setattr(classifier_module, "MODEL_VERSION", classifier_module.MODEL_VERSION + 1)
    with pytest.raises(ValueError, match="trained with testbed version .*; redo the classifier run with `trl run classifier --force`"):
        load_for(path, 3, SMALL)
