"""Learning curves: across-seed median and interquartile range, smoothing, cumulative sums.

Pure functions on NumPy arrays and pandas frames; no I/O, no plotting.

Paper references:

* tactile-ddpg-her §2.5 and the captions of Figures 4–6: "each curve shows the median
  success rate across five different training trials with a different random seed …
  the median smoothing window of plotted curves is equal to five epochs. Shaded areas
  represent the interquartile range." → :func:`median_iqr`, :func:`median_smooth`.
* contour-following-cmab §3.3, Fig. 8 and Table 1: cumulative rewards over consecutive
  actions and the sum of rewards per quarter of learning → :func:`cumulative`,
  :func:`segment_sums`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

__all__ = ["SMOOTHING_ALIGNS", "SmoothingAlign", "cumulative", "median_iqr", "median_smooth",
           "moving_average", "segment_sums"]

SmoothingAlign = Literal["centred", "trailing"]
"""Where a smoothing window sits: around its epoch, or ending at it (:func:`median_smooth`)."""
SMOOTHING_ALIGNS: tuple[str, ...] = ("centred", "trailing")
"""The values of :data:`SmoothingAlign` (a test keeps them equal)."""


def median_iqr(
    frame: pd.DataFrame,
    x: str = "step",
    y: str = "value",
    group: str = "seed",
    *,
    by: Sequence[str] = (),
    min_n: int = 1,
) -> pd.DataFrame:
    """Median and interquartile range across groups (seeds), per ``x``.

    ``frame``: long format, one row per (group, x) measurement (extra columns are
    ignored). Returns one row per distinct ``x`` (per ``by`` combination first, if
    given), sorted by ``x``, columns ``[*by, x, "median", "q25", "q75", "n"]``:

    * ``median``, ``q25``, ``q75``: across the groups that have a finite ``y`` at that
      ``x``; quartiles interpolate linearly between order statistics (NumPy / pandas
      default, so 5 seeds ``[0, 1, 2, 3, 4]`` give ``q25 = 1``, ``q75 = 3``).
    * ``n``: how many groups contributed at that ``x``.

    Ragged groups (a seed that stopped earlier, or skipped an evaluation) simply count
    less at the ``x`` they lack: ``n`` drops there. ``min_n`` drops the rows with fewer
    than ``min_n`` groups (e.g. ``min_n=5`` keeps only epochs every seed reached). Rows
    whose ``y`` is nan or infinite are ignored. If one group has several rows at the same
    ``x`` (a resumed run that logged an epoch twice), they are averaged first so every
    group counts once.
    """
    by = [by] if isinstance(by, str) else list(by)
    keys = [*by, x]
    columns = [*keys, "median", "q25", "q75", "n"]
    data = frame[[*by, x, group, y]]
    data = data[np.isfinite(data[y].to_numpy(dtype=float))]
    if data.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
    per_group = data.groupby([*keys, group], sort=True)[y].mean()
    grouped = per_group.groupby(level=list(range(len(keys))), sort=True)
    out = pd.DataFrame(
        {
            "median": grouped.median(),
            "q25": grouped.quantile(0.25),
            "q75": grouped.quantile(0.75),
            "n": grouped.size().astype(int),
        }
    ).reset_index()
    out.columns = columns
    out = out[out["n"] >= min_n].reset_index(drop=True)
    return out


def _window_bounds(window: int, align: str = "centred") -> tuple[int, int]:
    """Points taken before and after the epoch itself by a window of ``window`` points.

    Centred: odd windows are symmetric (5 → 2 before, 2 after); even windows take one more
    point before than after (4 → 2 before, 1 after), the same convention as pandas'
    ``rolling(window, center=True)``. Trailing: ``window - 1`` before, none after.
    """
    if int(window) != window or window < 1:
        raise ValueError(f"window must be a positive integer, got {window!r}")
    if align not in SMOOTHING_ALIGNS:
        raise ValueError(f"align must be one of {', '.join(SMOOTHING_ALIGNS)}, got {align!r}")
    if align == "trailing":
        return int(window) - 1, 0
    before = int(window) // 2
    return before, int(window) - 1 - before


def _centered(values: ArrayLike, window: int, reduce: Callable[..., np.ndarray],
              align: str = "centred") -> np.ndarray:
    """Apply ``reduce`` over a window (centred or trailing) cut off at the ends of the array."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"expected a 1-D curve, got shape {arr.shape}")
    before, after = _window_bounds(window, align)
    if arr.size == 0:
        return arr.copy()
    # Pad with nan and reduce with a nan-ignoring function: at the edges the window is
    # simply shorter, and nan values inside the curve are skipped the same way.
    padded = np.concatenate([np.full(before, np.nan), arr, np.full(after, np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, before + after + 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-nan windows → nan, on purpose
        out = np.asarray(reduce(windows, axis=1), dtype=float)
    if align == "trailing":
        # As few points as the centred window holds at the first epoch, never fewer.
        _, centred_after = _window_bounds(window)
        out[:centred_after] = np.nan
    return out


def median_smooth(values: ArrayLike, window: int = 5, align: SmoothingAlign = "centred") -> np.ndarray:
    """Running median over a window of ``window`` points (tactile-ddpg-her §2.5).

    ``values``: 1-D curve (one value per epoch). Returns an array of the same length.

    ``align="centred"`` (default): element ``i`` is the median of
    ``values[i - window//2 : i + (window-1)//2 + 1]`` clipped to the array, so the window
    *shrinks at the edges* (3 points at the first and last epoch for ``window=5``, 4 at
    the second and second-to-last); it uses the next ``(window-1)//2`` epochs.

    ``align="trailing"``: element ``i`` is the median of ``values[i - window + 1 : i + 1]``,
    the epoch and the ones before it, as a curve known only up to epoch ``i`` allows. At
    the start it holds no fewer points than the centred window at its first epoch
    (``window - window//2``: 3 for ``window=5``), so its first ``(window-1)//2`` values are
    nan. It lags the centred window by ``(window-1)//2`` epochs (2 for ``window=5``): on a
    monotone curve exactly, since a window's median is then its middle point.

    Why clipped rather than symmetric shrinking (1, 3, 5, …) or reflected padding: the
    paper smooths "to avoid early single-epoch spikes" before taking the first epoch at
    which the curve reaches a level. A clipped window of 3 still removes a single-epoch
    spike at the very first epoch, whereas a symmetric shrink leaves the first value raw,
    and reflection would count edge values twice (the trailing window's leading nan keep
    it to 3 points for the same reason). The centred window adds no lag, so the epoch at
    which a smoothed curve crosses a level is not shifted systematically.
    With an even window the median of an even count is the mean of the middle two.

    nan values are ignored inside a window; a window without any finite value gives nan.
    """
    return _centered(values, window, np.nanmedian, align)


def moving_average(values: ArrayLike, window: int) -> np.ndarray:
    """Running mean over a centred window, cut off at the edges like :func:`median_smooth`.

    ``values``: 1-D curve. Returns an array of the same length; element ``i`` is the mean
    of the (clipped) window around ``i``, nan values ignored, nan where a window holds no
    finite value. Even windows take one more point before than after the centre.
    """
    return _centered(values, window, np.nanmean)


def cumulative(
    frame: pd.DataFrame,
    x: str = "step",
    y: str = "value",
    group: str = "seed",
    *,
    by: Sequence[str] = (),
    name: str = "cumulative",
) -> pd.DataFrame:
    """Cumulative sum of ``y`` along ``x`` within each group (contour-following-cmab Fig. 8).

    ``frame``: long format (e.g. one reward per action, per seed). Returns a copy sorted by
    ``[*by, group, x]`` with a new column ``name`` = running sum of ``y`` in each
    ``(*by, group)`` (the "sum of all rewards received over all actions ever taken").
    A nan ``y`` adds nothing: its row shows the sum so far. Feed the result to
    :func:`median_iqr` with ``y=name`` for a median cumulative curve across seeds.
    """
    by = [by] if isinstance(by, str) else list(by)
    keys = [*by, group]
    out = frame.sort_values([*keys, x], kind="stable").reset_index(drop=True)
    filled = out[y].astype(float).fillna(0.0)
    out[name] = filled.groupby([out[k] for k in keys], sort=False).cumsum()
    return out


def segment_sums(values: ArrayLike, parts: int = 4) -> np.ndarray:
    """Sums of ``values`` over ``parts`` consecutive, nearly equal segments.

    contour-following-cmab Table 1 ("sum of rewards for each quarter of learning") is
    ``segment_sums(rewards, 4)``. ``values``: 1-D, in order (one reward per action).
    Segments follow ``numpy.array_split``: when the length is not a multiple of ``parts``
    the first ``len % parts`` segments hold one value more (10 values → 3, 3, 2, 2).
    A nan inside a segment makes that segment's sum nan. Returns shape ``(parts,)``.
    """
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"expected a 1-D sequence, got shape {arr.shape}")
    if int(parts) != parts or parts < 1:
        raise ValueError(f"parts must be a positive integer, got {parts!r}")
    return np.array([segment.sum() for segment in np.array_split(arr, int(parts))])
