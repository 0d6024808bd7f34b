"""Convergence level, convergence epoch and the ratios of tactile-ddpg-her Tables 4–7.

Definitions (tactile-ddpg-her §2.5, discussion in §4):

* **Convergence level** — a histogram of all success-rate values of the median curve of
  the seeds, 50 bins between its min and max; the fullest bin is the level (Table 4/6
  columns 2–8 / 2–5). The paper used the first 1,000 / 300 / 1,000 / 2,000 epochs of
  Egg / BlockRotateXYZ / PenRotate / Block: slice the curve before calling.
* **Convergence epoch** — the first epoch at which the median curve, median-smoothed over
  five epochs "to avoid early single-epoch spikes", first *intersects* the convergence
  level of the reference experiment E1 "No sensors" (Table 5/7 columns 2–8 / 2–5): the
  first smoothed value ``>=`` the level (curves rise from 0); nan if never. The earlier
  rule of this project, reaching E1's fullest *bin* (half a bin below the level), is kept
  as ``reach="bin"``. The paper does not say where its five-epoch window sits: centred on
  the epoch (``align="centred"``, default: no lag, so the epoch dated is the epoch the
  curve got there) or trailing it (``align="trailing"``: only past epochs, two epochs
  later on a rising curve).
* **No learning** — a curve that never leaves 0 (every ``tiny`` run) has no level to
  compare: :func:`convergence_table` gives it nan level, epoch and ratios and
  ``learned = False``; when the reference never learned, every epoch and ratio is nan
  (not 0 / 0 levels and a ratio of 1).
* **Performance ratio** = level / E1's level (Table 4 columns 9–15, Table 6 columns 6–9).
  Checked against the paper: Block E2 0.43 / 0.30 = 1.43 (printed 1.42 from unrounded
  levels), Egg E7 0.05 / 0.82 = 0.06.
* **Sample-efficiency ratio** = E1's epoch / epoch, so > 1 means fewer epochs than E1
  (Table 5 columns 9–15, Table 7 columns 6–9). Checked: Egg E2 355 / 115 = 3.09,
  Egg E8 355 / 428 = 0.83, BlockRotateXYZ E10 129 / 294 = 0.44; an epoch of nan gives nan
  (E7 in Table 5).
* **Mean row** — the arithmetic mean of the four tasks' ratios, nan if any task is nan
  (Table 5, E7) → :func:`mean_over_tasks`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from tactile_rl.analysis.curves import SmoothingAlign, median_smooth

__all__ = [
    "REACH_RULES",
    "convergence_bin",
    "convergence_epoch",
    "convergence_level",
    "convergence_table",
    "learned",
    "mean_over_tasks",
    "performance_ratio",
    "sample_efficiency_ratio",
]

# Relative slack when comparing a curve with a level: a level is a bin centre computed
# from bin edges, so a curve sitting exactly on it may differ in the last bits.
_REACH_RTOL = 1e-9

REACH_RULES: tuple[str, ...] = ("intersect", "bin")
"""How a curve reaches the reference level: the paper's first intersection (default), or
entering the reference's fullest histogram bin."""


def learned(values: ArrayLike) -> bool:
    """Whether a curve ever leaves 0: some finite value above 0."""
    arr = np.asarray(values, dtype=float).ravel()
    arr = arr[np.isfinite(arr)]
    return bool(arr.size and arr.max() > 0.0)


def convergence_bin(
    values: ArrayLike, bins: int = 50, ties: Literal["highest", "lowest"] = "highest"
) -> tuple[float, float]:
    """Edges ``(low, high)`` of the fullest of ``bins`` equal-width histogram bins (§2.5).

    ``values``: the points of a curve in any order; non-finite values are ignored. The
    bins span ``[min, max]`` of the finite values (``numpy.histogram`` bins: each
    half-open ``[low, high)``, the last one closed). Ties as in :func:`convergence_level`:
    ``"highest"`` (default) takes the largest-valued of the bins that share the largest
    count, ``"lowest"`` the smallest-valued.
    A constant curve gives ``(c, c)``; empty or all-nan input gives ``(nan, nan)``.
    """
    if int(bins) != bins or bins < 1:
        raise ValueError(f"bins must be a positive integer, got {bins!r}")
    if ties not in ("highest", "lowest"):
        raise ValueError(f"ties must be 'highest' or 'lowest', got {ties!r}")
    arr = np.asarray(values, dtype=float).ravel()
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return float("nan"), float("nan")
    low, high = float(arr.min()), float(arr.max())
    if low == high:
        return low, high
    counts, edges = np.histogram(arr, bins=int(bins), range=(low, high))
    fullest = np.flatnonzero(counts == counts.max())
    index = int(fullest[-1] if ties == "highest" else fullest[0])
    return float(edges[index]), float(edges[index + 1])


def convergence_level(
    values: ArrayLike, bins: int = 50, ties: Literal["highest", "lowest"] = "highest"
) -> float:
    """The centre of the fullest of ``bins`` equal-width histogram bins (tactile-ddpg-her §2.5).

    ``values``: the points of a curve in any order (units of the curve, e.g. success rate
    in [0, 1]); non-finite values are ignored. The bins span ``[min, max]`` of the finite
    values (``numpy.histogram`` bins: each half-open ``[a, b)``, the last one closed).
    Returns the centre ``(a + b) / 2`` of the bin holding the most values
    (:func:`convergence_bin` gives its edges).

    * Ties — when several bins hold the same, largest number of values: ``"highest"``
      (default) picks the tied bin with the largest values, ``"lowest"`` the one with the
      smallest; bins are compared by their counts alone, however far apart they lie, and
      a value on an inner edge counts in the bin above it (the maximum in the last bin).
      The paper does not say which it took. Why the highest: a learning curve spends its
      early epochs on the way up; when the rise and the plateau hold equally many epochs,
      the plateau is the convergence level (§4 explains the histogram was chosen so that
      "the duration of the initial slope" does not move the level). On coarse success
      rates (means of 10 or 380 test episodes) ties are common: a curve that sits at 0 for
      as many epochs as at its plateau would otherwise get the level 0.
    * A constant curve (min == max) returns that constant exactly.
    * Empty or all-nan input returns nan.
    """
    low, high = convergence_bin(values, bins, ties)
    if low == high:
        return low
    return (low + high) / 2.0


def _curve_and_steps(curve: ArrayLike, steps: ArrayLike | None) -> tuple[np.ndarray, np.ndarray]:
    if steps is None and isinstance(curve, pd.Series):
        steps = curve.index.to_numpy()
    values = np.asarray(curve, dtype=float)
    if values.ndim != 1:
        raise ValueError(f"expected a 1-D curve, got shape {values.shape}")
    positions = np.arange(values.size, dtype=float) if steps is None else np.asarray(steps)
    if positions.shape != values.shape:
        raise ValueError(
            f"steps has shape {positions.shape} but the curve has shape {values.shape}; "
            "pass one step (epoch number) per curve value"
        )
    return values, positions


def convergence_epoch(
    curve: ArrayLike,
    level: float,
    steps: ArrayLike | None = None,
    window: int = 5,
    smooth: bool = True,
    tolerance: float = 0.0,
    align: SmoothingAlign = "centred",
) -> float:
    """The first step at which the (median-smoothed) curve reaches ``level`` (§2.5).

    ``curve``: 1-D, one value per epoch, in epoch order (the median across seeds).
    ``steps``: the epoch number of each value; when None, a ``pandas.Series`` curve uses
    its index and an array uses positions ``0, 1, …, n-1``. With ``smooth`` the curve is
    first passed through :func:`~tactile_rl.analysis.curves.median_smooth` with
    ``window`` (the paper: five epochs) and ``align`` (``"centred"``, default, or
    ``"trailing"``; the first ``(window-1)//2`` values of a trailing window are nan and
    never count). "Reaches" means
    ``smoothed >= level - tolerance`` (plus a relative 1e-9 of slack for levels computed
    from bin edges); :func:`convergence_table` passes half a bin width so that entering
    the level's bin counts. Returns that step as a float; nan if the curve never
    reaches the level or the level is nan (as in Table 5, E7). nan points of the curve
    are skipped (they never count as reaching).
    """
    values, positions = _curve_and_steps(curve, steps)
    if not np.isfinite(level) or values.size == 0:
        return float("nan")
    smoothed = median_smooth(values, window, align) if smooth else values
    if not tolerance >= 0.0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance!r}")
    threshold = float(level) - float(tolerance) - _REACH_RTOL * max(1.0, abs(float(level)))
    with np.errstate(invalid="ignore"):
        reached = np.flatnonzero(smoothed >= threshold)
    if reached.size == 0:
        return float("nan")
    return float(positions[reached[0]])


def _divide(numerator: float, denominator: float) -> float:
    """IEEE division: x / 0 → ±inf, 0 / 0 → nan, nan anywhere → nan."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.float64(numerator) / np.float64(denominator))


def performance_ratio(level: float, reference_level: float) -> float:
    """``level / reference_level`` (tactile-ddpg-her Tables 4 and 6; > 1 performs better).

    nan if either is nan; a reference level of 0 gives inf (or nan for 0 / 0).
    """
    return _divide(level, reference_level)


def sample_efficiency_ratio(epoch: float, reference_epoch: float) -> float:
    """``reference_epoch / epoch`` (tactile-ddpg-her Tables 5 and 7; > 1 needs fewer epochs).

    nan if either is nan (a curve that never reaches the reference level); an epoch of 0
    gives inf.
    """
    return _divide(reference_epoch, epoch)


def convergence_table(
    curves: Mapping[str, ArrayLike],
    reference: str,
    steps: ArrayLike | Mapping[str, ArrayLike] | None = None,
    bins: int = 50,
    window: int = 5,
    smooth: bool = True,
    ties: Literal["highest", "lowest"] = "highest",
    reach: Literal["intersect", "bin"] = "intersect",
    align: SmoothingAlign = "centred",
) -> pd.DataFrame:
    """One task's row of Tables 4/5 (or 6/7), turned into one row per experiment.

    ``curves``: experiment id → its median curve across seeds (1-D, epoch order; a
    ``pandas.Series`` carries its epochs in its index). ``reference``: the experiment
    whose level every epoch is measured against (``"E1"``). ``steps``: epochs shared by
    all curves, or experiment → epochs, or None (Series index / positions, see
    :func:`convergence_epoch`).

    Returns columns ``experiment, level, epoch, performance_ratio,
    sample_efficiency_ratio, learned`` in the order of ``curves``:

    * ``level`` — :func:`convergence_level` of the raw curve (``bins``, ``ties``);
    * ``epoch`` — :func:`convergence_epoch` of the curve against the *reference's* level
      (the reference against its own level, as E1's 355 for Egg in Table 5). With
      ``reach="intersect"`` (default, the paper's §2.5) the smoothed curve must reach the
      level itself (``>=`` the bin centre); ``reach="bin"`` counts it once it enters the
      reference's fullest bin (``>=`` the bin's lower edge, half a bin below the level),
      which puts every epoch earlier: on coarse success rates (means of 10 test episodes)
      a plateau at 0.8 on a curve spanning 0 … 0.9 has the fullest bin ``[0.792, 0.81)``
      and its smoothed curve never touches the centre 0.801, so ``intersect`` gives nan
      where ``bin`` gives the plateau's first epoch. ``align`` places the smoothing
      window (:func:`convergence_epoch`);
    * ``performance_ratio`` = level / reference level, ``sample_efficiency_ratio`` =
      reference epoch / epoch (1.0 on the reference row unless its epoch is nan);
    * ``learned`` — :func:`learned`; a curve that never leaves 0 has nan level, epoch and
      ratios, and a reference that never learned makes every epoch and ratio nan.
    """
    if reference not in curves:
        raise ValueError(
            f"reference experiment {reference!r} has no curve; curves given: "
            f"{', '.join(map(str, curves)) or 'none'}"
        )

    def steps_of(name: str) -> ArrayLike | None:
        if isinstance(steps, Mapping):
            return steps.get(name)
        return steps

    if reach not in REACH_RULES:
        raise ValueError(f"reach must be one of {', '.join(map(repr, REACH_RULES))}, got {reach!r}")
    moved = {name: learned(curve) for name, curve in curves.items()}
    levels = {name: convergence_level(curve, bins, ties) if moved[name] else float("nan")
              for name, curve in curves.items()}
    reference_level = levels[reference]
    reference_low, _ = convergence_bin(curves[reference], bins, ties)
    tolerance = reference_level - reference_low if reach == "bin" else 0.0
    if not np.isfinite(tolerance):
        tolerance = 0.0  # reference curve empty: its level is nan and every epoch nan
    epochs = {
        name: convergence_epoch(curve, reference_level, steps_of(name), window, smooth, tolerance,
                                align)
        if moved[name] else float("nan")
        for name, curve in curves.items()
    }
    reference_epoch = epochs[reference]
    rows = [
        {
            "experiment": name,
            "level": levels[name],
            "epoch": epochs[name],
            "performance_ratio": performance_ratio(levels[name], reference_level),
            "sample_efficiency_ratio": sample_efficiency_ratio(epochs[name], reference_epoch),
            "learned": moved[name],
        }
        for name in curves
    ]
    columns = ["experiment", "level", "epoch", "performance_ratio", "sample_efficiency_ratio",
               "learned"]
    return pd.DataFrame(rows, columns=columns)


def mean_over_tasks(values: Iterable[float]) -> float:
    """Arithmetic mean that stays nan if any value is nan: the "Mean" rows of Tables 4–7.

    (pandas' ``DataFrame.mean`` skips nan by default and would print a number where the
    paper prints nan, e.g. E7 in Table 5.) Empty input gives nan.
    """
    arr = np.asarray(list(values), dtype=float)
    if arr.size == 0:
        return float("nan")
    return float(arr.mean())
