"""The tactile ``learning_curve`` analysis (E1-curve and E2-curve on BlockRotateXYZ, what
``scripts/tactile_learning_curve.py`` drew) from a store built in the test through the store's
own API: per-epoch rows with known values, the runs' CPU summed along each run, an older
configuration of E1-curve left out rather than pooled, and ``trl report … --only
learning_curve`` drawing it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.families.tactile import analyses, paper
from tactile_rl.report.build import report_data
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tactile_rl.store import RunStatus, Store

SUCCESS = {"E1-curve": [0.0, 0.01, 0.04], "E2-curve": [0.005, 0.02]}
"""Test success per epoch; E1-curve ran 3 epochs and is done, E2-curve 2 and still running."""
CPU_S = 600.0
"""Each epoch's CPU seconds (10 min)."""


def _store(url: str) -> None:
    """Seed 0 of E1-curve and E2-curve at paper, and before them an E1-curve of other settings
    (buffer 10⁵) whose success is 1.0 throughout, which the report must not pool."""
    keys = load_registry(PACKAGED_REGISTRY).expand(["E1-curve", "E2-curve"], [0], "paper", ["BlockRotateXYZ"])
    old = dataclasses.replace(keys[0], settings={**keys[0].settings, "buffer_size": 100_000})
    store = Store.open(url)
    try:
        store.enqueue([old])
        store.enqueue(keys)
        for _ in range(3):
            run = store.claim_next("test:1")
            assert run is not None and run.lease is not None
            success = [1.0, 1.0, 1.0] if run.id == 1 else SUCCESS[run.experiment]
            rows = []
            for step, value in enumerate(success):
                rows += [(step, "test/success_rate", value, 0.0), (step, "train/success_rate", value / 2, 0.0),
                         (step, "test/mean_q", -float(step), 0.0), (step, "time/epoch_cpu_s", CPU_S, 0.0),
                         (step, "time/epoch_s", 2 * CPU_S, 0.0)]
            store.write_metrics(run.lease, rows)
            if run.experiment == "E1-curve":
                store.finish(run.lease, RunStatus.DONE)
    finally:
        store.close()


@pytest.fixture
def url(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.chdir(tmp_path)
    url = f"sqlite:///{tmp_path / 'curve.db'}"
    _store(url)
    return url


def test_the_epochs_of_the_newest_settings_with_their_cpu_summed(url: str) -> None:
    store = Store.open(url)
    try:
        data = report_data(store, "tactile", include_unfinished=True)
    finally:
        store.close()
    assert data is not None
    epochs = analyses.curve_epochs(data)
    assert list(zip(epochs["experiment"], epochs["epoch"], strict=True)) == [
        ("E1-curve", 1), ("E1-curve", 2), ("E1-curve", 3), ("E2-curve", 1), ("E2-curve", 2)]
    assert list(epochs["test/success_rate"]) == [*SUCCESS["E1-curve"], *SUCCESS["E2-curve"]]  # not the old 1.0s
    assert list(epochs["cpu_hours"]) == pytest.approx([1 / 6, 2 / 6, 3 / 6, 1 / 6, 2 / 6])
    assert list(epochs["condition"].unique()) == ["E1", "E2"]

    per_epoch, per_run = analyses.learning_curve_tables(data)
    assert per_epoch.title == "Learning-curve runs on BlockRotateXYZ (paper) — per epoch"
    assert per_epoch.provenance.startswith(
        "experiments E1-curve, E2-curve · budget paper · seeds 0 · store ")
    assert "unfinished runs, as they stand: 1 running · 1 run of older settings left out" in per_epoch.provenance
    assert list(per_epoch.frame["epoch CPU min"]) == [10.0] * 5
    assert list(per_epoch.frame["epoch wall min"]) == [20.0] * 5
    rows = per_run.frame.set_index("run")
    assert rows.loc["E1-curve seed 0", "epochs"] == 3 and rows.loc["E2-curve seed 0", "status"] == "running"
    assert rows.loc["E1-curve seed 0", "best test success"] == 0.04
    assert rows["CPU min per epoch (median)"].tolist() == [10.0, 10.0]
    paper_column = f"paper: E1 reaches {paper.LEVELS['BlockRotateXYZ']['E1']} at epoch"
    assert rows.loc["E1-curve seed 0", paper_column] == paper.CONVERGENCE_EPOCHS["BlockRotateXYZ"]["E1"]


def test_trl_report_draws_it_alone(url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--db", url, "report", "figures", "--only", "learning_curve", "--include-unfinished",
                 "--out", "figs", "--format", "svg"]) == 0
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == ["tactile_learning_curve_paper.svg"]
    svg = (tmp_path / "figs" / "tactile_learning_curve_paper.svg").read_text()
    assert "experiments E1-curve, E2-curve · budget paper · seeds 0" in svg
    capsys.readouterr()
    assert main(["--db", url, "report", "tables", "--only", "learning_curve", "--include-unfinished",
                 "--format", "json"]) == 0
    titles = [t["title"] for t in json.loads(capsys.readouterr().out)]
    assert titles == ["Learning-curve runs on BlockRotateXYZ (paper) — per epoch",
                      "Learning-curve runs on BlockRotateXYZ (paper) — per run"]
    # without --include-unfinished only the done E1-curve is drawn
    assert main(["--db", url, "report", "tables", "--only", "learning_curve", "--format", "json"]) == 0
    [per_epoch, _] = json.loads(capsys.readouterr().out)
    assert {r["run"] for r in per_epoch["records"]} == {"E1-curve seed 0"}
