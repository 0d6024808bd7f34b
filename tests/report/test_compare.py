"""The basis of each row, the "what this shows" lines, the paper's parts a report lacks, and no
rows or figures that pass off an experiment that never ran as measured."""

from __future__ import annotations

import html
import re
from pathlib import Path

import pandas as pd

from tactile_rl.families.base import ReportData
from tactile_rl.families.curricula import figures, report
from tactile_rl.report.compare import (
    PaperPart,
    missing_parts,
    not_run_note,
    number,
    scale_basis,
    shows_of,
)
from tests.families.curricula.test_report import _data


def test_scale_basis_number_and_the_not_run_note() -> None:
    assert scale_basis("paper") == "emergent" and scale_basis("tiny") == "reduced scale"
    assert scale_basis("paper", full=False) == "reduced scale"
    assert scale_basis("tiny", calibrated=True) == "calibrated"
    assert [number(v) for v in (130.0, 0.4125, 1750.0, 17500.0, float("nan"))] == ["130", "0.412", "1750",
                                                                                  "17,500", "nan"]
    assert not_run_note(["Q", "CLUP", "Q-decay"], ["CLUP"]) == " Not run: Q, Q-decay (not shown)."
    assert not_run_note(["Q"], ["Q"]) == ""


def test_missing_parts_names_what_no_table_or_figure_draws_and_what_a_drawn_one_lacks() -> None:
    parts = (PaperPart("Table 4", "table", "levels", ("E1", "E2", "E3")),
             PaperPart("Table 8", "table", "E11", ("E11",)),
             PaperPart("Fig. 1", "figure", "phase 1", ("all",)))
    headings = ["Table 4 — success-rate convergence level", "Fig. 1 (phase 1 at 96 envs) — Phase 1A"]
    missing = missing_parts(parts, headings, ["E1", "E2", "all"])
    assert [(p.name, lacking) for p, lacking in missing] == [("Table 4", ["E3"]), ("Table 8", ["E11"])]
    assert not PaperPart("Table 1", "table", "", ()).matches("Table 10 — other")


def test_a_part_drawn_from_another_set_of_experiments_names_what_that_set_lacks() -> None:
    fig2 = PaperPart("Fig. 2", "figure", "Grasp", ("all", "developed"),
                     alternatives=(("phase23-all", "phase23-developed"),))
    drawn = ["Fig. 2 (96 envs, tiny) — Phase 2 (Grasp)"]
    # drawn from the 96-env study with both of its runs: nothing lacking, nothing said
    assert missing_parts([fig2], drawn, ["phase23-all", "phase23-developed"]) == []
    # one of that study's runs missing: that one named, not the whole chains never run
    assert missing_parts([fig2], drawn, ["phase23-developed"]) == [(fig2, ["phase23-all"])]
    # nothing run: the first set is named
    assert missing_parts([fig2], [], []) == [(fig2, ["all", "developed"])]


def test_curricula_rows_say_their_basis_and_the_tables_what_they_show() -> None:
    small = report.tables(_data("small"))
    assert set(small[0].frame["basis"]) == {"reduced scale"}
    paper_tables = report.tables(_data("paper"))
    assert set(paper_tables[0].frame["basis"]) == {"emergent"}
    ratios = paper_tables[1].frame.set_index("phase")
    assert ratios.loc["reach", "basis"] == "emergent"
    assert shows_of(paper_tables[1]) == ("developed / all training CPU time (CPU seconds here, wall-clock in the "
                                         "paper): Phase 1A (Reach) 0.25 (windows not recorded) (paper ≈ 1/5)")
    assert shows_of(small[0]).startswith("final success (median over seeds): Phase 1A (Reach) all 0.82, developed")
    # a run still in progress is read as it stands: not the paper's scale
    data = _data("paper")
    runs = data.runs.assign(status=["running", "done", "done", "done", "done"])
    unfinished = report.tables(ReportData(runs, data.metrics, data.artifacts, data.source))
    rows = unfinished[0].frame
    assert set(rows[rows["experiment"] == "all"]["basis"]) == {"reduced scale"}
    assert set(rows[rows["experiment"] == "developed"]["basis"]) == {"emergent"}
    assert set(unfinished[1].frame["basis"]) == {"reduced scale"}


def test_a_curriculum_that_never_ran_gets_no_rows_and_the_note_names_it() -> None:
    tables = report.tables(_data())
    assert set(tables[0].frame["experiment"]) == {"all", "developed", "scratch"}
    assert "Not run: random (no rows)." in tables[0].note.splitlines()[0]


def test_figure_6_without_a_run_from_scratch_says_so(tmp_path: Path) -> None:
    data = _data()
    runs = data.runs[data.runs["experiment"] != "scratch"]
    # the chain's Phase 3: pick-and-place evaluations of the all run
    extra = pd.DataFrame([{"run_id": 1, "step": 400 + 100 * i, "key": key, "value": value, "wall_s": 0.0}
                          for i in range(2) for key, value in (
                              ("pick_place/success_rate", 0.1 * i), ("pick_place/mean_reward", -100.0 + i),
                              ("pick_place/timesteps", 100.0 * (i + 1)), ("chain/timesteps", 400.0 + 100 * i))])
    without = ReportData(runs, pd.concat([data.metrics[data.metrics["run_id"].isin(runs["run_id"])], extra]),
                         data.artifacts, data.source)
    written = {p.name: p for p in figures.figures(without, tmp_path, "svg")}
    svg = written["curricula_fig6_scratch_small.svg"].read_text()
    shown = " ".join(html.unescape(t) for t in re.findall(r"<text[^>]*>([^<]*)</text>", svg))
    assert "no run from scratch to set beside it" in shown
    assert "No run from scratch in this store (experiment scratch)" in shown
    assert "Pick-and-Place from scratch beside" not in shown
    title = re.search(r"<dc:title>([^<]*)</dc:title>", svg)
    assert title is not None and "no run from scratch" in html.unescape(title.group(1))
