"""Named analyses of the tactile study, beside its tables and figures (``FAMILY.analyses``).

``trl report figures`` and ``trl report tables`` draw them with the paper's tables and
figures; ``--only NAME`` draws one alone:

    trl report figures --only headline --include-unfinished
    trl report tables --only headline --include-unfinished --format markdown

* ``headline`` — E1 vs E2 on BlockRotateXYZ (issue 27): the paper's claim that touch
  (E2, 92 continuous sensors) reaches E1's level in fewer epochs (Table 5: 56 against
  129), looked at while the runs train. Per budget, one figure (each seed's test success
  per epoch, the median over seeds smoothed over the paper's five epochs, the paper's E1
  level and both convergence epochs) and one table (per run and per median: epochs done of
  the total, the first epochs reaching 0.5, 0.8 and 0.92, E2 − E1 at epochs 30, 50 and
  70 seed by seed, and the convergence level and epoch once the curves are whole).

Epochs are counted from 1, as in the report (the epoch logged at step ``e`` is epoch
``e + 1``: epochs trained). A run is complete when it has logged its ``epochs`` (300 at the
paper budget); anything that needs the whole curve — the histogram convergence level and
the epoch a curve first meets E1's level (§2.5) — waits for that and says so, rather than
being computed from a prefix (:mod:`tactile_rl.analysis.progress`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from tactile_rl.analysis.convergence import convergence_epoch, convergence_level, learned
from tactile_rl.analysis.curves import SmoothingAlign, median_iqr, median_smooth
from tactile_rl.analysis.progress import first_reach, median_of_pairs, paired_differences
from tactile_rl.families.base import (
    Analysis,
    ReportData,
    ReportTable,
    _compact_ranges,
    resolve_settings,
)
from tactile_rl.families.figures import pyplot, save_figure
from tactile_rl.families.tactile import paper
from tactile_rl.families.tactile.figures import COLORS
from tactile_rl.families.tactile.report import ALIGN_WORDS, SMOOTHING_WINDOW, smoothing_align
from tactile_rl.families.tactile.settings import TactileSettings
from tactile_rl.report.provenance import code_versions

if TYPE_CHECKING:
    from matplotlib.axes import Axes

# ------------------------------------------------------------------ the headline
HEADLINE_TASK = "BlockRotateXYZ"
HEADLINE_CONDITIONS = ("E1", "E2")
"""The runs compared: E1 (no sensors) and E2 (92 continuous sensors); differences are E2 − E1."""
HEADLINE_KEY = "test/success_rate"
HEADLINE_KEYS: tuple[str, ...] = (HEADLINE_KEY,)
"""What the headline reads: test success per epoch (step = epoch index, from 0)."""
PAPER_LEVEL = paper.LEVELS[HEADLINE_TASK]["E1"]
"""E1's convergence level on the task (Table 4: 0.92), the level Table 5's epochs meet."""
REACH_LEVELS: tuple[float, ...] = (0.5, 0.8, PAPER_LEVEL)
"""The levels whose first epochs the table shows: half way, 0.8, and the paper's E1 level."""
DIFFERENCE_EPOCHS: tuple[int, ...] = (30, 50, 70)
"""Epochs (from 1) at which the table shows E2 − E1, seed by seed."""


@dataclass(frozen=True)
class HeadlineCurve:
    """One run's test success per epoch, or the median of one condition's seeds."""

    condition: str
    """``E1`` or ``E2``."""
    seeds: tuple[int, ...]
    """The run's seed, or the seeds of the median."""
    median: bool
    """The median over :attr:`seeds` at each epoch every one of them has logged."""
    values: pd.Series
    """Test success rate indexed by epoch (from 1), in epoch order."""
    total: int
    """Epochs the run will have (its ``epochs`` setting; the median: the largest of its seeds')."""
    done: int
    """Epochs logged so far (the median: the fewest of its seeds')."""
    complete: bool
    """Every epoch is logged (the median: of every seed)."""
    status: str
    """The run's status (``done``, ``running``, ``stopped`` …); the median: empty."""

    @property
    def label(self) -> str:
        """``seed 0``, or ``median (seeds 0–1)``."""
        if self.median:
            return f"median (seed{'s' if len(self.seeds) != 1 else ''} {_compact_ranges(list(self.seeds))})"
        return f"seed {self.seeds[0]}"


def _on_task(data: ReportData, task: str, experiments: tuple[str, ...]) -> ReportData | None:
    """``data`` cut to ``experiments`` on ``task`` (runs, metrics, artifacts and the runs of
    older settings its provenance counts); None where none of those runs is in it."""
    runs = data.runs[(data.runs["task"] == task) & data.runs["experiment"].isin(list(experiments))]
    if runs.empty:
        return None
    ids = set(runs["run_id"])
    artifacts = (data.artifacts[data.artifacts["run_id"].isin(ids)]
                 if "run_id" in data.artifacts.columns else data.artifacts)
    older = data.superseded
    if older is not None:
        older = older[(older["task"] == task) & older["experiment"].isin(list(experiments))]
    return ReportData(runs.reset_index(drop=True), data.metrics[data.metrics["run_id"].isin(ids)],
                      artifacts, data.source, data.budgets, older)


def headline_curves(part: ReportData) -> list[HeadlineCurve]:
    """The curves of one budget's E1 and E2 runs on BlockRotateXYZ: per condition (E1, E2)
    each run by seed, then the median over its seeds (epochs all of them have logged)."""
    joined = part.joined(HEADLINE_CONDITIONS)
    joined = joined[(joined["key"] == HEADLINE_KEY) & (joined["task"] == HEADLINE_TASK)]
    out: list[HeadlineCurve] = []
    for condition in HEADLINE_CONDITIONS:
        runs = part.runs[(part.runs["experiment"] == condition) & (part.runs["task"] == HEADLINE_TASK)]
        runs = runs.sort_values(["seed", "run_id"])
        seeds: list[HeadlineCurve] = []
        for run in runs.itertuples(index=False):
            rows = joined[joined["run_id"] == run.run_id]
            values = rows.groupby("step")["value"].mean().sort_index()  # an epoch logged twice counts once
            values.index = values.index.astype(int) + 1
            values.index.name = "epoch"
            total = int(resolve_settings(run.settings, TactileSettings).epochs)
            done = int(values.index.max()) if len(values) else 0
            seeds.append(HeadlineCurve(condition, (int(run.seed),), False, values.astype(float), total, done,
                                       done >= total, str(run.status)))
        if not seeds:
            continue
        out.extend(seeds)
        frame = pd.concat([pd.DataFrame({"seed": c.seeds[0], "epoch": c.values.index, "value": c.values.to_numpy()})
                           for c in seeds], ignore_index=True)
        med = median_iqr(frame, x="epoch", y="value", group="seed", min_n=len(seeds))
        done = min(c.done for c in seeds)
        med = med[med["epoch"] <= done]
        values = pd.Series(med["median"].to_numpy(dtype=float), index=med["epoch"].astype(int).to_numpy(),
                           name="median").rename_axis("epoch")
        out.append(HeadlineCurve(condition, tuple(c.seeds[0] for c in seeds), True, values,
                                 max(c.total for c in seeds), done, all(c.complete for c in seeds), ""))
    return out


def progress_label(curves: list[HeadlineCurve]) -> str:
    """How far the runs are: ``70 of 300 epochs, 2 seeds (0–1)``; where runs differ,
    ``70 of 300 epochs (runs at 70–85), …``, and seeds per condition where those differ
    (``seeds E1 0–1, E2 0``). Epochs done: the fewest any run has logged."""
    runs = [c for c in curves if not c.median]
    if not runs:
        return "no runs"
    done = [c.done for c in runs]
    totals = sorted({c.total for c in runs})
    text = f"{min(done)} of {'/'.join(str(t) for t in totals)} epochs"
    if min(done) != max(done):
        text += f" (runs at {min(done)}–{max(done)})"
    by_condition = {cond: sorted({c.seeds[0] for c in runs if c.condition == cond})
                    for cond in dict.fromkeys(c.condition for c in runs)}
    sets = list(by_condition.values())
    if all(s == sets[0] for s in sets):
        seeds = sets[0]
        text += f", {len(seeds)} seed{'s' if len(seeds) != 1 else ''} ({_compact_ranges(seeds)})"
    else:
        text += ", seeds " + ", ".join(f"{cond} {_compact_ranges(s)}" for cond, s in by_condition.items())
    return text


def _provenance(part: ReportData) -> str:
    return f"{part.provenance(HEADLINE_CONDITIONS)} · {code_versions(part.runs)}"


def _parts(data: ReportData) -> list[tuple[str, ReportData]]:
    """One budget's E1 and E2 runs on the task, per budget in the registry's order."""
    on_task = _on_task(data, HEADLINE_TASK, HEADLINE_CONDITIONS)
    return [] if on_task is None else on_task.by_budget(HEADLINE_CONDITIONS)


def _title(curves: list[HeadlineCurve]) -> str:
    return f"E1 vs E2 on {HEADLINE_TASK} — test success, {progress_label(curves)}"


# ------------------------------------------------------------------ the table
def _reach_cell(curve: HeadlineCurve, level: float, align: SmoothingAlign) -> int | str:
    epoch = first_reach(curve.values, level, window=SMOOTHING_WINDOW, align=align, complete=curve.complete)
    if np.isfinite(epoch):
        return int(epoch)
    return f"never ({curve.total} epochs)" if curve.complete else f"not yet ({curve.done} epochs)"


def _needs(total: int) -> str:
    return f"needs {total} epochs"


def _whole_curve_cells(curve: HeadlineCurve, reference: HeadlineCurve | None,
                       align: SmoothingAlign) -> tuple[float | str, float | str]:
    """(level, epoch at E1's level) of a complete curve; ``needs N epochs`` before then.

    The level: :func:`~tactile_rl.analysis.convergence.convergence_level` (50 bins, §2.5) of
    the curve; the epoch: the first epoch its smoothed curve meets the level of ``reference``
    (E1's median across seeds), as Table 5 — which needs E1's whole curve too."""
    if not curve.complete:
        return _needs(curve.total), _needs(curve.total)
    level: float | str = convergence_level(curve.values) if learned(curve.values) else "no learning"
    if reference is None:
        return level, "no E1 runs"
    if not reference.complete:
        return level, _needs(reference.total)
    if not learned(reference.values):
        return level, "E1 did not learn"
    if not learned(curve.values):
        return level, "never"
    epoch = convergence_epoch(curve.values, convergence_level(reference.values), window=SMOOTHING_WINDOW,
                              align=align)
    return level, int(epoch) if np.isfinite(epoch) else "never"


def _difference_cell(curve: HeadlineCurve, epoch: int, differences: pd.DataFrame,
                     e1_seeds: set[int]) -> float | str:
    """E2 − E1 at ``epoch`` on an E2 row: the same seed's difference, on the median row the
    median over seed pairs; blank on E1 rows."""
    if curve.condition != "E2":
        return ""
    if not e1_seeds:
        return "no E1 runs"
    if curve.median:
        value = float(median_of_pairs(differences).get(epoch, np.nan))
    elif curve.seeds[0] not in e1_seeds:
        return f"no E1 seed {curve.seeds[0]}"
    else:
        pair = differences[(differences["seed"] == curve.seeds[0]) & (differences["epoch"] == epoch)]
        value = float(pair["difference"].iloc[0])
    return value if np.isfinite(value) else "not reached"


def headline_frame(curves: list[HeadlineCurve], align: SmoothingAlign) -> pd.DataFrame:
    """The headline table's rows: per condition each run by seed, then its median.

    Columns ``condition, legend, seed, status, epochs`` (``70 of 300``), ``reaches <level>``
    per :data:`REACH_LEVELS` (an epoch, ``not yet (N epochs)`` or ``never (N epochs)``),
    ``E2 − E1 @<epoch>`` per :data:`DIFFERENCE_EPOCHS` (on the E2 rows: the same seed's
    difference of test success at that epoch, unsmoothed; the median row: the median over
    seed pairs; ``not reached`` where a run has not got that far), ``level`` and ``epoch @ E1
    level`` (whole-curve values, ``needs N epochs`` before), and the paper's level and epoch
    (Tables 4–5) on the median rows."""
    reference = next((c for c in curves if c.median and c.condition == "E1"), None)
    runs = [c for c in curves if not c.median]
    long = pd.concat([pd.DataFrame({"condition": c.condition, "seed": c.seeds[0], "epoch": c.values.index,
                                    "value": c.values.to_numpy()}) for c in runs], ignore_index=True)
    differences = paired_differences(long, "E2", "E1", DIFFERENCE_EPOCHS)
    e1_seeds = {c.seeds[0] for c in runs if c.condition == "E1"}
    rows: list[dict[str, object]] = []
    for curve in curves:
        row: dict[str, object] = {
            "condition": curve.condition, "legend": paper.LEGEND[curve.condition], "seed": curve.label,
            "status": curve.status, "epochs": f"{curve.done} of {curve.total}",
        }
        for level in REACH_LEVELS:
            row[f"reaches {level:g}"] = _reach_cell(curve, level, align)
        for epoch in DIFFERENCE_EPOCHS:
            row[f"E2 − E1 @{epoch}"] = _difference_cell(curve, epoch, differences, e1_seeds)
        level_cell, epoch_cell = _whole_curve_cells(curve, reference, align)
        row["level"] = level_cell
        row["epoch @ E1 level"] = epoch_cell
        row["paper level (Table 4)"] = paper.LEVELS[HEADLINE_TASK][curve.condition] if curve.median else ""
        row["paper epoch @ E1 level (Table 5)"] = (
            int(paper.CONVERGENCE_EPOCHS[HEADLINE_TASK][curve.condition]) if curve.median else "")
        rows.append(row)
    return pd.DataFrame(rows)


def _note(curves: list[HeadlineCurve], align: SmoothingAlign) -> str:
    total = max(c.total for c in curves)
    return (
        "Epochs counted from 1 (epochs trained). reaches L: the first epoch at which the curve, "
        f"median-smoothed over {SMOOTHING_WINDOW} epochs ({ALIGN_WORDS[align]}), reaches L — a window "
        "still open at the end of an unfinished run does not count; 'not yet (N epochs)': not by the N "
        "epochs logged so far; 'never': the run is complete. "
        f"{PAPER_LEVEL:g} is the paper's E1 level (Table 4). E2 − E1 @e: E2's test success minus E1's at "
        "epoch e, same seed, unsmoothed; on the median row the median over the seed pairs, 'not reached' "
        "until every pair has got that far. level: the histogram convergence level (fullest of 50 bins, "
        "§2.5) of the run's curve, on the median row of the median curve across seeds (Table 4's); epoch "
        "@ E1 level: the first epoch the smoothed curve meets our E1 median's level (Table 5's) — both need "
        f"the whole curve and are shown once it is complete ('needs {total} epochs' until then; the epoch "
        "also waits for every E1 run). paper: the paper's values (Tables 4–5; medians of five seeds over "
        "300 epochs), beside our medians."
    )


def headline_tables(data: ReportData) -> list[ReportTable]:
    """The headline table per budget (:func:`headline_frame`); none without E1 or E2 runs on
    BlockRotateXYZ."""
    align = smoothing_align()
    out: list[ReportTable] = []
    for _, part in _parts(data):
        curves = headline_curves(part)
        if not curves:
            continue
        out.append(ReportTable(title=_title(curves), frame=headline_frame(curves, align),
                               provenance=_provenance(part), note=_note(curves, align)))
    return out


# ------------------------------------------------------------------ the figure
def plot_headline(ax: Axes, curves: list[HeadlineCurve], align: SmoothingAlign = "centred") -> list[str]:
    """Each seed's test success per epoch (thin), each condition's median over seeds
    median-smoothed over five epochs (thick), the paper's E1 level (dashed) and its
    convergence epochs (dotted, where they fall inside the runs' epochs). The x axis runs to
    the runs' total epochs. Returns the paper's epochs that lie beyond it, as words."""
    total = max(c.total for c in curves)
    beyond: list[str] = []
    for curve in curves:
        color = COLORS.get(curve.condition, "gray")
        x = curve.values.index.to_numpy()
        if curve.median:
            ax.plot(x, median_smooth(curve.values.to_numpy(), SMOOTHING_WINDOW, align), color=color, lw=2.0,
                    label=f"{curve.condition} {paper.LEGEND[curve.condition]}: median of "
                          f"{len(curve.seeds)} seed{'s' if len(curve.seeds) != 1 else ''}, smoothed")
        else:
            first = curve.seeds[0] == min(c.seeds[0] for c in curves if c.condition == curve.condition)
            ax.plot(x, curve.values.to_numpy(), color=color, lw=0.7, alpha=0.45,
                    label=f"{curve.condition}: each seed" if first else None)
    ax.axhline(PAPER_LEVEL, color=COLORS["E1"], ls="--", lw=0.9,
               label=f"paper: E1's convergence level {PAPER_LEVEL:g} (Table 4)")
    for condition in dict.fromkeys(c.condition for c in curves):
        epoch = paper.CONVERGENCE_EPOCHS[HEADLINE_TASK][condition]
        text = f"paper: {condition} reaches {PAPER_LEVEL:g} at epoch {epoch:g} (Table 5)"
        if epoch <= total:
            ax.axvline(epoch, color=COLORS.get(condition, "gray"), ls=":", lw=1.2, label=text)
        else:
            beyond.append(f"{condition} {epoch:g}")
    ax.set_xlim(0, total)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(f"epoch (of {total})")
    ax.set_ylabel("test success rate")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)  # the curves rise on the left; the epochs to come are empty
    return beyond


def headline_figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """``tactile_headline_<budget>.<fmt>`` per budget (:func:`plot_headline`), titled with how
    far the runs are; none without E1 or E2 runs on BlockRotateXYZ."""
    align = smoothing_align()
    written: list[Path] = []
    for budget, part in _parts(data):
        curves = headline_curves(part)
        if not curves:
            continue
        fig, ax = pyplot().subplots(figsize=(8.0, 4.8))
        beyond = plot_headline(ax, curves, align)
        fig.suptitle(_title(curves), fontsize=10)
        caption = (f"Thin: each seed's test success per epoch; thick: the median over seeds, median-smoothed "
                   f"over {SMOOTHING_WINDOW} epochs ({ALIGN_WORDS[align]}). Dashed: the paper's E1 level; "
                   "dotted: the paper's convergence epochs.")
        if beyond:
            caption += f" Beyond these epochs: the paper's {', '.join(beyond)}."
        fig.text(0.5, 0.925, caption, fontsize=7, ha="center", va="top", wrap=True)
        written.append(save_figure(fig, Path(out_dir) / f"tactile_headline_{budget}.{fmt}", _provenance(part),
                                   layout=(0, 0.03, 1, 0.9)))
    return written


ANALYSES: dict[str, Analysis] = {
    "headline": Analysis(
        description="E1 vs E2 on BlockRotateXYZ: test success per epoch, first epochs reaching "
                    "0.5/0.8/0.92 and E2 − E1, as far as the runs have got",
        tables=headline_tables, figures=headline_figures, report_keys=HEADLINE_KEYS),
}
"""The tactile family's named analyses (``FAMILY.analyses``; ``trl report … --only NAME``)."""
