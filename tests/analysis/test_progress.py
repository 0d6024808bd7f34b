"""Curves still growing: settled smoothing, first epochs reaching a level, seed-paired
differences — on hand-made curves whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from tactile_rl.analysis.curves import median_smooth
from tactile_rl.analysis.progress import (
    first_reach,
    median_of_pairs,
    open_epochs,
    paired_differences,
    settled_smooth,
)


def test_open_epochs_are_the_window_s_forward_half() -> None:
    assert open_epochs(5, "centred") == 2
    assert open_epochs(4, "centred") == 1
    assert open_epochs(5, "trailing") == 0
    assert open_epochs(1) == 0


def test_settled_smooth_leaves_out_the_windows_still_open() -> None:
    curve = [0, 0, 1, 1, 1, 1]
    np.testing.assert_array_equal(settled_smooth(curve), [0, 0.5, 1, 1, np.nan, np.nan])
    # complete: the clipped windows at the end are the finished curve's own
    np.testing.assert_array_equal(settled_smooth(curve, complete=True), median_smooth(curve))
    # a trailing window never reaches ahead: nothing to leave out
    np.testing.assert_array_equal(settled_smooth(curve, align="trailing"), median_smooth(curve, align="trailing"))
    # every settled value is the one the longer curve has there
    longer = [*curve, 0, 0, 0, 0]
    settled = settled_smooth(curve)
    known = np.isfinite(settled)
    np.testing.assert_array_equal(settled[known], median_smooth(longer)[: len(curve)][known])


def test_first_reach_dates_only_settled_windows() -> None:
    epochs = np.arange(1, 7)
    assert first_reach([0, 0, 1, 1, 1, 1], 0.5, epochs) == 2  # window of epochs 1–4: 0, 0, 1, 1
    assert first_reach([0, 0, 1, 1, 1, 1], 1.0, epochs) == 3
    # the only windows with a median of 1 reach past the last epoch: not yet …
    assert math.isnan(first_reach([0, 0, 0, 1, 1], 1.0, epochs[:5]))
    # … though a curve that ends here reaches it at epoch 5 (its window, epochs 3–5: 0, 1, 1)
    assert first_reach([0, 0, 0, 1, 1], 1.0, epochs[:5], complete=True) == 5
    # a single-epoch spike does not count (the paper's reason to smooth)
    assert math.isnan(first_reach([0, 0, 1, 0, 0, 0, 0], 0.5, complete=True))
    # a Series carries its epochs
    series = pd.Series([0.1, 0.6, 0.7, 0.8, 0.9, 0.9, 0.9], index=range(1, 8))
    assert first_reach(series, 0.8) == 4  # epochs 2–6: 0.6, 0.7, 0.8, 0.9, 0.9
    assert first_reach(series, 0.5) == 1  # the centred window looks ahead: epochs 1–3, median 0.6


@pytest.fixture
def curves() -> pd.DataFrame:
    """E1 and E2, seeds 0–1; E2 seed 1 stops at epoch 40, E1 has a seed 2 E2 lacks."""
    rows = []
    for seed, length in ((0, 80), (1, 80), (2, 80)):
        rows += [{"condition": "E1", "seed": seed, "epoch": e, "value": 0.01 * e} for e in range(1, length + 1)]
    for seed, length in ((0, 80), (1, 40)):
        rows += [{"condition": "E2", "seed": seed, "epoch": e, "value": 0.01 * e + 0.1 * (seed + 1)}
                 for e in range(1, length + 1)]
    return pd.DataFrame(rows)


def test_paired_differences_pair_seeds_and_blank_what_is_not_there(curves: pd.DataFrame) -> None:
    diffs = paired_differences(curves, "E2", "E1", (30, 50, 70))
    assert list(diffs.columns) == ["seed", "epoch", "difference"]
    assert diffs["seed"].tolist() == [0, 0, 0, 1, 1, 1]  # seed 2 has no E2 run: no pair
    assert diffs["epoch"].tolist() == [30, 50, 70] * 2
    np.testing.assert_allclose(diffs["difference"].to_numpy()[:4], [0.1, 0.1, 0.1, 0.2])
    assert diffs["difference"].iloc[4:].isna().all()  # E2 seed 1 has 40 epochs
    medians = median_of_pairs(diffs)
    assert medians.loc[30] == pytest.approx(0.15)
    assert math.isnan(medians.loc[50]) and math.isnan(medians.loc[70])  # not every pair got there


def test_an_epoch_logged_twice_counts_once_and_nan_values_are_not_there(curves: pd.DataFrame) -> None:
    twice = pd.concat([curves, pd.DataFrame([{"condition": "E2", "seed": 0, "epoch": 30, "value": 0.6},
                                             {"condition": "E1", "seed": 0, "epoch": 50, "value": np.nan}])])
    diffs = paired_differences(twice, "E2", "E1", (30, 50)).set_index(["seed", "epoch"])["difference"]
    assert diffs.loc[(0, 30)] == pytest.approx((0.4 + 0.6) / 2 - 0.3)
    assert diffs.loc[(0, 50)] == pytest.approx(0.1)  # the nan row is skipped, the real one kept


def test_no_pairs_give_an_empty_frame(curves: pd.DataFrame) -> None:
    e1_only = curves[curves["condition"] == "E1"]
    diffs = paired_differences(e1_only, "E2", "E1", (30,))
    assert diffs.empty and list(diffs.columns) == ["seed", "epoch", "difference"]
    assert median_of_pairs(diffs).empty
