"""Curricula tables and figures on hand-built store frames with known values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.families.base import ReportData
from tactile_rl.families.curricula import paper, report


def _data(budget: str = "small") -> ReportData:
    """all and developed (2 seeds) and scratch (1 seed) with made-up evaluations.

    Reach: 3 evaluations at 100, 200, 300 phase timesteps; developed's success 0.5, 0.9,
    1.0 after 10, 20, 30 s, all's 0.2, 0.5, 0.9 after 50, 100, 150 s (seed 1: 0.15 lower);
    training CPU time: developed's equals its wall-clock, all's is 0.8 of it. Scratch logs
    no CPU time (as stores from before it was logged)."""
    runs: list[dict[str, object]] = []
    rows: list[dict[str, object]] = []
    run_id = 0
    success = {"all": [0.2, 0.5, 0.9], "developed": [0.5, 0.9, 1.0]}
    seconds = {"all": [50.0, 100.0, 150.0], "developed": [10.0, 20.0, 30.0]}
    cpu = {"all": [40.0, 80.0, 120.0], "developed": [10.0, 20.0, 30.0]}
    for exp in ("all", "developed"):
        for seed in (0, 1):
            run_id += 1
            runs.append({"run_id": run_id, "experiment": exp, "task": "chain", "seed": seed,
                         "budget": budget, "status": "done", "settings": {}})
            for i in range(3):
                step = 100 * (i + 1)
                for key, value in (("reach/success_rate", success[exp][i] - 0.15 * seed),
                                   ("reach/mean_reward", -50.0 + 10 * i), ("reach/timesteps", step),
                                   ("reach/train_s", seconds[exp][i]),
                                   ("reach/train_cpu_s", cpu[exp][i]), ("chain/timesteps", step),
                                   ("chain/train_s", seconds[exp][i])):
                    rows.append({"run_id": run_id, "step": step, "key": key, "value": value, "wall_s": 0.0})
    run_id += 1
    runs.append({"run_id": run_id, "experiment": "scratch", "task": "pick_place", "seed": 0,
                 "budget": budget, "status": "done", "settings": {}})
    for i in range(2):
        step = 300 * (i + 1)
        for key, value in (("pick_place/success_rate", 0.0), ("pick_place/mean_reward", -300.0 + i),
                           ("pick_place/timesteps", step), ("pick_place/train_s", 5.0 * (i + 1)),
                           ("chain/timesteps", step), ("chain/train_s", 5.0 * (i + 1))):
            rows.append({"run_id": run_id, "step": step, "key": key, "value": value, "wall_s": 0.0})
    return ReportData(pd.DataFrame(runs), pd.DataFrame(rows),
                      pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///t.db")


def test_phase_rows_give_final_success_and_time_to_level() -> None:
    rows = report.phase_rows(_data()).set_index(["experiment", "phase"])
    dev, al = rows.loc[("developed", "reach")], rows.loc[("all", "reach")]
    assert dev["seeds"] == 2 and dev["success"] == pytest.approx(0.925)  # seeds 1.0 and 0.85
    assert al["success"] == pytest.approx(0.825) and al["q25"] == pytest.approx(0.7875)
    assert dev["timesteps_to_0.8"] == pytest.approx(250.0)  # seed 0 at 200, seed 1 at 300
    assert dev["s_to_0.8"] == pytest.approx(25.0)
    assert dev["cpu_s_to_0.8"] == pytest.approx(25.0) and al["train_cpu_s"] == pytest.approx(120.0)
    assert np.isnan(al["timesteps_to_0.8"])  # seed 1 never reaches 0.8: the median is 'never'
    assert dev["paper"] == paper.FINAL_SUCCESS_STATEMENTS["reach"]
    assert rows.loc[("scratch", "pick_place")]["success"] == 0.0
    assert np.isnan(rows.loc[("scratch", "pick_place")]["train_cpu_s"])  # not logged: nan, no error


def test_ratio_table_is_developed_over_all_beside_the_paper() -> None:
    ratios = report.ratio_rows(report.phase_rows(_data())).set_index("phase")
    assert ratios.loc["reach", "ratio_phase"] == pytest.approx(30.0 / 150.0)
    assert ratios.loc["reach", "cpu_ratio_phase"] == pytest.approx(30.0 / 120.0)
    assert ratios.loc["reach", "paper_ratio"] == "≈ 1/5"


def test_tables_and_figures_name_experiments_budget_seeds_and_store(tmp_path: Path) -> None:
    data = _data()
    tables = report.tables(data)
    assert [t.title for t in tables] == [
        "Curricula — final success per curriculum and phase (small)",
        "Curricula — wall-clock ratio developed / all per phase (small)"]
    assert tables[0].provenance == "experiments all, developed, scratch · budget small · seeds 0–1 · store sqlite:///t.db"
    written = report.figures(data, tmp_path, "svg")
    names = sorted(p.name for p in written)
    # no grasp or pick-and-place evaluations of the chain: Figures 2–5 are left out
    assert names == ["curricula_fig1_phase1_small.svg", "curricula_fig6_scratch_small.svg"]
    assert all("budget small" in p.read_text() for p in written)


def test_curve_takes_median_and_iqr_per_evaluation_and_median_seconds() -> None:
    evals = report.evaluations(_data(), "reach")
    c = report.curve(evals, "developed", "success_rate", "train_s")
    assert c["x"].tolist() == [10.0, 20.0, 30.0]
    assert c["median"].tolist() == pytest.approx([0.425, 0.825, 0.925])
    assert c["n"].tolist() == [2, 2, 2]
