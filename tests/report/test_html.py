"""``trl report html`` on a store of a plug-in family: its page from its own tables, and the pages
of the built-in studies that have no runs there, which say so instead of drawing empty tables."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.report.compare import ComparedTable
from tactile_rl.report.html import with_code
from tests.report.test_build import medium  # noqa: F401 - the fixture


def test_a_plug_in_study_gets_its_page_and_the_studies_without_runs_say_so(
        capsys: pytest.CaptureFixture[str], medium: Path, tmp_path: Path) -> None:  # noqa: F811
    assert main(["run", "S1", "--budget", "tiny"]) == 0
    capsys.readouterr()
    assert main(["report", "html", "--out", "site"]) == 0
    out = capsys.readouterr().out
    assert "wrote site/ordered/index.html (1 table, 0 figures)" in out
    assert "wrote site/contour/index.html (no runs in this store yet)" in out
    page = (tmp_path / "site" / "ordered" / "index.html").read_text()
    assert '<table class="report-table">' in page and "last value (tiny)" in page
    assert "What is missing" not in page  # a plug-in declaring no PAPER_PARTS lacks nothing
    assert "experiments S1 · budget tiny · seeds 0 · store sqlite:///results.db · code trl " in page
    contour = (tmp_path / "site" / "contour" / "index.html").read_text()
    assert "No runs of this study in the store yet" in contour and "report-table" not in contour
    assert "not yet measured</span> Table 1 (table: sum of rewards" in contour
    index = (tmp_path / "site" / "index.html").read_text()
    assert '<a href="ordered/index.html">' in index and '<a href="contour/index.html">' in index

    # again: the page is rewritten whole, no figure of an earlier build left beside it
    stale = tmp_path / "site" / "ordered" / "old.png"
    stale.write_bytes(b"")
    assert main(["report", "html", "--out", "site", "--family", "ordered"]) == 0
    assert not stale.exists()
    assert main(["report", "html", "--out", "site", "--family", "nope"]) == 2


def test_a_provenance_line_gains_the_code_version_of_the_runs_it_names() -> None:
    runs = pd.DataFrame({"experiment": ["E1", "E2", "E1"], "budget": ["tiny", "tiny", "small"],
                         "package_version": ["0.1.0", "0.1.0", "0.0.9"], "git_revision": ["abc", "abc", None]})
    line = "experiments E1, E2 · budget tiny · seeds 0 · store sqlite:///r.db"
    assert with_code(line, runs) == line + " · code trl 0.1.0 @ abc"
    assert with_code(line + " · code trl 9", runs) == line + " · code trl 9"
    assert with_code("", runs) == ""


def test_a_table_s_cells_carry_their_row_s_basis() -> None:
    from tactile_rl.report.html import _table_view

    table = ComparedTable("Table 1 — t", pd.DataFrame({
        "learner": ["Q", "Q-decay"], "paper": [180.0, float("nan")], "basis": ["reduced scale", ""],
        "median": [9.0, 8.0], "seeds": [1.0, 1.0]}), "experiments Q · budget tiny · seeds 0 · store s", shows="s")
    view = _table_view(table, pd.DataFrame())
    q, decay = view.rows
    assert [c.kind for c in q] == ["label", "paper", "basis", "ours", "context"]
    assert q[3].css == "cell-ours num basis-reduced-scale" and q[3].hint.startswith("reduced scale: ")
    assert decay[1].text == "–" and decay[1].hint == "no value in the paper" and decay[3].basis == ""
    assert view.bases == ["reduced scale"]
