"""Tactile tables and figures: from MemoryRecorder frames of tiny runs (E1, E2 × 2 seeds and
one E11 on Egg), and from hand-made curves whose levels and epochs are known."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.analysis.convergence import convergence_table
from tactile_rl.analysis.curves import median_iqr
from tactile_rl.families.base import Job, MemoryRecorder, ReportData
from tactile_rl.families.tactile import FAMILY, figures, paper, report, sensors
from tactile_rl.families.tactile.settings import ConditionId, TactileSettings
from tactile_rl.report.compare import shows_of
from tests.families.report_keys import assert_tables_read_only_declared_keys, declared_only

FAST = TactileSettings(epochs=4, workers=1, rollouts_per_worker=1, cycles=2, batches_per_cycle=2,
                       test_rollouts=1, batch_size=32, buffer_size=5_000, hidden=16,
                       max_episode_steps=20, probe_episodes=2)
SOURCE = "sqlite:///test.db"
NO_ARTIFACTS = pd.DataFrame(columns=["run_id", "kind", "path"])


def _run_row(run_id: int, exp: str, task: str, seed: int, settings: object) -> dict[str, object]:
    return {"run_id": run_id, "experiment": exp, "task": task, "seed": seed, "budget": "tiny",
            "status": "done", "settings": dataclasses.asdict(settings)}  # type: ignore[call-overload]


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> ReportData:
    """The runs with every metric they logged."""
    tmp = tmp_path_factory.mktemp("tactile-report")
    runs, metrics = [], []
    plan: list[tuple[ConditionId, int]] = [("E1", 0), ("E1", 1), ("E2", 0), ("E2", 1), ("E11", 0)]
    # The E4 agent E11 needs (trained here; its run is not part of the report's data).
    e4 = MemoryRecorder()
    FAMILY.run(Job("E4", "tactile", "Egg", 0, "tiny", dataclasses.replace(FAST, condition="E4"),
                   tmp / "e4", tmp / "_cache"), e4)
    needs = {"E4": e4.artifacts[-1][1]}
    for run_id, (exp, seed) in enumerate(plan, start=1):
        settings = dataclasses.replace(FAST, condition=exp)
        job = Job(exp, "tactile", "Egg", seed, "tiny", settings, tmp / str(run_id), tmp / "_cache",
                  needs=needs if exp == "E11" else {})
        recorder = MemoryRecorder()
        FAMILY.run(job, recorder)
        frame = recorder.frame()
        frame.insert(0, "run_id", run_id)
        metrics.append(frame)
        runs.append(_run_row(run_id, exp, "Egg", seed, settings))
    return ReportData(pd.DataFrame(runs), pd.concat(metrics, ignore_index=True), NO_ARTIFACTS, SOURCE)


@pytest.fixture(scope="module")
def data(logged: ReportData) -> ReportData:
    """What the store hands the report: only the keys it declares (``report.REPORT_KEYS``)."""
    return declared_only(logged, report.REPORT_KEYS)


def test_report_keys_are_what_the_tables_read(logged: ReportData, data: ReportData) -> None:
    assert_tables_read_only_declared_keys(FAMILY, logged)
    assert set(data.metrics["key"]) >= {"test/success_rate", "test/mean_q", "e11/probe_episodes"}
    assert not any(k.startswith("train/") for k in data.metrics["key"])


def test_tables_of_tiny_runs_carry_ours_the_papers_and_provenance(data: ReportData) -> None:
    tables = {t.title.split(" — ")[0]: t for t in report.tables(data)}
    assert list(tables) == ["Table 4", "Table 5", "Table 8"]  # no E8–E10: no Tables 6/7
    for title in ("Table 4", "Table 5"):
        assert tables[title].provenance == f"experiments E1, E2 · budget tiny · seeds 0–1 · store {SOURCE}"
    assert tables["Table 8"].provenance == f"experiments E11 · budget tiny · seeds 0 · store {SOURCE}"

    levels = tables["Table 4"].frame.set_index(["task", "experiment"])
    assert levels.loc[("Egg", "E1"), "paper_level"] == 0.82
    assert levels.loc[("Egg", "E2"), "paper_level"] == 0.83
    assert levels.loc[("Egg", "E2"), "paper_performance_ratio"] == 1.01
    assert levels.loc[("Mean (1 of 4 tasks)", "E2"), "paper_performance_ratio"] == 1.16
    assert levels.loc[("Egg", "E1"), "seeds"] == 2 and levels.loc[("Egg", "E1"), "epochs"] == 4
    assert set(levels["basis"]) == {"reduced scale"}  # 4 of the paper's 1,000 epochs, at the tiny budget
    # rows only of what ran; the note names the rest
    assert set(levels.index.get_level_values("experiment")) == {"E1", "E2"}
    assert "Not run: E3, E4, E5, E6, E7 (no rows)." in tables["Table 4"].note
    assert "Tasks not run: BlockRotateXYZ, PenRotate, Block (no rows)." in tables["Table 4"].note
    assert shows_of(tables["Table 4"]).startswith("performance ratio against E1, mean over the tasks present: E2 ")
    assert "(paper 1.16)" in shows_of(tables["Table 4"])
    assert shows_of(tables["Table 8"]).startswith("most often active: ")

    # ours: the analysis functions on the median across the two seeds
    joined = data.metrics.merge(data.runs[["run_id", "experiment", "seed"]], on="run_id")
    curves = {}
    for exp in ("E1", "E2"):
        rows = joined[(joined["key"] == "test/success_rate") & (joined["experiment"] == exp)]
        median = median_iqr(rows, x="step", y="value", group="seed")
        curves[exp] = pd.Series(median["median"].to_numpy(), index=median["step"].to_numpy() + 1)
    expected = convergence_table(curves, "E1").set_index("experiment")
    for exp in ("E1", "E2"):
        assert levels.loc[("Egg", exp), "level"] == pytest.approx(expected.loc[exp, "level"], nan_ok=True)
        ratio = levels.loc[("Egg", exp), "performance_ratio"]
        assert ratio == pytest.approx(expected.loc[exp, "performance_ratio"], nan_ok=True)

    epochs = tables["Table 5"].frame.set_index(["task", "experiment"])
    assert epochs.loc[("Egg", "E1"), "paper_epoch"] == 355
    assert epochs.loc[("Egg", "E2"), "paper_sample_efficiency_ratio"] == 3.09
    for exp in ("E1", "E2"):
        assert epochs.loc[("Egg", exp), "epoch"] == pytest.approx(expected.loc[exp, "epoch"], nan_ok=True)
    # Tiny runs do not learn: no level of 0 and ratio of 1, but nan and a note naming them.
    for exp in ("E1", "E2"):
        if not expected.loc[exp, "learned"]:
            assert np.isnan(levels.loc[("Egg", exp), "level"])
            assert np.isnan(epochs.loc[("Egg", exp), "sample_efficiency_ratio"])
            assert f"{exp}/Egg" in tables["Table 5"].note and "No learning" in tables["Table 5"].note


def test_table_8_pools_the_probe_and_applies_the_nan_rule(data: ReportData) -> None:
    table = next(t for t in report.tables(data) if t.title.startswith("Table 8"))
    frame = table.frame.set_index("sensor")
    assert list(frame.index) == list(sensors.sensor_map().paper_names)
    assert list(frame.columns) == [
        "activations_all", "paper_activations_all", "activations_Egg", "paper_activations_Egg",
        "q_difference_all", "paper_q_difference_all", "q_difference_Egg", "paper_q_difference_Egg", "basis"]
    # tiny: 2 probe episodes of one task, not the paper's 100 of four; no basis for an illegible row
    assert set(frame["basis"]) == {"reduced scale", ""}
    assert (frame["basis"] == "").sum() == frame[[c for c in frame if c.startswith("paper_")]].isna().all(axis=1).sum()
    # the paper's values beside ours (Table 8; nan for the rows our copy does not print legibly)
    assert frame.loc["TH DP Tip", ["paper_activations_all", "paper_activations_Egg"]].tolist() == [2787, 575]
    assert frame.loc["TH DP Tip", "paper_q_difference_Egg"] == 0.08
    assert np.isnan(frame.loc["IF PP Tip", "paper_activations_Egg"])
    assert frame["paper_activations_Egg"].notna().sum() == 76
    probe = data.metrics[data.metrics["key"].str.startswith("e11/activations/")]
    assert frame["activations_Egg"].sum() == probe["value"].sum() > 0
    # mean |ΔQ| pools the seeds as summed |ΔQ| over summed activations (the one count key)
    def summed(prefix: str) -> pd.Series:
        rows = data.metrics[data.metrics["key"].str.startswith(prefix)]
        return rows.groupby(rows["key"].str.slice(len(prefix)))["value"].sum()

    pooled = (summed("e11/q_total_abs_dq/") / summed("e11/activations/")).reindex(frame.index)
    shown = frame["q_difference_Egg"].notna()
    assert shown.any()
    np.testing.assert_allclose(frame.loc[shown, "q_difference_Egg"], pooled[shown])
    assert not data.metrics["key"].str.startswith("e11/q_active_steps/").any()
    # nan rule at 2 episodes of one task: fewer than 25 · 2/100 = 0.5 activations → nan
    never = frame["activations_Egg"] == 0
    assert frame.loc[never, "q_difference_Egg"].isna().all()
    assert "2 probe episodes per task" in table.note


def test_figures_are_written_with_provenance(data: ReportData, tmp_path: Path) -> None:
    paths = figures.figures(data, tmp_path, "svg")
    assert [p.name for p in paths] == ["tactile_fig4_success_rate_tiny.svg", "tactile_fig5_mean_q_tiny.svg"]
    for path in paths:
        text = path.read_text()
        assert "budget tiny" in text and SOURCE in text


# --- hand-made curves: exact levels, epochs and ratios ------------------------------------


def _curve_data(curves: dict[tuple[str, ConditionId], list[list[float]]]) -> ReportData:
    """(task, experiment) → per seed a success curve; as the store would hand them over."""
    runs, metrics = [], []
    run_id = 0
    for (task, exp), seeds in curves.items():
        for seed, curve in enumerate(seeds):
            run_id += 1
            runs.append(_run_row(run_id, exp, task, seed, dataclasses.replace(FAST, condition=exp)))
            metrics += [{"run_id": run_id, "step": step, "key": "test/success_rate", "value": v,
                         "wall_s": 0.0} for step, v in enumerate(curve)]
    return ReportData(pd.DataFrame(runs), pd.DataFrame(metrics), NO_ARTIFACTS, SOURCE)


def test_levels_epochs_and_ratios_of_known_curves() -> None:
    e1 = [0.0, 0.0, 0.0, 0.0, 0.5] + [0.5] * 15  # level 0.495, smoothed reaches [0.49, 0.5] at epoch 5
    e8 = [0.0, 0.0, 0.0, 0.5] + [0.5] * 16  # same level, reaches it at epoch 4
    data = _curve_data({("Block", "E1"): [e1, e1, e1], ("Block", "E8"): [e8, e8, e8],
                        ("PenRotate", "E8"): [e8]})
    tables = {t.title.split(" — ")[0]: t.frame for t in report.tables(data)}
    assert list(tables) == ["Table 4", "Table 5", "Table 6", "Table 7"]
    level = tables["Table 6"].set_index(["task", "experiment"])
    assert level.loc[("Block", "E1"), "level"] == pytest.approx(0.495)
    assert level.loc[("Block", "E8"), "performance_ratio"] == pytest.approx(1.0)
    assert level.loc[("Block", "E8"), "paper_level"] == 0.34
    # no E1 for PenRotate: a level, but no ratio
    assert level.loc[("PenRotate", "E8"), "level"] == pytest.approx(0.495)
    assert math.isnan(level.loc[("PenRotate", "E8"), "performance_ratio"])
    epoch = tables["Table 7"].set_index(["task", "experiment"])
    assert epoch.loc[("Block", "E1"), "epoch"] == 5.0
    assert epoch.loc[("Block", "E8"), "epoch"] == 4.0
    assert epoch.loc[("Block", "E8"), "sample_efficiency_ratio"] == 1.25
    assert epoch.loc[("Block", "E8"), "paper_epoch"] == 411
    # the mean over tasks stays nan when a task's ratio is nan (the paper's Mean rows)
    assert math.isnan(epoch.loc[("Mean (2 of 4 tasks)", "E8"), "sample_efficiency_ratio"])
    assert epoch.loc[("Mean (2 of 4 tasks)", "E8"), "paper_sample_efficiency_ratio"] == 0.97
    # Table 4/5 here hold E1 alone (the paper's E1 column of both tables)
    assert tables["Table 4"]["experiment"].tolist() == ["E1", "E1"]


def test_the_smoothing_window_is_a_report_choice(tmp_path: Path) -> None:
    from tactile_rl.analysis.curves import SMOOTHING_ALIGNS
    from tactile_rl.specs import SpecError

    e1 = [0.0, 0.0, 0.0, 0.0, 0.5] + [0.5] * 15
    e8 = [0.0, 0.0, 0.0, 0.5] + [0.5] * 16
    data = _curve_data({("Block", "E1"): [e1, e1, e1], ("Block", "E8"): [e8, e8, e8]})

    def table7(chosen: ReportData) -> tuple[pd.DataFrame, str]:
        table = next(t for t in report.tables(chosen) if t.title.startswith("Table 7"))
        return table.frame.set_index(["task", "experiment"]), table.note

    assert report.SMOOTHING.choices == SMOOTHING_ALIGNS and report.SMOOTHING.default == "centred"
    assert report.smoothing_align(data) == "centred"
    frame, note = table7(data)
    assert frame.loc[("Block", "E1"), "epoch"] == 5.0 and frame.loc[("Block", "E8"), "epoch"] == 4.0
    assert "centred window: the epoch ± 2" in note
    trailing = dataclasses.replace(data, options={"smoothing": "trailing"})
    frame, note = table7(trailing)
    # the same curves, two epochs later each; the ratio 5 / 4 becomes 7 / 6
    assert frame.loc[("Block", "E1"), "epoch"] == 7.0 and frame.loc[("Block", "E8"), "epoch"] == 6.0
    assert frame.loc[("Block", "E8"), "sample_efficiency_ratio"] == pytest.approx(7 / 6)
    assert "trailing window: the epoch and the 4 before" in note
    # each budget's part keeps the choice; levels do not depend on it
    assert all(part.options == {"smoothing": "trailing"} for _, part in trailing.by_budget())
    levels = next(t for t in report.tables(trailing) if t.title.startswith("Table 6")).frame
    assert levels.set_index(["task", "experiment"]).loc[("Block", "E1"), "level"] == pytest.approx(0.495)
    assert "tactile_fig6_success_rate_tiny.svg" in [p.name for p in figures.figures(trailing, tmp_path, "svg")]
    leading = dataclasses.replace(data, options={"smoothing": "leading"})
    with pytest.raises(SpecError, match="smoothing='leading': choose one of centred, trailing"):
        report.tables(leading)
    with pytest.raises(SpecError, match="one of centred, trailing"):
        figures.figures(leading, tmp_path, "svg")


def test_curves_are_cut_to_the_papers_epochs() -> None:
    long = [0.1] * 305
    data = _curve_data({("BlockRotateXYZ", "E1"): [long]})
    curve = report.learning_curves(data)[("BlockRotateXYZ", "E1")]
    assert curve["epoch"].iloc[0] == 1 and curve["epoch"].iloc[-1] == paper.EPOCHS["BlockRotateXYZ"] == 300


def test_paper_table_8_rows_add_up_and_follow_the_nan_rule() -> None:
    from tactile_rl.families.tactile.activations import nan_mask

    assert set(paper.TABLE8) <= set(sensors.sensor_map().paper_names)
    rows = list(paper.TABLE8.values())
    for counts, _ in rows:
        assert counts[0] == sum(counts[1:])
    counts = pd.DataFrame([c for c, _ in rows], columns=list(paper.TABLE8_COLUMNS), index=list(paper.TABLE8))
    dq = pd.DataFrame([d for _, d in rows], columns=list(paper.TABLE8_COLUMNS), index=list(paper.TABLE8))
    # the paper prints nan exactly where its rule says so, in every quoted cell
    pd.testing.assert_frame_equal(dq.isna(), nan_mask(counts, paper.E11_EPISODES_PER_TASK))


def test_paper_values_cover_every_experiment_and_task() -> None:
    for table in (paper.LEVELS, paper.PERFORMANCE_RATIOS, paper.CONVERGENCE_EPOCHS,
                  paper.SAMPLE_EFFICIENCY_RATIOS):
        assert set(table) == set(paper.TASKS)
        for row in table.values():
            assert set(row) == set(paper.LEGEND)
    # the ratios the paper prints follow from its levels and epochs (to print rounding)
    for task in paper.TASKS:
        for exp in paper.LEGEND:
            level = paper.LEVELS[task][exp] / paper.LEVELS[task]["E1"]
            assert level == pytest.approx(paper.PERFORMANCE_RATIOS[task][exp], abs=0.03)
            ratio = paper.CONVERGENCE_EPOCHS[task]["E1"] / paper.CONVERGENCE_EPOCHS[task][exp]
            assert np.isnan(ratio) == np.isnan(paper.SAMPLE_EFFICIENCY_RATIOS[task][exp])
            if not np.isnan(ratio):
                assert ratio == pytest.approx(paper.SAMPLE_EFFICIENCY_RATIOS[task][exp], abs=0.02)
