"""Benchmark: the contour classifier's training vs a bare torch loop, one core.

Both train the paper's network (19 → 3 × 512 ReLU + dropout → 3) with SGD + L2 on the same
7,200 samples, with the same minibatch size and iteration count, in this one process with
one torch thread. "Ours" is the whole ``train_classifier`` call (split, standardisation,
the loop with its decaying learning rate, and the accuracy evaluation afterwards); "bare"
is the shortest hand-written loop (constant learning rate, nothing else). Runs alternate,
and the script prints each time, the medians and the ratio of medians (the goal: ≤ 1.2).

    python benchmarks/contour_classifier.py              # 1,500 iterations, 3 repeats
    python benchmarks/contour_classifier.py --full       # the paper's 15,000 iterations
    python benchmarks/contour_classifier.py --accuracy --seeds 0 1 2   # paper-setting accuracies

``--accuracy`` skips the timing and prints, per seed, what ``train_seed_classifier`` (what a
``classifier`` run trains) reports at the paper's settings (train / validation accuracy,
accuracy on day-84 drift data), with the median across seeds.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn
from torch.nn import functional as F

from tactile_rl.families.contour.classifier import (
    ClassifierSettings,
    split,
    train_classifier,
    train_seed_classifier,
)
from tactile_rl.families.contour.testbed import sample_dataset


def bare_loop(X: torch.Tensor, y: torch.Tensor, settings: ClassifierSettings, seed: int) -> float:
    """The reference: the same network, batch and iterations, nothing else. Seconds."""
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    mean, std = X.mean(dim=0), X.std(dim=0).clamp_min(1e-6)
    Xs = (X - mean) / std
    layers: list[nn.Module] = []
    width = X.shape[1]
    for _ in range(settings.layers):
        layers += [nn.Linear(width, settings.hidden), nn.ReLU(), nn.Dropout(settings.dropout)]
        width = settings.hidden
    net = nn.Sequential(*layers, nn.Linear(width, 3))
    opt = torch.optim.SGD(net.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)
    for _ in range(settings.iterations):
        b = torch.randint(0, Xs.shape[0], (settings.batch_size,))
        loss = F.cross_entropy(net(Xs[b]), y[b])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return time.perf_counter() - t0


def accuracy(seeds: list[int], settings: ClassifierSettings) -> None:
    """Paper-setting accuracies per seed (no timing comparison)."""
    print("seed  train   val    drift(day 84)  seconds   (paper: 0.89, 0.86, 0.71–0.74)")
    rows = []
    for seed in seeds:
        m = train_seed_classifier(seed, settings).metrics
        rows.append((m["train_accuracy"], m["val_accuracy"], m["drift_accuracy"]))
        print(
            f"{seed:4d}  {m['train_accuracy']:.3f}  {m['val_accuracy']:.3f}  "
            f"{m['drift_accuracy']:.3f}          {m['train_seconds']:.1f}",
            flush=True,
        )
    med = [statistics.median(col) for col in zip(*rows, strict=True)]
    print(f"median {med[0]:.3f}  {med[1]:.3f}  {med[2]:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=1500, help="SGD iterations per run")
    parser.add_argument("--full", action="store_true", help="the paper's 15,000 iterations")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each loop")
    parser.add_argument("--batch-size", type=int, default=ClassifierSettings().batch_size)
    parser.add_argument("--accuracy", action="store_true", help="paper-setting accuracies")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    if args.accuracy:
        accuracy(args.seeds, ClassifierSettings(batch_size=args.batch_size))
        return
    iterations = 15000 if args.full else args.iterations
    settings = ClassifierSettings(iterations=iterations, batch_size=args.batch_size)
    torch.set_num_threads(1)

    X, y = sample_dataset(settings.samples, seed=0)
    tr, _ = split(len(y), settings.val_fraction, 0)
    Xt, yt = torch.from_numpy(X[tr]), torch.from_numpy(y[tr])
    print(
        f"contour classifier: {len(tr)} samples, 19→{settings.layers}×{settings.hidden}→3, "
        f"batch {settings.batch_size}, {iterations} iterations, 1 torch thread"
    )

    ours: list[float] = []
    bare: list[float] = []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        clf = train_classifier(X, y, settings, seed=r)
        ours.append(time.perf_counter() - t0)
        bare.append(bare_loop(Xt, yt, settings, seed=r))
        print(
            f"  repeat {r}: ours {ours[-1]:6.2f} s (val acc {clf.val_accuracy:.3f})  "
            f"bare {bare[-1]:6.2f} s  ratio {ours[-1] / bare[-1]:.3f}"
        )
    m_ours, m_bare = statistics.median(ours), statistics.median(bare)
    ratios = [o / b for o, b in zip(ours, bare, strict=True)]
    print(f"median ours {m_ours:.2f} s, bare {m_bare:.2f} s")
    print(
        f"ratio of medians {m_ours / m_bare:.3f}; median of ratios {statistics.median(ratios):.3f}"
    )
    print(
        f"per iteration: ours {1e3 * m_ours / iterations:.2f} ms, bare {1e3 * m_bare / iterations:.2f} ms"
    )


if __name__ == "__main__":
    main()
