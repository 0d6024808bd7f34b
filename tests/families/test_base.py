"""The family contract's shared pieces: provenance lines, the in-memory recorder, the
report helpers (by budget, joined, settings, figures)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from tactile_rl.families.base import MemoryRecorder, ReportData


def test_provenance_names_experiments_in_natural_order_budget_seed_ranges_and_store() -> None:
    runs = pd.DataFrame({
        "experiment": ["E10", "E2", "E1", "E2", "E9"],
        "budget": ["tiny"] * 5,
        "seed": [0, 1, 2, 4, 5],
    })
    empty = pd.DataFrame()
    data = ReportData(runs=runs, metrics=empty, artifacts=empty, source="sqlite:///r.db")
    assert data.provenance() == "experiments E1, E2, E9, E10 · budget tiny · seeds 0–2, 4–5 · store sqlite:///r.db"
    assert data.provenance(["E2"]) == "experiments E2 · budget tiny · seeds 1, 4 · store sqlite:///r.db"


def test_memory_recorder_frame_is_long_format() -> None:
    rec = MemoryRecorder()
    rec.log(0, {"a": 1.0, "b": 2.0})
    rec.log(1, {"a": 3})
    frame = rec.frame()
    assert list(frame.columns) == ["step", "key", "value", "wall_s"]
    assert frame[["step", "key", "value"]].values.tolist() == [[0, "a", 1.0], [0, "b", 2.0], [1, "a", 3.0]]


def test_family_packages_import_without_torch_mujoco_or_pybullet() -> None:
    import subprocess
    import sys

    code = (
        "import sys, tactile_rl.families as f\n"
        "for name in f.FAMILY_NAMES: f.get_family(name)\n"
        "heavy = [m for m in ('torch', 'mujoco', 'pybullet', 'stable_baselines3') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_lazy_calls_the_target_on_demand() -> None:
    from tactile_rl.families.base import lazy

    join = lazy("os.path:join")
    assert join.__name__ == "join"
    assert join("a", "b") == "a/b"


def _two_budget_data() -> ReportData:
    runs = pd.DataFrame({
        "run_id": [1, 2, 3, 4],
        "experiment": ["Q", "CLUP", "Q", "other"],
        "task": ["bag"] * 4,
        "seed": [0, 0, 1, 0],
        "budget": ["tiny", "tiny", "small", "small"],
    })
    metrics = pd.DataFrame({
        "run_id": [1, 1, 2, 3, 4],
        "step": [0, 1, 0, 0, 0],
        "key": pd.Categorical(["r", "r", "r", "r", "x"]),
        "value": [1.0, 2.0, 3.0, 4.0, 5.0],
        "wall_s": [0.0] * 5,
    })
    artifacts = pd.DataFrame({"run_id": [3], "kind": ["checkpoint"], "path": ["c.pt"]})
    return ReportData(runs=runs, metrics=metrics, artifacts=artifacts, source="sqlite:///r.db")


def test_by_budget_splits_runs_metrics_and_artifacts_in_budget_order() -> None:
    parts = dict(_two_budget_data().by_budget())
    assert list(parts) == ["tiny", "small"]  # the registry's order (by default tiny, small, paper), not the alphabet's
    assert parts["small"].runs["run_id"].tolist() == [3, 4]
    assert parts["small"].metrics["value"].tolist() == [4.0, 5.0]
    assert parts["small"].artifacts["path"].tolist() == ["c.pt"]
    assert parts["tiny"].metrics["value"].tolist() == [1.0, 2.0, 3.0]
    assert parts["tiny"].artifacts.empty and parts["tiny"].source == "sqlite:///r.db"


def test_by_budget_keeps_only_the_named_experiments_and_drops_empty_budgets() -> None:
    data = _two_budget_data()
    parts = dict(data.by_budget(["CLUP"]))
    assert list(parts) == ["tiny"]
    assert parts["tiny"].runs["experiment"].tolist() == ["CLUP"]
    # A hand-built ReportData whose artifacts frame has no columns still splits.
    bare = ReportData(data.runs, data.metrics, pd.DataFrame(), data.source)
    assert [b for b, _ in bare.by_budget(["Q"])] == ["tiny", "small"]


def test_by_budget_and_provenance_follow_the_registry_s_budget_order() -> None:
    data = _two_budget_data()
    runs = data.runs.assign(budget=["paper", "medium", "legacy", "small"])
    ordered = ReportData(runs, data.metrics, data.artifacts, data.source, budgets=("tiny", "small", "medium", "paper"))
    parts = ordered.by_budget()
    # declared budgets in their order; one the registry no longer declares comes last
    assert [b for b, _ in parts] == ["small", "medium", "paper", "legacy"]
    assert dict(parts)["medium"].runs["run_id"].tolist() == [2]
    assert all(part.budgets == ordered.budgets for _, part in parts)
    assert "budget small, medium, paper, legacy ·" in ordered.provenance()


def test_joined_attaches_the_runs_columns_with_plain_string_keys() -> None:
    joined = _two_budget_data().joined(["Q"])
    assert joined[["run_id", "step", "value", "experiment", "task", "seed", "budget"]].values.tolist() == [
        [1, 0, 1.0, "Q", "bag", 0, "tiny"], [1, 1, 2.0, "Q", "bag", 0, "tiny"], [3, 0, 4.0, "Q", "bag", 1, "small"],
    ]
    assert not isinstance(joined["key"].dtype, pd.CategoricalDtype) and set(joined["key"]) == {"r"}
    assert len(_two_budget_data().joined()) == 5


def test_as_settings_accepts_the_dataclass_or_a_mapping_of_its_fields() -> None:
    import dataclasses
    import json

    import pytest

    from tactile_rl.families.base import as_settings
    from tactile_rl.families.contour.settings import ContourSettings
    from tactile_rl.families.tactile.settings import TactileSettings
    from tactile_rl.specs import settings_from_json

    tactile = TactileSettings(epochs=2, hidden=16)
    assert as_settings(tactile, TactileSettings) is tactile
    assert as_settings(dataclasses.asdict(tactile), TactileSettings) == tactile
    with pytest.raises(TypeError, match="TactileSettings"):
        as_settings(3, TactileSettings)
    s = as_settings({"learner": "q", "actions": 5}, ContourSettings)
    assert s == ContourSettings(learner="q", actions=5)
    with pytest.raises(ValueError, match="learner must be"):
        ContourSettings(learner="sarsa")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="learner must be"):
        as_settings({"learner": "sarsa"}, ContourSettings)  # the dataclass's own checks run
    # a stored run's JSON has lists where the dataclass has tuples: the same settings come back
    stored = json.loads(json.dumps(dataclasses.asdict(ContourSettings(baseline_contours=("test_bag",)))))
    assert stored["baseline_contours"] == ["test_bag"]
    assert as_settings(stored, ContourSettings) == ContourSettings(baseline_contours=("test_bag",))
    assert settings_from_json("contour", stored) == as_settings(stored, ContourSettings)


def test_save_figure_stamps_provenance_writes_the_format_and_closes(tmp_path: Path) -> None:
    from tactile_rl.report.figures import pyplot, save_figure

    plt = pyplot()
    assert plt.get_backend().lower() == "agg"
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    path = save_figure(fig, tmp_path / "sub" / "f.svg", "experiments Q · budget tiny · seeds 0 · store s")
    assert path == tmp_path / "sub" / "f.svg"
    svg = path.read_text()
    assert "<svg" in svg and "budget tiny" in svg
    assert not plt.fignum_exists(fig.number)
    fig, _ = plt.subplots()
    png = save_figure(fig, tmp_path / "g.png", "p", layout=None)
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_keys_filter_agrees_with_the_stores_sql_filter(tmp_path: Path) -> None:
    from tactile_rl.families.base import keys_filter
    from tactile_rl.store import Store

    keys = ["cumulative_reward", "cumulative_reward_x", "quarter/1", "quarter", "quarter0", "quarters/2",
            "q", "count/low/180", "test/success_rate", "a*b"]
    store = Store.open(f"sqlite:///{tmp_path / 'r.db'}")
    from tactile_rl.specs import RunKey

    (run_id,) = store.enqueue([RunKey("X", "synthetic", "work", 0, "tiny", {})]).queued
    run = store.claim_next("w", [run_id])
    assert run is not None
    store.write_metrics(run.lease, [(0, k, 1.0, 0.0) for k in keys])
    for patterns in [("cumulative_reward", "quarter/*"), ("count/*", "q"), ("*",), (), None]:
        from_store = set(store.metrics_frame([run_id], keys=patterns)["key"].astype(str))
        assert {k for k in keys if keys_filter(patterns)(k)} == from_store, patterns
    store.close()
