"""`trl run E1 E4 --task Egg --budget tiny --seeds 2`, then `trl report tables` / `figures`
for the tactile family, through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tactile_rl.cli import main


def test_tactile_tiny_end_to_end(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    assert main(["--db", db, "run", "E1", "E4", "--task", "Egg", "--budget", "tiny", "--seeds", "2"]) == 0
    assert capsys.readouterr().out.count(": done in") == 4  # E1 and E4 × 2 seeds

    assert main(["--db", db, "report", "tables", "--family", "tactile", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert [t["title"].split(" — ")[0] for t in tables] == ["Table 4", "Table 5"]
    for t in tables:
        assert t["provenance"] == f"experiments E1, E4 · budget tiny · seeds 0–1 · store {db}"
    level = tables[0]
    rows = [dict(zip(level["columns"], row, strict=True)) for row in level["rows"]]
    egg = {r["experiment"]: r for r in rows if r["task"] == "Egg"}
    assert egg["E1"]["paper_level"] == 0.82 and egg["E4"]["paper_level"] == 0.85
    assert egg["E4"]["seeds"] == 2 and egg["E4"]["epochs"] == 2  # the tiny budget: 2 epochs
    # tiny runs do not learn: "no learning" (nan → null) rather than a level of 0
    assert egg["E4"]["level"] is None or 0.0 < egg["E4"]["level"] <= 1.0
    assert "centred window: the epoch ± 2" in tables[1]["note"]
    # a report option: the smoothing window moves, nothing else is asked of the runs
    assert main(["--db", db, "report", "tables", "--family", "tactile", "--format", "json",
                 "--option", "smoothing=trailing"]) == 0
    trailing = json.loads(capsys.readouterr().out)
    assert "trailing window: the epoch and the 4 before" in trailing[1]["note"]
    assert [t["provenance"] for t in trailing] == [t["provenance"] for t in tables]

    figures = tmp_path / "figures"
    assert main(["--db", db, "report", "figures", "--family", "tactile", "--out", str(figures),
                 "--format", "svg"]) == 0
    written = sorted(p.name for p in figures.glob("*.svg"))
    assert written == ["tactile_fig4_success_rate_tiny.svg", "tactile_fig5_mean_q_tiny.svg"]
    assert all("budget tiny" in (figures / name).read_text() for name in written)


def test_e11_runs_after_the_e4_run_it_needs_and_shows_the_link(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    assert main(["--db", db, "run", "E11", "--task", "Egg", "--budget", "tiny", "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    assert "E4/Egg/seed0/tiny: done" in out and "E11/Egg/seed0/tiny: done" in out
    assert out.index("E4/Egg/seed0/tiny: done") < out.index("E11/Egg/seed0/tiny: done")
    assert main(["--db", db, "show", "2"]) == 0
    shown = capsys.readouterr().out
    assert "E11/Egg/seed0/tiny" in shown and "needs run 1 E4/Egg/seed0/tiny (done), checkpoint" in shown
    assert main(["--db", db, "show", "1"]) == 0
    assert "needed by run 2 E11/Egg/seed0/tiny (done)" in capsys.readouterr().out
    assert main(["--db", db, "status", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["runs"]
    assert [(r["experiment"], r["needs"]) for r in rows] == [("E11", ["E4"]), ("E4", [])]
    # Again: both done, nothing runs; the E4 run is reused, not retrained.
    assert main(["--db", db, "run", "E11", "--task", "Egg", "--budget", "tiny", "--seeds", "1"]) == 0
    assert "2 run(s) already done" in capsys.readouterr().out
    assert main(["--db", db, "report", "tables", "--family", "tactile", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert [t["title"].split(" — ")[0] for t in tables] == ["Table 4", "Table 5", "Table 8"]


@pytest.mark.parametrize(("option", "said"), [
    ("smoothing=leading", "error: --option smoothing='leading': tactile's smoothing is one of centred, trailing ("),
    ("colour=red", "error: --option colour: no report option of that name; report options: smoothing (tactile): "
                   "centred | trailing"),
    ("smoothing", "error: --option 'smoothing': expected NAME=VALUE, e.g. smoothing=trailing; report options: "),
])
@pytest.mark.parametrize("command", [["tables"], ["figures"], ["html"]])
def test_a_bad_report_option_is_one_line_and_exit_2_before_the_store_is_read(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, option: str, said: str, command: list[str]) -> None:
    db = tmp_path / "results.db"
    out = ["--out", str(tmp_path / "out")] if command != ["tables"] else []
    assert main(["--db", f"sqlite:///{db}", "report", *command, *out, "--option", option]) == 2
    err = capsys.readouterr().err
    assert err.startswith(said) and err.count("\n") == 1, err
    assert not db.exists() and not (tmp_path / "out").exists()
