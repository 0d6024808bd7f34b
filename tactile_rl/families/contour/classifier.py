"""The DNN state classifier: 19 electrode features → high / center / low (paper §2.6.3).

Paper: ``shared/papers/contour-following-cmab.txt`` §2.6.3 and §3.1: three hidden layers of
512 ReLU units, dropout 50 %, SGD with an exponentially decaying learning rate and L2
regularisation, about 15,000 iterations on 7,200 of 8,000 samples (90/10 split); 89 %
training and 86 % validation accuracy, 71–74 % on the data of the learning runs 84 days
later. The paper does not give the minibatch size, learning rate, decay or L2 weight;
ours are the defaults of ``ClassifierSettings`` (``docs/contour.md``).

One trained classifier serves every learner of a seed (as in the paper): the registry's
``classifier`` experiment trains it (``train_seed_classifier``) and records it as its run's
checkpoint (``TrainedClassifier.save``, a trl checkpoint file); the Q, CLUP and Q-decay
runs of the seed need that run (``needs = "classifier"``), so the runner finishes it first
and hands them the file (``Job.needs``), which ``load_for`` reads and checks.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from tactile_rl.families.contour.testbed import MODEL_VERSION, STATE_NAMES, sample_dataset

N_FEATURES = 19
N_CLASSES = len(STATE_NAMES)
TRAINING_VERSION = 2
"""Bumped whenever training changes what it produces; stored with the classifier, and a
learning run refuses a classifier of another version (``load_for``)."""
CHECKPOINT_KIND = "contour-state-classifier"
"""The ``kind`` in a classifier checkpoint's metadata."""
PROGRESS_EVERY = 250
"""SGD iterations between two ``progress`` calls of :func:`sgd_loop`."""


@dataclass(frozen=True)
class ClassifierSettings:
    """How the classifier is trained. Every field is a number (runs store them as metrics)."""

    samples: int = 8000
    """Labelled samples from random exploration at day 0 (paper: 8,000)."""
    val_fraction: float = 0.1
    """Held-out fraction for validation (paper: 800 of 8,000)."""
    hidden: int = 512
    """Units per hidden layer (paper: 512)."""
    layers: int = 3
    """Hidden layers (paper: 3)."""
    dropout: float = 0.5
    """Dropout rate after every hidden layer during training (paper: 50 %)."""
    lr: float = 0.1
    """Initial SGD learning rate (not in the paper; ours)."""
    lr_decay: float = 0.9
    """Learning-rate factor per ``decay_steps`` iterations, applied smoothly:
    lr_t = lr · lr_decay^(t / decay_steps) (the paper: "exponentially decaying")."""
    decay_steps: int = 1000
    """Iterations per ``lr_decay`` factor."""
    weight_decay: float = 1e-4
    """L2 regularisation coefficient on all parameters (the paper: "L2 regularization")."""
    iterations: int = 15000
    """SGD iterations, one minibatch each (paper: about 15,000)."""
    batch_size: int = 16
    """Minibatch size (not in the paper; ours: fits a paper-budget seed in 60 s on one core)."""
    drift_day: float = 84.0
    """Day of the drift data set the classifier is also scored on (paper: 84 days)."""
    drift_samples: int = 2000
    """Samples of the drift data set (random exploration on ``drift_day``)."""
    torch_threads: int = 1
    """torch intra-op threads during training (restored afterwards): 1 core per run."""

    def __post_init__(self) -> None:
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.samples < 10:
            raise ValueError(f"samples must be at least 10, got {self.samples}")
        if self.layers < 1 or self.hidden < 1:
            raise ValueError("layers and hidden must be at least 1")


# --------------------------------------------------------------------------- network


class Standardize(nn.Module):
    """Subtracts the training mean and divides by the training std (buffers, saved)."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("mean", mean)
        self.register_buffer("std", std)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


def build_network(
    settings: ClassifierSettings, mean: torch.Tensor | None = None, std: torch.Tensor | None = None
) -> nn.Sequential:
    """19 → ``layers`` × (Linear ``hidden``, ReLU, Dropout) → 3 logits, after standardising."""
    mean = torch.zeros(N_FEATURES) if mean is None else mean
    std = torch.ones(N_FEATURES) if std is None else std
    parts: list[nn.Module] = [Standardize(mean, std)]
    width = N_FEATURES
    for _ in range(settings.layers):
        parts += [nn.Linear(width, settings.hidden), nn.ReLU(), nn.Dropout(settings.dropout)]
        width = settings.hidden
    parts.append(nn.Linear(width, N_CLASSES))
    return nn.Sequential(*parts)


class TrainedClassifier:
    """A trained network with its accuracies. ``predict`` runs a numpy forward pass on
    cached float32 weights (cheap for the single 19-vector of every step)."""

    def __init__(
        self,
        network: nn.Sequential,
        settings: ClassifierSettings,
        train_accuracy: float = float("nan"),
        val_accuracy: float = float("nan"),
        metrics: dict[str, float] | None = None,
    ) -> None:
        self.network = network.eval()
        self.settings = settings
        self.train_accuracy = float(train_accuracy)
        self.val_accuracy = float(val_accuracy)
        self.metrics: dict[str, float] = dict(metrics or {})
        standardize = network[0]
        assert isinstance(standardize, Standardize)
        self._mean = standardize.mean.detach().numpy().astype(np.float32)
        self._std = standardize.std.detach().numpy().astype(np.float32)
        self._layers = [
            (m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
            for m in network
            if isinstance(m, nn.Linear)
        ]

    def logits(self, X: np.ndarray) -> np.ndarray:
        """[n, 3] logits for features X [n, 19] (or one [19] vector → [1, 3])."""
        h = (np.asarray(X, dtype=np.float32).reshape(-1, N_FEATURES) - self._mean) / self._std
        for i, (w, b) in enumerate(self._layers):
            h = h @ w + b
            if i < len(self._layers) - 1:
                np.maximum(h, 0.0, out=h)
        return h

    def predict(self, X: np.ndarray) -> np.ndarray:
        """int64 labels (index into ``STATE_NAMES``) for X [n, 19] or one [19] vector."""
        return np.argmax(self.logits(X), axis=1).astype(np.int64)

    def save(self, path: Path, seed: int) -> Path:
        """Write the classifier of ``seed`` as a trl checkpoint file (``families/checkpoint.py``:
        weights as tensors, settings, accuracies, metrics and the testbed and training
        versions as JSON; written whole or not at all); returns its path (``.ckpt``)."""
        from tactile_rl.families.checkpoint import write_checkpoint

        meta = {
            "kind": CHECKPOINT_KIND,
            "seed": int(seed),
            "settings": dataclasses.asdict(self.settings),
            "train_accuracy": self.train_accuracy,
            "val_accuracy": self.val_accuracy,
            "metrics": self.metrics,
            "model_version": MODEL_VERSION,
            "training_version": TRAINING_VERSION,
        }
        return write_checkpoint(Path(path), meta, tensors={"state_dict": self.network.state_dict()})

    @classmethod
    def load(cls, path: Path) -> tuple[TrainedClassifier, dict[str, Any]]:
        """Read a classifier written by ``save``: the classifier and the checkpoint's
        metadata (``seed``, ``model_version``, ``training_version`` …). A file that is not
        a classifier checkpoint is a ``CheckpointError``."""
        from tactile_rl.families.checkpoint import CheckpointError, read_checkpoint

        ckpt = read_checkpoint(Path(path))
        meta = ckpt.meta
        if meta.get("kind") != CHECKPOINT_KIND or "state_dict" not in ckpt.tensors:
            raise CheckpointError(f"checkpoint {path} is not a contour state classifier "
                                  f"(kind {meta.get('kind')!r}, expected {CHECKPOINT_KIND!r})")
        settings = ClassifierSettings(**meta["settings"])
        network = build_network(settings)
        network.load_state_dict(ckpt.tensors["state_dict"])
        metrics = {k: float(v) for k, v in meta["metrics"].items()}
        return cls(network, settings, meta["train_accuracy"], meta["val_accuracy"], metrics), meta


# --------------------------------------------------------------------------- training


def split(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random train / validation index arrays (paper: 90/10)."""
    order = np.random.default_rng([seed, 90]).permutation(n)
    n_val = max(1, int(round(n * val_fraction)))
    return order[n_val:], order[:n_val]


def lr_schedule(settings: ClassifierSettings) -> list[float]:
    """Learning rate per iteration: lr · lr_decay^(t / decay_steps)."""
    t = np.arange(settings.iterations, dtype=np.float64)
    return (settings.lr * settings.lr_decay ** (t / settings.decay_steps)).tolist()


def sgd_loop(
    network: nn.Module,
    X: torch.Tensor,
    y: torch.Tensor,
    settings: ClassifierSettings,
    generator: torch.Generator,
    progress: Callable[[int], None] | None = None,
) -> float:
    """The training loop: plain SGD (no momentum) on cross-entropy with L2 (weight decay),
    one random minibatch per iteration, learning rate decayed every iteration. Returns the
    last loss. ``progress(iterations_done)`` every ``PROGRESS_EVERY`` iterations and at the
    end (it draws no random numbers: the result is the same with or without it)."""
    network.train()
    # fused: weight decay and update in one pass over each parameter (the loop's
    # largest cost after the matrix products; same arithmetic as the default SGD).
    opt = torch.optim.SGD(
        network.parameters(), lr=settings.lr, weight_decay=settings.weight_decay, fused=True
    )
    group = opt.param_groups[0]
    rates = lr_schedule(settings)
    batches = torch.randint(
        0, X.shape[0], (settings.iterations, settings.batch_size), generator=generator
    )
    loss = torch.zeros(())
    for t in range(settings.iterations):
        b = batches[t]
        loss = F.cross_entropy(network(X[b]), y[b])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        group["lr"] = rates[t]
        opt.step()
        if progress is not None and ((t + 1) % PROGRESS_EVERY == 0 or t + 1 == settings.iterations):
            progress(t + 1)
    network.eval()
    return float(loss.detach())


def train_classifier(
    X: np.ndarray,
    y: np.ndarray,
    settings: ClassifierSettings,
    seed: int,
    progress: Callable[[int], None] | None = None,
) -> TrainedClassifier:
    """Train on X [n, 19], y [n] (90/10 split by ``seed``); accuracies in the result.
    ``progress`` as in :func:`sgd_loop`."""
    X = np.asarray(X, dtype=np.float32)
    y = np.asarray(y, dtype=np.int64)
    tr, va = split(len(y), settings.val_fraction, seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, settings.torch_threads))
    t0 = time.perf_counter()
    try:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            Xt = torch.from_numpy(X[tr])
            yt = torch.from_numpy(y[tr])
            mean = Xt.mean(dim=0)
            std = Xt.std(dim=0).clamp_min(1e-6)
            network = build_network(settings, mean, std)
            generator = torch.Generator().manual_seed(seed)
            last_loss = sgd_loop(network, Xt, yt, settings, generator, progress)
    finally:
        torch.set_num_threads(threads)
    seconds = time.perf_counter() - t0
    clf = TrainedClassifier(network, settings)
    clf.train_accuracy = evaluate(clf, X[tr], y[tr])
    clf.val_accuracy = evaluate(clf, X[va], y[va])
    clf.metrics = {
        "train_accuracy": clf.train_accuracy,
        "val_accuracy": clf.val_accuracy,
        "train_samples": float(len(tr)),
        "val_samples": float(len(va)),
        "train_seconds": seconds,
        "final_loss": last_loss,
    }
    return clf


def evaluate(classifier: TrainedClassifier, X: np.ndarray, y: np.ndarray) -> float:
    """Accuracy (0–1) of ``classifier`` on X [n, 19], y [n]."""
    y = np.asarray(y)
    if len(y) == 0:
        return float("nan")
    return float(np.mean(classifier.predict(X) == y))


# --------------------------------------------------------------------------- one seed


def _derived_seed(seed: int, purpose: int) -> int:
    return int(np.random.SeedSequence([seed, purpose]).generate_state(1)[0])


def train_seed_classifier(
    seed: int, settings: ClassifierSettings, progress: Callable[[int], None] | None = None
) -> TrainedClassifier:
    """The classifier of ``seed``: trained on ``settings.samples`` day-0 random-exploration
    samples and scored on ``settings.drift_samples`` of ``settings.drift_day`` (both data
    sets drawn from streams derived from ``seed``). What the ``classifier`` run records.

    Metrics: ``train_accuracy``, ``val_accuracy``, ``drift_accuracy``, ``drift_day``,
    ``train_seconds``, ``final_loss`` and the sample counts. ``progress(iterations_done)``
    as in :func:`sgd_loop`."""
    X, y = sample_dataset(settings.samples, seed=_derived_seed(seed, 0), day=0.0)
    clf = train_classifier(X, y, settings, seed, progress)
    Xd, yd = sample_dataset(settings.drift_samples, seed=_derived_seed(seed, 1), day=settings.drift_day)
    clf.metrics.update(
        drift_accuracy=evaluate(clf, Xd, yd),
        drift_day=float(settings.drift_day),
        drift_samples=float(len(yd)),
    )
    return clf


def load_for(path: Path | None, seed: int, settings: ClassifierSettings) -> TrainedClassifier:
    """The classifier a learning run of ``seed`` with classifier ``settings`` was handed
    (``Job.needs["classifier"]``), checked to be that seed's, trained with those settings
    by this testbed and training code; a ``ValueError`` that says how to fix it otherwise."""
    if path is None:
        raise ValueError(
            "a contour learning run needs its seed's state classifier: the registry experiment "
            'needs = "classifier" (the classifier run of the same seed and budget), and that run '
            "records it as its checkpoint; add the needs line or run the classifier experiment"
        )
    clf, meta = TrainedClassifier.load(path)
    redo = "redo the classifier run with `trl run classifier --force` (same --seeds and --budget)"
    if int(meta["seed"]) != seed:
        raise ValueError(f"classifier {path} is seed {meta['seed']}'s, this run is seed {seed}'s; {redo}")
    if clf.settings != settings:
        ours, theirs = dataclasses.asdict(settings), dataclasses.asdict(clf.settings)
        diff = ", ".join(f"{k} {theirs[k]!r} (this run: {ours[k]!r})" for k in ours if ours[k] != theirs[k])
        raise ValueError(
            f"classifier {path} was trained with other settings: {diff}; give the classifier "
            "experiment the same classifier_* settings as this one (experiments.toml)"
        )
    versions = (meta.get("model_version"), meta.get("training_version"))
    if versions != (MODEL_VERSION, TRAINING_VERSION):
        raise ValueError(
            f"classifier {path} was trained with testbed version {versions[0]} and training "
            f"version {versions[1]}, this code has {MODEL_VERSION} and {TRAINING_VERSION}; {redo}"
        )
    return clf
