"""``scripts/tactile_fetchpush.py`` on hand-built store frames with known values: the
per-epoch rows and running sums, the median and band over seeds, the first epoch at a level,
and the reference points at epochs trained. (The script on a real tiny store:
``test_fetchpush.py``.)"""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType

import pandas as pd
import pytest

from tactile_rl.families.tactile import paper
from tests.families.tactile.test_fetchpush import _script


@pytest.fixture(scope="module")
def script() -> ModuleType:
    return _script()


def _frames() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Three seeds: seeds 0 and 1 ran 3 epochs, seed 2 (still running) 2; seed 1 logged no
    CPU time for its last epoch."""
    layout = {"workers": 19, "rollouts_per_worker": 2, "cycles": 50, "test_rollouts": 10}
    runs = pd.DataFrame({"run_id": [1, 2, 3], "experiment": ["fetchpush"] * 3, "task": ["FetchPush"] * 3,
                         "seed": [0, 1, 2], "budget": ["paper"] * 3, "status": ["done", "done", "running"],
                         "settings": [layout] * 3})
    success = {1: [0.1, 0.5, 0.9], 2: [0.2, 0.6, 0.95], 3: [0.0, 0.3]}
    rows = []
    for run_id, values in success.items():
        for step, value in enumerate(values):
            rows.append((run_id, step, "test/success_rate", value))
            rows.append((run_id, step, "time/epoch_s", 100.0))
            if not (run_id == 2 and step == 2):
                rows.append((run_id, step, "time/epoch_cpu_s", 360.0 * (step + 1)))
    metrics = pd.DataFrame(rows, columns=["run_id", "step", "key", "value"]).assign(wall_s=0.0)
    return runs, metrics


def test_epochs_count_from_one_and_the_seconds_add_up(script: ModuleType) -> None:
    epochs = script.epochs_frame(*_frames())
    assert list(epochs.columns) == script.COLUMNS
    assert list(zip(epochs["seed"], epochs["epoch"], strict=True)) == [
        (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 1), (2, 2)]
    seed0 = epochs[epochs["seed"] == 0]
    assert list(seed0["cpu_s"]) == [360.0, 1080.0, 2160.0] and list(seed0["wall_s"]) == [100.0, 200.0, 300.0]
    seed1 = epochs[epochs["seed"] == 1]
    assert seed1["cpu_s"].iloc[1] == 1080.0 and math.isnan(seed1["cpu_s"].iloc[2])  # not timed: no sum
    assert list(epochs[epochs["seed"] == 2]["status"]) == ["running", "running"]


def test_the_band_is_the_median_min_and_max_of_the_seeds_that_reached_each_epoch(script: ModuleType) -> None:
    band = script.median_band(script.epochs_frame(*_frames())).set_index("epoch")
    assert list(band["seeds"]) == [3, 3, 2]
    assert band.loc[1, "median"] == pytest.approx(0.1) and band.loc[1, "low"] == 0.0 and band.loc[1, "high"] == 0.2
    assert band.loc[2, "median"] == pytest.approx(0.5) and band.loc[3, "median"] == pytest.approx(0.925)
    assert band.loc[2, "cpu_hours"] == pytest.approx(0.3)  # 1,080 CPU-s for every seed
    assert band.loc[3, "cpu_hours"] == pytest.approx(0.6)  # seed 1's untimed epoch left out
    reset = band.reset_index()
    assert script.first_reaching(reset, 0.5) == pytest.approx((2.0, 0.3))
    assert script.first_reaching(reset, 0.9) == pytest.approx((3.0, 0.6))
    assert all(math.isnan(v) for v in script.first_reaching(reset, 0.99))


def test_the_reference_points_are_baselines_epochs_plus_one(script: ModuleType) -> None:
    reference = script.reference_points()
    assert list(reference["epoch"]) == [1, 9, 10]  # baselines' epochs 0, 8, 9
    assert list(reference["success"]) == [paper.FETCHPUSH_BASELINES_591[e] for e in (0, 8, 9)]
    assert paper.FETCHPUSH_BASELINES_591[8] * 380 == pytest.approx(261)  # of 380 test episodes


def test_the_axes_name_the_papers_episodes_per_epoch(script: ModuleType) -> None:
    runs, _ = _frames()
    assert script.layout_words(runs) == ("1,900 training episodes", "380 test episodes")
    mixed = runs.assign(settings=[runs["settings"][0], {**runs["settings"][0], "cycles": 2}, runs["settings"][0]])
    assert script.layout_words(mixed) == ("", "380 test episodes")


def test_the_markdown_puts_baselines_beside_our_epochs(script: ModuleType) -> None:
    text = script.markdown(script.median_band(script.epochs_frame(*_frames())))
    lines = text.splitlines()
    assert lines[2] == "| 1 | 3 | 0.100 | 0.000 | 0.200 | 0.10 | 0.061 |"
    assert lines[4] == "| 3 | 2 | 0.925 | 0.900 | 0.950 | 0.60 |  |"


def _peer(tmp: Path) -> Path:
    """An SB3 CSV as ``scripts/tactile_fetchpush_sb3.py`` writes it: seed 0 for 2 epochs,
    seed 1 for 1."""
    path = tmp / "sb3.csv"
    pd.DataFrame({"implementation": ["sb3-ddpg-her"] * 3, "seed": [0, 0, 1], "epoch": [1, 2, 1],
                  "test_success_rate": [0.05, 0.2, 0.15], "epoch_cpu_s": [540.0] * 3,
                  "epoch_wall_s": [600.0] * 3, "cpu_s": [540.0, 1080.0, 540.0],
                  "wall_s": [600.0, 1200.0, 600.0]}).to_csv(path, index=False)
    return path


def test_sb3s_epochs_get_columns_of_their_own_beside_ours(script: ModuleType, tmp_path: Path) -> None:
    peer = script.median_band(script.read_peer(_peer(tmp_path)))
    assert list(peer["seeds"]) == [2, 1] and peer["median"].tolist() == pytest.approx([0.1, 0.2])
    lines = script.markdown(script.median_band(script.epochs_frame(*_frames())), peer).splitlines()
    assert lines[0].endswith("| SB3 median | SB3 seeds | SB3 CPU-hours |")
    assert lines[2] == "| 1 | 3 | 0.100 | 0.000 | 0.200 | 0.10 | 0.061 | 0.100 | 2 | 0.15 |"
    assert lines[4] == "| 3 | 2 | 0.925 | 0.900 | 0.950 | 0.60 |  |  |  |  |"  # SB3 has no epoch 3


def test_a_csv_that_is_not_sb3s_is_refused(script: ModuleType, tmp_path: Path) -> None:
    wrong = tmp_path / "ours.csv"
    pd.DataFrame({"seed": [0], "epoch": [1]}).to_csv(wrong, index=False)
    with pytest.raises(ValueError, match="not a CSV of scripts/tactile_fetchpush_sb3.py"):
        script.read_peer(wrong)


def _axes():  # noqa: ANN202 - matplotlib's Axes, imported lazily
    from tactile_rl.report.figures import pyplot

    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2)
    return plt, fig, left, right


def test_the_legend_gives_the_seeds_at_each_epoch_and_one_seed_gets_no_band(
        script: ModuleType, tmp_path: Path) -> None:
    band = script.median_band(script.epochs_frame(*_frames()))  # 3, 3, 2 seeds
    line, band_label = script.curve_labels("ours", band)
    assert line == "ours: median over the seeds at each epoch\n(3 at epochs 1–2, 2 at 3)"
    assert band_label == "ours: the seeds' min–max"
    one = script.median_band(script.read_peer(_peer(tmp_path)).query("seed == 0"))  # one seed, 2 epochs
    assert list(one["seeds"]) == [1, 1]
    assert script.curve_labels(script.PEER_LABEL, one) == (f"{script.PEER_LABEL}: 1 seed", None)
    three = band.assign(seeds=3)
    assert script.curve_labels("ours", three)[0] == "ours: median over 3 seeds"
    plt, fig, left, right = _axes()
    try:
        script.plot_success(left, right, band, script.reference_points(), peer=one)
        for ax in (left, right):
            labels = [t.get_text() for t in ax.get_legend().get_texts()]
            assert line in labels and f"{script.PEER_LABEL}: 1 seed" in labels
            assert not any("SB3" in label and "min–max" in label for label in labels)
            assert len(ax.collections) == 1  # ours' band only, none for SB3's single seed
    finally:
        plt.close(fig)


def test_the_band_stops_where_fewer_than_two_seeds_remain(script: ModuleType) -> None:
    band = script.median_band(script.epochs_frame(*_frames()))
    tail = pd.DataFrame({"epoch": [4], "seeds": [1], "median": [0.97], "low": [0.97], "high": [0.97],
                         "cpu_hours": [0.9]})
    band = pd.concat([band, tail], ignore_index=True)  # 3, 3, 2, 1 seeds
    line, band_label = script.curve_labels("ours", band)
    assert line.endswith("(3 at epochs 1–2, 2 at 3, 1 at 4)")
    assert band_label == "ours: the seeds' min–max (where ≥ 2 seeds)"
    plt, fig, left, right = _axes()
    try:
        script.plot_success(left, right, band, script.reference_points())
        [poly] = left.collections
        xs = [x for path in poly.get_paths() for x, _ in path.vertices]
        assert min(xs) == 1 and max(xs) == 3  # epoch 4 has one seed: no band there
        [ours] = [ln for ln in left.get_lines() if ln.get_label() == line]
        assert list(ours.get_xdata()) == [1, 2, 3, 4]  # the median is drawn at every epoch
    finally:
        plt.close(fig)


def test_the_figure_is_redrawn_from_a_csv_of_the_script(script: ModuleType, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    csv, figure = tmp_path / "fetchpush.csv", tmp_path / "fetchpush.svg"
    script.epochs_frame(*_frames()).to_csv(csv, index=False)
    read = script.read_epochs(csv)
    assert list(read.columns) == script.COLUMNS and list(read["seed"]) == [0, 0, 0, 1, 1, 1, 2, 2]
    runs = script.runs_from_epochs(read)
    assert list(runs["seed"]) == [0, 1, 2] and list(runs["status"]) == ["done", "done", "running"]
    assert script.layout_words(runs) == ("1,900 training episodes", "380 test episodes")  # the registry's
    assert script.main(["--from-csv", str(csv), "--figure", str(figure), "--no-peer",
                        "--csv", str(tmp_path / "not-written.csv")]) == 0
    assert not (tmp_path / "not-written.csv").exists()
    text = figure.read_text()
    assert f"seeds 0–2 · CSV {csv} · unfinished runs, as they stand: 1 running · scripts/tactile_fetchpush.py" in text
    assert "(3 at epochs 1–2, 2 at 3)" in text and "1,900 training episodes" in text
    assert "| 3 | 2 | 0.925 |" in capsys.readouterr().out
    wrong = tmp_path / "sb3.csv"
    _peer(tmp_path)
    assert script.main(["--from-csv", str(wrong), "--figure", str(figure)]) == 2
    assert "not a CSV of scripts/tactile_fetchpush.py" in capsys.readouterr().err
