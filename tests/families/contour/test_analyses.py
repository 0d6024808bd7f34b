"""The contour ``learning`` analysis (issue 10's gaps 4 and 5, what
``scripts/contour_learning_analysis.py`` printed) on hand-built per-action logs with values
worked out by hand, and through ``trl report tables --only learning`` on real tiny runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.families.base import ReportData, check_family
from tactile_rl.families.contour import FAMILY, analyses
from tactile_rl.report.build import find_analyses

CLUP_SELECTIONS = 22
"""CLUP seed 0 cycles the five arms in one state: each arm has N = 4 after 20 selections, and
D(21) = 21^0.086 · ln 21 ≈ 3.95 < 4, so selection 21 is its first that does not explore;
D(22) ≈ 4.03 ≥ 4 (the arms other than the first), so selection 22 explores again."""


def _log(run_id: int, label: list[int], state: list[int], action: list[int], reward: list[float]) -> pd.DataFrame:
    rows = [(run_id, step, key, float(value)) for key, values in
            (("label", label), ("state", state), ("action", action), ("reward", reward))
            for step, value in enumerate(values)]
    return pd.DataFrame(rows, columns=["run_id", "step", "key", "value"]).assign(wall_s=0.0)


def _data() -> ReportData:
    """Q seed 0: labels high, center, center, low; the classifier wrong once (the second
    center read as high); rewards 0, 1, 1, 0. Q seed 1: four centers, all read right, reward 1.
    CLUP seed 0: :data:`CLUP_SELECTIONS` in state high (label high), reward 1 on every
    other one. A classifier run, which logs none of these keys, is left alone."""
    n = CLUP_SELECTIONS
    arms = [analyses.ACTIONS_DEG[i % 5] for i in range(n)]
    metrics = pd.concat([
        _log(1, [0, 1, 1, 2], [0, 1, 0, 2], [135, 180, 180, 225], [0, 1, 1, 0]),
        _log(2, [1, 1, 1, 1], [1, 1, 1, 1], [180] * 4, [1, 1, 1, 1]),
        _log(3, [0] * n, [0] * n, arms, [float(i % 2) for i in range(n)]),
    ], ignore_index=True)
    runs = pd.DataFrame({"run_id": [1, 2, 3, 4], "experiment": ["Q", "Q", "CLUP", "classifier"],
                         "task": ["bag"] * 4, "seed": [0, 1, 0, 0], "budget": ["paper"] * 4,
                         "status": ["done"] * 4, "settings": [{}] * 4})
    return ReportData(runs, metrics, pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///hand.db")


def test_the_family_declares_the_analysis() -> None:
    check_family(FAMILY, "contour", resolve_lazy=True)
    assert list(find_analyses("table", "contour")) == ["learning"]
    assert find_analyses("figure", "contour") == {}
    assert analyses.ANALYSES["learning"].report_keys == ("state", "label", "action", "reward")


def test_contexts_and_accuracy_per_true_state() -> None:
    contexts, quarters, firsts = analyses.learning_tables(_data())
    assert contexts.provenance.startswith("experiments CLUP, Q · budget paper · seeds 0–1 · store sqlite:///hand.db")
    rows = contexts.frame.set_index(["learner", "true state"])
    assert rows.loc[("Q", "high"), "share of contexts"] == 0.125  # seeds: 0.25 and 0
    assert rows.loc[("Q", "center"), "share of contexts"] == 0.75  # 0.5 and 1
    assert rows.loc[("Q", "high"), "classifier accuracy there"] == 1.0  # seed 1 saw no high: seed 0's alone
    assert rows.loc[("Q", "center"), "classifier accuracy there"] == 0.75  # 0.5 and 1
    assert rows.loc[("Q", "all"), "classifier accuracy there"] == 0.875  # 0.75 and 1
    assert np.isnan(rows.loc[("CLUP", "low"), "classifier accuracy there"])  # no low context at all
    assert list(contexts.frame["learner"].unique()) == ["Q", "CLUP"]  # Q-decay never ran: no rows


def test_reward_per_quarter_and_clup_exploring() -> None:
    _, quarters, firsts = analyses.learning_tables(_data())
    rows = quarters.frame.set_index(["learner", "quarter"])
    assert [rows.loc[("Q", q), "reward per action"] for q in (1, 2, 3, 4)] == [0.5, 1.0, 1.0, 0.5]
    assert rows.loc[("Q", 1), "CLUP: share of selections exploring"] == ""
    # 22 selections in quarters of 6, 6, 5, 5: selection 21 (index 20) is the one that exploits
    shares = [rows.loc[("CLUP", q), "CLUP: share of selections exploring"] for q in (1, 2, 3, 4)]
    assert shares == [1.0, 1.0, 1.0, pytest.approx(0.8)]
    assert rows.loc[("CLUP", 1), "reward per action"] == 0.5
    assert firsts.title.endswith("median 21")
    assert firsts.frame.to_dict("records") == [{"seed": 0, "selections": 22, "first exploiting selection": 21}]


def test_trl_report_tables_only_learning_on_tiny_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'contour.db'}"
    assert main(["--db", db, "--runs-dir", str(tmp_path / "runs"), "run", "Q", "CLUP", "--budget", "tiny",
                 "--seeds", "1"]) == 0
    capsys.readouterr()
    assert main(["--db", db, "report", "tables", "--only", "learning", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert [t["title"].split(" (")[0] for t in tables] == [
        "What the learners saw", "Reward per action by quarter of learning", "CLUP's first exploiting selection per seed"]
    contexts = pd.DataFrame(tables[0]["records"])
    assert set(contexts["learner"]) == {"Q", "CLUP"}
    shares = contexts[contexts["true state"] != "all"].groupby("learner")["share of contexts"].sum()
    assert shares.to_dict() == {"CLUP": pytest.approx(1.0), "Q": pytest.approx(1.0)}  # one seed: the shares add up
    [first] = tables[2]["records"]
    assert first["seed"] == 0 and 1 <= first["first exploiting selection"] <= first["selections"] + 1
