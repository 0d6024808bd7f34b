"""The curricula report of phase23-* runs after their phase1-* runs, from a store written by
`trl run` at the registry's tiny budget: the ratio table per window, the offsets of Figure 4,
the verdicts, and a store without phase23 runs saying 'not yet measured'."""

from __future__ import annotations

import html
import json
import re
import sqlite3
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.analysis.windows import (
    attempt_durations,
    attempt_of_rows,
    attempt_of_steps,
    overlap_windows,
)
from tactile_rl.cli import main
from tactile_rl.families.base import ReportData, ReportTable
from tactile_rl.families.curricula import figures, report
from tactile_rl.report.build import report_data
from tactile_rl.report.compare import ComparedTable
from tactile_rl.store import Store

PAIR = ("phase23-developed", "phase23-all")


@pytest.fixture(scope="module")
def stores(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``apart``: `trl run phase23-developed phase23-all --budget tiny --seeds 1` (which runs
    phase1-developed and phase1-all first, one run at a time: developed's two runs, then
    all's). ``starts``: a copy in which all's attempts are moved to start when developed's did
    (phase1-all with phase1-developed, phase23-all with phase23-developed), so that each run's
    first phase (Reach, Grasp) ran side by side; ``ends``: moved so that each run's last
    evaluation came when developed's did, so its last phase (Reach-Hold, Pick-and-Place) ran
    side by side. Every metric is as the runs logged it; only the attempts' times differ."""
    tmp = tmp_path_factory.mktemp("phase23")
    db = tmp / "apart.db"
    assert main(["--db", f"sqlite:///{db}", "--runs-dir", str(tmp / "runs"), "run", *PAIR, "--budget", "tiny",
                 "--seeds", "1"]) == 0
    out = {"apart": db}
    for align in ("starts", "ends"):
        out[align] = tmp / f"{align}.db"
        source, con = sqlite3.connect(db), sqlite3.connect(out[align])
        source.backup(con)  # the store's WAL too, which a file copy would miss
        source.close()
        ids = dict(con.execute("SELECT experiment, id FROM runs").fetchall())
        for curriculum in ("phase1-", "phase23-"):
            dev, al = ids[curriculum + "developed"], ids[curriculum + "all"]
            shift = _moment(con, al, align) - _moment(con, dev, align)
            for column in ("started_at", "ended_at"):
                for attempt_id, value in con.execute(f"SELECT id, {column} FROM attempts WHERE run_id = ?",
                                                     (al,)).fetchall():
                    moved = datetime.fromisoformat(value) - shift
                    con.execute(f"UPDATE attempts SET {column} = ? WHERE id = ?", (moved.isoformat(" "), attempt_id))
        con.commit()
        con.close()
    return out


def _moment(con: sqlite3.Connection, run_id: int, align: str) -> datetime:
    """The run's attempt's start (``starts``) or its last evaluation (``ends``: the start plus
    that row's seconds)."""
    (start,) = con.execute("SELECT started_at FROM attempts WHERE run_id = ?", (run_id,)).fetchone()
    (last,) = con.execute("SELECT MAX(wall_s) FROM metrics WHERE run_id = ? AND key = 'chain/timesteps'",
                          (run_id,)).fetchone()
    return datetime.fromisoformat(start) + timedelta(seconds=last if align == "ends" else 0.0)


def _data(db: Path) -> ReportData:
    store = Store.open(f"sqlite:///{db}")
    try:
        data = report_data(store, "curricula")
    finally:
        store.close()
    assert data is not None
    return data


def _final(data: ReportData, experiment: str, key: str) -> float:
    """The last logged value of ``key`` of ``experiment``'s run, read from the metrics."""
    run_id = int(data.runs[data.runs["experiment"] == experiment]["run_id"].iloc[0])
    rows = data.metrics[(data.metrics["run_id"] == run_id) & (data.metrics["key"] == key)].sort_values("step")
    return float(rows["value"].iloc[-1])


def _table(tables: list[ReportTable], start: str) -> ComparedTable:
    (found,) = [t for t in tables if t.title.startswith(start) and "(96 envs, tiny)" in t.title]
    assert isinstance(found, ComparedTable)
    return found


@pytest.mark.parametrize(("align", "phases"), [("starts", ("reach", "grasp")), ("ends", ("reach_hold", "pick_place"))])
def test_side_by_side_runs_pair_in_one_window(stores: dict[str, Path], align: str, phases: tuple[str, str]) -> None:
    data = _data(stores[align])
    ratios = _table(report.tables(data), "Curricula — training-time ratio").frame.set_index("phase")
    assert list(ratios.index) == ["reach", "reach_hold", "grasp", "pick_place"]
    assert list(ratios["paper_ratio"]) == ["≈ 1/5", "≈ 1/4", "< 1/4", "not stated"]
    for phase, (dev, al) in zip(phases, (("phase1-developed", "phase1-all"), PAIR), strict=True):
        assert re.fullmatch(r"1 \(\d\d-\d\d \d\d:\d\d:\d\d–[-\d :]+ UTC\)", ratios.loc[phase, "window"])
        assert ratios.loc[phase, "seeds"] == "developed 0; all 0"
        dev_cpu, al_cpu = _final(data, dev, f"{phase}/train_cpu_s"), _final(data, al, f"{phase}/train_cpu_s")
        assert ratios.loc[phase, "developed_cpu_s"] == pytest.approx(dev_cpu)
        assert ratios.loc[phase, "all_cpu_s"] == pytest.approx(al_cpu)
        assert ratios.loc[phase, "cpu_ratio_phase"] == pytest.approx(dev_cpu / al_cpu)
        dev_s, al_s = _final(data, dev, f"{phase}/train_s"), _final(data, al, f"{phase}/train_s")
        assert ratios.loc[phase, "ratio_phase"] == pytest.approx(dev_s / al_s)


def test_runs_one_after_another_form_no_pair(stores: dict[str, Path]) -> None:
    tables = report.tables(_data(stores["apart"]))
    ratios = _table(tables, "Curricula — training-time ratio").frame
    assert set(ratios["window"]) == {"none shared"} and ratios["cpu_ratio_phase"].isna().all()
    table = _table(tables, "Curricula — training-time ratio")
    assert "Phase 2 (Grasp) no pair in one window (paper < 1/4)" in table.shows
    assert "wall-clock in the paper, CPU seconds here" in table.note
    verdicts = _table(tables, "Curricula — verdict per figure").frame.set_index("figure")
    assert "Phase 2 (Grasp) developed / all: no developed and all run side by side" in verdicts.loc["Fig. 2", "ours"]


def test_figure_4_offsets_phase_3_by_phase_1_and_grasp(stores: dict[str, Path], tmp_path: Path) -> None:
    data = _data(stores["starts"])
    (part,) = [p for b, p in data.by_budget(report.STUDIES[1].experiments) if b == "tiny"]
    evals = report.offset_evaluations(part, "pick_place", report.STUDIES[1])
    for curriculum in ("developed", "all"):
        row = evals[evals["experiment"] == f"phase23-{curriculum}"].iloc[0]
        phase1 = f"phase1-{curriculum}"
        expected_cpu = (_final(data, phase1, "reach/train_cpu_s") + _final(data, phase1, "reach_hold/train_cpu_s")
                        + _final(data, f"phase23-{curriculum}", "grasp/train_cpu_s"))
        assert row["offset_cpu_s"] == pytest.approx(expected_cpu)
        assert row["offset_timesteps"] == 96 and row["cum_timesteps"] == 128  # 32 per phase at tiny
        # the offset time is what the chain's own counters, going on from phase 1, logged
        assert row["cum_train_cpu_s"] == pytest.approx(_final(data, f"phase23-{curriculum}", "chain/train_cpu_s"))
        assert row["cum_train_s"] == pytest.approx(_final(data, f"phase23-{curriculum}", "chain/train_s"))
    written = figures.figures(data, tmp_path, "svg")
    assert sorted(p.name for p in written) == [
        "curricula_96envs_fig1_phase1_tiny.svg", "curricula_96envs_fig2_grasp_tiny.svg",
        "curricula_96envs_fig3_pick_place_tiny.svg", "curricula_96envs_fig4_offset_tiny.svg",
        "curricula_96envs_fig5_matched_time_tiny.svg"]
    fig4 = html.unescape((tmp_path / "curricula_96envs_fig4_offset_tiny.svg").read_text())
    dev = evals[evals["experiment"] == "phase23-developed"].iloc[0]
    assert f"phase23-developed {figures.si_label(dev['offset_cpu_s'])} CPU-s" in fig4
    assert "Grasp + phase1-developed's Reach, Reach-Hold" in fig4
    # the provenance names the phase-1 runs the offsets come from
    assert "experiments phase1-all, phase1-developed, phase23-all, phase23-developed · budget tiny · seeds 0" in fig4
    assert "1 env in-process; paper 96 workers" in fig4  # every wall-clock axis says what ran
    assert "verdict: not yet measured (runs at tiny, below the paper's budget)" in fig4
    fig5 = html.unescape((tmp_path / "curricula_96envs_fig5_matched_time_tiny.svg").read_text())
    m = report.matched_time(part, report.STUDIES[1])
    if m["developed_end"] < m["all_end"]:  # developed's runs stop short of all's total
        assert "not extended to all's time" in fig5 and np.isnan(m["developed_success"])
    else:
        assert f"at all's total {figures.si_label(m['all_end'])} CPU-s (dashed)" in fig5


def test_verdicts_at_tiny_are_not_yet_measured(stores: dict[str, Path]) -> None:
    tables = report.tables(_data(stores["starts"]))
    verdicts = _table(tables, "Curricula — verdict per figure").frame.set_index("figure")
    assert list(verdicts.index) == ["Fig. 1", "Fig. 2", "Fig. 3", "Fig. 4", "Fig. 5"]
    assert all(v.startswith("not yet measured (runs at tiny, below the paper's budget); at this scale ")
               for v in verdicts["verdict"])
    # tiny runs never succeed: Figure 4's 'developed reaches its successes sooner' cannot hold
    assert "neither succeeded" in verdicts.loc["Fig. 4", "ours"]
    beside = _table(tables, "Curricula — final success per phase beside the paper").frame.set_index("phase")
    assert list(beside.index) == ["reach", "reach_hold", "grasp", "pick_place"]
    assert beside.loc["grasp", "paper"] == "close; developed slightly below random and all"
    assert beside.loc["grasp", "spread"] == 0.0 and {"developed_last_step", "all_last_step"} <= set(beside.columns)


def test_a_store_without_phase23_runs_says_not_yet_measured_and_draws_no_empty_figure(
        stores: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The phase-1 runs alone (the store with its phase23 runs taken out), through the CLI."""
    db = tmp_path / "phase1.db"
    source, con = sqlite3.connect(stores["starts"]), sqlite3.connect(db)
    source.backup(con)
    source.close()
    later = [i for (i,) in con.execute("SELECT id FROM runs WHERE experiment LIKE 'phase23-%'")]
    assert len(later) == 2
    for table, column in (("metrics", "run_id"), ("attempts", "run_id"), ("artifacts", "run_id"),
                          ("run_needs", "run_id"), ("runs", "id")):
        con.execute(f"DELETE FROM {table} WHERE {column} IN ({', '.join('?' * len(later))})", later)
    con.commit()
    con.close()
    capsys.readouterr()
    assert main(["--db", f"sqlite:///{db}", "report", "tables", "--family", "curricula", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    (verdicts,) = [t for t in tables if t["title"] == "Curricula — verdict per figure (96 envs, tiny)"]
    by_figure = {r["figure"]: r for r in verdicts["records"]}
    assert list(by_figure) == ["Fig. 1", "Fig. 2", "Fig. 3", "Fig. 4", "Fig. 5"]
    for n in (2, 3, 4, 5):
        assert by_figure[f"Fig. {n}"]["verdict"] == (
            "not yet measured (no runs of phase23-all, phase23-random, phase23-developed: "
            "trl run phase23 --budget paper --seed 0)")
        assert by_figure[f"Fig. {n}"]["basis"] == "not yet measured"
    assert by_figure["Fig. 1"]["verdict"].startswith("not yet measured (runs at tiny, below the paper's budget)")
    out = tmp_path / "figures"
    assert main(["--db", f"sqlite:///{db}", "report", "figures", "--family", "curricula", "--out", str(out)]) == 0
    # the paper's figures (the family's analyses, such as reach96, draw their own beside them)
    assert sorted(p.name for p in out.iterdir() if re.match(r"curricula_(96envs_)?fig", p.name)) == [
        "curricula_96envs_fig1_phase1_tiny.png"]


def test_attempts_place_rows_and_overlapping_spans_share_a_window() -> None:
    # a run stopped after 9 s of its first attempt, resumed in a second; an attempt that
    # logged nothing (a failed start, 1 s) is passed over
    assert attempt_of_rows([5, 9, 3, 8], [10, 20]) == [0, 0, 1, 1]
    assert attempt_of_rows([5, 30], [10, 1, 40]) == [0, 2]
    # from the checkpoints each attempt resumed from: a second attempt that failed at its start
    # (resumed from 64, logged nothing) and a third from 64 again, which logged 96 and 128
    assert attempt_of_steps([32, 64, 96, 128], [float("-inf"), 64, 64]) == [0, 0, 2, 2]
    # a lost attempt (ended at its last heartbeat) may have rows a little past its end
    t0 = datetime(2026, 12, 25, 10)
    ends = [t0 + timedelta(seconds=10), t0 + timedelta(seconds=20), None]
    assert attempt_durations([t0, t0, t0], ends, ["lost", "stopped", "running"]) == [70.0, 20.5, float("inf")]
    t = datetime(2026, 12, 25, 10)
    h = timedelta(hours=1)
    assert overlap_windows([t, t + h, t + 5 * h], [t + 2 * h, t + 3 * h, t + 6 * h]) == [0, 0, 1]
    assert overlap_windows([t, t + h], [t + h, t + 2 * h]) == [0, 1]  # touching is not overlapping


def _two_runs(all_second_wall_s: float, attempts: pd.DataFrame) -> ReportData:
    """developed (run 1) and all (run 2) with two Reach evaluations each; all's second logged
    ``all_second_wall_s`` after its attempt's start."""
    runs = pd.DataFrame([{"run_id": 1, "experiment": "developed", "task": "chain", "seed": 0, "budget": "paper",
                          "status": "done", "settings": {}},
                         {"run_id": 2, "experiment": "all", "task": "chain", "seed": 0, "budget": "paper",
                          "status": "done", "settings": {}}])
    rows = []
    for run_id, step, wall, cpu in ((1, 100, 50.0, 40.0), (1, 200, 100.0, 80.0),
                                    (2, 100, 60.0, 90.0), (2, 200, all_second_wall_s, 200.0)):
        for key, value in (("reach/success_rate", 0.5), ("reach/train_cpu_s", cpu), ("reach/train_s", cpu),
                           ("reach/timesteps", step), ("reach/mean_reward", -1.0)):
            rows.append({"run_id": run_id, "step": step, "key": key, "value": value, "wall_s": wall})
    return ReportData(runs, pd.DataFrame(rows), pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///t.db",
                      attempts=attempts)


def test_a_phase_resumed_in_another_window_pairs_with_nothing() -> None:
    """developed's Reach in one attempt beside all's first; all's Reach stopped and resumed
    hours later, alone (its second evaluation 30 s into the new attempt): all's run-phase lies
    in two windows, so no pair, no ratio."""
    t = datetime(2026, 12, 25, 10)
    attempts = pd.DataFrame([
        {"run_id": 1, "number": 1, "started_at": t, "ended_at": t + timedelta(seconds=110), "status": "done"},
        {"run_id": 2, "number": 1, "started_at": t, "ended_at": t + timedelta(seconds=65), "status": "interrupted"},
        {"run_id": 2, "number": 2, "started_at": t + timedelta(hours=3), "ended_at": t + timedelta(hours=3, seconds=80),
         "status": "done"}])
    data = _two_runs(30.0, attempts)
    pieces = report.phase_pieces(data, "reach")
    assert list(pieces["attempt"]) == [1, 1, 2]
    assert pieces["start"].iloc[2] == t + timedelta(hours=3) and pieces["end"].iloc[2] == t + timedelta(hours=3, seconds=30)
    windows = report.pair_windows(data, "reach", ["developed", "all"]).set_index("run_id")["window"]
    assert windows[1] == 1 and windows[2] == report.UNPLACED
    (row,) = report.ratio_rows(data).to_dict("records")
    assert row["window"] == "none shared" and np.isnan(row["cpu_ratio_phase"])
    # all's Reach whole in its first attempt: the two pair in window 1
    whole = _two_runs(70.0, attempts.iloc[:2].assign(ended_at=[t + timedelta(seconds=110), t + timedelta(seconds=75)]))
    (row,) = report.ratio_rows(whole).to_dict("records")
    assert row["window"] == "1 (12-25 10:00:00–10:01:40 UTC)" and row["cpu_ratio_phase"] == pytest.approx(0.4)


def _grasp_runs(dev_cpu: float, successes: dict[str, float]) -> ReportData:
    """The chain's three curricula at paper, seed 0, one Grasp evaluation each, all three
    trained side by side in one attempt each; all's Grasp costs 100 CPU-s."""
    t = datetime(2026, 12, 25, 10)
    runs, rows, attempts = [], [], []
    for run_id, curriculum in enumerate(("all", "random", "developed"), start=1):
        runs.append({"run_id": run_id, "experiment": curriculum, "task": "chain", "seed": 0, "budget": "paper",
                     "status": "done", "settings": {}})
        cpu = {"developed": dev_cpu, "all": 100.0, "random": 90.0}[curriculum]
        for key, value in (("grasp/success_rate", successes[curriculum]), ("grasp/train_cpu_s", cpu),
                           ("grasp/train_s", cpu), ("grasp/timesteps", 5e6), ("grasp/mean_reward", 10.0)):
            rows.append({"run_id": run_id, "step": 5_000_000, "key": key, "value": value, "wall_s": 50.0})
        attempts.append({"run_id": run_id, "number": 1, "started_at": t, "ended_at": t + timedelta(seconds=60),
                         "status": "done"})
    return ReportData(pd.DataFrame(runs), pd.DataFrame(rows), pd.DataFrame(columns=["run_id", "kind", "path"]),
                      "sqlite:///t.db", attempts=pd.DataFrame(attempts))


def test_figure_2_verdicts_at_the_papers_budget() -> None:
    close = {"all": 0.80, "random": 0.78, "developed": 0.72}
    (fig2,) = [v for v in report.verdicts(_grasp_runs(20.0, close), report.STUDIES[0], "paper") if v.figure == 2]
    assert fig2.verdict == "reproduced" and fig2.basis == "emergent"
    assert "Phase 2 (Grasp) developed / all CPU 0.2 in window 1 (paper < 1/4, wall-clock)" in fig2.ours
    (fig2,) = [v for v in report.verdicts(_grasp_runs(50.0, close), report.STUDIES[0], "paper") if v.figure == 2]
    assert fig2.verdict == "not reproduced (Phase 2 (Grasp) 2× the paper's < 1/4)"
    apart = {"all": 0.80, "random": 0.78, "developed": 0.40}
    (fig2,) = [v for v in report.verdicts(_grasp_runs(20.0, apart), report.STUDIES[0], "paper") if v.figure == 2]
    assert fig2.verdict == ("not reproduced (spread 0.4, 0.3 over 0.1; developed at 0.4, the others' lowest 0.78 "
                            "(paper: slightly below random and all))")


def test_a_run_stopped_and_resumed_has_a_piece_in_each_attempt(tmp_path: Path) -> None:
    """phase23-developed stopped at the Grasp boundary (chain timestep 96 at tiny) and resumed:
    Grasp lies in its first attempt, Pick-and-Place in its second, each inside its attempt."""
    db = f"sqlite:///{tmp_path / 'stopped.db'}"
    runs_dir = str(tmp_path / "runs")
    assert main(["--db", db, "--runs-dir", runs_dir, "run", "phase23-developed", "--budget", "tiny", "--seeds", "1",
                 "--stop-at", "96"]) == 0
    assert main(["--db", db, "--runs-dir", runs_dir, "run", "phase23-developed", "--budget", "tiny", "--seeds", "1"]) == 0
    data = _data(tmp_path / "stopped.db")
    run_id = int(data.runs[data.runs["experiment"] == "phase23-developed"]["run_id"].iloc[0])
    assert data.attempts is not None
    tries = data.attempts[data.attempts["run_id"] == run_id].set_index("number")
    assert list(tries["status"]) == ["stopped", "done"]
    grasp, place = (report.phase_pieces(data, p).set_index("run_id").loc[run_id] for p in ("grasp", "pick_place"))
    assert grasp["attempt"] == 1 and place["attempt"] == 2
    assert place["start"] == pd.Timestamp(tries.loc[2, "started_at"])  # the attempt's first phase
    for piece in (grasp, place):
        attempt = tries.loc[int(piece["attempt"])]
        assert pd.Timestamp(attempt["started_at"]) <= piece["start"] < piece["end"] <= pd.Timestamp(attempt["ended_at"])
