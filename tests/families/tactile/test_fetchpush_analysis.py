"""The tactile ``fetchpush`` analysis (the agent check) on hand-built report data with known
values: the per-epoch rows and running sums, the median and band over seeds, the first epoch
at a level, the reference points at epochs trained, SB3's peer CSV beside ours at ``paper``
only, and the store rebuilt from a committed CSV (``studies/csv_store.py``) drawing the same
tables. (The analysis on a real tiny run: ``test_fetchpush.py``.)"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from tactile_rl.analysis.bands import first_reaching
from tactile_rl.families.base import ReportData
from tactile_rl.families.tactile import analyses, paper
from tactile_rl.report.build import report_data
from tactile_rl.store import Store
from tests.scripts import load_study

LAYOUT = {"workers": 19, "rollouts_per_worker": 2, "cycles": 50, "test_rollouts": 10}


def _data(budget: str = "paper") -> ReportData:
    """Three seeds: seeds 0 and 1 ran 3 epochs, seed 2 (still running) 2; seed 1 logged no
    CPU time for its last epoch."""
    runs = pd.DataFrame({"run_id": [1, 2, 3], "experiment": ["fetchpush"] * 3, "task": ["FetchPush"] * 3,
                         "seed": [0, 1, 2], "budget": [budget] * 3, "status": ["done", "done", "running"],
                         "settings": [LAYOUT] * 3})
    success = {1: [0.1, 0.5, 0.9], 2: [0.2, 0.6, 0.95], 3: [0.0, 0.3]}
    rows = []
    for run_id, values in success.items():
        for step, value in enumerate(values):
            rows.append((run_id, step, "test/success_rate", value))
            rows.append((run_id, step, "time/epoch_s", 100.0))
            if not (run_id == 2 and step == 2):
                rows.append((run_id, step, "time/epoch_cpu_s", 360.0 * (step + 1)))
    metrics = pd.DataFrame(rows, columns=["run_id", "step", "key", "value"]).assign(wall_s=0.0)
    return ReportData(runs, metrics, pd.DataFrame(), "sqlite:///hand.db")


@pytest.fixture
def no_peer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A working directory and a checkout without SB3's CSV."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(analyses, "CHECKOUT", tmp_path / "checkout")
    return tmp_path


def _peer(root: Path) -> Path:
    """An SB3 CSV as ``scripts/tactile_fetchpush_sb3.py`` writes it, where the analysis looks:
    seed 0 for 2 epochs, seed 1 for 1."""
    path = root / analyses.PEER_CSV
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame({"implementation": ["sb3-ddpg-her"] * 3, "seed": [0, 0, 1], "epoch": [1, 2, 1],
                  "test_success_rate": [0.05, 0.2, 0.15], "epoch_cpu_s": [540.0] * 3,
                  "epoch_wall_s": [600.0] * 3, "cpu_s": [540.0, 1080.0, 540.0],
                  "wall_s": [600.0, 1200.0, 600.0]}).to_csv(path, index=False)
    return path


def test_the_family_declares_the_fetchpush_analysis() -> None:
    analysis = analyses.ANALYSES["fetchpush"]
    assert analysis.report_keys == ("test/success_rate", "time/epoch_cpu_s", "time/epoch_s")
    assert analysis.tables is analyses.fetchpush_tables and analysis.figures is analyses.fetchpush_figures


def test_epochs_count_from_one_and_the_seconds_add_up() -> None:
    epochs = analyses.fetchpush_epochs(_data())
    assert list(epochs.columns) == analyses.EPOCH_COLUMNS
    assert list(zip(epochs["seed"], epochs["epoch"], strict=True)) == [
        (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 1), (2, 2)]
    seed0 = epochs[epochs["seed"] == 0]
    assert list(seed0["cpu_s"]) == [360.0, 1080.0, 2160.0] and list(seed0["wall_s"]) == [100.0, 200.0, 300.0]
    seed1 = epochs[epochs["seed"] == 1]
    assert seed1["cpu_s"].iloc[1] == 1080.0 and math.isnan(seed1["cpu_s"].iloc[2])  # not timed: no sum
    assert list(epochs[epochs["seed"] == 2]["status"]) == ["running", "running"]


def test_the_band_is_the_median_min_and_max_of_the_seeds_that_reached_each_epoch() -> None:
    band = analyses.fetchpush_band(analyses.fetchpush_epochs(_data())).set_index("epoch")
    assert list(band["seeds"]) == [3, 3, 2]
    assert band.loc[1, "median"] == pytest.approx(0.1) and band.loc[1, "low"] == 0.0 and band.loc[1, "high"] == 0.2
    assert band.loc[2, "median"] == pytest.approx(0.5) and band.loc[3, "median"] == pytest.approx(0.925)
    assert band.loc[2, "cpu_hours"] == pytest.approx(0.3)  # 1,080 CPU-s for every seed
    assert band.loc[3, "cpu_hours"] == pytest.approx(0.6)  # seed 1's untimed epoch left out
    reset = band.reset_index().rename(columns={"cpu_hours": "cost"})
    assert first_reaching(reset, 0.5) == pytest.approx((2.0, 0.3))
    assert first_reaching(reset, 0.9) == pytest.approx((3.0, 0.6))
    assert all(math.isnan(v) for v in first_reaching(reset, 0.99))


def test_the_reference_points_are_baselines_epochs_plus_one() -> None:
    reference = analyses.reference_points()
    assert list(reference["epoch"]) == [1, 9, 10]  # baselines' epochs 0, 8, 9
    assert list(reference["success"]) == [paper.FETCHPUSH_BASELINES_591[e] for e in (0, 8, 9)]
    assert paper.FETCHPUSH_BASELINES_591[8] * 380 == pytest.approx(261)  # of 380 test episodes


def test_the_axes_name_the_papers_episodes_per_epoch() -> None:
    runs = _data().runs
    assert analyses.layout_words(runs) == ("1,900 training episodes", "380 test episodes")
    mixed = runs.assign(settings=[LAYOUT, {**LAYOUT, "cycles": 2}, LAYOUT])
    assert analyses.layout_words(mixed) == ("", "380 test episodes")


def test_the_table_puts_baselines_beside_our_epochs_and_says_where_sb3_is(no_peer: Path) -> None:
    per_epoch, levels = analyses.fetchpush_tables(_data())
    assert per_epoch.title == ("FetchPush agent check (paper) — our median test success per epoch beside "
                               "baselines' published HER run")
    rows = per_epoch.frame.to_dict("records")
    assert rows[0] == {"epoch": 1, "seeds": 3, "median test success": pytest.approx(0.1), "min": 0.0, "max": 0.2,
                       "CPU-hours (median)": pytest.approx(0.1),
                       "baselines #591 (published)": paper.FETCHPUSH_BASELINES_591[0]}
    assert rows[2]["seeds"] == 2 and rows[2]["baselines #591 (published)"] == ""
    assert "SB3's peer run: no docs/results/tactile-fetchpush-sb3.csv here" in per_epoch.note
    assert per_epoch.provenance.startswith("experiments fetchpush · budget paper · seeds 0–2 · store "
                                           "sqlite:///hand.db · unfinished runs, as they stand: 1 running · code")
    assert levels.frame.to_dict("records") == [{
        "curve": "ours", "seeds": 3, "epochs": 3, "median ≥ 0.5: epoch": 2,
        "median ≥ 0.5: CPU-hours": pytest.approx(0.3), "median ≥ 0.9: epoch": 3,
        "median ≥ 0.9: CPU-hours": pytest.approx(0.6)}]
    assert "0.061 at epoch 1, 0.687 at 9, 0.895 at 10" in levels.note


def test_sb3s_epochs_get_columns_of_their_own_beside_ours_at_paper_only(no_peer: Path) -> None:
    _peer(no_peer)
    per_epoch, levels = analyses.fetchpush_tables(_data())
    assert per_epoch.title.endswith("beside baselines' published HER run and SB3's peer run")
    rows = per_epoch.frame.to_dict("records")
    assert (rows[0]["SB3 median (peer)"], rows[0]["SB3 seeds"], rows[0]["SB3 CPU-hours"]) == (
        pytest.approx(0.1), 2, pytest.approx(0.15))
    assert (rows[2]["SB3 median (peer)"], rows[2]["SB3 seeds"]) == ("", "")  # SB3 has no epoch 3
    assert per_epoch.provenance.endswith(" · SB3: docs/results/tactile-fetchpush-sb3.csv")
    sb3 = levels.frame.iloc[1]
    assert sb3["curve"] == "SB3 DDPG + HerReplayBuffer (peer run)"
    assert sb3["median ≥ 0.5: epoch"] == "not reached (2 epochs)" and sb3["median ≥ 0.5: CPU-hours"] == ""
    tiny_tables = analyses.fetchpush_tables(_data("tiny"))  # SB3 ran the paper's layout: not beside tiny
    assert "SB3 median (peer)" not in tiny_tables[0].frame
    assert "drawn beside budget paper only" in tiny_tables[0].note
    assert not tiny_tables[0].provenance.endswith("sb3.csv")


def test_a_csv_that_is_not_sb3s_is_named_and_not_drawn(no_peer: Path) -> None:
    wrong = no_peer / analyses.PEER_CSV
    wrong.parent.mkdir(parents=True)
    pd.DataFrame({"seed": [0], "epoch": [1]}).to_csv(wrong, index=False)
    with pytest.raises(ValueError, match="not a CSV of scripts/tactile_fetchpush_sb3.py"):
        analyses.read_peer(wrong)
    [per_epoch, _] = analyses.fetchpush_tables(_data())
    assert "SB3's peer run not drawn:" in per_epoch.note and "not a CSV of" in per_epoch.note


def test_no_fetchpush_runs_draw_nothing(no_peer: Path) -> None:
    data = _data()
    other = ReportData(data.runs.assign(experiment="E1", task="Egg"), data.metrics, data.artifacts, data.source)
    assert analyses.fetchpush_tables(other) == []
    assert analyses.fetchpush_figures(other, no_peer, "svg") == []


def _axes():  # noqa: ANN202 - matplotlib's Axes, imported lazily
    from tactile_rl.families.figures import pyplot

    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2)
    return plt, fig, left, right


def test_the_legend_gives_the_seeds_at_each_epoch_and_one_seed_gets_no_band(no_peer: Path) -> None:
    band = analyses.fetchpush_band(analyses.fetchpush_epochs(_data()))  # 3, 3, 2 seeds
    line, band_label = analyses.curve_labels("ours", band)
    assert line == "ours: median over the seeds at each epoch\n(3 at epochs 1–2, 2 at 3)"
    assert band_label == "ours: the seeds' min–max"
    one = analyses.fetchpush_band(analyses.read_peer(_peer(no_peer)).query("seed == 0"))  # one seed, 2 epochs
    assert list(one["seeds"]) == [1, 1]
    name = f"{analyses.PEER_LABEL} (peer run)"
    assert analyses.curve_labels(name, one) == (f"{name}: 1 seed", None)
    assert analyses.curve_labels("ours", band.assign(seeds=3))[0] == "ours: median over 3 seeds"
    plt, fig, left, right = _axes()
    try:
        analyses.plot_fetchpush(left, right, band, analyses.reference_points(), peer=one)
        for ax in (left, right):
            labels = [t.get_text() for t in ax.get_legend().get_texts()]
            assert line in labels and f"{name}: 1 seed" in labels
            assert not any("SB3" in label and "min–max" in label for label in labels)
            assert len(ax.collections) == 1  # ours' band only, none for SB3's single seed
        assert f"{analyses.REFERENCE_LABEL}, published" in [t.get_text() for t in left.get_legend().get_texts()]
    finally:
        plt.close(fig)


def test_the_band_stops_where_fewer_than_two_seeds_remain() -> None:
    band = analyses.fetchpush_band(analyses.fetchpush_epochs(_data()))
    tail = pd.DataFrame({"epoch": [4], "seeds": [1], "median": [0.97], "low": [0.97], "high": [0.97],
                         "cpu_hours": [0.9]})
    band = pd.concat([band, tail], ignore_index=True)  # 3, 3, 2, 1 seeds
    line, band_label = analyses.curve_labels("ours", band)
    assert line.endswith("(3 at epochs 1–2, 2 at 3, 1 at 4)")
    assert band_label == "ours: the seeds' min–max (where ≥ 2 seeds)"
    plt, fig, left, right = _axes()
    try:
        analyses.plot_fetchpush(left, right, band, analyses.reference_points())
        [poly] = left.collections
        xs = [x for path in poly.get_paths() for x, _ in path.vertices]
        assert min(xs) == 1 and max(xs) == 3  # epoch 4 has one seed: no band there
        [ours] = [ln for ln in left.get_lines() if ln.get_label() == line]
        assert list(ours.get_xdata()) == [1, 2, 3, 4]  # the median is drawn at every epoch
    finally:
        plt.close(fig)


def test_the_figure_says_what_it_shows_and_names_the_peer(no_peer: Path) -> None:
    _peer(no_peer)
    [path] = analyses.fetchpush_figures(_data(), no_peer / "figures", "svg")
    assert path.name == "tactile_fetchpush_paper.svg"
    text = path.read_text()
    assert "FetchPush-v4 (fetchpush, budget paper): our median test success across seeds" in text
    assert "(3 at epochs 1–2, 2 at 3)" in text and "1,900 training episodes" in text
    assert "SB3 DDPG + HerReplayBuffer (peer run): median over the seeds at each epoch" in text
    assert "seeds 0–2 · store sqlite:///hand.db · unfinished runs, as they stand: 1 running · code" in text
    assert "SB3: docs/results/tactile-fetchpush-sb3.csv" in text


def test_a_store_rebuilt_from_the_csv_draws_the_same_tables(no_peer: Path) -> None:
    """``studies/csv_store.py fetchpush``: the epochs of a CSV (as committed in
    docs/results/tactile-fetchpush.csv) into a new store, then the report's own reading."""
    study = load_study("csv_store")
    data = _data()
    csv = no_peer / "fetchpush.csv"
    analyses.fetchpush_epochs(data).to_csv(csv, index=False)
    db = f"sqlite:///{no_peer / 'rebuilt.db'}"
    assert study.main(["fetchpush", str(csv), "--db", db]) == 0
    store = Store.open(db)
    try:
        rebuilt = report_data(store, "tactile", include_unfinished=True)
        warnings = [r.warning for r in store.list_runs()]
    finally:
        store.close()
    assert rebuilt is not None
    assert list(rebuilt.runs["status"].astype(str)) == ["done", "done", "interrupted"]  # no worker: not running
    assert warnings[0] is not None and warnings[2] is not None
    assert warnings[0].startswith(f"rebuilt by studies/csv_store.py from {csv} (its run 1, status done)")
    assert "(its run 3, status running)" in warnings[2]
    ours, again = analyses.fetchpush_tables(data), analyses.fetchpush_tables(rebuilt)
    for table, other in zip(ours, again, strict=True):
        assert table.title == other.title
        pd.testing.assert_frame_equal(table.frame, other.frame)
    assert again[0].provenance.startswith(f"experiments fetchpush · budget paper · seeds 0–2 · store {db} · "
                                          "unfinished runs, as they stand: 1 interrupted")
    assert analyses.layout_words(rebuilt.runs) == ("1,900 training episodes", "380 test episodes")  # the registry's
    assert study.main(["fetchpush", str(csv), "--db", db]) == 2  # never merged into a store of such runs
    wrong = no_peer / "sb3.csv"
    pd.DataFrame({"seed": [0]}).to_csv(wrong, index=False)
    assert study.main(["fetchpush", str(wrong), "--db", f"sqlite:///{no_peer / 'other.db'}"]) == 2
