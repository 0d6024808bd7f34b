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
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_rl.analysis.curves import median_iqr
from tactile_rl.analysis.stats import quartiles
from tactile_rl.analysis.windows import (
    attempt_durations,
    attempt_of_rows,
    attempt_of_steps,
    overlap_windows,
)
from tactile_rl.families.base import ReportData, ReportTable
from tactile_rl.families.checkpoint import checkpoint_index
from tactile_rl.families.curricula import paper
from tactile_rl.families.curricula.settings import PHASES
from tactile_rl.report.compare import (
    EMERGENT,
    NOT_YET_MEASURED,
    PAPER_BUDGET,
    REDUCED_SCALE,
    ComparedTable,
    PaperPart,
    not_run_note,
    number,
    scale_basis,
)

CHAIN = paper.CURRICULA
EXPERIMENTS = (*paper.CURRICULA, paper.SCRATCH)
PHASE1_PREFIX = "phase1-"
PHASE1 = tuple(PHASE1_PREFIX + c for c in paper.CURRICULA)
"""The phase-1 study (Reach then Reach-Hold at the paper's 96 envs): one experiment per curriculum."""
PHASE23_PREFIX = "phase23-"
PHASE23 = tuple(PHASE23_PREFIX + c for c in paper.CURRICULA)
"""Grasp then Pick-and-Place continuing the phase-1 study: ``phase23-C`` needs ``phase1-C`` of
the same seed and budget and goes on from its final Reach-Hold model and its totals."""


@dataclass(frozen=True)
class Study:
    """Experiments reported together: ``experiments`` in drawing order (each trains one
    curriculum, :func:`curriculum_of`, and each phase is trained by one experiment per
    curriculum), ``label`` what titles call the study."""

    label: str
    experiments: tuple[str, ...]
    figures: tuple[int, ...]
    """The paper's figures drawn for it (1–6)."""
    name: str = ""
    """Prefix of its figure files' names (none for the chain)."""
    later: tuple[str, ...] = ()
    """Experiments that continue another of the study's runs (``phase23-*`` after
    ``phase1-*``): their figures and verdicts say 'not yet measured' while none has run."""

    def experiment(self, curriculum: str, phase: str, present: Sequence[str] | None = None) -> str | None:
        """The study's experiment that trains ``phase`` for ``curriculum`` (of ``present``
        where given), or None."""
        for exp in self.experiments:
            if curriculum_of(exp) == curriculum and (present is None or exp in present):
                if exp == paper.SCRATCH or (exp.startswith(PHASE1_PREFIX) and phase not in PHASE1_PHASES) or (
                        exp.startswith(PHASE23_PREFIX) and phase in PHASE1_PHASES):
                    continue
                return exp
        return None


PHASE1_PHASES = ("reach", "reach_hold")
STUDIES = (
    Study("", EXPERIMENTS, (1, 2, 3, 4, 5, 6)),
    Study("96 envs", (*PHASE1, *PHASE23), (1, 2, 3, 4, 5), "96envs_", PHASE23),
)


PAPER_PARTS: tuple[PaperPart, ...] = (
    PaperPart("Fig. 1", "figure", "Phase 1A and 1B success against time", CHAIN, alternatives=(PHASE1,)),
    PaperPart("Fig. 2", "figure", "Phase 2 (Grasp) success and reward", CHAIN, alternatives=(PHASE23,)),
    PaperPart("Fig. 3", "figure", "Phase 3 (Pick-and-Place) success and reward", CHAIN, alternatives=(PHASE23,)),
    PaperPart("Fig. 4", "figure", "Phase 3 against the chain's cumulative training time", CHAIN,
              alternatives=(PHASE23,)),
    PaperPart("Fig. 5", "figure", "Phase 3 reward with the training time matched", CHAIN, alternatives=(PHASE23,)),
    PaperPart("Fig. 6", "figure", "Pick-and-Place from scratch beside the chains' Phase 3", (*CHAIN, paper.SCRATCH),
              needs_all=True),
    PaperPart("Curricula — final success", "table", "final success per curriculum and phase (the paper: in words)",
              EXPERIMENTS, alternatives=((*PHASE1, *PHASE23),)),
    PaperPart("Curricula — training-time ratio", "table", "developed / all training time per phase",
              ("developed", "all"), needs_all=True,
              alternatives=(("phase1-developed", "phase1-all", "phase23-developed", "phase23-all"),)),
)
"""The paper's figures (its Results state no table; the two tables here hold what its text
states) this report draws (``trl report html`` names the missing)."""


def curriculum_of(experiment: str) -> str:
    """The curriculum an experiment of :data:`STUDIES` trains (its colour in the figures)."""
    return experiment.removeprefix(PHASE1_PREFIX).removeprefix(PHASE23_PREFIX)


def needed_experiment(experiment: str) -> str | None:
    """The experiment whose run of the same seed and budget ``experiment``'s run continues
    (the registry's ``needs`` of ``phase23-*``), or None."""
    if experiment.startswith(PHASE23_PREFIX):
        return PHASE1_PREFIX + experiment.removeprefix(PHASE23_PREFIX)
    return None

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


# ------------------------------------------------------------------ windows
UNRECORDED = -2
"""The window of a run whose data carry no attempt times (a hand-built :class:`ReportData`)."""
UNPLACED = -1
"""The window of a run-phase trained in two windows (resumed in another), or whose rows fit no
attempt: it pairs with nothing."""


def phase_pieces(data: ReportData, phase: str, experiments: Sequence[str] | None = None) -> pd.DataFrame:
    """When each run trained ``phase``: one row per run and attempt that logged an evaluation
    of it, columns ``run_id, experiment, seed, attempt, start, end`` (UTC). ``attempt`` is the
    attempt's number, -1 where no attempt fits a row (then ``start``/``end`` are NaT).

    A row's time is its attempt's start plus its ``wall_s`` (seconds since that attempt's
    recorder started). The attempt of each of the run's evaluations: the last attempt that
    started from a checkpoint before the row's step
    (:func:`~tactile_rl.analysis.windows.attempt_of_steps`, from the run's checkpoint
    artifacts: each one's time and chain step); without checkpoint times, from the rows'
    seconds in step order (:func:`~tactile_rl.analysis.windows.attempt_of_rows`). A piece ends at the phase's last
    evaluation in that attempt and begins at the evaluation before it in the same attempt (the
    previous phase's last) or, where there is none, at the attempt's start. Empty where
    ``data`` has no attempts."""
    columns = ["run_id", "experiment", "seed", "attempt", "start", "end"]
    if data.attempts is None or data.attempts.empty:
        return pd.DataFrame(columns=columns)
    joined = data.joined(experiments)
    keys = {f"{p}/success_rate": p for p in PHASES}
    rows = joined[joined["key"].isin(list(keys))].assign(phase=lambda f: f["key"].map(keys))
    out: list[dict[str, object]] = []
    for run_id, run in rows.groupby("run_id"):
        if phase not in set(run["phase"]):
            continue
        run = run.sort_values(["step", "wall_s"]).drop_duplicates(["step", "phase"])
        tries = data.attempts[data.attempts["run_id"] == run_id].sort_values("number")
        started = pd.to_datetime(tries["started_at"]).tolist()
        ended = pd.to_datetime(tries["ended_at"]).tolist()
        resumed = _resumed_from(data.artifacts, int(run_id), started)
        if resumed is not None:
            index = attempt_of_steps(run["step"].astype(float).tolist(), resumed)
        else:
            durations = attempt_durations(started, [None if pd.isna(e) else e for e in ended],
                                          tries["status"].tolist())
            index = attempt_of_rows(run["wall_s"].astype(float).tolist(), durations)
        times = [started[i] + pd.Timedelta(seconds=float(w)) if i >= 0 else pd.NaT
                 for i, w in zip(index, run["wall_s"], strict=True)]
        phases = run["phase"].tolist()
        first = run.iloc[0]
        pieces: dict[int, list[object]] = {}
        for k, (i, t, p) in enumerate(zip(index, times, phases, strict=True)):
            if p != phase:
                continue
            number = int(tries["number"].iloc[i]) if i >= 0 else -1
            if number not in pieces:
                before = times[k - 1] if k and index[k - 1] == i and i >= 0 else (started[i] if i >= 0 else pd.NaT)
                pieces[number] = [before, t]
            else:
                pieces[number][1] = t
        for number, (begin, finish) in pieces.items():
            out.append({"run_id": run_id, "experiment": first["experiment"], "seed": int(first["seed"]),
                        "attempt": number, "start": begin, "end": finish})
    return pd.DataFrame(out, columns=columns)


def _resumed_from(artifacts: pd.DataFrame, run_id: int, started: Sequence[pd.Timestamp]) -> list[float] | None:
    """Per attempt of the run (``started``: their starts in number order), the chain step of
    the newest checkpoint recorded before it started (its checkpoint's index, the chunk's
    mark: chain timesteps), ``-inf`` for none; None where the artifacts carry no checkpoint
    times (hand-built data), and the rows' seconds must say."""
    if "created_at" not in artifacts.columns or artifacts.empty:
        return None
    own = artifacts[(artifacts["run_id"] == run_id) & (artifacts["kind"] == "checkpoint")]
    marks: list[tuple[pd.Timestamp, int]] = []
    for created, path in zip(own["created_at"], own["path"], strict=True):
        index = checkpoint_index(Path(str(path)))
        if index is not None:
            marks.append((pd.Timestamp(created), index))
    if not marks:
        return None
    return [max((float(m) for c, m in marks if c < begin), default=float("-inf")) for begin in started]


def pair_windows(data: ReportData, phase: str, experiments: Sequence[str]) -> pd.DataFrame:
    """The window in which each run of ``experiments`` trained ``phase``: one row per run,
    columns ``run_id, window, start, end`` (the run-phase's first piece's start, last piece's
    end).

    A **window** is a set of runs that trained the phase side by side: the pieces of
    :func:`phase_pieces` of these runs that overlap in time, directly or through a chain of
    overlaps, are one window (:func:`~tactile_rl.analysis.windows.overlap_windows`), numbered
    1, 2, … in time order. A run-phase whose pieces fall in two windows (stopped, and resumed
    beside other runs or alone) is :data:`UNPLACED`, so that no ratio mixes two windows; where
    the data carry no attempt times every run is :data:`UNRECORDED`."""
    runs = data.runs[data.runs["experiment"].isin(list(experiments))]
    if data.attempts is None:
        return pd.DataFrame({"run_id": runs["run_id"], "window": UNRECORDED, "start": pd.NaT, "end": pd.NaT})
    pieces = phase_pieces(data, phase, experiments)
    placed = pieces[pieces["attempt"] >= 0]
    windows = overlap_windows(placed["start"].tolist(), placed["end"].tolist())
    placed = placed.assign(window=[w + 1 for w in windows])
    out = []
    for run_id, run in pieces.groupby("run_id"):
        own = placed[placed["run_id"] == run_id]
        window = int(own["window"].iloc[0]) if len(own) == len(run) and own["window"].nunique() == 1 else UNPLACED
        out.append({"run_id": run_id, "window": window, "start": run["start"].min(), "end": run["end"].max()})
    return pd.DataFrame(out, columns=["run_id", "window", "start", "end"])


def window_label(window: int, spans: pd.DataFrame) -> str:
    """``1 (12-16 20:10–23:42 UTC)``: the window's number and the span of its runs' pieces."""
    if window == UNRECORDED:
        return "not recorded"
    sel = spans[spans["window"] == window]
    begin, finish = sel["start"].min(), sel["end"].max()
    if pd.isna(begin) or pd.isna(finish):
        return str(window)
    end_fmt = "%H:%M:%S" if begin.date() == finish.date() else "%m-%d %H:%M:%S"
    return f"{window} ({begin:%m-%d %H:%M:%S}–{finish:{end_fmt}} UTC)"


def run_finals(data: ReportData, phase: str, level: float = SUCCESS_LEVEL) -> pd.DataFrame:
    """Per run that evaluated ``phase``: its last evaluation's ``train_cpu_s``, ``train_s``,
    ``timesteps``, ``success_rate``, ``mean_reward``, and the CPU and wall seconds of its first
    evaluation with success ≥ ``level`` (nan: never); columns ``run_id, experiment, seed, …``."""
    evals = evaluations(data, phase)
    out = []
    for run_id, run in evals.groupby("run_id"):
        last = run.iloc[-1]
        out.append({"run_id": run_id, "experiment": last["experiment"], "seed": int(last["seed"]),
                    "train_cpu_s": last["train_cpu_s"], "train_s": last["train_s"], "timesteps": last["timesteps"],
                    "success_rate": last["success_rate"], "mean_reward": last["mean_reward"],
                    "cpu_s_to_level": _first_crossing(run, level, "train_cpu_s"),
                    "s_to_level": _first_crossing(run, level, "train_s")})
    return pd.DataFrame(out, columns=["run_id", "experiment", "seed", "train_cpu_s", "train_s", "timesteps",
                                      "success_rate", "mean_reward", "cpu_s_to_level", "s_to_level"])


def ratio_rows(data: ReportData, level: float = SUCCESS_LEVEL, study: Study = STUDIES[0]) -> pd.DataFrame:
    """Per phase and window (:func:`pair_windows`) in which both developed and all trained the
    phase: developed's training CPU seconds over all's for the whole phase (the medians over the
    window's runs of each: the headline), and for the time to reach ``level``; the same two
    ratios of training wall-clock; the paper's wall-clock ratio beside. A phase that both
    trained but never side by side gets one row, window ``none shared``, with its ratios nan:
    no median here mixes two windows. ``seeds`` names each side's seeds in the window."""
    out = []
    key, cpu_key = f"ratio_to_{level:g}", f"cpu_ratio_to_{level:g}"
    for phase in PHASES:
        dev_exp, all_exp = study.experiment("developed", phase), study.experiment("all", phase)
        if dev_exp is None or all_exp is None:
            continue
        finals = run_finals(data, phase, level)
        finals = finals[finals["experiment"].isin([dev_exp, all_exp])]
        if set(finals["experiment"]) != {dev_exp, all_exp}:
            continue
        spans = pair_windows(data, phase, [dev_exp, all_exp])
        finals = finals.merge(spans, on="run_id", how="left")
        text, _ = paper.WALL_CLOCK_RATIO_DEVELOPED_ALL[phase]
        rows = []
        for window, sel in finals.groupby("window"):
            if window == UNPLACED:
                continue
            dev, al = sel[sel["experiment"] == dev_exp], sel[sel["experiment"] == all_exp]
            if dev.empty or al.empty:
                continue
            rows.append(_ratio_row(phase, window_label(int(window), spans), dev, al, text, key, cpu_key))
        if not rows:
            dev, al = finals[finals["experiment"] == dev_exp], finals[finals["experiment"] == all_exp]
            row = _ratio_row(phase, "none shared", dev, al, text, key, cpu_key)
            for column in ("cpu_ratio_phase", cpu_key, "ratio_phase", key):
                row[column] = float("nan")
            rows.append(row)
        out.extend(rows)
    return pd.DataFrame(out)


def _ratio_row(phase: str, window: str, dev: pd.DataFrame, al: pd.DataFrame, text: str,
               key: str, cpu_key: str) -> dict[str, object]:
    def med(frame: pd.DataFrame, column: str) -> float:
        return _median_never(frame[column].tolist()) if column.endswith("_to_level") else float(
            np.median(frame[column]))

    return {
        "phase": phase, "window": window,
        "seeds": f"{_seed_list(dev)}; {_seed_list(al)}",
        "developed_cpu_s": med(dev, "train_cpu_s"), "all_cpu_s": med(al, "train_cpu_s"),
        "cpu_ratio_phase": _ratio(med(dev, "train_cpu_s"), med(al, "train_cpu_s")),
        cpu_key: _ratio(med(dev, "cpu_s_to_level"), med(al, "cpu_s_to_level")),
        "developed_s": med(dev, "train_s"), "all_s": med(al, "train_s"),
        "ratio_phase": _ratio(med(dev, "train_s"), med(al, "train_s")),
        key: _ratio(med(dev, "s_to_level"), med(al, "s_to_level")),
        "paper_ratio": text,
    }


def _in_window(label: str) -> str:
    """``in window 2`` for a :func:`window_label`; ``(windows not recorded)`` without attempt times."""
    return "(windows not recorded)" if label == "not recorded" else f"in window {label.split(' ')[0]}"


def _seed_list(frame: pd.DataFrame) -> str:
    seeds = ", ".join(str(int(s)) for s in sorted(frame["seed"]))
    return f"{curriculum_of(str(frame['experiment'].iloc[0]))} {seeds}"


# ------------------------------------------------------------------ offsets (Figures 4 and 5)
def offset_evaluations(data: ReportData, phase: str, study: Study = STUDIES[0]) -> pd.DataFrame:
    """:func:`evaluations` of ``phase`` with each run's earlier phases added, as the paper's
    Figure 4 offsets each curriculum's Phase 3 by its prior training: columns
    ``offset_timesteps, offset_s, offset_cpu_s`` (per run: the final ``timesteps``, ``train_s``
    and ``train_cpu_s`` of every phase before ``phase`` that the run trained, and of every
    phase of the run it continues — ``phase1-C`` of the same seed for ``phase23-C`` —), and
    ``cum_timesteps, cum_train_s, cum_train_cpu_s`` (the phase's own plus the offset). Offsets
    are nan where a run it continues is not in ``data``."""
    evals = evaluations(data, phase)
    evals = evals[evals["experiment"].isin(list(study.experiments))]
    earlier = list(PHASES[:PHASES.index(phase)])
    finals = {p: run_finals(data, p) for p in earlier}
    offsets: dict[int, dict[str, float]] = {}
    for run_id, run in evals.groupby("run_id"):
        exp, seed = str(run["experiment"].iloc[0]), int(run["seed"].iloc[0])
        sources = [run_id]
        needed = needed_experiment(exp)
        if needed is not None:
            match = data.runs[(data.runs["experiment"] == needed) & (data.runs["seed"] == seed)]
            sources.append(int(match["run_id"].iloc[0]) if len(match) else -1)
        total = {"offset_timesteps": 0.0, "offset_s": 0.0, "offset_cpu_s": 0.0}
        for p in earlier:
            f = finals[p][finals[p]["run_id"].isin(sources)]
            total["offset_timesteps"] += float(f["timesteps"].sum())
            total["offset_s"] += float(f["train_s"].sum())
            total["offset_cpu_s"] += float(f["train_cpu_s"].sum())
        if -1 in sources:
            total = dict.fromkeys(total, float("nan"))
        offsets[int(run_id)] = total
    for column in ("offset_timesteps", "offset_s", "offset_cpu_s"):
        evals[column] = evals["run_id"].map(lambda r, c=column: offsets.get(int(r), {}).get(c, float("nan")))
    evals["cum_timesteps"] = evals["timesteps"] + evals["offset_timesteps"]
    evals["cum_train_s"] = evals["train_s"] + evals["offset_s"]
    evals["cum_train_cpu_s"] = evals["train_cpu_s"] + evals["offset_cpu_s"]
    return evals.reset_index(drop=True)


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
    phase; the training-time ratio developed / all per phase and window; final success per
    phase beside the paper's words; a verdict per figure. The paper's statements are in each
    table's note, once per phase (not a column repeated on every row)."""
    out: list[ReportTable] = []
    for study in STUDIES:
        out.extend(_study_tables(data, study))
    return out


WINDOW_NOTE = (
    "window: runs that trained the phase side by side, recognised from the store: each "
    "evaluation belongs to the last attempt that resumed from a checkpoint before its step, and "
    "its time is that attempt's start (the attempts table) plus its wall_s; a run's "
    "piece of the phase runs from the evaluation before it in that attempt (or the attempt's "
    "start) to the phase's last evaluation in it, and pieces of developed's and all's runs "
    "that overlap in time, directly or through a chain of overlaps, are one window (numbered "
    "in time order, its span in UTC); a run whose phase lies in two windows (stopped and "
    "resumed elsewhere) pairs with none; 'none shared': both trained the phase, never side by "
    "side, so no ratio. Medians are over one window's runs only, never across windows.")
PAPER_MEASURE = ("wall-clock in the paper, CPU seconds here: the paper's ratios are wall-clock "
                 "(\"real\") time at its 96 SubprocVecEnv workers per run (Results); ours, "
                 "cpu_ratio_*, are training CPU seconds of one process on one core, and ratio_* our "
                 "wall-clock at our own parallelism (vec_env of the runs), so neither is the paper's "
                 "measure until a wall-clock comparison at its parallelism exists")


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
        ratios = ratio_rows(part, study=study)
        pair = [e for e in experiments if curriculum_of(e) in ("developed", "all")]
        if not ratios.empty:
            pair_done = all(done.get(e, False) for e in pair)
            ratios["basis"] = [scale_basis(budget, pair_done) if paper.WALL_CLOCK_RATIO_DEVELOPED_ALL[p][1] else ""
                               for p in ratios["phase"]]
            out.append(ComparedTable(
                f"Curricula — training-time ratio developed / all per phase ({label}{budget})", ratios,
                part.provenance(pair),
                note=f"{WINDOW_NOTE} seeds: developed's, all's in the window; cpu_ratio_phase (the "
                     "headline): the phase's training CPU seconds, developed over all (medians over the "
                     "window's runs; less disturbed by other jobs than wall-clock, but not immune: on a "
                     "shared machine the same work has cost 1.6× the CPU seconds from one session to "
                     f"another, hence windows); cpu_ratio_to_{level}: the same for the CPU time to reach "
                     f"success {level}, like for like; ratio_*: the same two ratios of training "
                     f"wall-clock; paper_ratio: the paper's developed / all time per phase (Results, "
                     f"Figures 1–2), marked as the paper's. {PAPER_MEASURE}. " + BASIS_NOTE,
                shows=_ratio_shows(ratios)))
        beside = closeness_rows(rows, study)
        if not beside.empty:
            beside["basis"] = [scale_basis(budget, all(done.get(e, False) for e in experiments))] * len(beside)
            out.append(ComparedTable(
                f"Curricula — final success per phase beside the paper ({label}{budget})", beside, prov,
                note=f"per curriculum: the final success (median over seeds) and, *_last_step, the success "
                     f"at the episode's last step; spread: the largest minus the smallest final success "
                     f"of the curricula the paper compares (paper_curricula); ours: close / similar where "
                     f"the spread is at most {SIMILAR_SUCCESS:g} (our choice: the paper gives words, no "
                     f"numbers), and where the paper places a curriculum below the others, whether it is "
                     f"(slightly: by at most {SIMILAR_SUCCESS:g}; far: by more). " + BASIS_NOTE,
                shows=_closeness_shows(beside)))
        found = verdicts(part, study, budget)
        out.append(ComparedTable(
            f"Curricula — verdict per figure ({label}{budget})",
            pd.DataFrame([{"figure": f"Fig. {v.figure}", "paper": v.paper, "ours": v.ours, "verdict": v.verdict,
                           "basis": v.basis} for v in found]),
            part.provenance(),
            note="verdict: reproduced, not reproduced (by how much), or not yet measured, from the "
                 "runs in this table's provenance at this budget; a budget below paper or a run not "
                 "done is not yet measured whatever it shows. Ratios: " + PAPER_MEASURE + ". Final "
                 f"success: close / similar within {SIMILAR_SUCCESS:g}; '≈ r' within a factor "
                 f"{RATIO_TOLERANCE:g} of r. " + BASIS_NOTE,
            shows="; ".join(f"Fig. {v.figure}: {v.verdict.split(':')[0].split(' (')[0]}" for v in found)))
    return out


# ------------------------------------------------------------------ beside the paper's words
SIMILAR_SUCCESS = 0.1
"""Final success rates at most this far apart are 'close' / 'similar' (our choice: the paper
states words, no numbers)."""
RATIO_TOLERANCE = 1.25
"""A ratio within this factor of the paper's '≈ r' agrees with it (our choice)."""


def closeness_rows(rows: pd.DataFrame, study: Study = STUDIES[0]) -> pd.DataFrame:
    """Per phase of :func:`phase_rows` ``rows``: each curriculum's final success and its success
    at the episode's last step (medians over seeds), the spread of the curricula the paper
    compares (:data:`.paper.FINAL_SUCCESS_WORD`), the paper's word and ours."""
    out = []
    for phase in PHASES:
        sel = rows[rows["phase"] == phase]
        if sel.empty:
            continue
        by = {curriculum_of(str(r.experiment)): r for r in sel.itertuples(index=False)}
        word, compared = paper.FINAL_SUCCESS_WORD[phase]
        row: dict[str, object] = {"phase": phase}
        for c in paper.CURRICULA:
            if c in by:
                row[c] = by[c].success
        for c in paper.CURRICULA:
            if c in by:
                row[f"{c}_last_step"] = by[c].success_final_step
        claim = _closeness(phase, {c: float(by[c].success) for c in by})
        row["paper_curricula"] = ", ".join(compared)
        row["spread"] = claim.spread
        row["paper"] = word + (f"; {paper.BELOW[phase][0]} {paper.BELOW[phase][1]}" if phase in paper.BELOW else "")
        row["ours"] = claim.text
        out.append(row)
    return pd.DataFrame(out)


@dataclass(frozen=True)
class Claim:
    """One of the paper's statements read on our runs: ``ok`` True (holds), False (does
    not), None (cannot be read: a run or pair missing); ``text`` what we measured; ``by``
    how far off where it does not hold."""

    ok: bool | None
    text: str
    by: str = ""
    spread: float = float("nan")


def _closeness(phase: str, success: dict[str, float]) -> Claim:
    """The paper's final-success statement on ``phase`` against each curriculum's median."""
    word, compared = paper.FINAL_SUCCESS_WORD[phase]
    present = [c for c in compared if c in success]
    if len(present) < 2:
        return Claim(None, f"{word}: needs {', '.join(compared)}; ran {', '.join(success) or 'none'}")
    values = [success[c] for c in present]
    spread = max(values) - min(values)
    close = spread <= SIMILAR_SUCCESS + 1e-9
    parts = [f"{'' if close else 'not '}{word} (spread {number(spread, 2)}"
             f"{' ≤ ' if close else ' > '}{SIMILAR_SUCCESS:g})"]
    by = [] if close else [f"spread {number(spread, 2)}, {number(spread - SIMILAR_SUCCESS, 2)} over {SIMILAR_SUCCESS:g}"]
    ok: bool | None = close
    if phase in paper.BELOW:
        low, how = paper.BELOW[phase]
        others = [success[c] for c in paper.CURRICULA if c != low and c in success]
        if low not in success or not others:
            parts.append(f"{low} below: not run")
            ok = None if ok else ok
        else:
            gap = min(others) - success[low]
            slight = how.startswith("slightly")
            held = (0 < gap <= SIMILAR_SUCCESS + 1e-9) if slight else gap > SIMILAR_SUCCESS
            parts.append(f"{low} {'' if held else 'not '}{how.split(' ')[0]} below ({low} {number(success[low], 2)},"
                         f" the others' lowest {number(min(others), 2)})")
            if not held:
                by.append(f"{low} at {number(success[low], 2)}, the others' lowest {number(min(others), 2)}"
                          f" (paper: {how})")
            ok = (ok and held) if ok is not None else None
    return Claim(ok, "; ".join(parts), "; ".join(by), spread)


def _closeness_shows(beside: pd.DataFrame) -> str:
    return "final success beside the paper: " + "; ".join(
        f"{paper.PHASE_TITLES[r['phase']]} {r['ours']} (paper: {r['paper']})" for _, r in beside.iterrows())


# ------------------------------------------------------------------ verdicts
@dataclass(frozen=True)
class Verdict:
    """The verdict on one of the paper's figures: its claim, what our runs show, and
    ``reproduced``, ``not reproduced (…)`` or ``not yet measured (…)``."""

    figure: int
    paper: str
    ours: str
    verdict: str
    basis: str


REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
NOT_MEASURED = "not yet measured"


def _ratio_claims(part: ReportData, study: Study, phases: Sequence[str]) -> list[Claim]:
    """The paper's developed / all ratio of each of ``phases`` against ours, per window."""
    ratios = ratio_rows(part, study=study)
    claims = []
    for phase in phases:
        text, value = paper.WALL_CLOCK_RATIO_DEVELOPED_ALL[phase]
        if value is None:
            continue
        title = paper.PHASE_TITLES[phase]
        sel = ratios[ratios["phase"] == phase] if not ratios.empty else ratios
        measured = sel[sel["cpu_ratio_phase"].notna()] if len(sel) else sel
        if measured.empty:
            why = "no developed and all run side by side" if len(sel) else "developed or all not run"
            claims.append(Claim(None, f"{title} developed / all: {why}"))
            continue
        held, by, texts = [], [], []
        for r in measured.itertuples(index=False):
            ours = float(r.cpu_ratio_phase)
            ok = ours < value if text.startswith("<") else value / RATIO_TOLERANCE <= ours <= value * RATIO_TOLERANCE
            held.append(ok)
            texts.append(f"{number(ours, 2)} {_in_window(str(r.window))}")
            if not ok:
                by.append(f"{title} {number(ours / value, 2)}× the paper's {text}")
        claims.append(Claim(all(held), f"{title} developed / all CPU {', '.join(texts)} (paper {text}, wall-clock)",
                            "; ".join(by)))
    return claims


def _success_claims(part: ReportData, study: Study, phases: Sequence[str]) -> list[Claim]:
    rows = phase_rows(part, experiments=study.experiments)
    claims = []
    for phase in phases:
        sel = rows[rows["phase"] == phase] if not rows.empty else rows
        success = {curriculum_of(str(r.experiment)): float(r.success) for r in sel.itertuples(index=False)}
        claim = _closeness(phase, success)
        claims.append(Claim(claim.ok, f"{paper.PHASE_TITLES[phase]}: {claim.text}", claim.by))
    return claims


def _initial_reward_claim(part: ReportData, study: Study) -> Claim:
    """Figure 3: developed's initial Phase-3 reward above all's (first evaluation, medians)."""
    evals = evaluations(part, "pick_place")
    first = {}
    for c in ("developed", "all"):
        exp = study.experiment(c, "pick_place")
        sel = evals[evals["experiment"] == exp]
        if len(sel):
            first[c] = float(np.median(sel.groupby("seed").head(1)["mean_reward"]))
    if len(first) < 2:
        return Claim(None, "initial reward: developed or all not run")
    ok = first["developed"] > first["all"]
    return Claim(ok, f"first Phase-3 reward developed {number(first['developed'], 3)}, all {number(first['all'], 3)}",
                 "" if ok else f"developed {number(first['all'] - first['developed'], 3)} below all")


def first_success_times(part: ReportData, study: Study) -> dict[str, float]:
    """Figure 4: per curriculum, the median over seeds of the offset training CPU seconds
    (:func:`offset_evaluations`) of the first Phase-3 evaluation with any success (nan:
    half or more never succeeded)."""
    evals = offset_evaluations(part, "pick_place", study)
    out = {}
    for exp, sel in evals.groupby("experiment"):
        times = [_first_crossing(run, 1e-12, "cum_train_cpu_s") for _, run in sel.groupby("seed")]
        out[curriculum_of(str(exp))] = _median_never(times)
    return out


def _offset_claim(part: ReportData, study: Study) -> Claim:
    times = first_success_times(part, study)
    if "developed" not in times or "all" not in times:
        return Claim(None, "Phase 3 offset: developed or all not run")
    dev, al = times["developed"], times["all"]
    text = (f"first Phase-3 success at offset CPU {number(dev)} s (developed), {number(al)} s (all)")
    if np.isnan(dev) and np.isnan(al):
        return Claim(False, text + ": neither succeeded", "no Phase-3 success")
    if np.isnan(dev):
        return Claim(False, text, "developed never succeeded")
    ok = np.isnan(al) or dev < al
    return Claim(bool(ok), text, "" if ok else f"developed {number(dev / al, 2)}× all's time")


def matched_time(part: ReportData, study: Study) -> dict[str, float]:
    """Figure 5: all's total training CPU seconds at its Phase 3's end (median over seeds,
    offsets included), developed's end, and — where developed's runs go on that far —
    developed's success and reward at all's total against all's final ones; keys
    ``all_end, developed_end, developed_success, developed_reward, all_success, all_reward``
    (nan where not measured)."""
    evals = offset_evaluations(part, "pick_place", study)
    out = dict.fromkeys(("all_end", "developed_end", "developed_success", "developed_reward", "all_success",
                         "all_reward"), float("nan"))
    ends = {curriculum_of(str(e)): sel.groupby("seed").tail(1) for e, sel in evals.groupby("experiment")}
    if "all" not in ends or "developed" not in ends:
        return out
    out["all_end"] = float(np.median(ends["all"]["cum_train_cpu_s"]))
    out["developed_end"] = float(np.median(ends["developed"]["cum_train_cpu_s"]))
    out["all_success"] = float(np.median(ends["all"]["success_rate"]))
    out["all_reward"] = float(np.median(ends["all"]["mean_reward"]))
    if out["developed_end"] >= out["all_end"]:
        dev = evals[(evals["experiment"].map(curriculum_of) == "developed") & (evals["cum_train_cpu_s"] <= out["all_end"])]
        at = dev.groupby("seed").tail(1)
        out["developed_success"] = float(np.median(at["success_rate"]))
        out["developed_reward"] = float(np.median(at["mean_reward"]))
    return out


def _matched_claim(part: ReportData, study: Study) -> Claim:
    m = matched_time(part, study)
    if np.isnan(m["all_end"]):
        return Claim(None, "Phase 3 at matched time: developed or all not run")
    if np.isnan(m["developed_success"]):
        share = m["developed_end"] / m["all_end"] if m["all_end"] else float("nan")
        return Claim(None, f"developed's runs end at {number(m['developed_end'])} CPU-s, {number(share, 2)} of all's "
                           f"total {number(m['all_end'])}: not extended to all's time (no longer developed run)")
    gap = m["all_success"] - m["developed_success"]
    ok = abs(gap) <= SIMILAR_SUCCESS + 1e-9
    return Claim(ok, f"at all's total {number(m['all_end'])} CPU-s: developed success {number(m['developed_success'], 2)}, "
                     f"reward {number(m['developed_reward'])}; all {number(m['all_success'], 2)}, "
                     f"{number(m['all_reward'])}", "" if ok else f"success {number(gap, 2)} apart")


def _scratch_claim(part: ReportData) -> Claim:
    evals = evaluations(part, "pick_place")
    sel = evals[evals["experiment"] == paper.SCRATCH]
    if sel.empty:
        return Claim(None, "no run from scratch")
    best = float(sel["success_rate"].max())
    gain = float(np.median(sel.groupby("seed").tail(1)["mean_reward"]) - np.median(sel.groupby("seed").head(1)["mean_reward"]))
    return Claim(best <= 0.0, f"scratch best success {number(best, 2)}, reward gain {number(gain)} (first to last "
                              "evaluation)", "" if best <= 0.0 else f"scratch succeeded ({number(best, 2)})")


def verdicts(part: ReportData, study: Study, budget: str) -> list[Verdict]:
    """A verdict on each figure of ``study`` from ``part`` (one budget): the paper's claim
    (:data:`.paper.FIGURES`) read on our runs. Reproduced where every statement holds, not
    reproduced where one does not (saying by how much), not yet measured where one cannot be
    read, where the figure's experiments have not run (``phase23-*``), at a budget below
    ``paper`` or with a run not done."""
    done = _done(part)
    present = set(part.runs["experiment"])
    out = []
    for n in study.figures:
        phases = {1: ("reach", "reach_hold"), 2: ("grasp",), 3: ("pick_place",)}.get(n, ("pick_place",))
        needed = [e for e in study.experiments if e != paper.SCRATCH and any(
            study.experiment(curriculum_of(e), p) == e for p in phases)]
        if n == 6:
            needed = [paper.SCRATCH]
        missing = [e for e in needed if e not in present]
        if n == 6 and paper.SCRATCH not in present or n != 6 and not (set(needed) & present):
            out.append(Verdict(n, paper.FIGURES[n], "no runs", f"{NOT_MEASURED} (no runs of {', '.join(needed)}"
                               + (f": trl run {study.later[0].split('-')[0]} --budget paper --seed 0"
                                  if study.later and set(needed) <= set(study.later) else "") + ")",
                               NOT_YET_MEASURED))
            continue
        claims: list[Claim] = []
        if n in (1, 2, 3):
            claims += _success_claims(part, study, phases)
        if n in (1, 2):
            claims += _ratio_claims(part, study, phases)
        if n == 3:
            claims.append(_initial_reward_claim(part, study))
        if n == 4:
            claims.append(_offset_claim(part, study))
        if n == 5:
            claims.append(_matched_claim(part, study))
        if n == 6:
            claims.append(_scratch_claim(part))
        ours = "; ".join(c.text for c in claims)
        full = budget == PAPER_BUDGET and all(done.get(e, False) for e in needed if e in present) and not missing
        failed = [c for c in claims if c.ok is False]
        unread = [c for c in claims if c.ok is None]
        if failed:
            reading = f"{NOT_REPRODUCED} ({'; '.join(c.by for c in failed if c.by)})"
        elif unread:
            reading = f"{NOT_MEASURED} ({'; '.join(c.text for c in unread)})"
        else:
            reading = REPRODUCED
        if not full:
            why = (f"runs at {budget}, below the paper's budget" if budget != PAPER_BUDGET else
                   "not every run done" if not missing else f"not run: {', '.join(missing)}")
            verdict = f"{NOT_MEASURED} ({why}); at this scale {reading}"
            basis = REDUCED_SCALE if budget != PAPER_BUDGET or not missing else NOT_YET_MEASURED
        else:
            verdict, basis = reading, EMERGENT if not unread or failed else NOT_YET_MEASURED
        out.append(Verdict(n, paper.FIGURES[n], ours, verdict, basis))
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
    """Developed / all training CPU per phase and window beside the paper's wall-clock ratio."""
    parts = []
    for r in ratios.itertuples(index=False):
        where = "no pair in one window" if r.window == "none shared" else (
            f"{number(r.cpu_ratio_phase, 2)} {_in_window(str(r.window))}")
        parts.append(f"{paper.PHASE_TITLES[r.phase]} {where} (paper {r.paper_ratio})")
    return ("developed / all training CPU time (CPU seconds here, wall-clock in the paper): " + ", ".join(parts))
