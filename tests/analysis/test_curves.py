"""Hand-computed cases for tactile_rl.analysis.curves."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tactile_rl.analysis.curves import (
    SMOOTHING_ALIGNS,
    SmoothingAlign,
    cumulative,
    median_iqr,
    median_smooth,
    moving_average,
    segment_sums,
)

nan = float("nan")


# --- median_smooth ---------------------------------------------------------------------


def test_median_smooth_removes_a_single_epoch_spike() -> None:
    curve = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(median_smooth(curve, 5), np.zeros(7))


def test_median_smooth_removes_a_spike_at_the_first_epoch() -> None:
    # The clipped edge window (3 points at epoch 0, 4 at epoch 1) still outvotes it.
    np.testing.assert_array_equal(median_smooth([1.0, 0.0, 0.0, 0.0, 0.0], 5), np.zeros(5))


def test_median_smooth_window_shrinks_at_the_edges() -> None:
    # epoch 0: median(1,2,3)=2; 1: median(1,2,3,4)=2.5; 2: median(1..5)=3;
    # 3: median(2..6)=4; 4: median(3,4,5,6)=4.5; 5: median(4,5,6)=5
    got = median_smooth([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 5)
    np.testing.assert_array_equal(got, [2.0, 2.5, 3.0, 4.0, 4.5, 5.0])


def test_median_smooth_keeps_a_step_in_place() -> None:
    curve = [0.0] * 5 + [1.0] * 5
    np.testing.assert_array_equal(median_smooth(curve, 5), curve)


def test_median_smooth_even_window_takes_one_more_point_before() -> None:
    # window 4: two before, one after → [1,2], [1,2,3], [1..4], [2..5], [3,4,5]
    got = median_smooth([1.0, 2.0, 3.0, 4.0, 5.0], 4)
    np.testing.assert_array_equal(got, [1.5, 2.0, 2.5, 3.5, 4.0])


@pytest.mark.parametrize("window", [1, 2, 3, 4, 5, 8])
def test_median_smooth_matches_pandas_centered_rolling(window: int) -> None:
    curve = np.random.default_rng(3).normal(size=23)
    expected = pd.Series(curve).rolling(window, center=True, min_periods=1).median()
    np.testing.assert_allclose(median_smooth(curve, window), expected.to_numpy())


def test_median_smooth_ignores_nan_and_gives_nan_for_empty_windows() -> None:
    got = median_smooth([1.0, nan, 3.0, nan, nan, nan, nan], 3)
    np.testing.assert_array_equal(got, [1.0, 2.0, 3.0, 3.0, nan, nan, nan])


def test_median_smooth_window_one_is_identity_and_empty_stays_empty() -> None:
    np.testing.assert_array_equal(median_smooth([3.0, 1.0, 2.0], 1), [3.0, 1.0, 2.0])
    assert median_smooth([], 5).shape == (0,)


@pytest.mark.parametrize("window", [0, -1, 2.5])
def test_median_smooth_rejects_bad_windows(window: float) -> None:
    with pytest.raises(ValueError, match="window"):
        median_smooth([1.0, 2.0], window)  # type: ignore[arg-type]


def test_trailing_window_takes_the_epoch_and_the_four_before() -> None:
    curve = [5.0, 1.0, 4.0, 2.0, 3.0, 9.0, 0.0]
    got = median_smooth(curve, 5, align="trailing")
    # nan until the window holds 3 points (as many as the centred one at the first epoch)
    np.testing.assert_array_equal(got, [nan, nan, 4.0, 3.0, 3.0, 3.0, 3.0])
    np.testing.assert_array_equal(median_smooth(curve, 5), [4.0, 3.0, 3.0, 3.0, 3.0, 2.5, 3.0])


def test_trailing_is_the_centred_window_two_epochs_later_on_any_curve() -> None:
    """The trailing window at epoch i holds the points the centred one holds at i - 2
    (edges included), so on every curve the trailing median is the centred one moved by
    (window - 1) // 2 epochs, and it never sees the centred window's last clipped ones."""
    rng = np.random.default_rng(7)
    for window in (3, 4, 5, 6, 7):
        lag = (window - 1) // 2
        for _ in range(20):
            curve = rng.random(40)
            curve[rng.random(40) < 0.1] = nan
            trailing, centred = median_smooth(curve, window, "trailing"), median_smooth(curve, window)
            np.testing.assert_array_equal(trailing[lag:], centred[: curve.size - lag])
            assert np.isnan(trailing[:lag]).all()


def test_trailing_window_still_removes_an_early_single_epoch_spike() -> None:
    for at in range(5):
        curve = np.zeros(8)
        curve[at] = 1.0
        got = median_smooth(curve, 5, align="trailing")
        assert np.nanmax(got) == 0.0


def test_window_alignments_are_the_literal_and_others_are_refused() -> None:
    import typing

    assert typing.get_args(SmoothingAlign) == SMOOTHING_ALIGNS == ("centred", "trailing")
    with pytest.raises(ValueError, match="align must be one of centred, trailing"):
        median_smooth([1.0, 2.0], 5, align="leading")  # type: ignore[arg-type]


def test_median_smooth_rejects_2d_input() -> None:
    with pytest.raises(ValueError, match="1-D"):
        median_smooth(np.zeros((2, 3)), 3)


# --- moving_average --------------------------------------------------------------------


def test_moving_average_with_shrinking_edges() -> None:
    got = moving_average([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3)
    np.testing.assert_array_equal(got, [1.5, 2.0, 3.0, 4.0, 5.0, 5.5])


def test_moving_average_ignores_nan() -> None:
    np.testing.assert_array_equal(moving_average([2.0, nan, 4.0], 3), [2.0, 3.0, 4.0])


# --- median_iqr ------------------------------------------------------------------------


def _long(rows: list[tuple[int, int, float]]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["seed", "step", "value"])


def test_median_iqr_of_five_seeds() -> None:
    frame = _long([(s, 0, float(v)) for s, v in enumerate([4, 0, 3, 1, 2])])
    out = median_iqr(frame)
    assert list(out.columns) == ["step", "median", "q25", "q75", "n"]
    assert out.iloc[0].to_dict() == {"step": 0, "median": 2.0, "q25": 1.0, "q75": 3.0, "n": 5}


def test_median_iqr_ragged_seeds_count_less_where_they_are_missing() -> None:
    rows = [(s, 0, float(s)) for s in range(5)]
    rows += [(s, 1, 10.0 * (s + 1)) for s in range(4)]  # seed 4 stopped after step 0
    out = median_iqr(_long(rows))
    later = out[out["step"] == 1].iloc[0]
    # 10, 20, 30, 40: median 25; linear quartiles at positions 0.75 and 2.25
    assert (later["median"], later["q25"], later["q75"], later["n"]) == (25.0, 17.5, 32.5, 4)
    assert list(median_iqr(_long(rows), min_n=5)["step"]) == [0]


def test_median_iqr_skips_nan_and_averages_duplicate_rows_of_a_seed() -> None:
    rows = [(0, 0, 1.0), (1, 0, nan), (2, 0, 3.0), (2, 0, 5.0)]  # seed 2 logged step 0 twice
    out = median_iqr(_long(rows))
    assert out.iloc[0][["median", "n"]].tolist() == [2.5, 2]  # seeds: 1.0 and mean(3, 5) = 4


def test_median_iqr_sorts_steps_numerically_and_groups_by_extra_keys() -> None:
    frame = pd.DataFrame(
        {
            "experiment": ["E1", "E1", "E2", "E2", "E1"],
            "seed": [0, 0, 0, 1, 1],
            "epoch": [10, 2, 2, 2, 10],
            "success": [0.5, 0.1, 0.2, 0.4, 0.7],
        }
    )
    out = median_iqr(frame, x="epoch", y="success", by=["experiment"])
    assert out[["experiment", "epoch"]].values.tolist() == [["E1", 2], ["E1", 10], ["E2", 2]]
    np.testing.assert_allclose(out["median"], [0.1, 0.6, 0.3])
    assert out["n"].tolist() == [1, 2, 2]
    pd.testing.assert_frame_equal(median_iqr(frame, "epoch", "success", by="experiment"), out)


def test_median_iqr_of_nothing_is_an_empty_frame_with_the_columns() -> None:
    out = median_iqr(_long([(0, 0, nan)]))
    assert out.empty
    assert list(out.columns) == ["step", "median", "q25", "q75", "n"]


# --- cumulative, segment_sums ----------------------------------------------------------


def test_cumulative_per_seed_in_step_order() -> None:
    frame = _long([(1, 1, 1.0), (0, 1, 0.0), (0, 0, 1.0), (1, 0, 1.0), (0, 2, nan), (0, 3, 1.0)])
    out = cumulative(frame)
    assert out[["seed", "step"]].values.tolist() == [[0, 0], [0, 1], [0, 2], [0, 3], [1, 0], [1, 1]]
    assert out["cumulative"].tolist() == [1.0, 1.0, 1.0, 2.0, 1.0, 2.0]
    assert "cumulative" not in frame.columns  # the input is left alone


def test_segment_sums_quarters_like_contour_table_1() -> None:
    np.testing.assert_array_equal(segment_sums(np.arange(10.0)), [3.0, 12.0, 13.0, 17.0])
    rewards = np.r_[np.ones(61), np.zeros(39), np.ones(49), np.zeros(51)]
    np.testing.assert_array_equal(segment_sums(rewards, 2), [61.0, 49.0])


def test_segment_sums_propagates_nan_and_rejects_bad_parts() -> None:
    np.testing.assert_array_equal(segment_sums([1.0, nan, 1.0, 1.0], 2), [nan, 2.0])
    with pytest.raises(ValueError, match="parts"):
        segment_sums([1.0], 0)
