"""The synthetic family as the template a new family copies: its settings check themselves as
every family's do, its report reads only the keys it declares, and its figures carry their
provenance."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.families.base import Job, MemoryRecorder, ReportData, check_family
from tactile_rl.runner import synthetic as template
from tactile_rl.runner.synthetic import FAMILY, SyntheticSettings
from tactile_rl.specs import SpecError, load_registry
from tests.families.report_keys import assert_tables_read_only_declared_keys, declared_only

SOURCE = "sqlite:///test.db"


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> ReportData:
    """Two seeds of each increment at tiny and one at small, every key they logged."""
    tmp = tmp_path_factory.mktemp("synthetic-report")
    runs, metrics = [], []
    plan = [("S1", "normal", 0, "tiny"), ("S1", "normal", 1, "tiny"), ("U", "uniform", 0, "tiny"),
            ("U", "uniform", 1, "tiny"), ("S1", "normal", 0, "small")]
    for run_id, (exp, increment, seed, budget) in enumerate(plan, start=1):
        settings = SyntheticSettings(steps=12, increment=increment)  # type: ignore[arg-type]
        recorder = MemoryRecorder()
        (tmp / str(run_id)).mkdir()
        FAMILY.run(Job(exp, "synthetic", "work", seed, budget, settings, tmp / str(run_id), tmp), recorder)
        frame = recorder.frame()
        frame.insert(0, "run_id", run_id)
        metrics.append(frame)
        runs.append({"run_id": run_id, "experiment": exp, "task": "work", "seed": seed, "budget": budget,
                     "status": "done", "settings": dataclasses.asdict(settings)})
    return ReportData(pd.DataFrame(runs), pd.concat(metrics, ignore_index=True),
                      pd.DataFrame(columns=["run_id", "kind", "path"]), SOURCE)


def test_the_template_meets_the_contract_with_every_hook() -> None:
    assert check_family(FAMILY, "synthetic", resolve_lazy=True) is FAMILY
    for hook in ("tables", "figures", "report_keys", "resources", "work", "short_settings", "costs"):
        assert getattr(FAMILY, hook) is not None, hook
    assert FAMILY.summary_keys and FAMILY.report_keys is template.REPORT_KEYS


def test_its_report_reads_only_the_keys_it_declares(logged: ReportData) -> None:
    assert_tables_read_only_declared_keys(FAMILY, logged)


def test_the_table_is_ours_beside_the_reference_per_budget(logged: ReportData) -> None:
    data = declared_only(logged, template.REPORT_KEYS)
    tables = template.tables(data)
    assert [t.title for t in tables] == ["Synthetic — spread of a step's increment (tiny)",
                                         "Synthetic — spread of a step's increment (small)"]
    tiny = tables[0].frame.set_index("experiment")
    assert tiny.loc["S1", "runs"] == 2 and tiny.loc["S1", "steps"] == 12
    assert (tiny["paper_step_sd"] == template.PAPER_STEP_SD).all()
    values = data.joined(["U"])
    values = values[values["budget"] == "tiny"].sort_values(["run_id", "step"])
    increments = np.concatenate([np.diff(g["value"].to_numpy(), prepend=0.0) for _, g in values.groupby("run_id")])
    assert np.all(np.abs(increments) <= math.sqrt(3.0))  # uniform on [−√3, √3]
    assert tiny.loc["U", "step_sd"] == pytest.approx(float(np.std(increments)))
    assert tables[0].provenance == f"experiments S1, U · budget tiny · seeds 0–1 · store {SOURCE}"


def test_its_figures_are_written_per_budget_with_provenance(logged: ReportData, tmp_path: Path) -> None:
    paths = template.figures(declared_only(logged, template.REPORT_KEYS), tmp_path, "svg")
    assert [p.name for p in paths] == ["synthetic_value_tiny.svg", "synthetic_value_small.svg"]
    assert "budget tiny" in paths[0].read_text() and SOURCE in paths[0].read_text()


@pytest.mark.parametrize(("fields", "message"), [
    ({"increment": "poisson"}, "increment must be one of 'normal', 'uniform', got 'poisson'"),
    ({"steps": 0}, "steps = 0: must be at least 1"),
    ({"work": -1}, "work = -1: must be ≥ 0"),
    ({"cpus": 0.0}, "cpus = 0.0: must be > 0"),
])
def test_its_settings_check_themselves(fields: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SyntheticSettings(**fields)  # type: ignore[arg-type]


def test_a_bad_choice_fails_when_the_registry_loads(synthetic: Path) -> None:
    synthetic.write_text(synthetic.read_text() + '\n[[experiments]]\nid = "P"\nfamily = "synthetic"\n'
                         'tasks = ["work"]\nsettings = { increment = "poisson" }\n')
    with pytest.raises(SpecError, match="increment"):
        load_registry(synthetic)
