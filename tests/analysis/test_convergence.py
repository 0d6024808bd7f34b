"""Hand-computed cases for tactile_rl.analysis.convergence (tactile-ddpg-her §2.5, Tables 4–7)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from tactile_rl.analysis.convergence import (
    convergence_bin,
    convergence_epoch,
    convergence_level,
    convergence_table,
    mean_over_tasks,
    performance_ratio,
    sample_efficiency_ratio,
)

nan = float("nan")

# --- convergence_level -----------------------------------------------------------------


def test_level_of_a_constant_curve_is_the_constant() -> None:
    assert convergence_level([0.7] * 12) == 0.7
    assert convergence_level([0.0]) == 0.0
    assert convergence_bin([0.7, 0.7]) == (0.7, 0.7)


@pytest.mark.parametrize("values", [[], [nan, nan], [nan, math.inf]])
def test_level_of_nothing_is_nan(values: list[float]) -> None:
    assert math.isnan(convergence_level(values))
    low, high = convergence_bin(values)
    assert math.isnan(low) and math.isnan(high)


def test_level_is_the_centre_of_the_fullest_bin_of_a_plateau() -> None:
    # 0 … 0.8 in 50 bins of 0.016: the 30 plateau epochs fill the last bin [0.784, 0.8].
    curve = [0.0] * 10 + [0.8] * 30
    assert convergence_level(curve) == pytest.approx(0.792)
    assert convergence_bin(curve) == pytest.approx((0.784, 0.8))


def test_a_single_spike_does_not_move_the_level() -> None:
    # 0.2 … 1.0 in 50 bins of 0.016: 0.5 falls in bin 18 = [0.488, 0.504).
    curve = [0.2] * 5 + [1.0] + [0.5] * 20
    assert convergence_level(curve) == pytest.approx(0.496)


def test_level_of_an_oscillation_sits_at_its_centre() -> None:
    # 0 … 0.55 in bins of 0.011; 0.5 (20 of 42 points) falls in bin 45 = [0.495, 0.506).
    curve = [0.0, 0.25] + [0.45, 0.5, 0.55, 0.5] * 10
    assert convergence_level(curve) == pytest.approx(0.5005)


def test_histogram_ties_pick_the_highest_bin_by_default() -> None:
    # 4 bins of width 1 over 0 … 4: counts [1, 2, 1, 2] (4 joins the closed last bin).
    values = [0.0, 1.0, 1.0, 2.0, 3.0, 4.0]
    assert convergence_level(values, bins=4) == 3.5
    assert convergence_level(values, bins=4, ties="lowest") == 1.5
    assert convergence_bin(values, bins=4, ties="lowest") == (1.0, 2.0)


def test_tied_bins_are_decided_by_count_alone_and_the_highest_wins() -> None:
    """The documented tie rule (docs/tactile.md, Histogram ties): of the bins that share the
    largest count the highest-valued is the level, however far apart they lie; ``lowest``
    takes the other end. A curve as long at 0 as on its plateau gets the plateau."""
    curve = [0.0] * 10 + [0.5] * 10  # two bins of 10: [0, 0.01) and [0.49, 0.5]
    assert convergence_bin(curve) == pytest.approx((0.49, 0.5))
    assert convergence_level(curve) == pytest.approx(0.495)
    assert convergence_level(curve, ties="lowest") == pytest.approx(0.005)
    # three tied bins of 3: the highest of the three; the fourth bin holds one fewer
    curve = [0.0] * 3 + [0.2] * 3 + [0.7] * 2 + [1.0] * 3
    assert convergence_level(curve, bins=10) == pytest.approx(0.95)
    assert convergence_level(curve, bins=10, ties="lowest") == pytest.approx(0.05)
    # one value more in the lower bin breaks the tie: counts decide, not position
    assert convergence_level([0.0] * 11 + [0.5] * 10) == pytest.approx(0.005)
    # a value on an inner edge counts in the bin above it: 0.25 joins [0.25, 0.5)
    assert convergence_bin([0.0, 0.25, 0.3, 1.0], bins=4) == (0.25, 0.5)
    table = convergence_table({"E1": [0.0] * 10 + [0.5] * 10}, "E1")
    assert table["level"].item() == pytest.approx(0.495)  # the tables' default


def test_the_maximum_belongs_to_the_last_bin() -> None:
    assert convergence_level([0.0, 0.0, 1.0], bins=2) == 0.25
    assert convergence_level([0.0, 1.0, 1.0], bins=2) == 0.75


def test_level_ignores_nan_and_order() -> None:
    assert convergence_level([1.0, nan, 0.0, 0.0], bins=2) == convergence_level([0, 0, 1], bins=2)


def test_level_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="bins"):
        convergence_level([0.0, 1.0], bins=0)
    with pytest.raises(ValueError, match="ties"):
        convergence_level([0.0, 1.0], ties="middle")  # type: ignore[arg-type]


# --- convergence_epoch -----------------------------------------------------------------


def test_epoch_is_the_first_step_of_the_plateau() -> None:
    curve = [0.0] * 5 + [1.0] * 5
    assert convergence_epoch(curve, 1.0) == 5.0
    assert convergence_epoch(curve, 1.0, steps=np.arange(1, 11) * 10) == 60.0
    assert convergence_epoch(pd.Series(curve, index=range(100, 110)), 1.0) == 105.0


def test_smoothing_skips_an_early_single_epoch_spike() -> None:
    curve = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.9, 0.9, 0.9, 0.9]
    assert convergence_epoch(curve, 0.9) == 8.0
    assert convergence_epoch(curve, 0.9, smooth=False) == 3.0


def test_epoch_of_an_oscillating_curve_with_and_without_half_a_bin_of_tolerance() -> None:
    curve = [0.0, 0.25] + [0.45, 0.5, 0.55, 0.5] * 10
    # smoothed: 0.25, 0.35, 0.45, 0.5, 0.5, … — it sits on 0.5, below the bin centre 0.5005
    assert math.isnan(convergence_epoch(curve, 0.5005))
    assert convergence_epoch(curve, 0.5005, tolerance=0.0055) == 3.0


def test_a_trailing_window_dates_the_same_curve_two_epochs_later() -> None:
    rise = [0.0, 0.0, 0.1, 0.3, 0.6, 0.8, 0.9] + [0.9] * 8
    assert convergence_epoch(rise, 0.9) == 6.0
    assert convergence_epoch(rise, 0.9, align="trailing") == 8.0
    # noisy curves too: the trailing window is the centred one two epochs on
    rng = np.random.default_rng(3)
    for _ in range(50):
        curve = np.clip(np.linspace(0.0, 1.0, 60) + rng.normal(0.0, 0.1, 60), 0.0, 1.0)
        centred, trailing = (convergence_epoch(curve, 0.8, align=a) for a in ("centred", "trailing"))
        assert trailing == centred + 2.0
    # only a curve that gets there in its last two epochs (a clipped centred window, one
    # the trailing window never has) is dated by the centred window alone
    late = [0.0] * 11 + [1.0] * 2  # the last centred window: [0, 1, 1]
    assert convergence_epoch(late, 1.0) == 12.0
    assert math.isnan(convergence_epoch(late, 1.0, align="trailing"))
    table = convergence_table({"E1": rise, "E2": rise[1:]}, "E1", align="trailing")
    assert table["epoch"].tolist() == [8.0, 7.0]


def test_epoch_is_nan_when_the_level_is_never_reached_or_nan() -> None:
    assert math.isnan(convergence_epoch([0.0, 0.1, 0.2, 0.1], 0.5))
    assert math.isnan(convergence_epoch([0.0, 1.0], nan))
    assert math.isnan(convergence_epoch([], 0.5))


def test_epoch_counts_a_level_equal_up_to_rounding() -> None:
    assert convergence_epoch([0.0, 0.3], 0.1 + 0.2, smooth=False) == 1.0


def test_epoch_skips_nan_points() -> None:
    assert convergence_epoch([nan, 0.2, 1.0], 1.0, smooth=False) == 2.0


def test_epoch_rejects_mismatched_steps_and_negative_tolerance() -> None:
    with pytest.raises(ValueError, match="steps"):
        convergence_epoch([0.0, 1.0], 1.0, steps=[1, 2, 3])
    with pytest.raises(ValueError, match="tolerance"):
        convergence_epoch([0.0, 1.0], 1.0, tolerance=-0.1)


# --- ratios against the paper's own numbers --------------------------------------------

# Table 5 and Table 7: task → (E1 epoch, {experiment: (epoch, printed ratio)}).
PAPER_EPOCHS = {
    "Egg": (355, {"E2": (115, 3.09), "E4": (98, 3.62), "E8": (428, 0.83), "E9": (497, 0.71)}),
    "BlockRotateXYZ": (129, {"E3": (64, 2.02), "E6": (47, 2.75), "E10": (294, 0.44)}),
    "PenRotate": (125, {"E2": (41, 3.05), "E4": (58, 2.15), "E9": (81, 1.54)}),
    "Block": (373, {"E5": (182, 2.05), "E8": (411, 0.91), "E10": (701, 0.53)}),
}


def test_sample_efficiency_ratio_reproduces_tables_5_and_7() -> None:
    for reference_epoch, rows in PAPER_EPOCHS.values():
        for epoch, printed in rows.values():
            # the paper's epochs are printed rounded, so its ratios may differ in the last digit
            assert sample_efficiency_ratio(epoch, reference_epoch) == pytest.approx(
                printed, abs=0.01
            )


def test_performance_ratio_reproduces_tables_4_and_6() -> None:
    # (level, E1 level, printed ratio); levels are printed with two digits.
    for level, reference, printed in [
        (0.43, 0.30, 1.42),  # Table 4, Block E2
        (0.05, 0.82, 0.06),  # Table 4, Egg E7
        (0.32, 0.27, 1.18),  # Table 4, PenRotate E2
        (0.80, 0.82, 0.98),  # Table 6, Egg E9
        (0.27, 0.30, 0.89),  # Table 6, Block E10
    ]:
        assert performance_ratio(level, reference) == pytest.approx(printed, abs=0.015)


def test_ratio_directions_and_nan_propagation() -> None:
    assert performance_ratio(0.6, 0.3) == 2.0  # better than the reference → above 1
    assert sample_efficiency_ratio(50, 100) == 2.0  # fewer epochs than the reference → above 1
    assert math.isnan(performance_ratio(nan, 0.5))
    assert math.isnan(performance_ratio(0.5, nan))
    assert math.isnan(sample_efficiency_ratio(nan, 355))  # Table 5, E7
    assert math.isnan(sample_efficiency_ratio(100, nan))
    assert performance_ratio(0.5, 0.0) == math.inf
    assert math.isnan(performance_ratio(0.0, 0.0))


def test_mean_over_tasks_keeps_nan_like_the_papers_mean_rows() -> None:
    assert mean_over_tasks([3.09, 2.3, 3.05, 2.06]) == pytest.approx(2.625)  # Table 5 E2: 2.62
    assert math.isnan(mean_over_tasks([nan, nan, 1.0, 2.0]))  # Table 5 E7
    assert math.isnan(mean_over_tasks([]))


# --- convergence_table -----------------------------------------------------------------


def _three_experiments() -> dict[str, list[float]]:
    return {
        # 0 … 0.5, bins of 0.01: level 0.495 (last bin [0.49, 0.5]); smoothed reaches 0.5 at index 5
        "E1": [0.0, 0.0, 0.0, 0.0, 0.25] + [0.5] * 15,
        # 0 … 0.8, bins of 0.016: level 0.792; smoothed index 1 = median(0, .25, .8, .8) = 0.525
        "E2": [0.0, 0.25] + [0.8] * 18,
        # never learns: a constant 0
        "E7": [0.0] * 20,
    }


def test_convergence_table_rows_and_ratios() -> None:
    table = convergence_table(_three_experiments(), reference="E1", steps=np.arange(1, 21))
    assert list(table.columns) == [
        "experiment",
        "level",
        "epoch",
        "performance_ratio",
        "sample_efficiency_ratio",
        "learned",
    ]
    assert table["experiment"].tolist() == ["E1", "E2", "E7"]
    # E7 never leaves 0: no learning, so nan rather than a level of 0 and a ratio.
    np.testing.assert_allclose(table["level"], [0.495, 0.792, nan])
    np.testing.assert_array_equal(table["epoch"], [6.0, 2.0, nan])
    np.testing.assert_allclose(table["performance_ratio"], [1.0, 0.792 / 0.495, nan])
    np.testing.assert_array_equal(table["sample_efficiency_ratio"], [1.0, 3.0, nan])
    assert table["learned"].tolist() == [True, True, False]


def test_a_reference_that_never_learned_gives_no_epochs_or_ratios() -> None:
    # Every tiny run: all curves flat at 0. Before, levels 0, epochs 1 and ratios 1.
    flat = {"E1": [0.0] * 10, "E2": [0.0] * 10, "E4": [0.0] * 9 + [0.1]}
    table = convergence_table(flat, "E1")
    assert table["learned"].tolist() == [False, False, True]
    assert table[["epoch", "performance_ratio", "sample_efficiency_ratio"]].isna().all().all()
    assert math.isnan(table["level"][0]) and table["level"][2] == pytest.approx(0.001)


def test_intersect_is_the_default_and_bin_comes_earlier() -> None:
    # 0 … 0.9 in bins of 0.018: E1's plateau fills the last bin [0.882, 0.9], level 0.891.
    e1 = [0.0, 0.3, 0.6, 0.89] + [0.9] * 10
    e2 = [0.0, 0.5, 0.885, 0.895, 0.9]
    paper = convergence_table({"E1": e1, "E2": e2}, "E1", smooth=False)
    old = convergence_table({"E1": e1, "E2": e2}, "E1", smooth=False, reach="bin")
    assert paper["level"][0] == pytest.approx(0.891)
    # 0.89 and 0.885 are inside the bin but below the level: the bin rule counts them.
    assert paper["epoch"].tolist() == [4.0, 3.0] and old["epoch"].tolist() == [3.0, 2.0]
    with pytest.raises(ValueError, match="reach must be one of 'intersect', 'bin'"):
        convergence_table({"E1": e1}, "E1", reach="level")  # type: ignore[arg-type]


def test_convergence_table_takes_steps_per_experiment_or_from_series() -> None:
    curves = _three_experiments()
    per_experiment = {name: np.arange(len(c)) * 10 for name, c in curves.items()}
    table = convergence_table(curves, "E1", steps=per_experiment)
    np.testing.assert_array_equal(table["epoch"], [50.0, 10.0, nan])
    series = {name: pd.Series(c, index=np.arange(len(c)) * 10) for name, c in curves.items()}
    pd.testing.assert_frame_equal(convergence_table(series, "E1"), table)


def test_convergence_table_reaches_the_reference_bin_on_coarse_success_rates() -> None:
    # Means of 10 test episodes: multiples of 0.1. 0 … 0.9 in bins of 0.018: the plateau
    # at 0.8 fills [0.792, 0.81), centre 0.801, which the smoothed plateau (0.8) never touches.
    curve = [i / 10 for i in range(8)] + [0.8, 0.8, 0.9, 0.8, 0.7] * 6
    by_bin = convergence_table({"E1": curve}, "E1", reach="bin")
    assert by_bin["level"].item() == pytest.approx(0.801)
    assert by_bin["epoch"].item() == 8.0
    # The paper's intersection never happens here: the known weak spot of its rule.
    assert math.isnan(convergence_table({"E1": curve}, "E1")["epoch"].item())


def test_convergence_table_explains_a_missing_reference() -> None:
    with pytest.raises(
        ValueError, match="reference experiment 'E1' has no curve; curves given: E2"
    ):
        convergence_table({"E2": [0.0, 1.0]}, "E1")


def test_convergence_table_with_an_empty_reference_is_all_nan_ratios() -> None:
    table = convergence_table({"E1": [nan, nan], "E2": [0.0, 1.0]}, "E1")
    assert math.isnan(table["level"][0]) and table["level"][1] == pytest.approx(0.99)
    assert table[["epoch", "performance_ratio", "sample_efficiency_ratio"]].isna().all().all()
