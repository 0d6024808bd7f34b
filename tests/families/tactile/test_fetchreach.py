"""The agent's trust check as the registry experiment ``fetchreach`` (what
``scripts/tactile_fetchreach.py`` trained outside the runner) and the tactile analysis
``fetchreach`` that reports it: the registry's settings are the check's, a tiny run goes
through ``trl run`` and ``trl report tables --only fetchreach``, the verdicts on hand-built
rows, and (slow) the check itself at ``small``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.families.base import Job, MemoryRecorder, ReportData
from tactile_rl.families.tactile import FAMILY, analyses
from tactile_rl.families.tactile.settings import TactileSettings
from tactile_rl.report.build import find_analyses
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry

T = 50


def test_the_registry_s_small_budget_is_the_trust_check() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    exp = registry.experiments["fetchreach"]
    assert (exp.family, exp.tasks, exp.in_group) == ("tactile", ("FetchReach",), False)
    assert "fetchreach" not in registry.groups()["tactile"]  # `trl run tactile` leaves it out
    small = registry.resolve_settings(exp, "FetchReach", "small")
    # the paper's agent at FetchReach scale: 2 workers × 2 rollouts, 10 cycles of 40 batches,
    # 5 test rollouts per worker, a 10⁵ buffer, 5 epochs, γ = 1 − 1/T
    assert small == TactileSettings(epochs=5, workers=2, rollouts_per_worker=2, cycles=10, batches_per_cycle=40,
                                    test_rollouts=5, max_episode_steps=T, buffer_size=100_000, gamma=1.0 - 1.0 / T,
                                    probe_episodes=small.probe_episodes)
    assert registry.resolve_settings(exp, "FetchReach", "paper").epochs == 5
    assert list(find_analyses("table", "tactile")).count("fetchreach") == 1


def _data() -> ReportData:
    """Seed 0 reaches 0.9 at its second epoch; seed 1 (done) never does; seed 2 is still training."""
    success = {1: [0.3, 0.92, 1.0], 2: [0.1, 0.5], 3: [0.2]}
    rows = [(run_id, step, key, value if key == "test/success_rate" else 10.0)
            for run_id, values in success.items() for step, value in enumerate(values)
            for key in ("test/success_rate", "time/epoch_s")]
    runs = pd.DataFrame({"run_id": [1, 2, 3], "experiment": ["fetchreach"] * 3, "task": ["FetchReach"] * 3,
                         "seed": [0, 1, 2], "budget": ["small"] * 3, "status": ["done", "done", "running"],
                         "settings": [dataclasses.asdict(TactileSettings())] * 3})
    metrics = pd.DataFrame(rows, columns=["run_id", "step", "key", "value"]).assign(wall_s=0.0)
    return ReportData(runs, metrics, pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///hand.db")


def test_the_verdict_per_seed() -> None:
    [table] = analyses.fetchreach_tables(_data())
    assert table.title == "FetchReach trust check (small) — test success ≥ 0.9 within the run's epochs: 1 of 3 seeds"
    rows = table.frame.set_index("seed")
    assert rows.loc[0, "first epoch ≥ 0.9"] == 2 and rows.loc[0, "verdict"] == "met"
    assert rows.loc[0, "test success per epoch"] == "0.30, 0.92, 1.00"
    assert rows.loc[1, "first epoch ≥ 0.9"] == "" and rows.loc[1, "verdict"] == "not met"
    assert rows.loc[2, "verdict"] == "not yet" and rows.loc[1, "wall s per epoch (median)"] == 10.0


def test_trl_runs_it_and_reports_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'fr.db'}"
    assert main(["--db", db, "--runs-dir", "runs", "run", "fetchreach", "--budget", "tiny", "--seeds", "1"]) == 0
    capsys.readouterr()
    assert main(["--db", db, "report", "tables", "--only", "fetchreach", "--format", "json"]) == 0
    [table] = json.loads(capsys.readouterr().out)
    [row] = table["records"]
    assert (row["seed"], row["status"], row["epochs"]) == (0, "done", 2)  # the tiny budget's 2 epochs
    assert table["provenance"].startswith(f"experiments fetchreach · budget tiny · seeds 0 · store {db}")


@pytest.mark.slow
def test_learns_fetch_reach(tmp_path: Path) -> None:
    """The trust check of issue #4 at ``small`` (minutes on 2 cores): ≥ 90 % test success."""
    registry = load_registry(PACKAGED_REGISTRY)
    settings = registry.resolve_settings(registry.experiments["fetchreach"], "FetchReach", "small")
    recorder = MemoryRecorder()
    FAMILY.run(Job("fetchreach", "tactile", "FetchReach", 0, "small", settings, tmp_path / "run", tmp_path / "cache"),
               recorder)
    frame = recorder.frame()
    assert frame[frame["key"] == "test/success_rate"]["value"].max() >= 0.9
