"""Contour tables and figures from MemoryRecorder frames of tiny runs (2 learners × 2 seeds)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.families.base import Job, MemoryRecorder, ReportData
from tactile_rl.families.contour import FAMILY, figures, paper, report
from tactile_rl.families.contour.settings import ContourSettings
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tests.families.report_keys import assert_tables_read_only_declared_keys, declared_only

# The tiny budget exactly as the registry defines it (what `trl run contour --budget tiny` runs).
_REGISTRY = load_registry(PACKAGED_REGISTRY)
TINY: ContourSettings = _REGISTRY.resolve_settings(_REGISTRY.experiments["Q"], "bag", "tiny")
assert TINY.actions is not None
TINY_ACTIONS: int = TINY.actions
SOURCE = "sqlite:///test.db"


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> ReportData:
    """The runs with every metric they logged."""
    tmp = tmp_path_factory.mktemp("contour-report")
    runs, metrics = [], []
    run_id = 0
    for seed in (0, 1):
        needs: dict[str, Path | None] = {}
        for exp in ("classifier", "Q", "CLUP", "Q-decay"):  # the learners need the classifier
            run_id += 1
            settings = _REGISTRY.resolve_settings(_REGISTRY.experiments[exp], "bag", "tiny")
            job = Job(exp, "contour", "bag", seed, "tiny", settings, tmp / str(run_id), tmp / "cache",
                      needs=needs)
            job.run_dir.mkdir()
            recorder = MemoryRecorder()
            FAMILY.run(job, recorder)
            if exp == "classifier":
                needs = {"classifier": dict(recorder.artifacts)["checkpoint"]}
            frame = recorder.frame()
            frame.insert(0, "run_id", run_id)
            metrics.append(frame)
            runs.append({"run_id": run_id, "experiment": exp, "task": "bag", "seed": seed,
                         "budget": "tiny", "status": "done", "settings": dataclasses.asdict(settings)})
    return ReportData(
        runs=pd.DataFrame(runs),
        metrics=pd.concat(metrics, ignore_index=True),
        artifacts=pd.DataFrame(columns=["run_id", "kind", "path"]),
        source=SOURCE,
    )


@pytest.fixture(scope="module")
def data(logged: ReportData) -> ReportData:
    """What the store hands the report: only the keys it declares (``report.REPORT_KEYS``)."""
    return declared_only(logged, report.REPORT_KEYS)


def test_report_keys_are_what_the_tables_read(logged: ReportData) -> None:
    assert_tables_read_only_declared_keys(FAMILY, logged)


def per_seed(data: ReportData, exp: str, key: str) -> np.ndarray:
    m = data.metrics.merge(data.runs[["run_id", "experiment"]], on="run_id")
    return m[(m["experiment"] == exp) & (m["key"] == key)]["value"].to_numpy()


def test_every_table_carries_provenance_and_paper_values(data: ReportData) -> None:
    tables = FAMILY.tables(data)  # type: ignore[misc]
    assert len(tables) == 7
    with_decay = {"Table 1 — sum of rewards for each quarter of learning",
                  "Fig. 8 — cumulative reward (medians across seeds)"}
    for t in tables:
        exps = ("CLUP, Q, Q-decay" if t.title in with_decay
                else "CLUP, Q, classifier" if t.title.startswith("Classifier accuracy") else "CLUP, Q")
        assert t.provenance == f"experiments {exps} · budget tiny · seeds 0–1 · store " + SOURCE
        assert any(c.startswith("paper") for c in t.frame.columns), t.title
        assert len(t.frame) > 0


def test_table1_medians_and_paper_values(data: ReportData) -> None:
    frame = report.table_rewards_per_quarter(data).frame
    decay = frame[frame["learner"] == "Q-decay"]
    assert len(decay) == 5 and decay["paper"].isna().all() and (decay["basis"] == "").all()
    # the tiny budget is below the paper's settings: not tuned on, but not the paper's scale
    assert (frame[frame["learner"] != "Q-decay"]["basis"] == "reduced scale").all()
    for exp, learner in (("Q", "q"), ("CLUP", "clup")):
        rows = frame[frame["learner"] == exp]
        assert rows["paper"].tolist()[:4] == list(map(float, paper.TABLE1_REWARDS_PER_QUARTER[learner]))
        assert rows["paper"].tolist()[4] == sum(paper.TABLE1_REWARDS_PER_QUARTER[learner])
        for q in range(1, 5):
            values = per_seed(data, exp, f"quarter/{q}")
            row = rows[rows["quarter"] == str(q)].iloc[0]
            assert row["median"] == pytest.approx(np.median(values))
            assert row["q25"] == pytest.approx(np.quantile(values, 0.25))
            assert row["seeds"] == 2
        total = rows[rows["quarter"] == "total"].iloc[0]
        assert total["median"] == pytest.approx(np.median(per_seed(data, exp, "learning/cumulative_reward")))


def test_classifier_table(data: ReportData) -> None:
    frame = report.table_classifier(data).frame.set_index("measure")
    assert frame.loc["training accuracy", "paper"] == 0.89
    assert frame.loc["validation accuracy", "paper"] == 0.86
    assert frame.loc["during Q-learning (day 84)", "paper"] == 0.71
    assert frame.loc["during CLUP learning (day 84)", "paper"] == 0.74
    # one classifier per seed, its own run: two values
    assert frame.loc["validation accuracy", "seeds"] == 2
    val = per_seed(data, "classifier", "classifier/val_accuracy")
    assert len(val) == 2
    assert frame.loc["validation accuracy", "median"] == pytest.approx(np.median(val))
    during = per_seed(data, "CLUP", "classifier/learning_accuracy")
    assert frame.loc["during CLUP learning (day 84)", "median"] == pytest.approx(np.median(during))


def test_classifier_table_of_a_store_from_before_the_classifier_run(data: ReportData) -> None:
    """Old stores: no classifier runs, each learner run logged its seed's classifier metrics."""
    ids = data.runs[data.runs["experiment"] == "classifier"]["run_id"]
    firsts = data.runs[data.runs["experiment"] == "Q"][["run_id", "seed"]]
    moved = data.metrics[data.metrics["run_id"].isin(ids)].merge(
        data.runs[["run_id", "seed"]], on="run_id").drop(columns="run_id").merge(firsts, on="seed")
    old = ReportData(data.runs[~data.runs["run_id"].isin(ids)],
                     pd.concat([data.metrics[~data.metrics["run_id"].isin(ids)], moved.drop(columns="seed")]),
                     data.artifacts, data.source)
    ours, theirs = report.table_classifier(data), report.table_classifier(old)
    pd.testing.assert_frame_equal(ours.frame, theirs.frame)
    assert theirs.provenance.startswith("experiments CLUP, Q · ")


def test_a_budget_with_only_classifier_runs_has_no_tables(data: ReportData) -> None:
    runs = data.runs.assign(budget=np.where(data.runs["experiment"] == "classifier", "small", "tiny"))
    tables = report.tables(ReportData(runs, data.metrics, data.artifacts, data.source))
    assert {t.provenance.split(" · ")[1] for t in tables} == {"budget tiny"}


def test_policy_table(data: ReportData) -> None:
    frame = report.table_policy(data).frame
    high = frame[(frame["learner"] == "CLUP") & (frame["state"] == "high")].iloc[0]
    assert high["paper_deg"] == 155
    assert high["ours_deg"] in paper.ACTIONS_DEG
    assert 0.5 <= high["agreement"] <= 1.0
    low_q = frame[(frame["learner"] == "Q") & (frame["state"] == "low")].iloc[0]
    assert low_q["paper_deg"] == 225
    assert np.isnan(frame[frame["state"] == "center"]["paper_deg"]).all()


def test_expected_reward_table_counts_sum_to_actions(data: ReportData) -> None:
    frame = report.table_expected_reward(data).frame
    assert len(frame) == 2 * 3 * 5
    clup_low = frame[(frame["learner"] == "CLUP") & (frame["state"] == "low")].set_index("action_deg")
    assert clup_low.loc[225, "paper_arrivals"] == 130 and clup_low.loc[270, "paper_arrivals"] == 47


def test_trials_table(data: ReportData) -> None:
    frame = report.table_trials(data).frame
    test_bag = frame[frame["trial"] == "test_bag"].iloc[0]
    assert test_bag["paper"] == 10 and test_bag["trials"] == 2
    assert test_bag["CLUP_median"] == pytest.approx(np.median(per_seed(data, "CLUP", "trial/test_bag/closures")))
    baseline = frame[(frame["trial"] == "baseline_industrial_bag") & (frame["measure"] == "closures")].iloc[0]
    assert baseline["paper"] == 1 and baseline["trials"] == 9
    assert (frame[frame["paper"].notna()]["basis"] == "calibrated").all()
    assert (frame[frame["paper"].isna()]["basis"] == "").all()
    both = frame[frame["trial"] == "weighted_bag (both)"].iloc[0]
    for exp in ("CLUP", "Q"):
        even = per_seed(data, exp, "trial/weighted_bag_even/closures")
        end = per_seed(data, exp, "trial/weighted_bag_end/closures")
        assert both[f"{exp}_median"] == pytest.approx(np.median(even + end))
    assert both["trials"] == 2


def test_like_with_like_has_all_four_cells(data: ReportData) -> None:
    frame = report.table_like_with_like(data).frame.set_index("bag")
    for bag in ("industrial_bag", "test_bag"):
        for col, exp, key in (("CLUP_policy", "CLUP", f"trial/{bag}/closure_rate"),
                              ("Q_policy", "Q", f"trial/{bag}/closure_rate"),
                              ("baseline", "CLUP", f"trial/baseline_{bag}/closure_rate")):
            assert frame.loc[bag, col] == pytest.approx(np.median(per_seed(data, exp, key)))
    assert frame.loc["test_bag", "paper_policy"] == 1.0
    assert frame.loc["industrial_bag", "paper_baseline"] == pytest.approx(1 / 18)


def test_editing_a_paper_value_changes_the_tables(data: ReportData, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(paper.TRIALS, "test_bag", (7, 10))
    monkeypatch.setitem(paper.TRIALS, "baseline", (4, 18))
    monkeypatch.setitem(paper.ACTIONS_BEFORE_LOSS, "thin_wire", 5.5)
    monkeypatch.setitem(paper.TABLE1_REWARDS_PER_QUARTER, "q", (1, 2, 3, 4))
    frame = report.table_trials(data).frame
    row = frame[frame["trial"] == "test_bag"].iloc[0]
    assert row["paper"] == 7 and row["paper_text"].startswith("7 of 10")
    base = frame[(frame["trial"] == "baseline_industrial_bag") & (frame["measure"] == "closures")]
    assert base["paper"].iloc[0] == 4 and "4 of 18" in base["paper_text"].iloc[0]
    assert frame[frame["trial"] == "thin_wire"]["paper"].iloc[0] == 5.5
    like = report.table_like_with_like(data).frame.set_index("bag")
    assert like.loc["test_bag", "paper_policy"] == pytest.approx(0.7)
    table1 = report.table_rewards_per_quarter(data).frame
    q = table1[table1["learner"] == "Q"]["paper"].tolist()
    assert q == [1.0, 2.0, 3.0, 4.0, 10.0]


def test_every_paper_comparison_says_its_basis(data: ReportData) -> None:
    for t in FAMILY.tables(data):  # type: ignore[misc]
        paper_cols = [c for c in t.frame.columns if c.startswith("paper") and c != "paper_text"]
        assert "basis" in t.frame.columns, t.title
        assert "calibrated" in t.note and "emergent" in t.note
        for _, row in t.frame.iterrows():
            compared = any(pd.notna(row[c]) for c in paper_cols)
            assert (row["basis"] in ("calibrated", "emergent", "reduced scale")) == compared, (t.title, dict(row))
        # the tiny budget: every comparison not tuned on is at a reduced scale
        assert "emergent" not in set(t.frame["basis"]), t.title


def test_calibration_seeds_are_not_reported_seeds(data: ReportData) -> None:
    from tactile_rl.cli import _seeds
    from tactile_rl.families.contour.calibration import CALIBRATION_SEEDS

    # the docs report `trl run contour --seeds 5` (the quickstart): seeds 0–4
    assert _seeds(5, None) == [0, 1, 2, 3, 4]
    assert set(CALIBRATION_SEEDS).isdisjoint(_seeds(5, None))
    # no `--seeds N` up to 1000 reaches them
    assert set(CALIBRATION_SEEDS).isdisjoint(_seeds(1000, None))
    assert "WARNING" not in report.table_rewards_per_quarter(data).note
    # a report over a calibration seed says so
    runs = data.runs.copy()
    runs.loc[runs["seed"] == 1, "seed"] = CALIBRATION_SEEDS[0]
    flagged = report.table_rewards_per_quarter(ReportData(runs, data.metrics, data.artifacts, data.source))
    assert f"seed(s) {CALIBRATION_SEEDS[0]} are calibration seeds" in flagged.note


def test_cumulative_curves_and_crossover(data: ReportData) -> None:
    curves = report.cumulative_curves(data)
    assert set(curves) == {"Q", "CLUP", "Q-decay"}
    q = curves["Q"]
    assert q["action"].tolist() == list(range(1, TINY_ACTIONS + 1))
    assert (q["n"] == 2).all()
    final = per_seed(data, "Q", "learning/cumulative_reward")
    assert q["median"].iloc[-1] == pytest.approx(np.median(final))
    # crossover on hand-made curves: CLUP behind until action 3, ahead from 4 on
    a = np.arange(1, 7)
    hand = {
        "Q": pd.DataFrame({"action": a, "median": [1, 2, 3, 3, 3, 3.0]}),
        "CLUP": pd.DataFrame({"action": a, "median": [0, 1, 2, 3, 4, 5.0]}),
    }
    assert report.crossover(hand) == 4
    hand["Q-decay"] = hand["Q"].assign(median=[0, 0, 0, 0, 0, 6.0])
    assert np.isnan(report.crossover(hand, "Q-decay"))  # CLUP falls behind at the end
    hand["CLUP"]["median"] = 0.0
    assert np.isnan(report.crossover(hand))


def test_exploration_rounds_are_where_d_steps_up() -> None:
    from tactile_rl.families.contour.learners import control_function

    rounds = figures.exploration_rounds(758)
    d = [math.floor(float(control_function(float(t)))) for t in range(1, 759)]
    assert rounds.tolist() == [t for t in range(2, 759) if d[t - 1] > d[t - 2]]
    assert math.floor(float(control_function(float(rounds[-1])))) == 11


def test_figures_are_written_with_provenance(data: ReportData, tmp_path: Path) -> None:
    import matplotlib

    matplotlib.rcParams["svg.fonttype"] = "none"  # keep text as text to read it back
    paths = FAMILY.figures(data, tmp_path, "svg")  # type: ignore[misc]
    names = sorted(p.name for p in paths)
    assert names == [
        "contour_fig2_control_function_tiny.svg",
        "contour_fig6_tactile_signals_tiny.svg",
        "contour_fig7_expected_reward_tiny.svg",
        "contour_fig8_cumulative_reward_tiny.svg",
    ]
    for p in paths:
        text = p.read_text()
        assert "seeds 0–1" in text and SOURCE in text, p.name
    fig8 = next(p for p in paths if "fig8" in p.name).read_text()
    assert "Q-decay ours" in fig8 and "steps to" in fig8  # Q-decay's curve and the inset


def test_budgets_are_reported_apart(data: ReportData) -> None:
    runs = data.runs.copy()
    runs.loc[runs["seed"] == 1, "budget"] = "small"
    split = ReportData(runs, data.metrics, data.artifacts, data.source)
    tables = report.tables(split)
    assert len(tables) == 14
    assert {t.provenance.split(" · ")[1] for t in tables} == {"budget tiny", "budget small"}


def test_at_the_paper_budget_comparisons_are_emergent_or_calibrated(data: ReportData) -> None:
    runs = data.runs.assign(budget="paper")
    tables = report.tables(ReportData(runs, data.metrics, data.artifacts, data.source))
    bases = {b for t in tables for b in t.frame["basis"]}
    assert bases == {"emergent", "calibrated", ""}


def test_a_learner_that_never_ran_gets_no_row_of_nan(data: ReportData) -> None:
    """Without Q-decay runs its rows are left out, the note says so; without Q runs the paper's
    Q rows stay, ``not yet measured``, printed ``not run``, and Q's columns go."""
    from tactile_rl.report.render import to_markdown

    no_decay = data.runs[data.runs["experiment"] != "Q-decay"]
    tables = report.tables(ReportData(no_decay, data.metrics, data.artifacts, data.source))
    table1 = tables[0]
    assert "Q-decay" not in set(table1.frame["learner"])
    assert "Not run: Q-decay (not shown)." in table1.note
    fig8 = next(t for t in tables if t.title.startswith("Fig. 8"))
    assert not fig8.frame["measure"].str.contains("Q-decay").any()
    assert "nan" not in to_markdown([table1, fig8]).split("_experiments")[0]

    no_q = data.runs[data.runs["experiment"] != "Q"]
    tables = report.tables(ReportData(no_q, data.metrics, data.artifacts, data.source))
    table1 = tables[0]
    q_rows = table1.frame[table1.frame["learner"] == "Q"]
    assert len(q_rows) == 5 and (q_rows["basis"] == "not yet measured").all() and q_rows["paper"].notna().all()
    text = to_markdown([table1])
    assert "|      61 | not yet measured |  not run | not run | not run |       0 |" in text
    assert "Not run: Q (the paper's values beside 'not run')." in table1.note
    trials = next(t for t in tables if t.title.startswith("Task performance"))
    assert "CLUP_median" in trials.frame and "Q_median" not in trials.frame
    assert trials.frame["trials"].notna().any()
    like = next(t for t in tables if t.title.startswith("Like with like"))
    assert "Q_policy" not in like.frame and like.frame["baseline"].notna().all()
    policy = next(t for t in tables if t.title.startswith("Learned policy"))
    assert set(policy.frame[policy.frame["learner"] == "Q"]["state"]) == {"high", "low"}  # the stated ones


def test_every_table_says_what_it_shows(data: ReportData) -> None:
    from tactile_rl.report.compare import shows_of

    for t in report.tables(data):
        assert shows_of(t), t.title
    table1 = report.table_rewards_per_quarter(data)
    q = table1.frame[(table1.frame["learner"] == "Q") & (table1.frame["quarter"] == "total")]["median"].iloc[0]
    assert f"Q {q:g} (paper 180)" in shows_of(table1) and "CLUP" in shows_of(table1)
