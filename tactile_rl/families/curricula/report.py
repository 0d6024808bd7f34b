"""Tables of the curricula study, our numbers beside the paper's statements, and the frames
its figures (``figures.py``) draw from.

``tables(data)`` here and ``figures.figures(data, out_dir, fmt)`` read the finished runs of two studies
from a :class:`ReportData` (metric keys as :mod:`.ppo` logs them): the chain (``all``,
``random``, ``developed`` and ``scratch``) and the phase-1 study at the paper's 96 envs
(``phase1-all``, ``phase1-random``, ``phase1-developed``: :data:`STUDIES`). Each study and
budget gets its own tables and figures.

Curves: at every evaluation the runs of one curriculum share their timesteps (the chain's
chunks are deterministic), so per evaluation we take the median and IQR across seeds of
the value (:func:`~tactile_rl.analysis.curves.median_iqr`) and the median across seeds of
the wall-clock (training seconds: collection plus updates, evaluations excluded). The
paper smooths its curves; we plot the evaluations as measured.

The paper states its results in words, not numbers (``paper.py``), so the tables set ours
beside its statements (in the notes) and its developed / all time ratios. Every row says its
``basis`` (``report.compare``): ``reduced scale`` below the paper's budget or where a run of
the row is not done (read as it stands), ``emergent`` otherwise; a ratio row the paper states
nothing for has none. Rows are only the experiments and phases that ran; the first line of a
note names the study's experiments that have not. Each table's ``shows`` line is made from its
rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from tactile_rl.analysis.curves import median_iqr
from tactile_rl.analysis.stats import quartiles
from tactile_rl.families.base import ReportData, ReportTable
from tactile_rl.families.curricula import paper
from tactile_rl.families.curricula.settings import PHASES
from tactile_rl.report.compare import ComparedTable, PaperPart, not_run_note, number, scale_basis

CHAIN = paper.CURRICULA
EXPERIMENTS = (*paper.CURRICULA, paper.SCRATCH)
PHASE1_PREFIX = "phase1-"
PHASE1 = tuple(PHASE1_PREFIX + c for c in paper.CURRICULA)
"""The phase-1 study (Reach then Reach-Hold at the paper's 96 envs): one experiment per curriculum."""


@dataclass(frozen=True)
class Study:
    """Experiments reported together: ``experiments`` in drawing order, ``developed`` and
    ``all`` the two whose ratio the tables give, ``label`` what titles call the study."""

    label: str
    experiments: tuple[str, ...]
    developed: str
    all: str
    figures: tuple[int, ...]
    """The paper's figures drawn for it (1–6)."""
    name: str = ""
    """Prefix of its figure files' names (none for the chain)."""


STUDIES = (
    Study("", EXPERIMENTS, "developed", "all", (1, 2, 3, 4, 5, 6)),
    Study("phase 1 at 96 envs", PHASE1, PHASE1_PREFIX + "developed", PHASE1_PREFIX + "all", (1,), "96envs_"),
)


PAPER_PARTS: tuple[PaperPart, ...] = (
    PaperPart("Fig. 1", "figure", "Phase 1A and 1B success against time", CHAIN),
    PaperPart("Fig. 2", "figure", "Phase 2 (Grasp) success and reward", CHAIN),
    PaperPart("Fig. 3", "figure", "Phase 3 (Pick-and-Place) success and reward", CHAIN),
    PaperPart("Fig. 4", "figure", "Phase 3 against the chain's cumulative training time", CHAIN),
    PaperPart("Fig. 5", "figure", "Phase 3 reward with the training time matched", CHAIN),
    PaperPart("Fig. 6", "figure", "Pick-and-Place from scratch beside the chains' Phase 3", (*CHAIN, paper.SCRATCH),
              needs_all=True),
    PaperPart("Curricula — final success", "table", "final success per curriculum and phase (the paper: in words)",
              EXPERIMENTS),
    PaperPart("Curricula — training-time ratio", "table", "developed / all training time per phase",
              ("developed", "all"), needs_all=True),
)
"""The paper's figures (its Results state no table; the two tables here hold what its text
states) this report draws (``trl report html`` names the missing)."""


def curriculum_of(experiment: str) -> str:
    """The curriculum an experiment of :data:`STUDIES` trains (its colour in the figures)."""
    return experiment.removeprefix(PHASE1_PREFIX)

SUCCESS_LEVEL = 0.8
"""Success rate whose first crossing the time-to-level table reports (our choice: the
paper names no level)."""
COLORS = {"all": "tab:blue", "random": "tab:orange", "developed": "tab:green", "scratch": "tab:gray"}

# ------------------------------------------------------------------ frames
EVAL_COLUMNS = ("success_rate", "success_final_step", "mean_reward", "timesteps", "train_s", "train_cpu_s")
"""Per-phase metrics of an evaluation that the report reads (``P/<column>``)."""
CHAIN_COLUMNS = {"chain/train_s": "chain_train_s", "chain/train_cpu_s": "chain_train_cpu_s",
                 "chain/timesteps": "chain_timesteps"}
REPORT_KEYS: tuple[str, ...] = (
    *(f"{phase}/{column}" for phase in PHASES for column in EVAL_COLUMNS), *CHAIN_COLUMNS)
"""What the tables and figures here read, the store's filter of metric keys
(``Family.report_keys``): :data:`EVAL_COLUMNS` of every phase and :data:`CHAIN_COLUMNS`. A
key read but not declared here would reach the report as no rows:
``tests/families/curricula/test_report.py`` runs the tables on exactly these keys and on
every key a run logs, and compares."""


def evaluations(data: ReportData, phase: str) -> pd.DataFrame:
    """One row per evaluation of ``phase`` in every run: ``experiment, seed, run_id, step,``
    :data:`EVAL_COLUMNS` ``, chain_train_s, chain_train_cpu_s, chain_timesteps``
    (``timesteps``, ``train_s`` and ``train_cpu_s`` phase-local; ``step`` the chain's
    timesteps; a column a store did not log — ``train_cpu_s`` or ``success_final_step`` in
    stores from before they were — is nan). Steps of ``phase`` without an evaluation (the
    per-update rows) are left out."""
    joined = data.joined()
    keys = {f"{phase}/{c}": c for c in EVAL_COLUMNS}
    rows = joined[joined["key"].isin(list(keys))]
    columns = ["experiment", "seed", "run_id", "step", *EVAL_COLUMNS, *CHAIN_COLUMNS.values()]
    if rows.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
    wide = rows.pivot_table(index=["experiment", "seed", "run_id", "step"], columns="key",
                            values="value", aggfunc="last").rename(columns=keys).reset_index()
    chain = joined[joined["key"].isin(list(CHAIN_COLUMNS))]
    if not chain.empty:
        chain = chain.pivot_table(index=["run_id", "step"], columns="key", values="value",
                                  aggfunc="last").reset_index().rename(columns=CHAIN_COLUMNS)
        wide = wide.merge(chain, on=["run_id", "step"], how="left")
    for c in columns:
        if c not in wide:
            wide[c] = np.nan
    wide = wide[wide["success_rate"].notna()]
    return wide[columns].sort_values(["experiment", "seed", "step"]).reset_index(drop=True)


def curve(evals: pd.DataFrame, experiment: str, y: str, x: str) -> pd.DataFrame:
    """Median and IQR across seeds of ``y`` per evaluation, with the median ``x`` there:
    columns ``x, median, q25, q75, n``."""
    sel = evals[evals["experiment"] == experiment]
    if sel.empty:
        return pd.DataFrame(columns=["x", "median", "q25", "q75", "n"])
    stats = median_iqr(sel, x="step", y=y, group="seed")
    xs = sel.groupby("step")[x].median()
    stats["x"] = stats["step"].map(xs)
    return stats[["x", "median", "q25", "q75", "n"]]


def _first_crossing(run: pd.DataFrame, level: float, column: str) -> float:
    hit = run[run["success_rate"] >= level]
    return float(hit[column].iloc[0]) if len(hit) else float("nan")


def phase_rows(data: ReportData, level: float = SUCCESS_LEVEL,
               experiments: Sequence[str] = EXPERIMENTS) -> pd.DataFrame:
    """Per experiment and phase: seeds, final success (the last evaluation's any-step
    success rate: median, q25, q75; and the median of its success at the episode's last
    step), final mean reward (median), phase timesteps and training seconds, wall and CPU
    (median), and the median
    over seeds of the first timesteps / wall seconds / CPU seconds at which the success rate
    reached ``level`` (nan where a seed never did: the median then counts it as never, i.e.
    nan if half or more never did)."""
    out = []
    for phase in PHASES:
        evals = evaluations(data, phase)
        for exp in experiments:
            sel = evals[evals["experiment"] == exp]
            if sel.empty:
                continue
            finals = sel.groupby("seed").tail(1)
            q25, med, q75 = quartiles(finals["success_rate"])
            last_step = finals["success_final_step"].dropna()
            t_level, s_level, c_level = [], [], []
            for _, run in sel.groupby("seed"):
                t_level.append(_first_crossing(run, level, "timesteps"))
                s_level.append(_first_crossing(run, level, "train_s"))
                c_level.append(_first_crossing(run, level, "train_cpu_s"))
            out.append({
                "experiment": exp, "phase": phase, "seeds": int(finals["seed"].nunique()),
                "success": med, "q25": q25, "q75": q75,
                "success_final_step": float(np.median(last_step)) if len(last_step) else float("nan"),
                "reward": float(np.median(finals["mean_reward"])),
                "timesteps": float(np.median(finals["timesteps"])),
                "train_s": float(np.median(finals["train_s"])),
                "train_cpu_s": float(np.median(finals["train_cpu_s"])),
                f"timesteps_to_{level:g}": _median_never(t_level),
                f"s_to_{level:g}": _median_never(s_level),
                f"cpu_s_to_{level:g}": _median_never(c_level),
            })
    return pd.DataFrame(out)


def _median_never(values: Sequence[float]) -> float:
    """Median where nan means 'never' (counted as +∞); nan if the median is never."""
    arr = np.array([np.inf if np.isnan(v) else v for v in values], dtype=float)
    if arr.size == 0:
        return float("nan")
    m = float(np.median(arr))
    return m if np.isfinite(m) else float("nan")


def ratio_rows(rows: pd.DataFrame, level: float = SUCCESS_LEVEL, study: Study = STUDIES[0]) -> pd.DataFrame:
    """Per phase: developed's training CPU time over all's for the whole phase (median CPU
    seconds: the headline, which other jobs on the machine inflate less than wall-clock) and for the time
    to reach ``level``, like for like; the same two ratios of wall-clock; the paper's ratio
    beside. ``study`` names which experiments are developed and all."""
    out = []
    for phase in PHASES:
        sel = rows[rows["phase"] == phase].set_index("experiment")
        if study.developed not in sel.index or study.all not in sel.index:
            continue
        dev, al = sel.loc[study.developed], sel.loc[study.all]
        text, _ = paper.WALL_CLOCK_RATIO_DEVELOPED_ALL[phase]
        key, cpu_key = f"s_to_{level:g}", f"cpu_s_to_{level:g}"
        out.append({
            "phase": phase, "seeds": f"{int(dev['seeds'])}, {int(al['seeds'])}",
            "developed_cpu_s": dev["train_cpu_s"], "all_cpu_s": al["train_cpu_s"],
            "cpu_ratio_phase": _ratio(dev["train_cpu_s"], al["train_cpu_s"]),
            f"cpu_ratio_to_{level:g}": _ratio(dev[cpu_key], al[cpu_key]),
            "ratio_phase": _ratio(dev["train_s"], al["train_s"]),
            f"ratio_to_{level:g}": _ratio(dev[key], al[key]),
            "paper_ratio": text,
        })
    return pd.DataFrame(out)


def _ratio(a: float, b: float) -> float:
    return a / b if b and not np.isnan(b) else float("nan")


# ------------------------------------------------------------------ tables
def paper_notes(phases: Sequence[str], experiments: Sequence[str]) -> list[str]:
    """The paper's statements on final success, one line per phase in ``phases`` (in the
    chain's order), and the scratch statement where scratch is in ``experiments``."""
    lines = []
    for phase in PHASES:
        if phase not in phases:
            continue
        text = paper.FINAL_SUCCESS_STATEMENTS[phase]
        if phase == "pick_place" and paper.SCRATCH in experiments:
            text += "; " + paper.SCRATCH_STATEMENT
        lines.append(f"paper, {paper.PHASE_TITLES[phase]}: {text}.")
    return lines


def tables(data: ReportData) -> list[ReportTable]:
    """Per study and budget: final success and time to a success level per curriculum and
    phase; the training-time ratio developed / all per phase. The paper's statements are in
    each table's note, once per phase (not a column repeated on every row)."""
    out: list[ReportTable] = []
    for study in STUDIES:
        out.extend(_study_tables(data, study))
    return out


def _study_tables(data: ReportData, study: Study) -> list[ReportTable]:
    out: list[ReportTable] = []
    label = f"{study.label}, " if study.label else ""
    for budget, part in data.by_budget(study.experiments):
        rows = phase_rows(part, experiments=study.experiments)
        if rows.empty:
            continue
        done = _done(part)
        rows["basis"] = [scale_basis(budget, done[e]) for e in rows["experiment"]]
        experiments = list(dict.fromkeys(rows["experiment"]))
        prov = part.provenance(experiments)
        level = f"{SUCCESS_LEVEL:g}"
        note = "\n".join([
            "success: the phase's last evaluation, the fraction of episodes in which the phase's "
            "success criterion held at some step (median across seeds; q25, q75: IQR); "
            "success_final_step: the fraction in which it held at the episode's last step (median); "
            "reward: mean episode reward there; "
            f"*_to_{level}: first evaluation with success ≥ {level}, median over seeds (nan: half "
            "or more never got there); train_s: training wall-clock (collection + updates) of the "
            "phase, train_cpu_s its CPU time. " + BASIS_NOTE
            + not_run_note(study.experiments, experiments, "no rows"),
            *paper_notes(list(dict.fromkeys(rows["phase"])), experiments),
        ])
        out.append(ComparedTable(f"Curricula — final success per curriculum and phase ({label}{budget})",
                                 rows, prov, note=note, shows=_success_shows(rows)))
        ratios = ratio_rows(rows, study=study)
        if not ratios.empty:
            pair_done = done.get(study.developed, False) and done.get(study.all, False)
            ratios["basis"] = [scale_basis(budget, pair_done) if paper.WALL_CLOCK_RATIO_DEVELOPED_ALL[p][1] else ""
                               for p in ratios["phase"]]
            out.append(ComparedTable(
                f"Curricula — training-time ratio developed / all per phase ({label}{budget})", ratios,
                part.provenance([study.developed, study.all]),
                note="seeds: developed's, all's; cpu_ratio_phase (the headline): the phase's "
                     "training CPU seconds, developed over all (medians over seeds; less disturbed "
                     "by other jobs than wall-clock, but not immune: on a shared machine the same "
                     "work has cost 1.6× the CPU seconds from one session to another, so compare "
                     f"runs that ran under the same conditions); cpu_ratio_to_{level}: the same for the CPU "
                     f"time to reach success {level}, like for like; ratio_*: the same two ratios "
                     "of training wall-clock; paper_ratio: the paper's developed / all time per "
                     "phase (Results, Figures 1–2: a wall-clock ratio on its cluster). " + BASIS_NOTE,
                shows=_ratio_shows(ratios)))
    return out


BASIS_NOTE = ("basis: reduced scale = below the paper's budget, or a run not done (as it stands); "
              "emergent = the paper's settings, runs done.")


def _done(part: ReportData) -> dict[str, bool]:
    """Experiment → whether every run of it in ``part`` is done (not one still in progress)."""
    status = part.runs["status"] if "status" in part.runs else pd.Series("done", index=part.runs.index)
    return {str(e): bool((status[part.runs["experiment"] == e] == "done").all())
            for e in part.runs["experiment"].unique()}


def _success_shows(rows: pd.DataFrame) -> str:
    """Per phase, each curriculum's final success (median over seeds)."""
    parts = []
    for phase in PHASES:
        sel = rows[rows["phase"] == phase]
        if len(sel):
            values = ", ".join(f"{r.experiment} {number(r.success, 2)}" for r in sel.itertuples(index=False))
            parts.append(f"{paper.PHASE_TITLES[phase]} {values}")
    return "final success (median over seeds): " + "; ".join(parts) if parts else ""


def _ratio_shows(ratios: pd.DataFrame) -> str:
    """Developed / all training CPU per phase beside the paper's wall-clock ratio."""
    parts = [f"{paper.PHASE_TITLES[r.phase]} {number(r.cpu_ratio_phase, 2)} (paper {r.paper_ratio})"
             for r in ratios.itertuples(index=False)]
    return "developed / all training CPU time: " + ", ".join(parts)
