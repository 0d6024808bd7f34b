"""Named analyses of the tactile study, beside its tables and figures (``FAMILY.analyses``).

``trl report figures`` and ``trl report tables`` draw them with the paper's tables and
figures; ``--only NAME`` draws one alone:

    trl report figures --only headline --include-unfinished
    trl report tables --only headline --include-unfinished --format markdown
    trl report figures --only fetchpush --include-unfinished
    trl report figures --only learning_curve --include-unfinished
    trl report tables --only fetchreach --format markdown

* ``headline`` — E1 vs E2 on BlockRotateXYZ (issue 27): the paper's claim that touch
  (E2, 92 continuous sensors) reaches E1's level in fewer epochs (Table 5: 56 against
  129), looked at while the runs train. Per budget, one figure (each seed's test success
  per epoch, the median over seeds smoothed over the paper's five epochs, the paper's E1
  level and both convergence epochs) and one table (per run and per median: epochs done of
  the total, the first epochs reaching 0.5, 0.8 and 0.92, E2 − E1 at epochs 30, 50 and
  70 seed by seed, and the convergence level and epoch once the curves are whole).

* ``fetchpush`` — the agent check (issue 15 part 1): the registry experiment ``fetchpush``, our
  DDPG + HER on FetchPush-v4 at the paper's per-epoch layout. Per budget, one figure (test
  success against epochs and CPU-hours: the median over the seeds that reached each epoch,
  their min–max band where ≥ 2 seeds, baselines' published run of openai/baselines#591 and,
  at ``paper``, SB3's peer run from the committed ``docs/results/tactile-fetchpush-sb3.csv``
  that ``scripts/tactile_fetchpush_sb3.py`` writes) and two tables (the median per epoch beside
  both; the first epoch and CPU-hours at which each median reaches 0.5 and 0.9). Drawn from
  the committed per-epoch CSV through a store ``studies/csv_store.py`` rebuilds from it.

* ``fetchreach`` — the agent's trust check (issue #4): the registry experiment ``fetchreach``,
  our DDPG + HER on FetchReach-v4 (``trl run fetchreach --budget small --seeds 3``). Per budget,
  one table: per seed its test success per epoch, the first epoch at ≥ 0.9 and the verdict.

* ``learning_curve`` — the learning-curve runs ``E1-curve`` and ``E2-curve`` on BlockRotateXYZ
  (the paper's per-epoch settings, replay capped; superseded by E1 / E2 with a stop point, kept
  for the stores that hold them). Per budget, one figure (each run's test success against
  epochs and CPU-hours, log axes, beside the paper's convergence epochs at 0.95 core-hours per
  epoch and at our CPU per epoch) and two tables (per run and epoch; per run).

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

from tactile_rl.analysis.bands import (
    first_reaching,
    median_band,
    running_sum,
    seed_counts,
    seed_spans,
    wide_steps,
)
from tactile_rl.analysis.convergence import convergence_epoch, convergence_level, learned
from tactile_rl.analysis.curves import SmoothingAlign, median_iqr, median_smooth
from tactile_rl.analysis.progress import first_reach, median_of_pairs, paired_differences
from tactile_rl.families.base import (
    Analysis,
    ReportData,
    ReportTable,
    _compact_ranges,
    as_settings,
)
from tactile_rl.families.figures import pyplot, save_figure
from tactile_rl.families.provenance import code_versions
from tactile_rl.families.tactile import paper
from tactile_rl.families.tactile.figures import COLORS
from tactile_rl.families.tactile.report import ALIGN_WORDS, SMOOTHING_WINDOW, smoothing_align
from tactile_rl.families.tactile.settings import TactileSettings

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
                      artifacts, data.source, data.budgets, older, options=data.options)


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
            total = int(as_settings(run.settings, TactileSettings).epochs)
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
    align = smoothing_align(data)
    out: list[ReportTable] = []
    for _, part in _parts(data):
        curves = headline_curves(part)
        if not curves:
            continue
        out.append(ReportTable(title=_title(curves), frame=headline_frame(curves, align),
                               provenance=_provenance(part), note=_note(curves, align)))
    return out


# ------------------------------------------------------------------ the figure
SHORT_CURVE = 20
"""Below this many epochs a seed's curve is drawn with its points marked (a run's first
epochs: a line of one or two points is otherwise invisible; the smoothed median needs three)."""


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
            few = len(x) < SHORT_CURVE  # a line of a few points shows nothing without its points
            ax.plot(x, curve.values.to_numpy(), color=color, lw=0.7, alpha=0.8 if few else 0.45,
                    marker="o" if few else None, ms=3.5, label=f"{curve.condition}: each seed" if first else None)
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
    align = smoothing_align(data)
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


# ------------------------------------------------------------------ the FetchPush agent check
FETCHPUSH = "fetchpush"
"""The registry experiment of the agent check (issue 15 part 1): E1 on FetchPush-v4 at the
paper's per-epoch layout (19 workers × 2 rollouts × 50 cycles, 40 batches of 19 × 256, 380
test episodes), γ 0.98; ``trl queue fetchpush --budget paper --seeds 3``."""
FETCHPUSH_TASK = "FetchPush"
EPOCH_CPU, EPOCH_WALL = "time/epoch_cpu_s", "time/epoch_s"
FETCHPUSH_KEYS: tuple[str, ...] = (HEADLINE_KEY, EPOCH_CPU, EPOCH_WALL)
"""What the agent check reads of each run (``agent.train`` logs them after every epoch): test
success, and the epoch's CPU and wall seconds (training and the epoch's test episodes; CPU of
the run's own process, so with ``vec_env = "subproc"`` the env processes' CPU is not in it)."""
EPOCH_COLUMNS = ["run_id", "seed", "budget", "status", "epoch", "test_success_rate", "epoch_cpu_s",
                 "epoch_wall_s", "cpu_s", "wall_s"]
"""One row per run and epoch (:func:`fetchpush_epochs`): the columns of the committed
``docs/results/tactile-fetchpush.csv``."""
FETCHPUSH_LEVELS: tuple[float, ...] = (0.5, 0.9)
"""The median test success levels whose first epoch (and CPU-hours) the check reports."""
PEER_CSV = Path("docs/results/tactile-fetchpush-sb3.csv")
"""The peer run's epochs, as ``scripts/tactile_fetchpush_sb3.py`` writes them (committed),
relative to the working directory or, failing that, to the source checkout (:data:`CHECKOUT`)."""
CHECKOUT = Path(__file__).resolve().parents[3]
"""The source checkout this module was imported from (where :data:`PEER_CSV` is committed)."""
PEER_COLUMNS = ["implementation", "seed", "epoch", "test_success_rate", "epoch_cpu_s", "epoch_wall_s",
                "cpu_s", "wall_s"]
"""The columns of ``scripts/tactile_fetchpush_sb3.py``'s CSV."""
PEER_BUDGET = "paper"
"""The peer run is at the paper's per-epoch layout, so it is drawn beside this budget only."""
REFERENCE_LABEL = "baselines HER (openai/baselines#591)"
PEER_LABEL = "SB3 DDPG + HerReplayBuffer"
FETCHPUSH_CAPTION = (
    "★ openai/baselines#591: a maintainer's run of baselines' HER on FetchPush-v1, 19 MPI workers, one seed, "
    "at epochs trained (its epoch 8 at our 9); on the right at our median CPU-hours of the same epoch, its time "
    "not being published. Plappert et al. 2018's FetchPush curve: its values are not available here, not plotted.")


@dataclass(frozen=True)
class Peer:
    """The peer run beside one budget's runs: its band (:func:`fetchpush_band`) or None, and
    what the caption says of it (why it is not drawn, where it is not)."""

    band: pd.DataFrame | None
    words: str


def fetchpush_epochs(part: ReportData) -> pd.DataFrame:
    """One row per ``fetchpush`` run on FetchPush and epoch, :data:`EPOCH_COLUMNS`: ``epoch``
    counts epochs trained (step + 1); ``cpu_s`` / ``wall_s`` are the running sums of the
    per-epoch seconds (nan from the first epoch a run did not time). Sorted by seed, then epoch."""
    runs = part.runs[(part.runs["experiment"] == FETCHPUSH) & (part.runs["task"] == FETCHPUSH_TASK)]
    wide = wide_steps(part.metrics[part.metrics["run_id"].isin(set(runs["run_id"]))], FETCHPUSH_KEYS)
    if wide.empty:
        return pd.DataFrame(columns=EPOCH_COLUMNS)
    wide = wide.merge(runs[["run_id", "seed", "budget", "status"]], on="run_id")
    wide = wide.rename(columns={HEADLINE_KEY: "test_success_rate", EPOCH_CPU: "epoch_cpu_s",
                                EPOCH_WALL: "epoch_wall_s"})
    wide["epoch"] = wide["step"].astype(int) + 1
    wide = wide.sort_values(["seed", "run_id", "epoch"]).reset_index(drop=True)
    wide["cpu_s"] = running_sum(wide, "epoch_cpu_s")
    wide["wall_s"] = running_sum(wide, "epoch_wall_s")
    for column, kind in (("run_id", int), ("seed", int), ("status", str), ("budget", str)):
        wide[column] = wide[column].astype(kind)
    return wide[EPOCH_COLUMNS]


def fetchpush_band(epochs: pd.DataFrame) -> pd.DataFrame:
    """Per epoch, over the seeds that reached it: ``seeds``, test success ``median``, ``low``
    and ``high`` (the seeds' min and max) and ``cpu_hours`` (the median of the seeds'
    cumulative CPU-hours there). ``epochs``: :func:`fetchpush_epochs`, or the peer's CSV."""
    band = median_band(epochs, x="epoch", y="test_success_rate", cost="cpu_s", cost_scale=1 / 3600)
    return band.rename(columns={"cost": "cpu_hours"})


def read_peer(path: Path) -> pd.DataFrame:
    """The epochs of ``scripts/tactile_fetchpush_sb3.py``'s CSV at ``path``; ``ValueError``
    naming the missing columns if it is not one."""
    frame = pd.read_csv(path)
    missing = [c for c in PEER_COLUMNS if c not in frame]
    if missing:
        raise ValueError(f"{path} is not a CSV of scripts/tactile_fetchpush_sb3.py (no {', '.join(missing)})")
    return frame.sort_values(["seed", "epoch"]).reset_index(drop=True)


def peer_csv() -> Path | None:
    """:data:`PEER_CSV` under the working directory, else under the source checkout; None
    where neither holds it (an installed package without the repository)."""
    for root in (Path.cwd(), CHECKOUT):
        if (root / PEER_CSV).is_file():
            return root / PEER_CSV
    return None


def peer_beside(budget: str) -> Peer:
    """The peer run to draw beside ``budget``'s runs: read from :func:`peer_csv` at
    :data:`PEER_BUDGET` only; otherwise None, with the reason in :attr:`Peer.words`."""
    if budget != PEER_BUDGET:
        return Peer(None, f"SB3's peer run ({PEER_CSV}) is at the paper's layout: drawn beside budget "
                          f"{PEER_BUDGET} only.")
    path = peer_csv()
    if path is None:
        return Peer(None, f"SB3's peer run: no {PEER_CSV} here (scripts/tactile_fetchpush_sb3.py writes it); "
                          "not drawn.")
    try:
        return Peer(fetchpush_band(read_peer(path)), "")
    except (OSError, ValueError) as error:
        return Peer(None, f"SB3's peer run not drawn: {error}.")


def reference_points() -> pd.DataFrame:
    """The baselines run's points at epochs trained: ``epoch, success`` (baselines' epoch + 1)."""
    items = sorted(paper.FETCHPUSH_BASELINES_591.items())
    return pd.DataFrame({"epoch": [e + 1 for e, _ in items], "success": [v for _, v in items]})


def layout_words(runs: pd.DataFrame) -> tuple[str, str]:
    """How the axes name an epoch's episodes, from the runs' stored settings: ``("1,900
    training episodes", "380 test episodes")`` at ``paper``; empty where the runs differ."""
    def count(settings: object, per: str) -> int:
        s = as_settings(settings, TactileSettings)
        return int(s.workers * s.rollouts_per_worker * getattr(s, per))

    words = []
    for per, what in (("cycles", "training"), ("test_rollouts", "test")):
        counts = {count(s, per) for s in runs["settings"]}
        n = counts.pop() if len(counts) == 1 else 0
        words.append(f"{n:,} {what} episode{'s' if n != 1 else ''}" if n else "")
    return words[0], words[1]


def curve_labels(name: str, band: pd.DataFrame) -> tuple[str, str | None]:
    """The legend's words for one curve of :func:`fetchpush_band`: the line's, giving how many
    seeds each epoch's point has (:func:`~tactile_rl.analysis.bands.seed_counts` where the
    count changes), and the band's, None where no epoch has two seeds (a min–max of one seed is
    no range)."""
    counts = sorted({int(n) for n in band["seeds"]})
    if counts == [1]:
        line = f"{name}: 1 seed"
    elif len(counts) == 1:
        line = f"{name}: median over {counts[0]} seeds"
    else:
        line = f"{name}: median over the seeds at each epoch\n({seed_counts(band)})"
    has_band = bool((band["seeds"] >= 2).any())
    return line, (f"{name}: the seeds' min–max" + ("" if min(counts) >= 2 else " (where ≥ 2 seeds)")
                  if has_band else None)


def plot_fetchpush(ax_epochs: Axes, ax_cpu: Axes, band: pd.DataFrame, reference: pd.DataFrame,
                   layout: tuple[str, str] = ("", ""), peer: pd.DataFrame | None = None) -> None:
    """Our median against epochs (``ax_epochs``) and CPU-hours (``ax_cpu``), with the seeds'
    min–max band over the epochs that at least two seeds reached, and the reference points; on
    the CPU axis they sit at our CPU-hours of their epoch. ``layout``: how an epoch's training
    and test episodes are named on the axes. ``peer``: SB3's band (:func:`fetchpush_band` of
    :func:`read_peer`), drawn the same way (no band for a single seed)."""
    curves = [(band, "ours", "tab:blue", "o-")]
    if peer is not None and len(peer):
        curves.append((peer, f"{PEER_LABEL} (peer run)", "tab:orange", "s--"))
    for ax, x in ((ax_epochs, "epoch"), (ax_cpu, "cpu_hours")):
        for frame, name, color, style in curves:
            line, band_label = curve_labels(name, frame)
            if band_label is not None:
                ax.fill_between(frame[x], frame["low"], frame["high"], where=(frame["seeds"] >= 2).to_numpy(),
                                color=color, alpha=0.2, label=band_label, lw=0)
            ax.plot(frame[x], frame["median"], style, color=color, ms=3, label=line)
    ax_epochs.plot(reference["epoch"], reference["success"], "*", color="black", ms=10,
                   ls="none", label=f"{REFERENCE_LABEL}, published")
    at_ours = reference.merge(band[["epoch", "cpu_hours"]], on="epoch").dropna()
    if len(at_ours):
        ax_cpu.plot(at_ours["cpu_hours"], at_ours["success"], "*", color="black", ms=10, ls="none",
                    label=f"{REFERENCE_LABEL}, published, at our CPU-hours")
    training, test = layout
    ax_epochs.set_xlabel("epochs trained" + (f" ({training} each)" if training else ""), fontsize=8)
    ax_cpu.set_xlabel("cumulative CPU-hours of the run's process (training and test)", fontsize=8)
    for ax in (ax_epochs, ax_cpu):
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("test success rate" + (f" ({test} per epoch)" if test else ""), fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="upper left")


def _fetchpush_parts(data: ReportData) -> list[tuple[str, ReportData, pd.DataFrame]]:
    """Per budget (the registry's order): the ``fetchpush`` runs and their epochs; budgets
    whose runs have logged no epoch are left out."""
    on_task = _on_task(data, FETCHPUSH_TASK, (FETCHPUSH,))
    if on_task is None:
        return []
    out = []
    for budget, part in on_task.by_budget([FETCHPUSH]):
        epochs = fetchpush_epochs(part)
        if len(epochs):
            out.append((budget, part, epochs))
    return out


def _fetchpush_provenance(part: ReportData, peer: Peer) -> str:
    text = f"{part.provenance([FETCHPUSH])} · {code_versions(part.runs)}"
    return text + (f" · SB3: {PEER_CSV}" if peer.band is not None else "")


def fetchpush_figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """``tactile_fetchpush_<budget>.<fmt>`` per budget with ``fetchpush`` epochs: test success
    against epochs and against CPU-hours, our median over the seeds that reached each epoch
    (the legend gives how many) with their min–max band where ≥ 2 seeds, beside baselines'
    published points and, at ``paper``, SB3's peer run (:func:`peer_beside`)."""
    import textwrap

    from matplotlib.ticker import MaxNLocator

    written: list[Path] = []
    for budget, part, epochs in _fetchpush_parts(data):
        band, peer = fetchpush_band(epochs), peer_beside(budget)
        fig, (ax_epochs, ax_cpu) = pyplot().subplots(1, 2, figsize=(10, 5.0))
        plot_fetchpush(ax_epochs, ax_cpu, band, reference_points(), layout_words(part.runs), peer.band)
        ax_cpu.xaxis.set_major_locator(MaxNLocator(6))
        ax_epochs.xaxis.set_major_locator(MaxNLocator(8, integer=True))
        title = (f"FetchPush-v4 ({FETCHPUSH}, budget {budget}): our median test success across seeds (band: "
                 "min–max where ≥ 2 seeds) against epochs and CPU-hours, beside baselines' published HER run"
                 + (" and SB3's DDPG + HER without baselines' additions at the same layout (peer run)"
                    if peer.band is not None else ""))
        fig.suptitle(textwrap.fill(title, 130), fontsize=9)
        caption = f"Ours: the median of {seed_spans(band)}; the band where ≥ 2 seeds."
        if peer.band is not None:
            caption += (f" SB3's DDPG + HerReplayBuffer without baselines' additions (peer run, "
                        f"scripts/tactile_fetchpush_sb3.py, {PEER_CSV}): {seed_spans(peer.band)}; what it leaves "
                        "out (random actions, action-L2 term, target clip, per-cycle target updates, baselines' "
                        "normaliser, per-worker buffers and relabelling) is listed in that script.")
        else:
            caption += f" {peer.words}"
        caption += f" {FETCHPUSH_CAPTION}"
        fig.text(0.5, 0.04, textwrap.fill(caption, 160), fontsize=6.5, ha="center", va="bottom")
        written.append(save_figure(fig, Path(out_dir) / f"tactile_fetchpush_{budget}.{fmt}",
                                   _fetchpush_provenance(part, peer), layout=(0.0, 0.15, 1.0, 1.0)))
    return written


def _reference_words() -> str:
    """baselines' published points in words: ``0.061 at epoch 1, 0.687 at 9, 0.895 at 10``."""
    points = [f"{s:.3f} at {'epoch ' if i == 0 else ''}{int(e)}"
              for i, (e, s) in enumerate(zip(reference_points()["epoch"], reference_points()["success"], strict=True))]
    return ", ".join(points)


def _not_reached(band: pd.DataFrame) -> str:
    return f"not reached ({int(band['epoch'].max())} epochs)" if len(band) else "no epochs"


def fetchpush_frame(band: pd.DataFrame, peer: pd.DataFrame | None = None) -> pd.DataFrame:
    """The median per epoch beside baselines' published points (and SB3's median, seeds and
    CPU-hours where ``peer`` is given): one row per epoch of ours; blank where the other has
    no such epoch."""
    reference = dict(zip(reference_points()["epoch"], reference_points()["success"], strict=True))
    peers = {} if peer is None else {int(r.epoch): r for r in peer.itertuples(index=False)}
    rows: list[dict[str, object]] = []
    for r in band.itertuples(index=False):
        row: dict[str, object] = {
            "epoch": int(r.epoch), "seeds": int(r.seeds), "median test success": float(r.median),
            "min": float(r.low), "max": float(r.high), "CPU-hours (median)": float(r.cpu_hours),
            "baselines #591 (published)": reference.get(int(r.epoch), ""),
        }
        if peer is not None:
            other = peers.get(int(r.epoch))
            row["SB3 median (peer)"] = "" if other is None else float(other.median)
            row["SB3 seeds"] = "" if other is None else int(other.seeds)
            row["SB3 CPU-hours"] = "" if other is None else float(other.cpu_hours)
        rows.append(row)
    return pd.DataFrame(rows)


def levels_frame(curves: list[tuple[str, pd.DataFrame]]) -> pd.DataFrame:
    """Per curve (``ours``, the peer), the first epoch and its CPU-hours at which the median
    reaches each of :data:`FETCHPUSH_LEVELS` (``not reached (N epochs)`` where it has not)."""
    rows: list[dict[str, object]] = []
    for name, band in curves:
        row: dict[str, object] = {"curve": name, "seeds": int(band["seeds"].max()) if len(band) else 0,
                                  "epochs": int(band["epoch"].max()) if len(band) else 0}
        for level in FETCHPUSH_LEVELS:
            epoch, hours = first_reaching(band.rename(columns={"cpu_hours": "cost"}), level)
            row[f"median ≥ {level:g}: epoch"] = int(epoch) if np.isfinite(epoch) else _not_reached(band)
            row[f"median ≥ {level:g}: CPU-hours"] = float(hours) if np.isfinite(epoch) else ""
        rows.append(row)
    return pd.DataFrame(rows)


FETCHPUSH_NOTE = (
    "Epochs counted as trained (the stored step + 1). Ours: the median, min and max over the seeds that reached "
    "each epoch (runs still under way have fewer), CPU-hours the median of the seeds' cumulative CPU of the run's "
    "process (training and test). baselines #591: the published test success of a maintainer's run of "
    "baselines' HER on FetchPush-v1 with 19 MPI workers, one seed (openai/baselines#591), at epochs trained (its "
    "epoch 8 at our 9); only three of its epochs could be read. Plappert et al. 2018's curve: not available here.")


def fetchpush_tables(data: ReportData) -> list[ReportTable]:
    """Per budget with ``fetchpush`` epochs: the median per epoch beside baselines' published
    points (and SB3's peer run at ``paper``), and the first epochs at which the medians reach
    0.5 and 0.9."""
    out: list[ReportTable] = []
    for budget, part, epochs in _fetchpush_parts(data):
        band, peer = fetchpush_band(epochs), peer_beside(budget)
        provenance = _fetchpush_provenance(part, peer)
        peer_note = (f" SB3 (peer run): SB3's DDPG + HerReplayBuffer without baselines' additions at the same "
                     f"layout (scripts/tactile_fetchpush_sb3.py, {PEER_CSV}), its median over its seeds."
                     if peer.band is not None else f" {peer.words}")
        beside = " and SB3's peer run" if peer.band is not None else ""
        out.append(ReportTable(
            title=f"FetchPush agent check ({budget}) — our median test success per epoch beside baselines' "
                  f"published HER run{beside}",
            frame=fetchpush_frame(band, peer.band), provenance=provenance, note=FETCHPUSH_NOTE + peer_note))
        curves = [("ours", band)] + ([(f"{PEER_LABEL} (peer run)", peer.band)] if peer.band is not None else [])
        out.append(ReportTable(
            title=f"FetchPush agent check ({budget}) — the first epoch at which the median test success reaches "
                  + " and ".join(f"{level:g}" for level in FETCHPUSH_LEVELS),
            frame=levels_frame(curves), provenance=provenance,
            note="CPU-hours: the median of the seeds' cumulative CPU-hours at that epoch. baselines' published run "
                 f"(openai/baselines#591, epochs trained): {_reference_words()}." + peer_note))
    return out


# ------------------------------------------------------------------ the learning-curve runs
CURVE_EXPERIMENTS: dict[str, str] = {"E1-curve": "E1", "E2-curve": "E2"}
"""The learning-curve runs (registry, BlockRotateXYZ only, superseded by E1 / E2 with a stop
point but kept in the stores that hold them) → the paper's condition each one is."""
CURVE_TASK = "BlockRotateXYZ"
CURVE_KEYS: tuple[str, ...] = ("test/success_rate", "test/mean_q", "train/success_rate", EPOCH_CPU, EPOCH_WALL)
"""What the learning-curve analysis reads per epoch (``agent.train`` logs them)."""
CURVE_COLORS = {"E1": COLORS["E1"], "E2": COLORS["E2"]}


def curve_epochs(part: ReportData) -> pd.DataFrame:
    """One row per learning-curve run and epoch: ``run_id, experiment, condition, seed,
    status, epoch`` (trained, from 1), the :data:`CURVE_KEYS` and ``cpu_hours`` (the running
    sum of the epochs' CPU seconds, in hours; nan from the first epoch not timed). Sorted
    by experiment, seed, epoch."""
    runs = part.runs[part.runs["experiment"].isin(list(CURVE_EXPERIMENTS)) & (part.runs["task"] == CURVE_TASK)]
    wide = wide_steps(part.metrics[part.metrics["run_id"].isin(set(runs["run_id"]))], CURVE_KEYS)
    columns = ["run_id", "experiment", "condition", "seed", "status", "epoch", *CURVE_KEYS, "cpu_hours"]
    if wide.empty:
        return pd.DataFrame(columns=columns)
    wide = wide.merge(runs[["run_id", "experiment", "seed", "status"]], on="run_id")
    wide["condition"] = wide["experiment"].map(CURVE_EXPERIMENTS)
    wide["epoch"] = wide["step"].astype(int) + 1
    wide = wide.sort_values(["experiment", "seed", "run_id", "epoch"]).reset_index(drop=True)
    wide["cpu_hours"] = running_sum(wide, EPOCH_CPU) / 3600.0
    return wide[columns]


def _curve_parts(data: ReportData) -> list[tuple[str, ReportData, pd.DataFrame]]:
    on_task = _on_task(data, CURVE_TASK, tuple(CURVE_EXPERIMENTS))
    if on_task is None:
        return []
    out = []
    for budget, part in on_task.by_budget(list(CURVE_EXPERIMENTS)):
        epochs = curve_epochs(part)
        if len(epochs):
            out.append((budget, part, epochs))
    return out


def _curve_provenance(part: ReportData) -> str:
    return f"{part.provenance(list(CURVE_EXPERIMENTS))} · {code_versions(part.runs)}"


def plot_learning_curve(ax_epochs: Axes, ax_cpu: Axes, epochs: pd.DataFrame) -> None:
    """Each run's test success against epochs (``ax_epochs``) and its CPU-hours (``ax_cpu``),
    log axes, beside the paper's convergence epochs of E1 and E2 on the task (Table 5) at
    E1's level (Table 4): on the CPU axis at the paper's 0.95 core-hours per epoch and at
    our median CPU per epoch."""
    level = paper.LEVELS[CURVE_TASK]["E1"]
    for (experiment, seed), run in epochs.groupby(["experiment", "seed"], sort=True):
        color = CURVE_COLORS[CURVE_EXPERIMENTS[str(experiment)]]
        label = f"{experiment} seed {seed} (ours, {len(run)} epochs)"
        ax_epochs.plot(run["epoch"], run["test/success_rate"], "o-", color=color, ms=3, label=label)
        ax_cpu.plot(run["cpu_hours"], run["test/success_rate"], "o-", color=color, ms=3, label=label)
    per_epoch_h = float(np.nanmedian(epochs[EPOCH_CPU])) / 3600.0 if epochs[EPOCH_CPU].notna().any() else np.nan
    for condition in sorted(set(CURVE_EXPERIMENTS.values())):
        epoch, color = paper.CONVERGENCE_EPOCHS[CURVE_TASK][condition], CURVE_COLORS[condition]
        ax_epochs.plot([epoch], [level], marker="*", ms=12, color=color, ls="none",
                       label=f"paper {condition}: reaches {level} at epoch {epoch:g}")
        hours = epoch * paper.EPOCH_CORE_HOURS
        ax_cpu.plot([hours], [level], marker="*", ms=12, color=color, ls="none",
                    label=f"paper {condition}: epoch {epoch:g} ≈ {hours:.0f} core-hours")
        if np.isfinite(per_epoch_h):
            ax_cpu.plot([epoch * per_epoch_h], [level], marker="x", ms=9, color=color, ls="none",
                        label=f"paper's epoch {epoch:g} ({condition}) at our {per_epoch_h * 60:.0f} CPU-min per epoch")
    for ax in (ax_epochs, ax_cpu):
        ax.axhline(level, color=CURVE_COLORS["E1"], ls="--", lw=0.8)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("test success rate")
        ax.grid(alpha=0.3, which="both")
        ax.set_xscale("log")
        ax.legend(fontsize=7, loc="center left")
    ax_epochs.set_xlim(0.8, 400)
    ax_epochs.set_xlabel("epochs trained (log scale)", fontsize=8)
    low = float(np.nanmin(epochs["cpu_hours"])) if epochs["cpu_hours"].notna().any() else 0.05
    ax_cpu.set_xlim(min(0.05, low * 0.8) or 0.05, 400)
    ax_cpu.set_xlabel(f"CPU-hours of the run's process (paper: {paper.EPOCH_MINUTES:g} min × "
                      f"{paper.EPOCH_CORES} cores per epoch; log scale)", fontsize=8)


def learning_curve_figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """``tactile_learning_curve_<budget>.<fmt>`` per budget with E1-curve / E2-curve epochs on
    BlockRotateXYZ: :func:`plot_learning_curve`."""
    written: list[Path] = []
    for budget, part, epochs in _curve_parts(data):
        fig, (ax_epochs, ax_cpu) = pyplot().subplots(1, 2, figsize=(10, 4.4))
        plot_learning_curve(ax_epochs, ax_cpu, epochs)
        statuses = ", ".join(f"{r.experiment} seed {r.seed} {r.status}"
                             for r in part.runs.sort_values(["experiment", "seed"]).itertuples(index=False))
        fig.suptitle(f"Hand{CURVE_TASK} (budget {budget}): test success per epoch against epochs and CPU-hours, "
                     f"beside the paper's convergence epochs ({statuses})", fontsize=9)
        written.append(save_figure(fig, Path(out_dir) / f"tactile_learning_curve_{budget}.{fmt}",
                                   _curve_provenance(part)))
    return written


def learning_curve_tables(data: ReportData) -> list[ReportTable]:
    """Per budget: one row per learning-curve run and epoch (test and train success, mean test
    Q, the epoch's CPU and wall minutes, CPU-hours so far), then per run its epochs, median
    CPU-minutes per epoch and best test success."""
    out: list[ReportTable] = []
    for budget, part, epochs in _curve_parts(data):
        provenance = _curve_provenance(part)
        frame = pd.DataFrame({
            "run": [f"{e} seed {s}" for e, s in zip(epochs["experiment"], epochs["seed"], strict=True)],
            "epoch": epochs["epoch"].astype(int), "test success": epochs["test/success_rate"],
            "train success": epochs["train/success_rate"], "mean test Q": epochs["test/mean_q"],
            "epoch CPU min": epochs[EPOCH_CPU] / 60, "epoch wall min": epochs[EPOCH_WALL] / 60,
            "CPU-hours so far": epochs["cpu_hours"]})
        out.append(ReportTable(
            title=f"Learning-curve runs on {CURVE_TASK} ({budget}) — per epoch", frame=frame,
            provenance=provenance,
            note="Epochs counted as trained (the stored step + 1); CPU of the run's own process (training and the "
                 "epoch's test episodes)."))
        rows = []
        for (experiment, seed), run in epochs.groupby(["experiment", "seed"], sort=True):
            rows.append({"run": f"{experiment} seed {seed}", "status": str(run["status"].iloc[0]),
                         "epochs": len(run), "CPU min per epoch (median)": float(run[EPOCH_CPU].median() / 60),
                         "best test success": float(run["test/success_rate"].max()),
                         f"paper: {CURVE_EXPERIMENTS[str(experiment)]} reaches {paper.LEVELS[CURVE_TASK]['E1']} at epoch":
                             paper.CONVERGENCE_EPOCHS[CURVE_TASK][CURVE_EXPERIMENTS[str(experiment)]]})
        out.append(ReportTable(
            title=f"Learning-curve runs on {CURVE_TASK} ({budget}) — per run", frame=pd.DataFrame(rows),
            provenance=provenance,
            note=f"The paper's epoch: {paper.EPOCH_MINUTES:g} min on {paper.EPOCH_CORES} cores "
                 f"({paper.EPOCH_CORE_HOURS:.2f} core-hours; §2.3–2.4); its convergence epochs: Table 5, E1's "
                 "level: Table 4."))
    return out


# ------------------------------------------------------------------ the FetchReach trust check
FETCHREACH = "fetchreach"
"""The registry experiment of the agent's trust check (issue #4): E1 on FetchReach-v4, γ 0.98;
``trl run fetchreach --budget small --seeds 3``."""
FETCHREACH_TASK = "FetchReach"
FETCHREACH_LEVEL = 0.9
"""The check's bar: a seed's test success ≥ 0.9 within its epochs."""
FETCHREACH_KEYS: tuple[str, ...] = (HEADLINE_KEY, "test/mean_q", "train/success_rate", EPOCH_WALL)


def fetchreach_frame(part: ReportData) -> pd.DataFrame:
    """Per ``fetchreach`` run on FetchReach: seed, status, epochs logged, the test success of
    each epoch, the first epoch (from 1) at ≥ :data:`FETCHREACH_LEVEL` (blank where none),
    the best, the median wall seconds per epoch, and the verdict (``met``; ``not met`` for a
    run that ended without; ``not yet`` for one still training)."""
    runs = part.runs[(part.runs["experiment"] == FETCHREACH) & (part.runs["task"] == FETCHREACH_TASK)]
    wide = wide_steps(part.metrics[part.metrics["run_id"].isin(set(runs["run_id"]))], FETCHREACH_KEYS)
    rows = []
    for run in runs.sort_values(["seed", "run_id"]).itertuples(index=False):
        epochs = wide[wide["run_id"] == run.run_id].sort_values("step")
        if epochs.empty:
            continue
        success = epochs[HEADLINE_KEY].to_numpy(dtype=float)
        hit = np.flatnonzero(success >= FETCHREACH_LEVEL)
        status = str(run.status)
        rows.append({"seed": int(run.seed), "status": status, "epochs": len(epochs),
                     "test success per epoch": ", ".join(f"{v:.2f}" for v in success),
                     f"first epoch ≥ {FETCHREACH_LEVEL:g}": int(hit[0]) + 1 if hit.size else "",
                     "best": float(np.nanmax(success)),
                     "wall s per epoch (median)": float(epochs[EPOCH_WALL].median()),
                     "verdict": "met" if hit.size else ("not yet" if status in ("running", "queued") else "not met")})
    return pd.DataFrame(rows)


def fetchreach_tables(data: ReportData) -> list[ReportTable]:
    """Per budget with ``fetchreach`` epochs: :func:`fetchreach_frame`."""
    on_task = _on_task(data, FETCHREACH_TASK, (FETCHREACH,))
    if on_task is None:
        return []
    out = []
    for budget, part in on_task.by_budget([FETCHREACH]):
        frame = fetchreach_frame(part)
        if frame.empty:
            continue
        met = int((frame["verdict"] == "met").sum())
        out.append(ReportTable(
            title=f"FetchReach trust check ({budget}) — test success ≥ {FETCHREACH_LEVEL:g} within the run's epochs: "
                  f"{met} of {len(frame)} seeds",
            frame=frame, provenance=f"{part.provenance([FETCHREACH])} · {code_versions(part.runs)}",
            note="DDPG + HER with the paper's agent settings on FetchReach-v4 (T = 50, γ 0.98), the task HER solves "
                 "fastest: an agent that does not reach the bar within a few small epochs is broken. Epochs counted "
                 "as trained; wall seconds under whatever load the machine had."))
    return out


ANALYSES: dict[str, Analysis] = {
    "headline": Analysis(
        description="E1 vs E2 on BlockRotateXYZ: test success per epoch, first epochs reaching "
                    "0.5/0.8/0.92 and E2 − E1, as far as the runs have got",
        tables=headline_tables, figures=headline_figures, report_keys=HEADLINE_KEYS),
    "fetchpush": Analysis(
        description="the agent check: our DDPG + HER on FetchPush-v4 at the paper's per-epoch layout, median "
                    "test success against epochs and CPU-hours beside baselines' published run and SB3's peer run",
        tables=fetchpush_tables, figures=fetchpush_figures, report_keys=FETCHPUSH_KEYS),
    "fetchreach": Analysis(
        description="the agent's trust check: DDPG + HER on FetchReach-v4, test success per epoch and the first "
                    "epoch at ≥ 0.9 per seed",
        tables=fetchreach_tables, report_keys=FETCHREACH_KEYS),
    "learning_curve": Analysis(
        description="the learning-curve runs E1-curve and E2-curve on BlockRotateXYZ: test success per epoch "
                    "against epochs and CPU-hours beside the paper's convergence epochs",
        tables=learning_curve_tables, figures=learning_curve_figures, report_keys=CURVE_KEYS),
}
"""The tactile family's named analyses (``FAMILY.analyses``; ``trl report … --only NAME``)."""
