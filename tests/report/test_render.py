"""Table output through pandas' writers: our cell text, the provenance and the note in every format."""

from __future__ import annotations

import csv
import io
import json

import pandas as pd

from tactile_rl.families.base import ReportTable
from tactile_rl.report.compare import ComparedTable
from tactile_rl.report.render import to_csv, to_json, to_latex, to_markdown

TABLE = ReportTable(
    title="Table 1 — rewards & quarters",
    frame=pd.DataFrame({"learner": ["Q", "C|LUP"], "q_1": [1234.5, float("nan")], "n": [12345.0, 3.0]}),
    provenance="experiments Q · budget tiny · seeds 0–1 · store sqlite:///r_1.db",
    note="paper: 50 % of trials\nsecond line",
)


def test_markdown_keeps_cell_text_escapes_pipes_and_carries_provenance_and_note() -> None:
    assert to_markdown([TABLE]) == (
        "### Table 1 — rewards & quarters\n\n"
        "| learner   |      q_1 |      n |\n"
        "|:----------|---------:|-------:|\n"
        "| Q         | 1.23e+03 | 12,345 |\n"  # our 3 significant digits, not re-read as a number
        "| C\\|LUP    |      nan |      3 |\n\n"
        "_experiments Q · budget tiny · seeds 0–1 · store sqlite:///r_1.db_\n\n"
        "paper: 50 % of trials\nsecond line\n\n"
    )


def test_csv_has_title_provenance_and_note_as_comments_then_the_rows() -> None:
    block = (
        "# Table 1 — rewards & quarters\n"
        "# experiments Q · budget tiny · seeds 0–1 · store sqlite:///r_1.db\n"
        "# paper: 50 % of trials\n# second line\n"
        'learner,q_1,n\nQ,1.23e+03,"12,345"\nC|LUP,nan,3\n'
    )
    text = to_csv([TABLE, TABLE])
    assert text == block + "\n" + block
    rows = list(csv.reader(io.StringIO("".join(line for line in block.splitlines(True) if not line.startswith("#")))))
    assert rows == [["learner", "q_1", "n"], ["Q", "1.23e+03", "12,345"], ["C|LUP", "nan", "3"]]


def test_latex_escapes_cells_headers_and_caption_and_keeps_the_note() -> None:
    text = to_latex([TABLE])
    assert text.startswith("\\begin{table}[ht]\n\\centering\n\\caption{Table 1 — rewards \\& quarters. ")
    assert "store sqlite:///r\\_1.db. paper: 50 \\% of trials" in text
    assert "learner & q\\_1 & n \\\\" in text
    assert "Q & 1.23e+03 & 12,345 \\\\" in text and "C|LUP & nan & 3 \\\\" in text
    assert "\\begin{tabular}{lll}" in text and "\\toprule" in text and text.rstrip().endswith("\\end{table}")


def test_json_keeps_values_as_numbers_and_nan_as_null() -> None:
    (payload,) = json.loads(to_json([TABLE]))
    assert payload["note"] == TABLE.note and payload["columns"] == ["learner", "q_1", "n"]
    assert payload["rows"] == [["Q", 1234.5, 12345.0], ["C|LUP", None, 3.0]]


SHOWN = ComparedTable(
    title="Table 9 — basis and what it shows",
    frame=pd.DataFrame({"learner": ["Q", "CLUP"], "paper": [180.0, 241.0],
                        "basis": ["not yet measured", "reduced scale"], "median": [float("nan"), 7.0]}),
    provenance="experiments CLUP · budget tiny · seeds 0 · store sqlite:///r.db",
    note="a note",
    shows="total reward: Q not run (paper 180), CLUP 7 (paper 241)",
)


def test_a_row_not_yet_measured_prints_not_run_and_every_format_carries_what_it_shows() -> None:
    markdown = to_markdown([SHOWN])
    assert "| Q         |     180 | not yet measured |  not run |" in markdown
    assert "| CLUP      |     241 | reduced scale    |        7 |" in markdown
    assert "\nWhat this shows: total reward: Q not run (paper 180), CLUP 7 (paper 241)\n\na note\n" in markdown
    assert "# What this shows: total reward" in to_csv([SHOWN])
    assert "What this shows: total reward" in to_latex([SHOWN])
    (payload,) = json.loads(to_json([SHOWN]))
    assert payload["shows"] == SHOWN.shows and payload["records"][0]["median"] is None
    assert payload["records"][0]["basis"] == "not yet measured"
    (plain,) = json.loads(to_json([TABLE]))
    assert plain["shows"] == ""  # a plain ReportTable has nothing to show
    assert "What this shows" not in to_markdown([TABLE])
