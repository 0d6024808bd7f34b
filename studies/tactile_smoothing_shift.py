"""How far the smoothing window's placement moves a convergence epoch, on synthetic curves.

The paper smooths the median curve over five epochs before dating its first intersection
with E1's level (§2.5), without saying where the window sits. This script dates the same
synthetic curves with a centred window (the epoch ± 2, the default) and a trailing one
(the epoch and the 4 before; ``tactile_rl.analysis.curves.median_smooth``).

Curves: per task an E1 and an E2 curve over the paper's epochs of the task, logistic rises
to the paper's levels (Table 4) of width a tenth of the paper's convergence epoch (Table 5):
E1 gets within 2 % of its level at its epoch, E2 crosses E1's level at its own (a curve
touching its own level, and one crossing another's). Every epoch, five seeds each score the mean of
380 test episodes (binomial, our test rollouts per paper epoch), and the median of the
five is the curve, as the report takes it. ``--draws`` independent draws; the noiseless
curve (``--draws 0`` row) is the exact logistic. Each draw goes through
``convergence_table`` (50 bins, intersection rule) once per window.

    python studies/tactile_smoothing_shift.py [--draws 200] [--seed 0]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np
import pandas as pd

from tactile_rl.analysis.convergence import convergence_table
from tactile_rl.families.tactile import paper

SEEDS = 5
TEST_EPISODES = 380


def logistic(epochs: int, plateau: float, crossing: float, epoch: float) -> np.ndarray:
    """Success probability per epoch 1 … ``epochs``: a logistic rise to ``plateau`` of width
    ``epoch / 10`` that passes ``crossing`` (< ``plateau``) at ``epoch``."""
    width = epoch / 10.0
    middle = epoch - width * np.log(crossing / (plateau - crossing))
    e = np.arange(1, epochs + 1, dtype=float)
    return plateau / (1.0 + np.exp(-(e - middle) / width))


def median_curve(p: np.ndarray, rng: np.random.Generator | None) -> pd.Series:
    """The median across :data:`SEEDS` seeds of binomial test scores (exact ``p`` without
    ``rng``), indexed by epoch from 1."""
    if rng is None:
        values = p
    else:
        values = np.median(rng.binomial(TEST_EPISODES, p, size=(SEEDS, p.size)) / TEST_EPISODES, axis=0)
    return pd.Series(values, index=np.arange(1, p.size + 1))


def dated(curves: dict[str, pd.Series]) -> dict[str, tuple[float, float, float]]:
    """Per window: (E1's epoch, E2's epoch, sample-efficiency ratio E1 / E2)."""
    out = {}
    for align in ("centred", "trailing"):
        table = convergence_table(curves, "E1", align=align).set_index("experiment")
        out[align] = (float(table.loc["E1", "epoch"]), float(table.loc["E2", "epoch"]),
                      float(table.loc["E2", "sample_efficiency_ratio"]))
    return out


def shifts(task: str, draws: int, seed: int = 0) -> pd.DataFrame:
    """One row per draw (draw -1: the noiseless curves) with both windows' epochs and ratios."""
    epochs = paper.EPOCHS[task]
    e1, e2 = paper.LEVELS[task]["E1"], paper.LEVELS[task]["E2"]
    p = {"E1": logistic(epochs, e1, 0.98 * e1, paper.CONVERGENCE_EPOCHS[task]["E1"]),
         "E2": logistic(epochs, e2, e1, paper.CONVERGENCE_EPOCHS[task]["E2"])}
    rng = np.random.default_rng([seed, paper.TASKS.index(task)])
    rows = []
    for draw in range(-1, draws):
        source = None if draw < 0 else rng
        got = dated({e: median_curve(p[e], source) for e in ("E1", "E2")})
        rows.append({"draw": draw,
                     **{f"{a}_{k}": v for a, vals in got.items()
                        for k, v in zip(("e1", "e2", "ratio"), vals, strict=True)}})
    return pd.DataFrame(rows)


def summary(tasks: Sequence[str], draws: int, seed: int = 0) -> list[dict[str, object]]:
    """The first table's rows: per task and curve (E1, E2) the noiseless epochs, the draws'
    median epochs (draws dated by both windows), the shift trailing − centred over those
    draws (min, max), the draws dated by neither window or by one only, and the median
    E1 / E2 ratio under each window (draws where both curves are dated)."""
    out: list[dict[str, object]] = []
    for task in tasks:
        frame = shifts(task, draws, seed)
        exact, noisy = frame[frame["draw"] < 0].iloc[0], frame[frame["draw"] >= 0]
        for curve in ("e1", "e2"):
            centred, trailing = noisy[f"centred_{curve}"], noisy[f"trailing_{curve}"]
            both = centred.notna() & trailing.notna()
            shift = (trailing - centred)[both]
            ratios = noisy[noisy["centred_ratio"].notna() & noisy["trailing_ratio"].notna()]
            out.append({
                "task": task, "curve": curve.upper(),
                "paper_epoch": paper.CONVERGENCE_EPOCHS[task][curve.upper()],
                "exact_centred": exact[f"centred_{curve}"], "exact_trailing": exact[f"trailing_{curve}"],
                "centred": float(centred[both].median()), "trailing": float(trailing[both].median()),
                "shift_min": float(shift.min()), "shift_max": float(shift.max()),
                "dated": int(both.sum()), "neither": int((centred.isna() & trailing.isna()).sum()),
                "one_only": int((centred.isna() ^ trailing.isna()).sum()),
                "ratio_centred": float(ratios["centred_ratio"].median()),
                "ratio_trailing": float(ratios["trailing_ratio"].median()),
                "draws": len(noisy),
            })
    return out


def paper_ratios(shift: float = 2.0) -> list[dict[str, object]]:
    """The second table: the sample-efficiency ratios of Tables 5 and 7 recomputed from the
    paper's printed epochs, and with every epoch ``shift`` later (as the other window would
    date the same curves): per experiment the largest change over the four tasks."""
    out: list[dict[str, object]] = []
    experiments = [e for e in (*paper.FIGURE4_EXPERIMENTS, *paper.FIGURE6_EXPERIMENTS) if e != "E1"]
    for exp in experiments:
        changes = []
        for task in paper.TASKS:
            e1, e = paper.CONVERGENCE_EPOCHS[task]["E1"], paper.CONVERGENCE_EPOCHS[task][exp]
            if np.isfinite(e):
                changes.append((task, e1 / e, (e1 + shift) / (e + shift)))
        if changes:
            task, before, after = max(changes, key=lambda c: abs(c[2] - c[1]))
            out.append({"experiment": exp, "task": task, "ratio": before, "shifted": after,
                        "change": after - before})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tasks", nargs="+", default=list(paper.TASKS), choices=paper.TASKS)
    args = parser.parse_args()
    print(f"{args.draws} draws per task, {SEEDS} seeds × {TEST_EPISODES} test episodes per epoch, "
          f"seed {args.seed}\n")
    print("| task | curve (paper epoch) | noiseless: centred → trailing | noisy, median: centred → "
          "trailing | shift [min, max] | draws dated by both / neither / one only | "
          "E1/E2 ratio, median: centred → trailing |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in summary(args.tasks, args.draws, args.seed):
        ratio = f"{r['ratio_centred']:.3f} → {r['ratio_trailing']:.3f}" if r["curve"] == "E2" else ""
        print(f"| {r['task']} | {r['curve']} ({r['paper_epoch']}) | {r['exact_centred']:.0f} → "
              f"{r['exact_trailing']:.0f} | {r['centred']:.0f} → {r['trailing']:.0f} | "
              f"[{r['shift_min']:+.0f}, {r['shift_max']:+.0f}] | {r['dated']} / {r['neither']} / "
              f"{r['one_only']} | {ratio} |", flush=True)
    print("\nThe paper's printed epochs (Tables 5 and 7), every epoch 2 later: largest change of "
          "the sample-efficiency ratio per experiment\n")
    print("| experiment | task | ratio from the printed epochs | all epochs + 2 | change |")
    print("|---|---|---:|---:|---:|")
    for r in paper_ratios():
        print(f"| {r['experiment']} | {r['task']} | {r['ratio']:.3f} | {r['shifted']:.3f} | "
              f"{r['change']:+.3f} |")


if __name__ == "__main__":
    main()
