"""``analysis.bands``: per-step rows, running sums that stop at the first untimed step, the
median and min–max over the seeds at each step, and how many seeds each step has, in words."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from tactile_rl.analysis.bands import (
    count_spans,
    first_reaching,
    median_band,
    running_sum,
    seed_counts,
    seed_spans,
    wide_steps,
)


def test_wide_steps_pivots_the_keys_asked_for_and_fills_the_missing_ones() -> None:
    metrics = pd.DataFrame({"run_id": [1, 1, 1, 2], "step": [0, 0, 1, 0], "key": ["a", "b", "a", "a"],
                            "value": [1.0, 2.0, 3.0, 4.0], "wall_s": 0.0})
    wide = wide_steps(metrics, ["a", "c"])
    assert list(wide.columns) == ["run_id", "step", "a", "c"]
    assert wide["a"].tolist() == [1.0, 3.0, 4.0] and wide["c"].isna().all()
    assert list(wide_steps(metrics.iloc[0:0], ["a"]).columns) == ["run_id", "step", "a"]


def test_a_running_sum_is_unknown_from_the_first_untimed_step() -> None:
    frame = pd.DataFrame({"run_id": [1, 1, 1, 2, 2], "s": [1.0, None, 2.0, 5.0, 5.0]})
    sums = running_sum(frame, "s").tolist()
    assert sums[:1] == [1.0] and all(math.isnan(v) for v in sums[1:3]) and sums[3:] == [5.0, 10.0]


def test_the_band_counts_the_seeds_at_each_step() -> None:
    frame = pd.DataFrame({"seed": [0, 0, 1, 1, 2], "epoch": [1, 2, 1, 2, 1], "value": [0.1, 0.5, 0.3, 0.7, 0.2],
                          "cost": [3600.0, 7200.0, 3600.0, 7200.0, 3600.0]})
    band = median_band(frame, cost="cost", cost_scale=1 / 3600)
    assert band.to_dict("list") == {"epoch": [1, 2], "seeds": [3, 2], "median": pytest.approx([0.2, 0.6]),
                                    "low": [0.1, 0.5], "high": [0.3, 0.7], "cost": [1.0, 2.0]}
    assert first_reaching(band, 0.5) == (2.0, 2.0)
    assert all(math.isnan(v) for v in first_reaching(band, 0.9))
    assert seed_spans(band) == "3 seeds at epoch 1, 2 at epoch 2"


def test_spans_of_seed_counts_in_words() -> None:
    assert count_spans([1, 2, 3, 4, 6], [3, 3, 2, 2, 2]) == [(3, 1, 2), (2, 3, 4), (2, 6, 6)]
    band = pd.DataFrame({"epoch": range(1, 14), "seeds": [3] * 10 + [2, 2, 1]})
    assert seed_spans(band) == "3 seeds at epochs 1–10, 2 at epochs 11–12, 1 at epoch 13"
    assert seed_counts(band) == "3 at epochs 1–10, 2 at 11–12, 1 at 13"
    assert seed_spans(band.iloc[0:0]) == "no seeds"
    assert seed_spans(pd.DataFrame({"epoch": [1], "seeds": [1]})) == "1 seed at epoch 1"
