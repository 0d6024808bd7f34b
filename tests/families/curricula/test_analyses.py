"""The curricula analyses ``reach96`` (the Reach diagnosis, what ``scripts/curricula_reach96.py``
printed and drew) and ``trust`` (the trust check, what ``scripts/curricula_trust_check.py``
trained and drew, now the registry experiments ``trust-developed`` / ``trust-all``): on
hand-built report data with known values, and through ``trl run`` + ``trl report … --only``
on real tiny runs. The failures-by-target study (``studies/curricula_reach96_failures.py``)
bins on known episodes."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import matplotlib
import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.families.base import ReportData, check_family
from tactile_rl.families.curricula import FAMILY, analyses
from tactile_rl.families.curricula.settings import CurriculaSettings
from tactile_rl.report.build import find_analyses
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tests.families.curricula.test_report import svg_text
from tests.scripts import load_study


def _data(experiment: str = "phase1-developed") -> ReportData:
    """Two seeds of one experiment: 3 Reach updates each (seed 1's second update stopped by
    the KL rule after 2.5 of its 5 epochs), evaluations at 100, 200, 300 phase timesteps
    (chain steps 1,100, 1,200, 1,300: the phase started at chain step 1,000)."""
    settings = dataclasses.asdict(CurriculaSettings(curriculum="developed", phases=("reach",)))
    runs = pd.DataFrame({"run_id": [1, 2], "experiment": [experiment] * 2, "task": ["chain"] * 2, "seed": [0, 1],
                         "budget": ["paper"] * 2, "status": ["done", "running"], "settings": [settings] * 2})
    rows = []
    for run_id, epochs, success in ((1, [5, 5, 5], [0.5, 0.9, 0.8]), (2, [5, 2.5, 5], [0.1, 0.3, 0.85])):
        for i in range(3):
            step = 1_000 + 100 * (i + 1)
            for key, value in (("epochs_run", epochs[i]), ("approx_kl", 0.01 * (i + 1)), ("clip_fraction", 0.1),
                               ("explained_variance", 0.2 * i), ("grad_norm", 1.0), ("grad_norm_max", 2.0),
                               ("log_std", -0.1 * i), ("value_loss", 4.0), ("policy_loss", -0.02),
                               ("entropy_loss", -7.0), ("success_rate", success[i]),
                               ("success_final_step", success[i] / 2), ("mean_reward", 1.0),
                               ("timesteps", 100 * (i + 1)), ("train_cpu_s", 10.0 * (i + 1)), ("train_s", 20.0)):
                rows.append({"run_id": run_id, "step": step, "key": f"reach/{key}", "value": float(value), "wall_s": 0.0})
    return ReportData(runs, pd.DataFrame(rows), pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///hand.db")


def test_the_family_declares_both_and_they_name_the_registry_s_groups() -> None:
    check_family(FAMILY, "curricula", resolve_lazy=True)
    assert list(find_analyses("table", "curricula")) == ["reach96", "trust"]
    assert list(find_analyses("figure", "curricula")) == ["reach96", "trust"]
    groups = load_registry(PACKAGED_REGISTRY).groups()
    assert analyses.DIAGNOSED == (*groups["phase1"], *groups["reach96"])
    assert analyses.TRUST == tuple(groups["trust"])


def test_trust_runs_are_phase_1a_alone_at_the_machine_s_scale() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    small = registry.resolve_settings(registry.experiments["trust-developed"], "chain", "small")
    assert (small.curriculum, small.phases, small.n_envs, small.vec_env) == ("developed", ("reach",), 8, "dummy")
    assert (small.n_eval_envs, small.eval_episodes, small.evals_per_phase) == (10, 20, 10)
    assert small.timesteps["reach"] == 500_000  # the paper's Phase 1A
    assert registry.resolve_settings(registry.experiments["trust-all"], "chain", "paper").n_envs == 96


def test_update_summary_counts_epochs_and_the_kl_stops() -> None:
    data = _data()
    updates = analyses.per_update(data)
    assert list(updates["update"]) == [1, 2, 3, 1, 2, 3]
    row = analyses.update_summary(updates, analyses.update_epochs(data.runs)).iloc[0]
    assert row["seeds"] == 2 and row["updates"] == 3
    assert row["epochs_run"] == pytest.approx((5.0 + (12.5 / 3)) / 2)  # seed medians of means
    assert row["stopped_early"] == pytest.approx((0 + 1 / 3) / 2)
    assert row["first_stop"] == 2.0  # seed 0 never stopped, seed 1 at update 2: the median of one
    assert row["log_std_last"] == pytest.approx(-0.2) and row["value_over_policy"] == pytest.approx(200.0)
    unstopped = updates[updates["run_id"] == 1]
    assert analyses.update_summary(unstopped, analyses.update_epochs(data.runs)).iloc[0]["first_stop"] == "none"


def test_eval_summary_medians_and_never() -> None:
    row = analyses.eval_summary(_data()).iloc[0]
    assert row["final"] == pytest.approx(0.825) and row["best"] == pytest.approx(0.875)
    assert row["final_last_step"] == pytest.approx(0.4125)
    assert row["to_0.8"] == pytest.approx(250.0)  # seed 0 at 200, seed 1 at 300
    assert row["to_0.9"] == "not reached"  # seed 1 never reaches 0.9: half the seeds never did
    assert row["unfinished"] == 1 and row["finals"] == "0.80 0.85"


def test_the_diagnosis_tables_and_figure(tmp_path: Path) -> None:
    data = _data()
    updates, evals = analyses.reach96_tables(data)
    assert updates.title == "Reach diagnosis (paper) — PPO updates per experiment and phase, medians over seeds"
    assert evals.provenance.startswith("experiments phase1-developed · budget paper · seeds 0–1 · store sqlite:///hand.db"
                                       " · unfinished runs, as they stand: 1 running")
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # the figure's text kept as text
        [path] = analyses.reach96_figures(data, tmp_path, "svg")
    assert path.name == "curricula_reach96_reach_paper.svg"
    text = svg_text(path)
    assert "one line per run: phase1-developed" in text and "mean log σ after the update" in text
    assert "experiments phase1-developed · budget paper · seeds 0–1" in text  # the provenance stamp
    # an experiment outside the groups is not drawn
    assert analyses.reach96_tables(_data("developed")) == []


def test_the_trust_verdicts() -> None:
    data = _data("trust-developed")
    data.runs.loc[:, "settings"] = [dataclasses.asdict(CurriculaSettings(timesteps={
        "reach": 250, "reach_hold": 1, "grasp": 1, "pick_place": 1}))] * 2
    [table] = analyses.trust_tables(data)
    assert table.title == "Trust check (paper) — Reach success ≥ 0.9 within the phase's timesteps: 1 of 2 runs"
    rows = table.frame.set_index("seed")
    assert rows.loc[0, "first ≥ 0.9: timesteps"] == 200 and rows.loc[0, "first ≥ 0.9: training CPU s"] == 20.0
    assert rows.loc[0, "verdict"] == "met" and rows.loc[0, "of"] == 250
    assert rows.loc[1, "first ≥ 0.9: timesteps"] == "" and rows.loc[1, "verdict"] == "not yet"  # still running
    assert rows.loc[1, "final success"] == 0.85 and rows.loc[1, "best"] == 0.85


def test_trl_runs_them_and_reports_them_alone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'c.db'}"
    assert main(["--db", db, "--runs-dir", "runs", "run", "trust-developed", "phase1-developed", "--budget", "tiny",
                 "--seeds", "1"]) == 0
    capsys.readouterr()
    assert main(["--db", db, "report", "tables", "--only", "trust", "--format", "json"]) == 0
    [trust] = json.loads(capsys.readouterr().out)
    [record] = trust["records"]
    assert record["experiment"] == "trust-developed" and record["timesteps"] == record["of"] == 32
    assert record["verdict"] in {"met", "not met"}
    assert main(["--db", db, "report", "tables", "--only", "reach96", "--format", "json"]) == 0
    updates, evals = json.loads(capsys.readouterr().out)
    assert [(r["experiment"], r["phase"]) for r in updates["records"]] == [
        ("phase1-developed", "reach"), ("phase1-developed", "reach_hold")]
    assert {r["experiment"] for r in evals["records"]} == {"phase1-developed"}  # not the trust run
    assert main(["--db", db, "report", "figures", "--only", "reach96", "--out", "figs", "--format", "svg"]) == 0
    assert main(["--db", db, "report", "figures", "--only", "trust", "--out", "figs", "--format", "svg"]) == 0
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "curricula_reach96_reach_hold_tiny.svg", "curricula_reach96_reach_tiny.svg", "curricula_trust_tiny.svg"]


def test_failures_bin_by_azimuth_around_the_joint_stop_and_height() -> None:
    study = load_study("curricula_reach96_failures")
    frame = pd.DataFrame({
        "azimuth": [0.0, 0.1, math.pi - 0.05, -math.pi + 0.05, math.pi / 2],
        "height": [0.11, 0.24, 0.16, 0.16, 0.20],
        "success": [1.0, 1.0, 0.0, 0.0, 1.0], "success_final_step": [1.0, 0.0, 0.0, 0.0, 1.0],
        "closest_m": [0.01] * 5,
    })
    table = study.bin_failures(frame).set_index("azimuth (deg)")
    assert table.loc["+0", "episodes"] == 2 and table.loc["+0", "success"] == 1.0
    assert table.loc["+0", "last step"] == 0.5
    assert table.loc["+180", "episodes"] == 2 and table.loc["+180", "success"] == 0.0  # both sides of ±π
    assert table.loc["+180", "h 0.15–0.20 m"] == "0.00 (2)"
    assert table.loc["+90", "h 0.20–0.25 m"] == "1.00 (1)"
    assert table["episodes"].sum() == 5


def test_a_store_rebuilt_from_trust_csvs_reports_their_evaluations(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """``studies/csv_store.py trust``: the committed CSVs' two forms (the first without
    ``curriculum`` and ``n_envs``: developed, 8 envs) into a new store, read back by the analysis."""
    old = tmp_path / "trust.csv"
    pd.DataFrame({"seed": [0, 0], "timesteps": [49152.0, 102400.0], "success_rate": [0.5, 0.95],
                  "mean_reward": [1.0, 2.0], "train_s": [30.0, 70.0], "fps": [1.0, 1.0]}).to_csv(old, index=False)
    new = tmp_path / "all.csv"
    pd.DataFrame({"curriculum": ["all", "all"], "n_envs": [96, 96], "seed": [1, 1], "timesteps": [49152.0, 540672.0],
                  "success_rate": [0.0, 0.35], "mean_reward": [0.0, 0.0], "train_s": [40.0, 400.0],
                  "fps": [1.0, 1.0]}).to_csv(new, index=False)
    study = load_study("csv_store")
    db = f"sqlite:///{tmp_path / 'rebuilt.db'}"
    assert study.main(["trust", str(old), str(new), "--db", db]) == 0
    assert capsys.readouterr().out.startswith("wrote 2 trust runs (1, 2) into")
    capsys.readouterr()
    assert main(["--db", db, "report", "tables", "--only", "trust", "--format", "json"]) == 0
    small, paper_table = json.loads(capsys.readouterr().out)
    assert small["title"].startswith("Trust check (small)") and paper_table["title"].startswith("Trust check (paper)")
    [row] = small["records"]
    assert (row["experiment"], row["seed"], row["first ≥ 0.9: timesteps"], row["verdict"]) == (
        "trust-developed", 0, 102400, "met")
    assert row["first ≥ 0.9: training wall s"] == 70.0 and row["training CPU s"] == ""  # the CSV has no CPU
    [row] = paper_table["records"]
    assert (row["experiment"], row["final success"], row["timesteps"], row["verdict"]) == (
        "trust-all", 0.35, 540672, "not met")
    # again into the same store: refused, nothing added
    assert study.main(["trust", str(old), "--db", db]) == 2
    assert "already holds trust runs (1, 2)" in capsys.readouterr().err
    # one seed in two CSVs: refused
    assert study.main(["trust", str(old), str(old), "--db", f"sqlite:///{tmp_path / 'twice.db'}"]) == 2
    assert "trust-developed seed 0 at small is in two of the CSVs" in capsys.readouterr().err
