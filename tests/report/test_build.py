"""Reports gathered from a real store through the CLI: the registry's budget order, the store
named as given, and output folders whose names hold braces."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.families.base import Family, ReportData, ReportTable
from tactile_rl.runner import synthetic
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tactile_rl.store import RunStatus, Store


def _words(text: str) -> str:
    """Help text as words: rich's boxes and line breaks taken out."""
    return " ".join(text.replace("│", " ").split())


def _last_values(data: ReportData) -> list[ReportTable]:
    """One table per budget, in the order ``by_budget`` gives: each run's last ``value``."""
    tables = []
    for budget, part in data.by_budget():
        last = part.joined().sort_values("step").groupby("run_id").tail(1)
        frame = pd.DataFrame({"seed": last["seed"].tolist(), "value": last["value"].tolist()})
        tables.append(ReportTable(f"last value ({budget})", frame, part.provenance()))
    return tables


ORDERED = Family(name="ordered", settings_type=synthetic.SyntheticSettings, run=synthetic.run,
                 tables=_last_values, report_keys=("value",), tasks=("work",))
"""A plug-in family: the synthetic workload with a table per budget."""

MEDIUM = """
schema = 1
budgets = ["tiny", "small", "medium", "paper"]
[families.ordered.budgets.tiny]
steps = 3
[families.ordered.budgets.small]
steps = 4
[families.ordered.budgets.medium]
steps = 5
[families.ordered.budgets.paper]
steps = 6

[[experiments]]
id = "S1"
family = "ordered"
tasks = ["work"]
"""


@pytest.fixture
def medium(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """A working directory whose registry declares a fourth budget, medium, between small
    and paper, for a plug-in family; the store is the relative ``sqlite:///results.db``."""
    monkeypatch.setenv("TRL_FAMILY_MODULES", "ordered=tests.report.test_build:ORDERED")
    registry = tmp_path / "experiments.toml"
    registry.write_text(MEDIUM)
    monkeypatch.setenv("TRL_EXPERIMENTS", str(registry))
    monkeypatch.setenv("TRL_DB", "sqlite:///results.db")
    monkeypatch.chdir(tmp_path)
    return registry


def test_a_fourth_budget_is_listed_run_and_reported_in_the_registry_s_order(
    capsys: pytest.CaptureFixture[str], medium: Path, tmp_path: Path
) -> None:
    assert main(["list"]) == 0
    assert "budgets, in order: tiny, small, medium, paper" in capsys.readouterr().out
    assert main(["run", "--help"]) == 0
    assert "tiny | small | medium | paper" in _words(capsys.readouterr().out)  # the plug-in's budgets, from the registry
    assert main(["report", "tables", "--help"]) == 0
    assert "contour | tactile | curricula | ordered" in _words(capsys.readouterr().out)
    for budget in ("paper", "medium", "tiny", "small"):  # stored in this order: ids 1–4
        assert main(["run", "S1", "--budget", budget]) == 0
    capsys.readouterr()
    assert main(["report", "tables", "--family", "ordered", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert [t["title"] for t in tables] == [f"last value ({b})" for b in ("tiny", "small", "medium", "paper")]
    medium_table = tables[2]
    # the store as given: relative, not this machine's absolute path
    assert medium_table["provenance"] == "experiments S1 · budget medium · seeds 0 · store sqlite:///results.db"
    assert str(tmp_path) not in json.dumps(tables)
    steps = load_registry(medium).expand(["S1"], [0], "medium")[0].settings["steps"]
    store = Store.open("sqlite:///results.db")
    [run] = [r for r in store.list_runs() if r.budget == "medium"]
    assert medium_table["records"] == [{"seed": 0, "value": store.last_metrics(run.id)["value"][1]}]
    assert store.last_metrics(run.id)["value"][0] == steps - 1
    store.close()


def test_reports_draw_only_the_newest_settings_of_an_experiment_and_say_how_many_runs_they_left_out(
    capsys: pytest.CaptureFixture[str], medium: Path
) -> None:
    assert main(["run", "S1", "--budget", "tiny", "--seeds", "2"]) == 0
    medium.write_text(MEDIUM.replace('tasks = ["work"]', 'tasks = ["work"]\nsettings = { increment = "uniform" }'))
    capsys.readouterr()
    assert main(["run", "S1", "--budget", "tiny", "--seed", "0"]) == 0  # the edited registry: new settings
    out = _words(capsys.readouterr().out)
    assert ("note: S1: the store holds earlier runs of these seeds with other settings (increment); "
            "the new settings run anew") in out
    store = Store.open("sqlite:///results.db")
    runs = store.list_runs()
    assert [(r.seed, r.settings["increment"]) for r in runs] == [(0, "normal"), (1, "normal"), (0, "uniform")]
    newest = store.last_metrics(runs[2].id)["value"][1]
    store.close()
    assert main(["report", "tables", "--family", "ordered", "--format", "json"]) == 0
    [table] = json.loads(capsys.readouterr().out)
    # Seed 1 ran only under the old settings: left out with the old seed 0, never mixed in.
    assert table["records"] == [{"seed": 0, "value": newest}]
    assert table["provenance"] == ("experiments S1 · budget tiny · seeds 0 · store sqlite:///results.db"
                                   " · 2 runs of older settings left out")
    assert main(["run", "S1", "--budget", "tiny", "--seed", "0"]) == 0  # nothing new to say
    assert "note:" not in capsys.readouterr().out
    # Settings queued but not run yet: a run that has logged nothing does not displace them.
    medium.write_text(MEDIUM.replace('tasks = ["work"]', 'tasks = ["work"]\nsettings = { increment = "uniform", steps = 7 }'))
    assert main(["queue", "S1", "--budget", "tiny", "--seed", "0"]) == 0
    assert "other settings (steps)" in _words(capsys.readouterr().out)
    assert main(["report", "tables", "--family", "ordered", "--format", "json", "--include-unfinished"]) == 0
    [table] = json.loads(capsys.readouterr().out)
    assert table["records"] == [{"seed": 0, "value": newest}]


def test_a_real_family_s_report_leaves_out_the_runs_of_an_edited_experiment_s_older_settings(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    registry = tmp_path / "experiments.toml"
    text = PACKAGED_REGISTRY.read_text()
    registry.write_text(text)
    monkeypatch.setenv("TRL_EXPERIMENTS", str(registry))
    monkeypatch.setenv("TRL_DB", "sqlite:///results.db")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "Q", "--budget", "tiny", "--seed", "0"]) == 0
    edited = text.replace('settings = { learner = "q" }', 'settings = { learner = "q", alpha = 0.5 }')
    assert edited != text
    registry.write_text(edited)
    capsys.readouterr()
    assert main(["run", "Q", "--budget", "tiny", "--seed", "0"]) == 0
    assert "note: Q: the store holds earlier runs of these seeds with other settings (alpha)" in _words(
        capsys.readouterr().out)
    assert main(["report", "tables", "--family", "contour", "--format", "json"]) == 0
    tables = {t["title"]: t for t in json.loads(capsys.readouterr().out)}
    quarters = tables["Table 1 — sum of rewards for each quarter of learning"]
    assert quarters["provenance"].endswith("store sqlite:///results.db · 1 run of older settings left out")
    assert {r["seeds"] for r in quarters["records"] if r["learner"] == "Q"} == {1.0}
    # The classifier's settings did not change: its one run is drawn, and the table that
    # names both experiments counts only Q's older run.
    classifier = next(t for title, t in tables.items() if title.startswith("Classifier accuracy"))
    assert classifier["provenance"] == ("experiments Q, classifier · budget tiny · seeds 0 · store "
                                        "sqlite:///results.db · 1 run of older settings left out")


SCRATCH_ROWS = [(step, key, value, 0.0) for i, step in enumerate((64, 128)) for key, value in (
    ("pick_place/success_rate", 0.25 * i), ("pick_place/mean_reward", -300.0 + i), ("pick_place/timesteps", step),
    ("pick_place/train_s", 5.0 * (i + 1)), ("chain/timesteps", step), ("chain/train_s", 5.0 * (i + 1)))]
"""What a tiny scratch run logs at its two evaluations (the keys Figure 6 reads)."""


def test_curricula_figures_go_into_a_folder_named_with_braces_naming_the_store_as_given(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """`--out 'figs{v2}'` was a KeyError traceback (str.format on the whole path); a figure's
    provenance, drawn and in its metadata, names a relative store as it was given."""
    monkeypatch.delenv("TRL_EXPERIMENTS", raising=False)
    monkeypatch.delenv("TRL_FAMILY_MODULES", raising=False)
    monkeypatch.chdir(tmp_path)
    store = Store.open("sqlite:///results.db")
    store.enqueue(load_registry(PACKAGED_REGISTRY).expand(["scratch"], [0], "tiny"))
    run = store.claim_next("w1")
    assert run is not None
    store.write_metrics(run.lease, SCRATCH_ROWS)
    assert store.finish(run.lease, RunStatus.DONE)
    store.close()
    for fmt in ("svg", "png"):
        code = main(["--db", "sqlite:///results.db", "report", "figures", "--family", "curricula",
                     "--out", "figs{v2}", "--format", fmt])
        out, err = capsys.readouterr()
        assert (code, err) == (0, ""), err
        written = tmp_path / "figs{v2}" / f"curricula_fig6_scratch_tiny.{fmt}"
        assert f"wrote figs{{v2}}/{written.name}" in out
    provenance = "experiments scratch · budget tiny · seeds 0 · store sqlite:///results.db"
    svg = (tmp_path / "figs{v2}" / "curricula_fig6_scratch_tiny.svg").read_text()
    assert provenance in svg and str(tmp_path) not in svg
    from PIL import Image

    with Image.open(tmp_path / "figs{v2}" / "curricula_fig6_scratch_tiny.png") as png:
        assert png.info["Description"] == provenance
