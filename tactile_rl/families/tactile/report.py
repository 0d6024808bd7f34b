"""Tables of the tactile study, our numbers beside the paper's (§2.5, §3).

``tables(data)`` reads the finished runs of E1–E11 from a :class:`ReportData` (metric keys
as written by ``experiment.run``). Each budget in the data gets its own tables. The figures
(``figures.py``) are drawn from the frames made here (:func:`learning_curves`,
:func:`convergence_rows`), and :data:`REPORT_KEYS` declares what both read.

How a curve becomes a table row (§2.5, with :mod:`tactile_rl.analysis`): per task and
experiment, ``test/success_rate`` of every seed per epoch → the median across seeds
(:func:`~tactile_rl.analysis.curves.median_iqr`), cut to the paper's epochs of the task
(1,000 / 300 / 1,000 / 2,000); its convergence level (50-bin histogram), the convergence
epoch against E1's level after median smoothing over five epochs, and the ratios against
E1 (:func:`~tactile_rl.analysis.convergence.convergence_table`; the "Mean" rows with
:func:`~tactile_rl.analysis.convergence.mean_over_tasks`, over the tasks present).
Epochs are counted from 1 (the epoch logged at step ``e`` is epoch ``e + 1``: epochs
trained), so a ratio never divides by a zeroth epoch.

Every row says its ``basis`` (``report.compare``): ``reduced scale`` below the paper's budget,
for a curve shorter than the paper's epochs of its task, and for a Mean over fewer than the
four tasks; ``emergent`` otherwise. Rows are only the experiments and tasks that ran; the note
names the table's experiments and the tasks that have not (no row of nan). Each table's
``shows`` line sets the ratios against E1 beside the paper's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from tactile_rl.analysis.convergence import (
    convergence_level,
    convergence_table,
    learned,
    mean_over_tasks,
)
from tactile_rl.analysis.curves import SmoothingAlign, median_iqr
from tactile_rl.families.base import ReportData, ReportTable
from tactile_rl.families.tactile import REPORT_OPTIONS, paper
from tactile_rl.report.compare import ComparedTable, PaperPart, not_run_note, number, scale_basis

TASKS = paper.TASKS
REFERENCE = "E1"
TRAINED = ("E1", "E2", "E3", "E4", "E5", "E6", "E7", "E8", "E9", "E10")
PROBE = "E11"
REPORT_KEYS: tuple[str, ...] = ("test/success_rate", "test/mean_q", "e11/*")
"""What the tables here and the figures (``figures.py``) read, the store's filter of metric keys
(``Family.report_keys``): per epoch the test success rate (Tables 4–7, Fig. 4/6) and mean
test Q (Fig. 5); the E11 probe's rows (Table 8). A key read but not declared here would
reach the report as no rows: ``tests/families/tactile/test_report.py`` runs the tables on
exactly these keys and on every key a run logs, and compares."""
GROUPS: tuple[tuple[str, tuple[str, ...], str, str, str], ...] = (
    # (figure, experiments, level table, epoch table, file stem)
    ("Fig. 4", paper.FIGURE4_EXPERIMENTS, "Table 4", "Table 5", "fig4"),
    ("Fig. 6", paper.FIGURE6_EXPERIMENTS, "Table 6", "Table 7", "fig6"),
)
PAPER_PARTS: tuple[PaperPart, ...] = (
    PaperPart("Table 4", "table", "success-rate convergence level and performance ratio, E1–E7",
              paper.FIGURE4_EXPERIMENTS),
    PaperPart("Table 5", "table", "convergence epoch and sample-efficiency ratio, E1–E7", paper.FIGURE4_EXPERIMENTS),
    PaperPart("Table 6", "table", "convergence level and performance ratio, E1 and E8–E10", paper.FIGURE6_EXPERIMENTS),
    PaperPart("Table 7", "table", "convergence epoch and sample-efficiency ratio, E1 and E8–E10",
              paper.FIGURE6_EXPERIMENTS),
    PaperPart("Table 8", "table", "E11: sensor activations and |ΔQ| of the trained E4 agents", ("E11",)),
    PaperPart("Fig. 4", "figure", "test success per epoch, E1–E7", paper.FIGURE4_EXPERIMENTS),
    PaperPart("Fig. 5", "figure", "mean test Q per epoch, E1–E7", paper.FIGURE4_EXPERIMENTS),
    PaperPart("Fig. 6", "figure", "test success per epoch, E1 and E8–E10", paper.FIGURE6_EXPERIMENTS),
)
"""The paper's tables and figures this report draws (``trl report html`` names the missing)."""
SMOOTHING_WINDOW = 5
"""Figures 4–6: "the median smoothing window of plotted curves is equal to five epochs"."""
ALIGN_WORDS: dict[str, str] = {"centred": "centred window: the epoch ± 2",
                               "trailing": "trailing window: the epoch and the 4 before"}
"""How a table note or figure caption names the smoothing window."""
SMOOTHING = REPORT_OPTIONS["smoothing"]
"""The report option ``smoothing`` (``trl report … --option smoothing=trailing``): where the
five-epoch smoothing window sits (:func:`smoothing_align`); its choices are
``analysis.curves.SMOOTHING_ALIGNS`` (a test keeps them equal)."""


def smoothing_align(data: ReportData) -> SmoothingAlign:
    """Where the five-epoch smoothing window sits: the report option ``smoothing`` of ``data``.

    ``centred`` (default): the epoch, the two before and the two after; ``trailing``: the
    epoch and the four before (:func:`~tactile_rl.analysis.curves.median_smooth`). The
    paper does not say which it used; centred adds no lag, so a convergence epoch is the
    epoch the curve got there, while trailing dates it two epochs later on a rising curve
    (``docs/tactile.md``). A report choice, not a run setting: it changes no run, so it is
    kept out of the runs' settings (and their identity).
    """
    return "trailing" if data.option("smoothing", SMOOTHING) == "trailing" else "centred"


# ------------------------------------------------------------------ frames
def learning_curves(data: ReportData, key: str = "test/success_rate") -> dict[tuple[str, str], pd.DataFrame]:
    """(task, experiment) → median and IQR across seeds of ``key`` per epoch.

    Columns ``epoch, median, q25, q75, n`` (epoch counted from 1), cut to the paper's epochs
    of the task. E11's training curves (the E2 condition) are not included.
    """
    joined = data.joined()
    rows = joined[(joined["key"] == key) & joined["experiment"].isin(TRAINED)]
    out: dict[tuple[str, str], pd.DataFrame] = {}
    for (task, exp), frame in rows.groupby(["task", "experiment"], sort=False):
        curve = median_iqr(frame, x="step", y="value", group="seed")
        curve = curve.rename(columns={"step": "epoch"})
        curve["epoch"] = curve["epoch"].astype(int) + 1
        curve = curve[curve["epoch"] <= paper.EPOCHS.get(str(task), len(curve))]
        out[(str(task), str(exp))] = curve.reset_index(drop=True)
    return out


def _seed_counts(data: ReportData) -> dict[tuple[str, str], int]:
    runs = data.runs
    return {(str(t), str(e)): int(g["seed"].nunique()) for (t, e), g in runs.groupby(["task", "experiment"])}


def convergence_rows(data: ReportData, experiments: Sequence[str],
                     align: SmoothingAlign | None = None) -> pd.DataFrame:
    """Per task (paper order) and experiment: level, epoch and both ratios against E1.

    Columns ``task, experiment, seeds, epochs, level, epoch, performance_ratio,
    sample_efficiency_ratio, learned``. Where a task has no E1 runs the ratios and epochs
    are nan; a curve that never leaves 0 has ``learned`` False and nan values. ``align``:
    where the smoothing window sits for the epochs (None: :func:`smoothing_align` of ``data``).
    """
    align = smoothing_align(data) if align is None else align
    curves = learning_curves(data)
    seeds = _seed_counts(data)
    rows: list[dict[str, object]] = []
    for task in TASKS:
        present = [e for e in experiments if (task, e) in curves]
        if not present:
            continue
        series = {e: pd.Series(curves[(task, e)]["median"].to_numpy(), index=curves[(task, e)]["epoch"].to_numpy())
                  for e in present}
        if REFERENCE in series:
            table = convergence_table(series, REFERENCE, window=SMOOTHING_WINDOW,
                                      align=align).set_index("experiment")
        else:
            table = pd.DataFrame({"level": {e: convergence_level(s) if learned(s) else np.nan
                                            for e, s in series.items()}})
            for col in ("epoch", "performance_ratio", "sample_efficiency_ratio"):
                table[col] = np.nan
            table["learned"] = [learned(s) for s in series.values()]
        for exp in present:
            rows.append({
                "task": task, "experiment": exp, "seeds": seeds.get((task, exp), 0),
                "epochs": len(series[exp]),
                **{col: float(table.loc[exp, col]) for col in
                   ("level", "epoch", "performance_ratio", "sample_efficiency_ratio")},
                "learned": bool(table.loc[exp, "learned"]),
            })
    columns = ["task", "experiment", "seeds", "epochs", "level", "epoch", "performance_ratio",
               "sample_efficiency_ratio", "learned"]
    return pd.DataFrame(rows, columns=columns)


def _mean_rows(rows: pd.DataFrame, experiments: Sequence[str], column: str) -> list[dict[str, object]]:
    out = []
    for exp in experiments:
        values = rows[rows["experiment"] == exp][column].to_numpy(dtype=float)
        if values.size:
            out.append({"experiment": exp, "ours": mean_over_tasks(values),
                        "tasks": len(values)})
    return out


# ------------------------------------------------------------------ tables
@dataclass(frozen=True)
class _ConvergenceMeasure:
    """One of the paper's two convergence tables: a value and a ratio against E1."""

    value: str
    """Column of :func:`convergence_rows` shown per task (``level`` or ``epoch``)."""
    paper_values: Mapping[str, Mapping[str, float]]
    ratio: str
    """Column of the ratio against E1."""
    paper_ratios: Mapping[str, Mapping[str, float]]
    paper_mean_ratios: Mapping[str, float]
    heading: str
    note: str


def _budget(data: ReportData) -> str:
    """The budget of ``data`` (one per table: ``by_budget``)."""
    return ", ".join(map(str, dict.fromkeys(data.runs["budget"])))


def _convergence_table(
    data: ReportData, experiments: Sequence[str], title: str, m: _ConvergenceMeasure
) -> ReportTable:
    align = smoothing_align(data)
    rows = convergence_rows(data, experiments, align)
    budget = _budget(data)
    out: list[dict[str, object]] = []
    reduced: dict[str, bool] = {}  # experiment → some task's curve short of the paper's epochs
    for r in rows.itertuples(index=False):
        row = r._asdict()
        whole = r.epochs >= paper.EPOCHS[r.task]
        reduced[r.experiment] = reduced.get(r.experiment, False) or not whole
        out.append({
            "task": r.task, "experiment": r.experiment, "legend": paper.LEGEND[r.experiment],
            "seeds": r.seeds, "epochs": r.epochs,
            m.value: row[m.value], f"paper_{m.value}": float(m.paper_values[r.task][r.experiment]),
            m.ratio: row[m.ratio], f"paper_{m.ratio}": m.paper_ratios[r.task][r.experiment],
            "basis": scale_basis(budget, whole),
        })
    for mean in _mean_rows(rows, experiments, m.ratio):
        exp = str(mean["experiment"])
        whole = mean["tasks"] == len(TASKS) and not reduced.get(exp, False)
        out.append({"task": f"Mean ({mean['tasks']} of 4 tasks)", "experiment": exp,
                    "legend": paper.LEGEND[exp], m.ratio: mean["ours"],
                    f"paper_{m.ratio}": m.paper_mean_ratios[exp], "basis": scale_basis(budget, whole)})
    columns = ["task", "experiment", "legend", "seeds", "epochs", m.value, f"paper_{m.value}",
               m.ratio, f"paper_{m.ratio}", "basis"]
    flat = [f"{r.experiment}/{r.task}" for r in rows.itertuples(index=False) if not r.learned]
    note = m.note.format(align=ALIGN_WORDS[align])
    if flat:
        note += (f" No learning (test success never left 0; nan, not a level or a ratio): "
                 f"{', '.join(flat)}.")
    note += _not_run(rows, experiments) + BASIS_NOTE
    frame = pd.DataFrame(out, columns=columns)
    return ComparedTable(
        title=f"{title} — {m.heading}",
        frame=frame,
        provenance=data.provenance(experiments),
        note=note,
        shows=_ratio_shows(frame, m),
    )


BASIS_NOTE = (" basis: reduced scale = below the paper's budget, a curve shorter than the paper's "
              "epochs of its task, or a Mean over fewer than its four tasks; emergent = at the "
              "paper's scale.")


def _not_run(rows: pd.DataFrame, experiments: Sequence[str]) -> str:
    """The note's words on what the table's experiments and tasks lack: the experiments with
    no run on any task, and the paper's tasks none of them ran (no rows of nan for either)."""
    note = not_run_note(list(experiments), rows["experiment"], "no rows")
    missing_tasks = [t for t in TASKS if t not in set(rows["task"])]
    if missing_tasks and len(rows):
        note += f" Tasks not run: {', '.join(missing_tasks)} (no rows)."
    return note


def _ratio_shows(frame: pd.DataFrame, m: _ConvergenceMeasure) -> str:
    """Each experiment's ratio against E1 beside the paper's: the Mean row's over the tasks
    present (its task where only one ran); and how many of ours lie on the paper's side of 1."""
    means = frame[frame["task"].astype(str).str.startswith("Mean")]
    means = means[means["experiment"] != REFERENCE]
    if means.empty:
        return ""
    parts, same_side, compared = [], 0, 0
    for r in means.itertuples(index=False):
        ours, theirs = float(getattr(r, m.ratio)), float(getattr(r, f"paper_{m.ratio}"))
        parts.append(f"{r.experiment} {number(ours)} (paper {number(theirs)})")
        if np.isfinite(ours) and np.isfinite(theirs):
            compared += 1
            same_side += (ours >= 1) == (theirs >= 1)
    what = "performance ratio" if m.ratio == "performance_ratio" else "sample-efficiency ratio"
    line = f"{what} against E1, mean over the tasks present: " + ", ".join(parts)
    if compared:
        line += f"; {same_side} of {compared} on the paper's side of 1"
    else:
        line += "; no ratio to compare (nan: no learning, or no E1 run of the task)"
    return line


LEVELS = _ConvergenceMeasure(
    value="level", paper_values=paper.LEVELS,
    ratio="performance_ratio", paper_ratios=paper.PERFORMANCE_RATIOS,
    paper_mean_ratios=paper.MEAN_PERFORMANCE_RATIOS,
    heading="success-rate convergence level and performance ratio (level / E1's)",
    note="ours: level = centre of the fullest of 50 histogram bins of the median test "
    "success curve across seeds (§2.5; of tied bins the highest-valued), over our epochs (paper: 1,000 / 300 / 1,000 / "
    "2,000); Mean over the tasks present (paper: all four).",
)
EPOCHS = _ConvergenceMeasure(
    value="epoch", paper_values=paper.CONVERGENCE_EPOCHS,
    ratio="sample_efficiency_ratio", paper_ratios=paper.SAMPLE_EFFICIENCY_RATIOS,
    paper_mean_ratios=paper.MEAN_SAMPLE_EFFICIENCY_RATIOS,
    heading="convergence epoch and sample-efficiency ratio (E1's epoch / epoch)",
    note="ours: first epoch (counted from 1) at which the median curve, median-smoothed "
    "over 5 epochs ({align}), intersects E1's convergence level (§2.5); nan: never reached, "
    "or no E1 runs for the task. Mean over the tasks present, nan if any is nan.",
)


def table_levels(data: ReportData, experiments: Sequence[str], title: str) -> ReportTable:
    """Table 4 / 6: success-rate convergence level and performance ratio, ours and the paper's."""
    return _convergence_table(data, experiments, title, LEVELS)


def table_epochs(data: ReportData, experiments: Sequence[str], title: str) -> ReportTable:
    """Table 5 / 7: convergence epoch and sample-efficiency ratio, ours and the paper's."""
    return _convergence_table(data, experiments, title, EPOCHS)


def e11_frame(data: ReportData) -> tuple[pd.DataFrame, int]:
    """Table 8 from the E11 runs: per sensor (the paper's names), activations and mean
    ``|ΔQ|`` pooled over seeds, per task and ``all``, with the paper's nan rule applied.

    Returns the frame (columns ``sensor``, then ``activations_<column>`` and
    ``paper_activations_<column>`` for ``all`` and each task present, then the same for
    ``q_difference``; the paper's values from :data:`.paper.TABLE8`, nan for its illegible
    rows) and the episodes per task it pools (the smallest over tasks: probe episodes × seeds).
    """
    from tactile_rl.families.tactile.activations import ALL, activation_frame, apply_nan_rule
    from tactile_rl.families.tactile.sensors import sensor_map

    joined = data.joined()
    joined = joined[(joined["experiment"] == PROBE) & joined["key"].str.startswith("e11/")]
    names = list(sensor_map().paper_names)
    tasks = [t for t in TASKS if t in set(joined["task"])]
    counts: dict[str, np.ndarray] = {}  # e11/activations: also the probe's active steps
    total: dict[str, np.ndarray] = {}
    episodes: list[int] = []

    def per_sensor(rows: pd.DataFrame, prefix: str) -> np.ndarray:
        sel = rows[rows["key"].str.startswith(prefix)]
        sums = sel.assign(sensor=sel["key"].str.slice(len(prefix))).groupby("sensor")["value"].sum()
        return sums.reindex(names).fillna(0.0).to_numpy(dtype=float)

    for task in tasks:
        rows = joined[joined["task"] == task]
        counts[task] = per_sensor(rows, "e11/activations/").astype(np.int64)
        total[task] = per_sensor(rows, "e11/q_total_abs_dq/")
        episodes.append(int(rows[rows["key"] == "e11/probe_episodes"]["value"].sum()))
    count_frame = activation_frame(counts)
    active = {task: c.astype(float) for task, c in counts.items()}
    with np.errstate(invalid="ignore", divide="ignore"):
        dq = {task: np.where(active[task] > 0, total[task] / active[task], np.nan) for task in tasks}
        all_active, all_total = sum(active.values()), sum(total.values())
        dq_all = np.where(all_active > 0, all_total / np.maximum(all_active, 1), np.nan)
    dq_frame = pd.DataFrame({ALL: dq_all} | dq, index=count_frame.index)
    per_task = min(episodes) if episodes else 0
    dq_frame = apply_nan_rule(dq_frame, count_frame, per_task)
    columns: dict[str, pd.Series] = {}
    for source, name in ((count_frame, "activations"), (dq_frame, "q_difference")):
        block = 0 if name == "activations" else 1
        for column in source.columns:
            i = paper.TABLE8_COLUMNS.index(column)
            columns[f"{name}_{column}"] = source[column]
            columns[f"paper_{name}_{column}"] = pd.Series(
                [float(paper.TABLE8[n][block][i]) if n in paper.TABLE8 else np.nan for n in names],
                index=source.index)
    return pd.DataFrame(columns).reset_index(), per_task


def table_e11(data: ReportData) -> ReportTable:
    """Table 8: E11 activations and Q differences of the trained E4 agents."""
    frame, per_task = e11_frame(data)
    paper_columns = [c for c in frame.columns if str(c).startswith("paper_")]
    legible = frame[paper_columns].notna().any(axis=1)
    full = per_task >= PAPER_PROBE_EPISODES and all(f"activations_{t}" in frame for t in TASKS)
    frame["basis"] = np.where(legible, scale_basis(_budget(data), full), "")
    return ComparedTable(
        title="Table 8 — E11: sensor activations and mean |ΔQ| when an active sensor is set to 0",
        frame=frame,
        provenance=data.provenance([PROBE]),
        note=f"ours: the trained E4 agents (Boolean touch, as the paper's -v0 envs) that E11 "
        f"needs, {per_task} probe episodes per task pooled over seeds, activations counted in "
        "the probe's own states (paper: 100 per task over five trained weights); nan where a "
        "sensor had fewer than 25 activations per 100 episodes of a task (50 per 400 over "
        "the tasks in 'all'), thresholds scaled to our episodes. Our 'all' covers the tasks "
        "present, the paper's all four; paper columns: nan for the 16 rows our copy does not "
        "print legibly (paper.TABLE8). basis: reduced scale = below the paper's budget, fewer "
        f"than its {PAPER_PROBE_EPISODES} probe episodes per task or fewer than its four tasks; "
        "emergent = at the paper's scale; empty where the paper's row is illegible.",
        shows=_e11_shows(frame),
    )


PAPER_PROBE_EPISODES = 100
"""Table 8: the paper's probe episodes per task."""


def _e11_shows(frame: pd.DataFrame) -> str:
    """The sensors most often active and with the largest mean |ΔQ| over the tasks present,
    ours and the paper's (over its four tasks)."""
    from tactile_rl.families.tactile.activations import ALL

    def top(column: str) -> str:
        values = frame.set_index("sensor")[column].dropna()
        return str(values.idxmax()) if len(values) and values.max() > 0 else "none"

    parts = []
    for name, what in (("activations", "most often active"), ("q_difference", "largest mean |ΔQ|")):
        column = f"{name}_{ALL}"
        if column in frame:
            parts.append(f"{what}: {top(column)} (paper {top('paper_' + column)})")
    return "; ".join(parts)


def tables(data: ReportData) -> list[ReportTable]:
    """Tables 4–7 for the experiment groups present, and Table 8 when E11 ran, per budget."""
    smoothing_align(data)  # a bad smoothing option stops here, before any table
    out: list[ReportTable] = []
    for _, part in data.by_budget():
        present = set(part.runs["experiment"])
        for _, experiments, level_title, epoch_title, _ in GROUPS:
            if not present & (set(experiments) - {REFERENCE}) and not (
                    experiments == paper.FIGURE4_EXPERIMENTS and REFERENCE in present):
                continue
            out.append(table_levels(part, experiments, level_title))
            out.append(table_epochs(part, experiments, epoch_title))
        if PROBE in present:
            out.append(table_e11(part))
    return out
