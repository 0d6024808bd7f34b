"""Curves of runs still in progress: what a prefix of a learning curve already settles.

Pure functions on arrays and frames; no I/O. A run that has logged 70 of its 300 epochs
has a curve whose first epochs will not change, but two things computed from it would:

* **A smoothed value near the end.** A centred five-epoch median (tactile-ddpg-her §2.5,
  :func:`~tactile_rl.analysis.curves.median_smooth`) at the last two logged epochs is
  taken over a window cut short by the end of the log; the epochs still to come will
  change it. :func:`settled_smooth` leaves those values out (nan) until the run is
  complete, so a first epoch reaching a level (:func:`first_reach`) is never dated by a
  window that is still open. A trailing window has no open end: nothing is left out.
* **Whatever needs the whole curve** — the histogram convergence level, and so the epoch
  a curve first meets it — is not computed from a prefix at all; callers show it once
  the run is complete (the tactile headline prints "needs 300 epochs").

:func:`paired_differences` and :func:`median_of_pairs` compare two conditions seed by
seed at chosen epochs, blank (nan) where a run has not got that far.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from tactile_rl.analysis.convergence import convergence_epoch
from tactile_rl.analysis.curves import SmoothingAlign, _window_bounds, median_smooth

__all__ = ["first_reach", "median_of_pairs", "open_epochs", "paired_differences", "settled_smooth"]


def open_epochs(window: int = 5, align: SmoothingAlign = "centred") -> int:
    """How many of a curve's last values a smoothing window still reaches past: the epochs
    after the epoch itself that the window takes (``centred``, 5 → 2; ``trailing`` → 0)."""
    _, after = _window_bounds(window, align)
    return after


def settled_smooth(values: ArrayLike, window: int = 5, align: SmoothingAlign = "centred",
                   complete: bool = False) -> np.ndarray:
    """:func:`~tactile_rl.analysis.curves.median_smooth` of a curve that may still grow.

    ``values``: 1-D, one value per epoch logged so far, in epoch order. ``complete``: the
    run has logged every epoch it will (then this is ``median_smooth`` itself). Otherwise
    the last :func:`open_epochs` values — whose windows reach epochs not logged yet — are
    nan, so every finite value returned is the one the finished curve will have there.
    Returns an array of the same length as ``values``.

    Example: ``settled_smooth([0, 0, 1, 1, 1, 1])`` →
    ``[0, 0.5, 1, 1, nan, nan]``.
    """
    smoothed = median_smooth(values, window, align)
    cut = open_epochs(window, align)
    if not complete and cut:
        smoothed[-cut:] = np.nan
    return smoothed


def first_reach(values: ArrayLike, level: float, steps: ArrayLike | None = None, window: int = 5,
                align: SmoothingAlign = "centred", complete: bool = False) -> float:
    """The first epoch at which the smoothed curve reaches ``level`` (``>=``), from what is
    settled (:func:`settled_smooth`); nan where it has not (yet).

    ``values``: 1-D, one value per epoch logged so far; ``steps``: the epoch of each value
    (a ``pandas.Series`` carries them in its index; else positions ``0, 1, …``). The rule
    is :func:`~tactile_rl.analysis.convergence.convergence_epoch`'s on the settled curve.
    ``complete``: the run has logged every epoch it will; a nan then means "never", and
    before then "not yet". Example: a curve ``[0, 0, 1, 1, 1, 1]`` at epochs 1–6 reaches
    0.5 at epoch 2 (the window of epochs 1–4 holds 0, 0, 1, 1: median 0.5), whether or
    not it is complete; ``[0, 0, 0, 1, 1]`` has not reached 1 yet — its only windows
    with a median of 1 are still open.
    """
    if steps is None and isinstance(values, pd.Series):
        steps = values.index.to_numpy()
    settled = settled_smooth(np.asarray(values, dtype=float), window, align, complete)
    return convergence_epoch(settled, level, steps, smooth=False)


def paired_differences(frame: pd.DataFrame, minuend: str, subtrahend: str, at: Sequence[int], *,
                       x: str = "epoch", y: str = "value", group: str = "seed",
                       by: str = "condition") -> pd.DataFrame:
    """``minuend − subtrahend`` at the ``at`` values of ``x``, pair by pair of ``group``.

    ``frame``: long format, one row per (``by``, ``group``, ``x``): e.g. per condition and
    seed the test success per epoch. Pairs are the groups (seeds) that both conditions have.
    Returns one row per pair and ``at`` value, pairs in ascending order, columns
    ``[group, x, "difference"]``; the difference is nan where either run has no finite
    value at that ``x`` (it has not got that far). Several rows at one point (an epoch
    logged twice) are averaged first.

    Example: E2 seed 0 at 0.4 and E1 seed 0 at 0.1 at epoch 30 →
    ``{"seed": 0, "epoch": 30, "difference": 0.3}``.
    """
    data = frame[[by, group, x, y]]
    data = data[np.isfinite(data[y].to_numpy(dtype=float))]
    wide = data.groupby([by, group, x])[y].mean()

    def of(condition: str) -> pd.Series:
        if condition not in wide.index.get_level_values(0):
            return pd.Series(dtype=float, index=pd.MultiIndex.from_tuples([], names=[group, x]))
        return wide.xs(condition, level=0)

    high, low = of(minuend), of(subtrahend)
    seeds = frame[frame[by] == minuend][group].unique()
    pairs = sorted(set(seeds) & set(frame[frame[by] == subtrahend][group].unique()))
    rows = []
    for seed in pairs:
        for point in at:
            a = high.get((seed, point), np.nan)
            b = low.get((seed, point), np.nan)
            rows.append({group: seed, x: point, "difference": float(a) - float(b)})
    return pd.DataFrame(rows, columns=[group, x, "difference"])


def median_of_pairs(differences: pd.DataFrame, x: str = "epoch") -> pd.Series:
    """The median over pairs of :func:`paired_differences` per ``x``, nan where any pair's
    difference is nan (a median over the pairs that got there would change its seeds from
    one epoch to the next). Returns a Series indexed by ``x`` in the order first seen."""
    out: dict[object, float] = {}
    for point, rows in differences.groupby(x, sort=False):
        values = rows["difference"].to_numpy(dtype=float)
        out[point] = float(np.median(values)) if values.size and np.isfinite(values).all() else np.nan
    return pd.Series(out, dtype=float, name="difference").rename_axis(x)
