"""``scripts/curricula_reach96.py``: the Reach diagnosis tables on hand-built frames with known values."""

from __future__ import annotations

import math
from types import ModuleType

import pandas as pd
import pytest

from tests.scripts import load_script


@pytest.fixture(scope="module")
def diag() -> ModuleType:
    return load_script("curricula_reach96")


def _store_frames() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Two seeds of one experiment: 3 updates each (seed 1's second update stopped by the KL
    rule after 2.5 epochs), evaluations at 100, 200, 300 phase timesteps."""
    runs = pd.DataFrame({"run_id": [1, 2], "experiment": ["x", "x"], "seed": [0, 1], "status": ["done", "running"]})
    rows = []
    for run_id, epochs, success in ((1, [5, 5, 5], [0.5, 0.9, 0.8]), (2, [5, 2.5, 5], [0.1, 0.3, 0.85])):
        for i in range(3):
            step = 100 * (i + 1)
            for key, value in (("epochs_run", epochs[i]), ("approx_kl", 0.01 * (i + 1)), ("clip_fraction", 0.1),
                               ("explained_variance", 0.2 * i), ("grad_norm", 1.0), ("grad_norm_max", 2.0),
                               ("log_std", -0.1 * i), ("value_loss", 4.0), ("policy_loss", -0.02),
                               ("entropy_loss", -7.0), ("success_rate", success[i]),
                               ("success_final_step", success[i] / 2), ("mean_reward", 1.0),
                               ("timesteps", step), ("train_cpu_s", 10.0 * (i + 1))):
                rows.append({"run_id": run_id, "step": step, "key": f"reach/{key}", "value": float(value), "wall_s": 0.0})
    return runs, pd.DataFrame(rows)


def test_update_summary_counts_epochs_and_the_kl_stops(diag: ModuleType) -> None:
    runs, metrics = _store_frames()
    updates = diag.per_update(runs, metrics)
    assert list(updates["update"]) == [1, 2, 3, 1, 2, 3]
    row = diag.update_summary(updates, {"reach": 5}).iloc[0]
    assert row["seeds"] == 2 and row["updates"] == 3
    assert row["epochs_run"] == pytest.approx((5.0 + (12.5 / 3)) / 2)  # seed medians of means
    assert row["stopped_early"] == pytest.approx((0 + 1 / 3) / 2)
    assert row["first_stop"] == 2.0  # seed 0 never stopped (nan), seed 1 at update 2: median of one
    assert row["log_std_last"] == pytest.approx(-0.2) and row["value_over_policy"] == pytest.approx(200.0)


def test_eval_summary_medians_and_never(diag: ModuleType) -> None:
    runs, metrics = _store_frames()
    row = diag.eval_summary(runs, metrics).iloc[0]
    assert row["final"] == pytest.approx(0.825) and row["best"] == pytest.approx(0.875)
    assert row["final_last_step"] == pytest.approx(0.4125)
    assert row["to_0.8"] == pytest.approx(250.0)  # seed 0 at 200, seed 1 at 300
    assert math.isnan(row["to_0.9"])  # seed 1 never reaches 0.9: half the seeds never did
    assert row["unfinished"] == 1 and row["finals"] == "0.80 0.85"


def test_failures_bin_by_azimuth_around_the_joint_stop_and_height(diag: ModuleType) -> None:
    frame = pd.DataFrame({
        "azimuth": [0.0, 0.1, math.pi - 0.05, -math.pi + 0.05, math.pi / 2],
        "height": [0.11, 0.24, 0.16, 0.16, 0.20],
        "success": [1.0, 1.0, 0.0, 0.0, 1.0], "success_final_step": [1.0, 0.0, 0.0, 0.0, 1.0],
        "closest_m": [0.01] * 5,
    })
    table = diag.bin_failures(frame).set_index("azimuth (deg)")
    assert table.loc["+0", "episodes"] == 2 and table.loc["+0", "success"] == 1.0
    assert table.loc["+0", "last step"] == 0.5
    assert table.loc["+180", "episodes"] == 2 and table.loc["+180", "success"] == 0.0  # both sides of ±π
    assert table.loc["+180", "h 0.15–0.20 m"] == "0.00 (2)"
    assert table.loc["+90", "h 0.20–0.25 m"] == "1.00 (1)"
    assert table["episodes"].sum() == 5
