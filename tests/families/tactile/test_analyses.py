"""The tactile headline (E1 vs E2 on BlockRotateXYZ) from a store built in the test: metric
rows written through the store's own API for runs at the paper budget (300 epochs), with
curves whose first-reach epochs, differences and convergence values are worked out by hand.

Test success per epoch ``e`` (from 1) is ``min(1, e / slope)``, slope per run:
E1 seed 0: 100, E1 seed 1: 200, E2 seed 0: 50, E2 seed 1: 80. The curves are monotone, so
the centred five-epoch median is the curve itself inside it; the median of two seeds is
their mean.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.families.base import ReportData, check_family
from tactile_rl.families.tactile import FAMILY, analyses, paper
from tactile_rl.families.tactile.settings import TactileSettings
from tactile_rl.report.build import find_analyses, report_data
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tactile_rl.store import RunStatus, Store
from tests.families.report_keys import declared_only

SLOPES = {("E1", 0): 100, ("E1", 1): 200, ("E2", 0): 50, ("E2", 1): 80}
TITLE = "E1 vs E2 on BlockRotateXYZ — test success"


def _store(url: str, epochs: int, status: RunStatus | None) -> None:
    """E1 and E2 × seeds 0–1 on BlockRotateXYZ at the paper budget, each with ``epochs``
    epochs logged, left running (``status`` None) or ended with ``status``."""
    keys = load_registry(PACKAGED_REGISTRY).expand(["E1", "E2"], [0, 1], "paper", ["BlockRotateXYZ"])
    assert {k.settings["epochs"] for k in keys} == {300}
    store = Store.open(url)
    try:
        store.enqueue(keys)
        for _ in keys:
            run = store.claim_next("test:1")
            assert run is not None
            slope = SLOPES[(run.experiment, run.seed)]
            rows = [(e - 1, "test/success_rate", min(1.0, e / slope), 0.0) for e in range(1, epochs + 1)]
            rows += [(e - 1, key, 0.5, 0.0) for e in range(1, epochs + 1) for key in ("test/mean_q", "train/success_rate", "train/episodes")]
            store.write_metrics(run.lease, rows)
            if status is not None:
                store.finish(run.lease, status)
    finally:
        store.close()


@pytest.fixture
def at_70(tmp_path: Path) -> str:
    """The runs at epoch 70 of 300, still running."""
    url = f"sqlite:///{tmp_path / 'results.db'}"
    _store(url, 70, None)
    return url


@pytest.fixture
def complete(tmp_path: Path) -> str:
    """The runs done: all 300 epochs."""
    url = f"sqlite:///{tmp_path / 'results.db'}"
    _store(url, 300, RunStatus.DONE)
    return url


def _data(url: str, include_unfinished: bool = True) -> ReportData:
    store = Store.open(url)
    try:
        data = report_data(store, "tactile", include_unfinished=include_unfinished)
    finally:
        store.close()
    assert data is not None
    return data


def _rows(data: ReportData) -> dict[tuple[str, str], dict[str, object]]:
    [table] = analyses.headline_tables(data)
    return {(str(r["condition"]), str(r["seed"])): r for r in table.frame.to_dict("records")}


def test_the_tactile_family_declares_the_headline_and_meets_the_contract() -> None:
    check_family(FAMILY, "tactile", resolve_lazy=True)
    assert list(find_analyses("table", "tactile")) == ["headline", "fetchpush", "fetchreach", "learning_curve"]
    assert list(find_analyses("figure", "tactile")) == ["headline", "fetchpush", "learning_curve"]
    assert analyses.ANALYSES["headline"].report_keys == ("test/success_rate",)


def test_the_headline_of_runs_at_epoch_70_shows_what_is_settled(at_70: str) -> None:
    data = _data(at_70)
    [table] = analyses.headline_tables(data)
    assert table.title == f"{TITLE}, 70 of 300 epochs, 2 seeds (0–1)"
    assert table.provenance.startswith(
        f"experiments E1, E2 · budget paper · seeds 0–1 · store {at_70} · unfinished runs, as they stand: 4 running"
        " · code trl ")
    rows = _rows(data)
    assert list(rows) == [("E1", "seed 0"), ("E1", "seed 1"), ("E1", "median (seeds 0–1)"),
                          ("E2", "seed 0"), ("E2", "seed 1"), ("E2", "median (seeds 0–1)")]
    assert {r["epochs"] for r in rows.values()} == {"70 of 300"}
    assert rows[("E1", "seed 0")]["status"] == "running"
    # first epochs reaching 0.5 / 0.8 / 0.92, from the settled smoothed curve
    reach = {k: (r["reaches 0.5"], r["reaches 0.8"], r["reaches 0.92"]) for k, r in rows.items()}
    not_yet = "not yet (70 epochs)"
    assert reach[("E1", "seed 0")] == (50, not_yet, not_yet)
    assert reach[("E1", "seed 1")] == (not_yet, not_yet, not_yet)
    assert reach[("E1", "median (seeds 0–1)")] == (67, not_yet, not_yet)  # 0.0075 e ≥ 0.5
    assert reach[("E2", "seed 0")] == (25, 40, 46)
    assert reach[("E2", "seed 1")] == (40, 64, not_yet)  # 0.92 · 80 = 73.6: not logged yet
    assert reach[("E2", "median (seeds 0–1)")] == (31, 50, 68)  # (1 + 68/80) / 2 = 0.925
    # E2 − E1 at epochs 30, 50, 70, same seed, and the median over the pairs
    diffs = {k: [r[f"E2 − E1 @{e}"] for e in (30, 50, 70)] for k, r in rows.items()}
    assert diffs[("E1", "seed 0")] == ["", "", ""]
    assert diffs[("E2", "seed 0")] == pytest.approx([0.3, 0.5, 0.3])
    assert diffs[("E2", "seed 1")] == pytest.approx([0.225, 0.375, 0.525])
    assert diffs[("E2", "median (seeds 0–1)")] == pytest.approx([0.2625, 0.4375, 0.4125])
    # what needs the whole curve waits for it
    for row in rows.values():
        assert (row["level"], row["epoch @ E1 level"]) == ("needs 300 epochs", "needs 300 epochs")
    # the paper's values on the median rows
    assert rows[("E1", "median (seeds 0–1)")]["paper level (Table 4)"] == paper.LEVELS["BlockRotateXYZ"]["E1"] == 0.92
    assert rows[("E1", "median (seeds 0–1)")]["paper epoch @ E1 level (Table 5)"] == 129
    assert rows[("E2", "median (seeds 0–1)")]["paper epoch @ E1 level (Table 5)"] == 56
    assert rows[("E2", "seed 0")]["paper epoch @ E1 level (Table 5)"] == ""
    assert "needs 300 epochs" in table.note and "paper" in table.note


def test_the_headline_of_complete_runs_has_the_convergence_values(complete: str) -> None:
    rows = _rows(_data(complete, include_unfinished=False))
    assert rows[("E1", "median (seeds 0–1)")]["reaches 0.92"] == 168  # (1 + e/200) / 2 ≥ 0.92
    # E1's median spans 0.0075 … 1 and sits at 1 for its last 100 epochs: the top bin's centre
    e1_level = 1 - (1 - 0.0075) / 100
    assert rows[("E1", "median (seeds 0–1)")]["level"] == pytest.approx(e1_level)
    assert rows[("E2", "median (seeds 0–1)")]["level"] == pytest.approx(1 - (1 - 0.01625) / 100)
    assert rows[("E1", "seed 0")]["level"] == pytest.approx(1 - 0.99 / 100)
    # the first epoch each smoothed curve meets E1's median level (0.990075)
    epochs = {k: r["epoch @ E1 level"] for k, r in rows.items()}
    assert epochs == {("E1", "seed 0"): 100, ("E1", "seed 1"): 199, ("E1", "median (seeds 0–1)"): 197,
                      ("E2", "seed 0"): 50, ("E2", "seed 1"): 80, ("E2", "median (seeds 0–1)"): 79}
    assert {r["status"] for k, r in rows.items() if not k[1].startswith("median")} == {"done"}


def test_the_headline_reads_only_its_declared_keys(at_70: str) -> None:
    data = _data(at_70)
    # train/episodes, which no report of the family reads, is left out by the store
    assert set(data.metrics["key"]) == {"test/success_rate", "test/mean_q", "train/success_rate"}
    everything = declared_only(data, None)
    ours = declared_only(data, analyses.HEADLINE_KEYS)
    [a], [b] = analyses.headline_tables(ours), analyses.headline_tables(everything)
    pd.testing.assert_frame_equal(a.frame, b.frame)


def _hand_made(lengths: dict[tuple[str, int], int], status: str = "stopped") -> ReportData:
    """The same curves, each run cut at its own length, as a ReportData built by hand."""
    settings = dataclasses.asdict(TactileSettings(epochs=300))
    runs, metrics = [], []
    for run_id, ((exp, seed), length) in enumerate(lengths.items(), start=1):
        runs.append({"run_id": run_id, "experiment": exp, "task": "BlockRotateXYZ", "seed": seed,
                     "budget": "paper", "status": status, "settings": settings})
        metrics += [{"run_id": run_id, "step": e - 1, "key": "test/success_rate",
                     "value": min(1.0, e / SLOPES[(exp, seed)]), "wall_s": 0.0} for e in range(1, length + 1)]
    runs.append({"run_id": 99, "experiment": "E1", "task": "Egg", "seed": 0, "budget": "paper",
                 "status": "done", "settings": settings})  # another task: not the headline's
    return ReportData(pd.DataFrame(runs), pd.DataFrame(metrics), pd.DataFrame(columns=["run_id", "kind", "path"]),
                      "sqlite:///hand.db")


def test_runs_that_differ_in_length_are_named_and_what_one_lacks_is_not_reached() -> None:
    data = _hand_made({("E1", 0): 70, ("E1", 1): 70, ("E2", 0): 70, ("E2", 1): 40})
    [table] = analyses.headline_tables(data)
    assert table.title == f"{TITLE}, 40 of 300 epochs (runs at 40–70), 2 seeds (0–1)"
    assert "unfinished runs, as they stand: 4 stopped" in table.provenance
    assert "Egg" not in table.provenance and "code version not recorded" in table.provenance
    rows = {(r["condition"], r["seed"]): r for r in table.frame.to_dict("records")}
    assert rows[("E2", "seed 1")]["epochs"] == "40 of 300"
    assert [rows[("E2", "seed 1")][f"E2 − E1 @{e}"] for e in (30, 50, 70)] == [
        pytest.approx(0.225), "not reached", "not reached"]
    median = rows[("E2", "median (seeds 0–1)")]
    assert median["epochs"] == "40 of 300"  # the median is taken where every seed has logged
    assert median["E2 − E1 @30"] == pytest.approx(0.2625) and median["E2 − E1 @50"] == "not reached"
    assert median["reaches 0.8"] == "not yet (40 epochs)"


def test_seeds_that_differ_between_conditions_are_named_per_condition() -> None:
    data = _hand_made({("E1", 0): 70, ("E1", 1): 70, ("E2", 0): 70})
    [table] = analyses.headline_tables(data)
    assert table.title == f"{TITLE}, 70 of 300 epochs, seeds E1 0–1, E2 0"
    rows = {(r["condition"], r["seed"]): r for r in table.frame.to_dict("records")}
    assert rows[("E2", "median (seed 0)")]["E2 − E1 @30"] == pytest.approx(0.3)  # the one pair


def test_no_e1_or_e2_runs_on_the_task_draw_nothing(tmp_path: Path) -> None:
    data = _hand_made({})
    assert analyses.headline_tables(data) == []
    assert analyses.headline_figures(data, tmp_path, "png") == []


def test_the_headline_figure_names_the_runs_and_the_paper_s_epochs(at_70: str, tmp_path: Path) -> None:
    [path] = analyses.headline_figures(_data(at_70), tmp_path, "svg")
    assert path.name == "tactile_headline_paper.svg"
    svg = path.read_text()
    assert f"{TITLE}, 70 of 300 epochs, 2 seeds (0–1)" in svg
    assert "paper: E1 reaches 0.92 at epoch 129 (Table 5)" in svg and "paper: E2 reaches 0.92 at epoch 56" in svg
    assert "paper: E1's convergence level 0.92 (Table 4)" in svg
    assert f"budget paper · seeds 0–1 · store {at_70} · unfinished runs, as they stand: 4 running · code trl" in svg


def test_trl_report_only_headline_through_the_cli(at_70: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    figures = tmp_path / "figures"
    assert main(["--db", at_70, "report", "figures", "--only", "headline", "--include-unfinished",
                 "--out", str(figures), "--format", "svg"]) == 0
    assert f"wrote {figures / 'tactile_headline_paper.svg'}" in capsys.readouterr().out
    assert sorted(p.name for p in figures.iterdir()) == ["tactile_headline_paper.svg"]  # not Fig. 4/5
    assert main(["--db", at_70, "report", "tables", "--only", "headline", "--include-unfinished",
                 "--format", "json"]) == 0
    [table] = json.loads(capsys.readouterr().out)
    assert table["title"] == f"{TITLE}, 70 of 300 epochs, 2 seeds (0–1)"
    assert table["records"][0]["reaches 0.5"] == 50
    # without --include-unfinished the running runs are not read, and the analysis says so
    assert main(["--db", at_70, "report", "tables", "--only", "headline"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "nothing to report: headline (E1 vs E2 on BlockRotateXYZ" in out and "--include-unfinished" in out
    # the whole report draws the headline with the paper's tables
    assert main(["--db", at_70, "report", "tables", "--include-unfinished", "--format", "json"]) == 0
    titles = [t["title"].split(" — ")[0] for t in json.loads(capsys.readouterr().out)]
    assert titles == ["Table 4", "Table 5", "E1 vs E2 on BlockRotateXYZ"]
