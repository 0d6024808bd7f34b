"""The analyses seam: a family's named analyses beside its tables and figures, drawn by
``trl report tables|figures`` with the rest or alone with ``--only NAME``; an unknown name
is one line, exit 2, nothing written. A plug-in family built here (the synthetic workload)
declares three analyses; its runs are real runs of the synthetic family."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.families.base import (
    Analysis,
    Family,
    FamilyError,
    ReportData,
    ReportTable,
    analyses_of,
    check_family,
    lazy,
)
from tactile_rl.report.build import find_analyses, read_keys
from tactile_rl.report.figures import pyplot, save_figure
from tactile_rl.runner import synthetic


def _last_values(data: ReportData) -> list[ReportTable]:
    """The family's own table, per budget: each seed's last ``value``."""
    tables = []
    for budget, part in data.by_budget():
        last = part.joined().query("key == 'value'").sort_values("step").groupby("run_id").tail(1)
        tables.append(ReportTable(f"last value ({budget})", pd.DataFrame({"seed": last["seed"].tolist()}),
                                  part.provenance()))
    return tables


def _checksum_table(data: ReportData) -> list[ReportTable]:
    """An analysis's table: how many ``work_checksum`` rows each budget has (a key only the
    analysis declares)."""
    out = []
    for budget, part in data.by_budget():
        rows = part.metrics[part.metrics["key"] == "work_checksum"]
        out.append(ReportTable(f"checksum rows ({budget})", pd.DataFrame({"rows": [len(rows)]}), part.provenance()))
    return out


def _steps_figure(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    written = []
    for budget, part in data.by_budget():
        fig, ax = pyplot().subplots()
        values = part.joined().query("key == 'value'")
        ax.plot(values["step"], values["value"], ".")
        written.append(save_figure(fig, out_dir / f"probe_steps_{budget}.{fmt}", part.provenance()))
    return written


ANALYSES = {
    "checksum": Analysis("rows of work_checksum per budget", tables=_checksum_table, report_keys=("work_checksum",)),
    "steps": Analysis("value per step", figures=_steps_figure),
    "both": Analysis("value per step, and rows of work_checksum", tables=_checksum_table, figures=_steps_figure,
                     report_keys=("work_checksum",)),
}
PROBE = Family(name="probe", settings_type=synthetic.SyntheticSettings, run=synthetic.run, tables=_last_values,
               report_keys=("value",), tasks=("work",), analyses=lazy("tests.report.test_analyses:ANALYSES"))
"""A plug-in family with a table of its own, no figures of its own, and three analyses."""

REGISTRY = """
schema = 1
[families.probe.budgets.tiny]
steps = 3
[families.probe.budgets.small]
steps = 4
[families.probe.budgets.paper]
steps = 5

[[experiments]]
id = "P1"
family = "probe"
tasks = ["work"]
"""


@pytest.fixture
def probe(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> str:
    """A working directory with the probe family's registry and two done runs (seeds 0–1, tiny)."""
    monkeypatch.setenv("TRL_FAMILY_MODULES", "probe=tests.report.test_analyses:PROBE")
    registry = tmp_path / "experiments.toml"
    registry.write_text(REGISTRY)
    monkeypatch.setenv("TRL_EXPERIMENTS", str(registry))
    monkeypatch.setenv("TRL_DB", "sqlite:///results.db")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "P1", "--budget", "tiny", "--seeds", "2"]) == 0
    return "sqlite:///results.db"


def _json_titles(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return [t["title"] for t in json.loads(capsys.readouterr().out)]


def test_analyses_are_drawn_with_the_family_s_own_tables_and_figures(
        probe: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["report", "tables", "--family", "probe", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert [t["title"] for t in tables] == ["last value (tiny)", "checksum rows (tiny)", "checksum rows (tiny)"]
    # every table names experiment, budget, seeds and store
    assert {t["provenance"] for t in tables} == {"experiments P1 · budget tiny · seeds 0–1 · store sqlite:///results.db"}
    # the analysis's own key reached it through the store's filter: 3 steps × 2 seeds
    assert tables[1]["records"] == [{"rows": 6}]
    assert main(["report", "figures", "--family", "probe", "--out", "figs", "--format", "svg"]) == 0
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == ["probe_steps_tiny.svg"]  # "both" and "steps"
    assert "budget tiny · seeds 0–1 · store sqlite:///results.db" in (tmp_path / "figs" / "probe_steps_tiny.svg").read_text()


def test_only_draws_one_analysis(probe: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["report", "tables", "--only", "checksum", "--format", "json"]) == 0
    assert _json_titles(capsys) == ["checksum rows (tiny)"]  # not the family's own table
    assert main(["report", "figures", "--only", "both", "--out", "only", "--format", "png"]) == 0
    assert "wrote only/probe_steps_tiny.png" in capsys.readouterr().out
    assert [p.name for p in (tmp_path / "only").iterdir()] == ["probe_steps_tiny.png"]


def _builtin(kind: Literal["table", "figure"]) -> str:
    """The built-in families' analyses that draw ``kind``, as the error names them: ``headline
    (tactile), fetchpush (tactile), …`` (the families' own lists, which grow as studies do)."""
    found = find_analyses(kind)
    names = [f"{name} ({', '.join(fam for fam, _ in pairs)})" for name, pairs in found.items()
             if all(fam != "probe" for fam, _ in pairs)]
    assert "headline (tactile)" in names
    return ", ".join(names)


@pytest.mark.parametrize(("command", "message"), [
    (["report", "tables", "--only", "nope"],
     "error: --only 'nope' is not a named analysis that draws tables; choose one of {table}, "
     "checksum (probe), both (probe)"),
    (["report", "figures", "--only", "checksum", "--out", "never"],
     "error: --only 'checksum' is not a named analysis that draws figures; choose one of {figure}, "
     "steps (probe), both (probe)"),
    (["report", "figures", "--family", "probe", "--only", "headline", "--out", "never"],
     "error: --only 'headline' is not a named analysis of probe that draws figures; choose one of "
     "steps (probe), both (probe)"),
    (["report", "figures", "--family", "contour", "--only", "headline", "--out", "never"],
     "error: --only 'headline': no family of contour has a named analysis that draws figures"),
])
def test_an_unknown_name_is_one_line_exit_2_and_nothing_written(
        probe: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str], message: str) -> None:
    def files() -> list[str]:  # SQLite's -wal/-shm files come and go with its connections
        return sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("results.db"))

    capsys.readouterr()
    before = files()
    assert main(command) == 2
    out, err = capsys.readouterr()
    assert err == message.format(table=_builtin("table"), figure=_builtin("figure")) + "\n" and out == ""
    assert files() == before and not (tmp_path / "never").exists()  # no figures folder made


def test_the_store_reads_the_keys_of_the_family_and_of_its_analyses() -> None:
    assert read_keys(PROBE) == ("value", "work_checksum")
    assert read_keys(Family("bare", synthetic.SyntheticSettings, synthetic.run, tasks=("work",))) is None
    assert list(analyses_of(PROBE)) == ["checksum", "steps", "both"]
    assert analyses_of(Family("bare", synthetic.SyntheticSettings, synthetic.run, tasks=("work",))) == {}


def test_find_analyses_lists_each_name_with_its_families(probe: str) -> None:
    tables = find_analyses("table")  # the built-in families first, then the plug-ins
    names = list(tables)  # the built-ins' (tactile's headline, fetchpush, …), then the probe's
    assert names[-2:] == ["checksum", "both"] and "headline" in names
    assert [fam for fam, _ in tables["headline"]] == ["tactile"]
    assert list(find_analyses("figure", "probe")) == ["steps", "both"]


def _with(analyses: object) -> Family:
    return Family("probe", synthetic.SyntheticSettings, synthetic.run, tasks=("work",),
                  analyses=analyses)  # type: ignore[arg-type]


def _two_args(data: ReportData, extra: int) -> list[ReportTable]:
    return []


@pytest.mark.parametrize(("analyses", "message"), [
    (("checksum",), "analyses must be a mapping of name → Analysis, got tuple"),
    ({"../up": ANALYSES["steps"]}, "analysis name '../up' is not a safe name"),
    ({"none": Analysis("nothing")}, "analyses['none'] draws nothing: give it tables, figures or both"),
    ({"odd": Analysis("two arguments", tables=_two_args)},  # type: ignore[arg-type]
     "analyses['odd'].tables(data, extra) cannot be called with 1 positional argument(s)"),
    ({"keys": Analysis("bad keys", tables=_checksum_table, report_keys="work_checksum")},  # type: ignore[arg-type]
     "analyses['keys'].report_keys must be a tuple of str, got 'work_checksum'"),
    ({"plain": _checksum_table}, "analyses['plain'] is a function, not an Analysis(description, tables, figures)"),
    (lazy("tests.report.test_analyses:MISSING"), "analyses = lazy(tests.report.test_analyses:MISSING) cannot be loaded"),
])
def test_check_family_names_what_is_wrong_with_the_analyses(analyses: object, message: str) -> None:
    with pytest.raises(FamilyError, match="^family 'probe': .*") as caught:
        check_family(_with(analyses), resolve_lazy=True)
    assert message in str(caught.value)


def test_a_lazy_declaration_is_checked_only_when_resolved() -> None:
    check_family(_with(lazy("tests.report.test_analyses:MISSING")))  # not imported: trusted
    check_family(PROBE, resolve_lazy=True)
    with pytest.raises(FamilyError, match="analyses must be a mapping"):
        analyses_of(_with(lazy("tests.report.test_analyses:REGISTRY")))
