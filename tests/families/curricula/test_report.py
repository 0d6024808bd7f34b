"""Curricula tables and figures on hand-built store frames with known values."""

from __future__ import annotations

import html
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pytest

from tactile_rl.families.base import Job, MemoryRecorder, ReportData
from tactile_rl.families.curricula import FAMILY, figures, paper, report
from tactile_rl.report.figures import pyplot
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tests.families.report_keys import assert_tables_read_only_declared_keys

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _data(budget: str = "small") -> ReportData:
    """all and developed (2 seeds) and scratch (1 seed) with made-up evaluations.

    Reach: 3 evaluations at 100, 200, 300 phase timesteps; developed's success 0.5, 0.9,
    1.0 after 10, 20, 30 s, all's 0.2, 0.5, 0.9 after 50, 100, 150 s (seed 1: 0.15 lower);
    training CPU time: developed's equals its wall-clock, all's is 0.8 of it. Scratch logs
    no CPU time (as stores from before it was logged)."""
    runs: list[dict[str, object]] = []
    rows: list[dict[str, object]] = []
    run_id = 0
    success = {"all": [0.2, 0.5, 0.9], "developed": [0.5, 0.9, 1.0]}
    seconds = {"all": [50.0, 100.0, 150.0], "developed": [10.0, 20.0, 30.0]}
    cpu = {"all": [40.0, 80.0, 120.0], "developed": [10.0, 20.0, 30.0]}
    for exp in ("all", "developed"):
        for seed in (0, 1):
            run_id += 1
            runs.append({"run_id": run_id, "experiment": exp, "task": "chain", "seed": seed,
                         "budget": budget, "status": "done", "settings": {}})
            for i in range(3):
                step = 100 * (i + 1)
                for key, value in (("reach/success_rate", success[exp][i] - 0.15 * seed),
                                   ("reach/mean_reward", -50.0 + 10 * i), ("reach/timesteps", step),
                                   ("reach/train_s", seconds[exp][i]),
                                   ("reach/train_cpu_s", cpu[exp][i]), ("chain/timesteps", step),
                                   ("chain/train_s", seconds[exp][i])):
                    rows.append({"run_id": run_id, "step": step, "key": key, "value": value, "wall_s": 0.0})
    run_id += 1
    runs.append({"run_id": run_id, "experiment": "scratch", "task": "pick_place", "seed": 0,
                 "budget": budget, "status": "done", "settings": {}})
    for i in range(2):
        step = 300 * (i + 1)
        for key, value in (("pick_place/success_rate", 0.0), ("pick_place/mean_reward", -300.0 + i),
                           ("pick_place/timesteps", step), ("pick_place/train_s", 5.0 * (i + 1)),
                           ("chain/timesteps", step), ("chain/train_s", 5.0 * (i + 1))):
            rows.append({"run_id": run_id, "step": step, "key": key, "value": value, "wall_s": 0.0})
    return ReportData(pd.DataFrame(runs), pd.DataFrame(rows),
                      pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///t.db")


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> ReportData:
    """Tiny runs of ``developed`` (the chain) and ``scratch`` (pick-and-place) at the registry's
    tiny budget, with every metric they logged; ``all`` is the developed run's frame again
    (a second chain run would log the same keys)."""
    tmp = tmp_path_factory.mktemp("curricula-report")
    registry = load_registry(PACKAGED_REGISTRY)
    frames: dict[str, pd.DataFrame] = {}
    for exp, task in (("developed", "chain"), ("scratch", "pick_place")):
        settings = registry.resolve_settings(registry.experiments[exp], task, "tiny")
        recorder = MemoryRecorder()
        FAMILY.run(Job(exp, "curricula", task, 0, "tiny", settings, tmp / exp, tmp / "cache"), recorder)
        frames[exp] = recorder.frame()
    runs, metrics = [], []
    for run_id, (exp, task, frame) in enumerate((("all", "chain", frames["developed"]),
                                                 ("developed", "chain", frames["developed"]),
                                                 ("scratch", "pick_place", frames["scratch"])), start=1):
        runs.append({"run_id": run_id, "experiment": exp, "task": task, "seed": 0, "budget": "tiny",
                     "status": "done", "settings": {}})
        metrics.append(frame.assign(run_id=run_id)[["run_id", "step", "key", "value", "wall_s"]])
    return ReportData(pd.DataFrame(runs), pd.concat(metrics, ignore_index=True),
                      pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///t.db")


def test_report_keys_are_what_the_tables_read(logged: ReportData) -> None:
    assert_tables_read_only_declared_keys(FAMILY, logged)


def test_phase_rows_give_final_success_and_time_to_level() -> None:
    rows = report.phase_rows(_data()).set_index(["experiment", "phase"])
    dev, al = rows.loc[("developed", "reach")], rows.loc[("all", "reach")]
    assert dev["seeds"] == 2 and dev["success"] == pytest.approx(0.925)  # seeds 1.0 and 0.85
    assert al["success"] == pytest.approx(0.825) and al["q25"] == pytest.approx(0.7875)
    assert dev["timesteps_to_0.8"] == pytest.approx(250.0)  # seed 0 at 200, seed 1 at 300
    assert dev["s_to_0.8"] == pytest.approx(25.0)
    assert dev["cpu_s_to_0.8"] == pytest.approx(25.0) and al["train_cpu_s"] == pytest.approx(120.0)
    assert np.isnan(al["timesteps_to_0.8"])  # seed 1 never reaches 0.8: the median is 'never'
    assert "paper" not in rows.columns  # the paper's words are in the table's note, once per phase
    assert rows.loc[("scratch", "pick_place")]["success"] == 0.0
    assert np.isnan(rows.loc[("scratch", "pick_place")]["train_cpu_s"])  # not logged: nan, no error


def test_ratio_table_is_developed_over_all_beside_the_paper() -> None:
    ratios = report.ratio_rows(_data()).set_index("phase")
    assert ratios.loc["reach", "window"] == "not recorded"  # hand-built data: no attempt times
    assert ratios.loc["reach", "ratio_phase"] == pytest.approx(30.0 / 150.0)
    assert ratios.loc["reach", "cpu_ratio_phase"] == pytest.approx(30.0 / 120.0)
    assert ratios.loc["reach", "paper_ratio"] == "≈ 1/5"


def test_the_phase1_study_gets_its_own_tables_and_figure_1(tmp_path: Path) -> None:
    chain = _data("paper")
    runs = chain.runs[chain.runs["experiment"] != "scratch"].copy()
    runs["experiment"] = "phase1-" + runs["experiment"]
    data = ReportData(runs, chain.metrics[chain.metrics["run_id"].isin(runs["run_id"])],
                      chain.artifacts, chain.source)
    tables = report.tables(data)
    assert [t.title for t in tables] == [
        "Curricula — final success per curriculum and phase (96 envs, paper)",
        "Curricula — training-time ratio developed / all per phase (96 envs, paper)",
        "Curricula — final success per phase beside the paper (96 envs, paper)",
        "Curricula — verdict per figure (96 envs, paper)"]
    ratios = tables[1].frame.set_index("phase")
    assert ratios.loc["reach", "cpu_ratio_phase"] == pytest.approx(30.0 / 120.0)  # the headline
    assert ratios.loc["reach", "seeds"] == "developed 0, 1; all 0, 1"
    verdicts = tables[3].frame.set_index("figure")["verdict"]
    assert verdicts["Fig. 2"] == ("not yet measured (no runs of phase23-all, phase23-random, phase23-developed: "
                                  "trl run phase23 --budget paper --seed 0)")
    assert list(tables[0].frame["experiment"].unique()) == ["phase1-all", "phase1-developed"]
    assert tables[1].provenance.startswith("experiments phase1-all, phase1-developed · budget paper")
    written = figures.figures(data, tmp_path, "svg")
    assert [p.name for p in written] == ["curricula_96envs_fig1_phase1_paper.svg"]
    text = html.unescape(written[0].read_text())
    assert "Fig. 1 (96 envs) — Phase 1A" in text
    assert "phase1-developed (n=2)" in text


def test_tables_and_figures_name_experiments_budget_seeds_and_store(tmp_path: Path) -> None:
    data = _data()
    tables = report.tables(data)
    assert [t.title for t in tables] == [
        "Curricula — final success per curriculum and phase (small)",
        "Curricula — training-time ratio developed / all per phase (small)",
        "Curricula — final success per phase beside the paper (small)",
        "Curricula — verdict per figure (small)"]
    assert tables[0].provenance == "experiments all, developed, scratch · budget small · seeds 0–1 · store sqlite:///t.db"
    written = figures.figures(data, tmp_path, "svg")
    names = sorted(p.name for p in written)
    # no grasp or pick-and-place evaluations of the chain: Figures 2–5 are left out
    assert names == ["curricula_fig1_phase1_small.svg", "curricula_fig6_scratch_small.svg"]
    assert all("budget small" in p.read_text() for p in written)
    note = tables[0].note.splitlines()
    assert note[1:] == [
        f"paper, Phase 1A (Reach): {paper.FINAL_SUCCESS_STATEMENTS['reach']}.",
        f"paper, Phase 3 (Pick-and-Place): {paper.FINAL_SUCCESS_STATEMENTS['pick_place']}; "
        f"{paper.SCRATCH_STATEMENT}."]


def test_curve_takes_median_and_iqr_per_evaluation_and_median_seconds() -> None:
    evals = report.evaluations(_data(), "reach")
    c = report.curve(evals, "developed", "success_rate", "train_s")
    assert c["x"].tolist() == [10.0, 20.0, 30.0]
    assert c["median"].tolist() == pytest.approx([0.425, 0.825, 0.925])
    assert c["n"].tolist() == [2, 2, 2]


# ---------------------------------------------------------------- realistic magnitudes

EVAL_STEP = 49_152


def realistic(budget: str = "small") -> ReportData:
    """Stores as a `small` comparison leaves them: Reach evaluated 10 times at multiples of
    49,152 timesteps, Reach-Hold 5 times; all and developed 2 seeds, random 1; developed's
    Pick-and-Place evaluated 4 times with success 0 throughout (all and random never got
    there). Per-update rows (``reach/epochs_run`` …) between evaluations, as the chain logs
    them. all ran at half the CPU ÷ wall-clock of developed (a busier machine)."""
    runs: list[dict[str, object]] = []
    rows: list[dict[str, object]] = []

    def add(run_id: int, step: int, values: dict[str, float]) -> None:
        rows.extend({"run_id": run_id, "step": step, "key": k, "value": v, "wall_s": 0.0}
                    for k, v in values.items())

    run_id = 0
    for exp, seeds in (("all", (0, 1)), ("random", (0,)), ("developed", (0, 1))):
        cost = {"all": 2.1, "random": 2.0, "developed": 0.8}[exp]  # CPU ms per step
        load = 0.5 if exp == "all" else 0.95  # CPU ÷ wall
        for seed in seeds:
            run_id += 1
            runs.append({"run_id": run_id, "experiment": exp, "task": "chain", "seed": seed,
                         "budget": budget, "status": "done", "settings": {}})
            chain, chain_cpu = 0, 0.0
            for phase, evals, gain in (("reach", 10, 0.09), ("reach_hold", 5, 0.02)):
                for i in range(1, evals + 1):
                    for u in range(11):  # per-update rows between evaluations
                        add(run_id, chain + (i - 1) * EVAL_STEP + 4096 * (u + 1) - 4096 * 12,
                            {f"{phase}/epochs_run": 5.0, f"{phase}/grad_norm": 3.0}) if i > 1 else None
                    ts = i * EVAL_STEP
                    cpu = cost * ts / 1000
                    success = min(0.95, gain * i + 0.05 * seed + (0.6 if phase == "reach_hold" else 0.0))
                    add(run_id, chain + ts, {
                        f"{phase}/success_rate": success, f"{phase}/success_final_step": success / 2,
                        f"{phase}/mean_reward": 40.0 * i - 80, f"{phase}/timesteps": ts,
                        f"{phase}/train_s": cpu / load, f"{phase}/train_cpu_s": cpu,
                        "chain/timesteps": chain + ts, "chain/train_s": (chain_cpu + cpu) / load,
                        "chain/train_cpu_s": chain_cpu + cpu})
                chain += evals * EVAL_STEP
                chain_cpu += cost * evals * EVAL_STEP / 1000
            if exp == "developed":
                for i in range(1, 5):
                    ts = i * EVAL_STEP
                    cpu = 5 * ts / 1000
                    add(run_id, chain + ts, {
                        "pick_place/success_rate": 0.0, "pick_place/success_final_step": 0.0,
                        "pick_place/mean_reward": -183.0 + 25 * i, "pick_place/timesteps": ts,
                        "pick_place/train_s": cpu / load, "pick_place/train_cpu_s": cpu,
                        "chain/timesteps": chain + ts, "chain/train_s": (chain_cpu + cpu) / load,
                        "chain/train_cpu_s": chain_cpu + cpu})
    return ReportData(pd.DataFrame(runs), pd.DataFrame(rows),
                      pd.DataFrame(columns=["run_id", "kind", "path"]), "sqlite:///small.db")


def overlapping_tick_labels(fig: Figure) -> list[tuple[str, str]]:
    """Pairs of visible tick labels of one axis whose drawn boxes intersect."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    clashes = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            labels = [t for loc, t in zip(axis.get_majorticklocs(), axis.get_majorticklabels(), strict=True)
                      if lo <= loc <= hi and t.get_visible() and t.get_text()]
            boxes = [t.get_window_extent(renderer) for t in labels]
            for i in range(len(boxes)):
                for j in range(i + 1, len(boxes)):
                    if boxes[i].overlaps(boxes[j]):
                        clashes.append((labels[i].get_text(), labels[j].get_text()))
    return clashes


def test_evaluations_skip_the_per_update_rows_and_read_the_last_step_success() -> None:
    evals = report.evaluations(realistic(), "reach")
    assert (evals["timesteps"] % EVAL_STEP == 0).all() and len(evals) == 5 * 10
    assert (evals["success_final_step"] == evals["success_rate"] / 2).all()
    rows = report.phase_rows(realistic()).set_index(["experiment", "phase"])
    assert rows.loc[("developed", "reach"), "success_final_step"] == pytest.approx(
        rows.loc[("developed", "reach"), "success"] / 2)


def svg_text(path: Path) -> str:
    """The text a figure shows (SVG written with its text kept as text), its lines joined
    by spaces, and its metadata's description (the provenance) after them."""
    svg = path.read_text()
    shown = " ".join(html.unescape(t) for t in re.findall(r"<text[^>]*>([^<]*)</text>", svg))
    return shown


def test_figures_say_what_they_show(tmp_path: Path) -> None:
    written = {p.name: svg_text(p) for p in figures.figures(realistic(), tmp_path, "svg")}
    assert sorted(written) == ["curricula_fig1_phase1_small.svg", "curricula_fig3_pick_place_small.svg",
                               "curricula_fig4_offset_small.svg", "curricula_fig5_matched_time_small.svg",
                               "curricula_fig6_scratch_small.svg"]
    fig1, fig3 = written["curricula_fig1_phase1_small.svg"], written["curricula_fig3_pick_place_small.svg"]
    # the title describes the plot; the paper's claim follows on its own line, marked paper:
    assert ("Fig. 1 — Phase 1A (top) and 1B (bottom): success rate against timesteps, "
                           "training CPU time and wall-clock; median and IQR across seeds paper: ") in fig1
    assert f"paper: {paper.FIGURES[1]}" in fig1
    assert "Fig. 3 — Phase 3 (Pick-and-Place): success rate (top) and mean episode reward (bottom) against" in fig3
    assert f"paper: {paper.FIGURES[3]}" in fig3 and "similar final success" not in fig3.split("paper: ")[0]
    # both time axes; all ran at half the CPU ÷ wall of the others: the caption says so
    assert "training CPU time (s)" in fig1 and "training wall-clock (s)" in fig1
    assert "training CPU ÷ wall-clock per run and phase 0.50–0.95: unequal" in fig1
    assert "0.95–0.95: similar loads" in fig3
    # only developed reached Pick-and-Place: the provenance names it alone, and the caption
    # says no run reached the phase's goal
    assert fig3.endswith("experiments developed · budget small · seeds 0–1 · store sqlite:///small.db")
    assert "Phase 3 (Pick-and-Place): no run reached the phase's goal — success 0 at every evaluation." in fig3
    assert "random (n=1)" in fig1 and "random (n=" not in fig3 and "all (n=" not in fig3
    assert fig1.endswith("experiments all, developed, random · budget small · seeds 0–1 · store sqlite:///small.db")
    assert "Phase 1B (Reach-Hold): no run reached success 0.8 at any evaluation (best 0.75)." in fig1
    assert "Phase 1A (Reach): no run" not in fig1
    # SI tick labels (200k), not 200000 or an offset
    assert " 200k " in fig1 and "200000" not in fig1 and "1e5" not in fig1


def test_no_figure_has_overlapping_tick_labels() -> None:
    part = realistic()
    drawn = [d for spec in figures.figure_specs() if (d := figures.draw(part, spec)) is not None]
    assert len(drawn) == 5
    for d in drawn:
        assert overlapping_tick_labels(d.figure) == []
        pyplot().close(d.figure)


def test_engineering_ticks_part_labels_that_overlap() -> None:
    fig, ax = pyplot().subplots(figsize=(2.0, 2.0))  # half a panel: 200000 and 400000 collide
    ax.plot([0, 540_672], [0, 1])
    assert ("200000", "400000") in overlapping_tick_labels(fig)
    figures.engineering_ticks(ax, y=False)
    assert overlapping_tick_labels(fig) == []
    assert [t.get_text() for t in ax.get_xticklabels()][1:4] == ["0", "200k", "400k"]
    pyplot().close(fig)


def test_a_phase_never_reaching_the_tables_level_is_named_in_the_caption() -> None:
    evals = {"reach": report.evaluations(realistic(), "reach")}
    assert figures.goal_captions(evals, ["random"], level=0.99) == [
        "Phase 1A (Reach): no run reached success 0.99 at any evaluation (best 0.90)."]
    assert figures.goal_captions(evals, ["random"]) == []


def test_si_labels_have_no_milli_prefix_and_no_offset() -> None:
    labels = [figures.si_label(v) for v in (0.0, 0.15, 500.0, 1_250.0, 200_000.0, 1_500_000.0, -200_000.0)]
    assert labels == ["0", "0.15", "500", "1.25k", "200k", "1.5M", "−200k"]
