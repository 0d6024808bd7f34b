"""Figures of the curricula study: the paper's Figures 1–6 from the store, ours beside its claims.

``figures(data, out_dir, fmt)`` draws them per study and budget from the frames the tables
read (``report.py``: :func:`~.report.evaluations`, :func:`~.report.curve`,
:data:`~.report.STUDIES`). Every time axis is drawn in training CPU time and in
wall-clock; a title says what the plot shows and the paper's claim is on its own line,
marked ``paper:``. Plot functions take data and an ``Axes``; only :func:`figures` writes
files (``families.figures.save_figure``: provenance stamp, Agg backend).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from tactile_rl.families.base import ReportData
from tactile_rl.families.curricula import paper
from tactile_rl.families.curricula.report import (
    CHAIN,
    COLORS,
    EXPERIMENTS,
    STUDIES,
    SUCCESS_LEVEL,
    Study,
    curriculum_of,
    curve,
    evaluations,
    matched_time,
    needed_experiment,
    offset_evaluations,
    verdicts,
)
from tactile_rl.families.figures import pyplot, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


# ------------------------------------------------------------------ plots
SECONDS = {"train_s": "training wall-clock (s)", "train_cpu_s": "training CPU time (s)",
           "chain_train_s": "chain's training wall-clock (s)",
           "chain_train_cpu_s": "chain's training CPU time (s)",
           "cum_train_s": "wall-clock with earlier phases (s)",
           "cum_train_cpu_s": "CPU time with earlier phases (s)",
           "cum_timesteps": "timesteps with earlier phases"}
WALL = ("train_s", "chain_train_s", "cum_train_s")
"""The wall-clock axes: each says at what parallelism our runs stepped their envs, beside the
paper's 96 SubprocVecEnv workers (:func:`wall_note`)."""
LOAD_SPREAD = 1.25
"""CPU ÷ wall-clock ratios of the drawn runs more than this factor apart: the runs did not
share one load, and the caption says to read the CPU panels."""


@dataclass(frozen=True)
class Panel:
    """One axes of a figure: ``y`` of ``phase``'s evaluations against ``x``
    (a column of :func:`evaluations`)."""

    phase: str
    y: str
    x: str
    xlabel: str
    ylabel: str


@dataclass(frozen=True)
class FigureSpec:
    """One figure: its file ``name``, panel grid, the experiments it may draw, its ``title``
    (what the plot shows), and ``claim`` (the paper's, printed on a line marked ``paper:``)."""

    name: str
    panels: tuple[tuple[Panel, ...], ...]
    experiments: tuple[str, ...]
    title: str
    claim: str
    symlog: bool = False
    offset: bool = False
    """Phase 3 offset by each run's earlier phases (:func:`~.report.offset_evaluations`;
    Figures 4 and 5), and the offsets in the caption."""
    matched: bool = False
    """Figure 5: the x axes reach all's total time, marked, and the caption says how far
    developed's runs go (:func:`~.report.matched_time`)."""

    @property
    def figure(self) -> int:
        """The paper's figure number."""
        return int(self.name.split("fig")[-1].split("_")[0])


@dataclass
class Drawn:
    """A drawn figure before it is saved: the figure, its provenance line (only the runs
    drawn), and its caption lines."""

    figure: Figure
    provenance: str
    caption: list[str]


def _success(phase: str, x: str, xlabel: str) -> Panel:
    return Panel(phase, "success_rate", x, xlabel, "success rate (any step)")


def _reward(phase: str, x: str, xlabel: str, symlog: bool = False) -> Panel:
    return Panel(phase, "mean_reward", x, xlabel, "mean episode reward" + (" (symlog)" if symlog else ""))


def figure_specs(study: Study = STUDIES[0]) -> list[FigureSpec]:
    """Figures 1–6 as the paper's Results describe them, those of ``study`` (the phase-1
    study draws Figure 1 only); every time axis is drawn twice, in training CPU time and in
    wall-clock."""
    specs = [s for s in _chain_figure_specs() if s.figure in study.figures]
    if study is STUDIES[0]:
        return specs
    out = []
    for s in specs:
        phases = {p.phase for row in s.panels for p in row}
        experiments = tuple(dict.fromkeys(
            e for p in sorted(phases) for c in CHAIN if (e := study.experiment(c, p)) is not None))
        out.append(dataclasses.replace(
            s, name=study.name + s.name, experiments=experiments,
            title=s.title.replace(f"Fig. {s.figure} — ", f"Fig. {s.figure} ({study.label}) — ")))
    return out


def _chain_figure_specs() -> list[FigureSpec]:
    ts = "timesteps"
    phase1 = tuple(
        (_success(p, "timesteps", ts), _success(p, "train_cpu_s", SECONDS["train_cpu_s"]),
         _success(p, "train_s", SECONDS["train_s"])) for p in ("reach", "reach_hold"))
    specs = [FigureSpec(
        "fig1_phase1", phase1, CHAIN,
        "Fig. 1 — Phase 1A (top) and 1B (bottom): success rate against timesteps, training CPU time "
        "and wall-clock; median and IQR across seeds", paper.FIGURES[1])]
    for n, phase in ((2, "grasp"), (3, "pick_place")):
        xs = ("timesteps", "train_cpu_s", "train_s")
        labels = (ts, SECONDS["train_cpu_s"], SECONDS["train_s"])
        specs.append(FigureSpec(
            f"fig{n}_{phase}",
            (tuple(_success(phase, x, label) for x, label in zip(xs, labels, strict=True)),
             tuple(_reward(phase, x, label) for x, label in zip(xs, labels, strict=True))),
            CHAIN, f"Fig. {n} — {paper.PHASE_TITLES[phase]}: success rate (top) and mean episode reward "
                   "(bottom) against timesteps, training CPU time and wall-clock; median and IQR across seeds",
            paper.FIGURES[n]))
    cum = ("cum_timesteps", "cum_train_cpu_s", "cum_train_s")
    specs.append(FigureSpec(
        "fig4_offset",
        (tuple(_success("pick_place", x, SECONDS[x]) for x in cum),
         tuple(_reward("pick_place", x, SECONDS[x]) for x in cum)),
        CHAIN, "Fig. 4 — Phase 3 (Pick-and-Place) with each curriculum offset by its earlier phases: success "
               "(top) and mean episode reward (bottom) against timesteps, training CPU time and wall-clock "
               "counted from the chain's start",
        paper.FIGURES[4], offset=True))
    specs.append(FigureSpec(
        "fig5_matched_time",
        (tuple(_success("pick_place", x, SECONDS[x]) for x in cum[1:]),
         tuple(_reward("pick_place", x, SECONDS[x], True) for x in cum[1:])),
        CHAIN, "Fig. 5 — Phase 3 (Pick-and-Place) against the chain's training CPU time and wall-clock, "
               "up to all's total (dashed), success (top) and mean episode reward (bottom, symlog y)",
        paper.FIGURES[5], symlog=True, offset=True, matched=True))
    specs.append(FigureSpec(
        "fig6_scratch",
        ((_success("pick_place", "chain_timesteps", "cumulative timesteps"),
          _reward("pick_place", "chain_timesteps", "cumulative timesteps")),),
        EXPERIMENTS, "Fig. 6 — Pick-and-Place from scratch beside the chains' Phase 3, against "
                     "cumulative timesteps", paper.FIGURES[6]))
    return specs


def plot_curves(ax: Axes, curves: dict[str, pd.DataFrame], xlabel: str, ylabel: str,
                offsets: dict[str, float] | None = None) -> None:
    """Median curve and IQR band per experiment; ``offsets`` shift an experiment's x."""
    for exp, c in curves.items():
        if c.empty:
            continue
        x = c["x"].to_numpy(dtype=float) + (offsets or {}).get(exp, 0.0)
        color = COLORS.get(curriculum_of(exp), "black")
        ax.plot(x, c["median"], color=color, lw=1.5, marker=".", ms=3,
                label=f"{exp} (n={int(c['n'].max())})")
        ax.fill_between(x, c["q25"].to_numpy(dtype=float), c["q75"].to_numpy(dtype=float),
                        color=color, alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def si_label(value: float, _pos: object = None) -> str:
    """A tick label with an SI multiplier for thousands and up (200k, 1.5M), plain below
    (0.15, 500): no milli- prefix on seconds, no ×10⁵ offset."""
    text = f"{value:.4g}"
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(value) >= scale:
            text = f"{value / scale:.4g}{suffix}"
            break
    return text.replace("-", "−")


def engineering_ticks(ax: Axes, *, y: bool) -> None:
    """At most 4 ticks per axis, labelled by :func:`si_label`: long plain numbers (200000)
    or an offset (×10⁵) crowd and overlap in a 4-inch panel."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    axes = [ax.xaxis, ax.yaxis] if y else [ax.xaxis]
    for axis in axes:
        axis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]))
        axis.set_major_formatter(FuncFormatter(si_label))


def goal_captions(evals: dict[str, pd.DataFrame], drawn: Sequence[str], level: float = SUCCESS_LEVEL) -> list[str]:
    """One caption line per phase whose drawn runs never reached its goal: no evaluation
    episode succeeded, or no evaluation reached success ``level`` (the tables' level)."""
    lines = []
    for phase, frame in evals.items():
        sel = frame[frame["experiment"].isin(list(drawn))]
        if sel.empty:
            continue
        best = float(sel["success_rate"].max())
        title = paper.PHASE_TITLES[phase]
        if best <= 0.0:
            lines.append(f"{title}: no run reached the phase's goal — success 0 at every evaluation.")
        elif best < level:
            lines.append(f"{title}: no run reached success {level:g} at any evaluation (best {best:.2f}).")
    return lines


def load_caption(evals: dict[str, pd.DataFrame], drawn: Sequence[str], wall: bool) -> list[str]:
    """Where a figure has wall-clock panels: the drawn runs' training CPU ÷ wall-clock per
    run and phase, and whether they shared a load (the CPU panels compare like for like)."""
    if not wall:
        return []
    ratios: list[float] = []
    for frame in evals.values():
        sel = frame[frame["experiment"].isin(list(drawn))]
        finals = sel.groupby("run_id").tail(1)
        r = (finals["train_cpu_s"] / finals["train_s"]).replace([np.inf, -np.inf], np.nan).dropna()
        ratios.extend(float(v) for v in r if v > 0)
    if not ratios:
        return ["wall-clock panels: no CPU time logged for these runs, so whether they shared one "
                "machine load is unknown."]
    lo, hi = min(ratios), max(ratios)
    verdict = ("unequal: the runs did not share one load (or one vec-env kind); compare them in the "
               "CPU panels" if hi > LOAD_SPREAD * lo else "similar loads")
    return [f"training CPU ÷ wall-clock per run and phase {lo:.2f}–{hi:.2f}: {verdict}."]


def missing_caption(spec: FigureSpec, drawn: Sequence[str]) -> list[str]:
    """A caption line naming the experiments of ``spec`` that have no curve in it (never
    run, or no evaluation of its phases): without them the figure is not the paper's
    comparison, and says so (Fig. 6 without a run from scratch: the chains' Phase 3 alone)."""
    missing = [e for e in spec.experiments if e not in drawn]
    if not missing:
        return []
    if paper.SCRATCH in missing:
        return [f"No run from scratch in this store (experiment {paper.SCRATCH}): this is the chains' Phase 3 "
                "alone, without the from-scratch run the paper sets beside it."
                + (f" Not drawn either: {', '.join(e for e in missing if e != paper.SCRATCH)}."
                   if len(missing) > 1 else "")]
    return [f"Not drawn (no evaluations of these phases): {', '.join(missing)}."]


def title_of(spec: FigureSpec, drawn: Sequence[str]) -> str:
    """The figure's title: ``spec.title``, or for Fig. 6 without a run from scratch what it
    then shows."""
    if paper.SCRATCH in spec.experiments and paper.SCRATCH not in drawn:
        return ("Fig. 6 — the chains' Phase 3 (Pick-and-Place) against cumulative timesteps; "
                "no run from scratch to set beside it")
    return spec.title


def wall_note(runs: pd.DataFrame) -> str:
    """The second line of a wall-clock axis: how our runs stepped their envs (their
    ``n_envs`` and ``vec_env``), beside the paper's 96 SubprocVecEnv workers per run."""
    kinds = set()
    for settings in runs["settings"]:
        if isinstance(settings, dict) and "vec_env" in settings:
            kinds.add((settings.get("n_envs"), settings["vec_env"]))
    if len(kinds) == 1:
        n, vec = next(iter(kinds))
        return f"{n} env{'' if n == 1 else 's'} {'in-process' if vec == 'dummy' else 'in subprocs'}; paper 96 workers"
    return "paper: 96 workers per run"


def offset_caption(evals: pd.DataFrame, drawn: Sequence[str]) -> list[str]:
    """Figures 4–5: per drawn experiment, the median over seeds of what its Phase 3 is offset
    by (:func:`~.report.offset_evaluations`), CPU and wall-clock, and where the earlier phases
    come from (the run itself, or for ``phase23-*`` the ``phase1-*`` run it continues)."""
    parts = []
    for exp in drawn:
        sel = evals[evals["experiment"] == exp].groupby("run_id").head(1)
        if sel.empty:
            continue
        cpu, wall = float(np.median(sel["offset_cpu_s"])), float(np.median(sel["offset_s"]))
        needed = needed_experiment(exp)
        source = f"Grasp + {needed}'s Reach, Reach-Hold" if needed else "its Reach, Reach-Hold, Grasp"
        parts.append(f"{exp} {si_label(cpu)} CPU-s, {si_label(wall)} s wall ({source})")
    return ["Phase 3 offset by the earlier phases (median over seeds): " + "; ".join(parts) + "."] if parts else []


def matched_caption(m: dict[str, float]) -> list[str]:
    """Figure 5: how far developed's runs go against all's total time."""
    if np.isnan(m["all_end"]):
        return []
    if np.isnan(m["developed_success"]):
        return [f"developed's runs end at {si_label(m['developed_end'])} CPU-s, "
                f"{m['developed_end'] / m['all_end']:.2f} of all's total {si_label(m['all_end'])} (dashed): "
                "not extended to all's time — no developed run trained longer."]
    return [f"at all's total {si_label(m['all_end'])} CPU-s (dashed): developed success "
            f"{m['developed_success']:.2f}, reward {si_label(m['developed_reward'])}; all "
            f"{m['all_success']:.2f}, {si_label(m['all_reward'])}."]


def draw(part: ReportData, spec: FigureSpec, study: Study = STUDIES[0], verdict: str = "") -> Drawn | None:
    """Draw ``spec`` from ``part`` (one budget) of ``study``; None when no panel has a curve.
    ``verdict``: the figure's verdict line (:func:`~.report.verdicts`), printed in the caption."""
    plt = pyplot()
    runs = part.runs[part.runs["experiment"].isin(list(spec.experiments))]
    if runs.empty:
        return None
    phases = list(dict.fromkeys(p.phase for row in spec.panels for p in row))
    evals = {phase: offset_evaluations(part, phase, study) if spec.offset else evaluations(part, phase)
             for phase in phases}
    drawn = [e for e in spec.experiments
             if any(not f[f["experiment"] == e].empty for f in evals.values())]
    if not drawn:
        return None
    matched = matched_time(part, study) if spec.matched else None
    n_rows, n_cols = len(spec.panels), max(len(row) for row in spec.panels)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.6 * n_cols, 2.9 * n_rows + 0.9), squeeze=False)
    note = wall_note(runs)
    for r, row in enumerate(spec.panels):
        for c in range(n_cols):
            ax = axes[r][c]
            if c >= len(row):
                ax.set_visible(False)
                continue
            panel = row[c]
            frame = evals[panel.phase]
            curves = {e: curve(frame, e, panel.y, panel.x) for e in drawn}
            curves = {e: k.dropna(subset=["x"]) for e, k in curves.items()}
            xlabel = f"{panel.xlabel}\n{note}" if panel.x in WALL else panel.xlabel
            plot_curves(ax, curves, xlabel, panel.ylabel)
            if all(k.empty for k in curves.values()):
                ax.text(0.5, 0.5, f"no {panel.xlabel.split(' (')[0]} logged", ha="center", va="center",
                        transform=ax.transAxes, fontsize=8, color="0.4")
            if matched is not None and not np.isnan(matched["all_end"]):
                total = _all_total(frame, panel.x)
                if not np.isnan(total):
                    ax.axvline(total, color=COLORS["all"], ls="--", lw=1)
            symlog = spec.symlog and panel.y == "mean_reward"
            if symlog:
                symlog_axis(ax)
            if panel.y == "success_rate":
                ax.set_ylim(-0.02, 1.02)
            engineering_ticks(ax, y=panel.y != "success_rate" and not symlog)
            ax.set_title(paper.PHASE_TITLES[panel.phase], fontsize=9)
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        axes[0][0].legend(fontsize=7, loc="best")
    wall = any(p.x in WALL for row in spec.panels for p in row)
    caption = missing_caption(spec, drawn) + goal_captions(evals, drawn) + load_caption(evals, drawn, wall)
    if spec.offset:
        caption += offset_caption(evals["pick_place"], drawn)
    if matched is not None:
        caption += matched_caption(matched)
    if verdict:
        caption.append(f"verdict: {verdict}")
    ids = set()
    for f in evals.values():
        ids |= set(f[f["experiment"].isin(drawn)]["run_id"])
    if spec.offset:  # the runs whose earlier phases the offsets add
        for exp in drawn:
            needed = needed_experiment(exp)
            seeds = set(evals["pick_place"][evals["pick_place"]["experiment"] == exp]["seed"])
            if needed is not None:
                ids |= set(part.runs[(part.runs["experiment"] == needed) & part.runs["seed"].isin(seeds)]["run_id"])
    drawn_runs = ReportData(part.runs[part.runs["run_id"].isin(ids)], part.metrics, part.artifacts, part.source,
                            options=part.options)
    figure_texts(fig, title_of(spec, drawn), spec.claim, caption)
    return Drawn(fig, drawn_runs.provenance(), caption)


def symlog_axis(ax: Axes) -> None:
    """A symlog y axis (Figure 5's reward, as the paper's); where the data span less than
    the decades it ticks (−322.3 to −322.2), its two limits are the ticks instead, so the
    axis is never left without numbers."""
    from matplotlib.ticker import FuncFormatter

    ax.set_yscale("symlog")
    lo, hi = ax.get_ylim()
    if sum(lo <= t <= hi for t in ax.get_yticks()) < 2:
        ax.set_yticks([lo, hi])
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:.4g}".replace("-", "−")))


def _all_total(frame: pd.DataFrame, x: str) -> float:
    """All's total of ``x`` at its last evaluation, the median over seeds (Figure 5's mark)."""
    sel = frame[frame["experiment"].map(curriculum_of) == "all"]
    if sel.empty:
        return float("nan")
    return float(np.median(sel.groupby("seed").tail(1)[x]))


def _wrap(text: str, width_in: float, points: float) -> list[str]:
    """``text`` in lines that fit ``width_in`` inches at ``points`` (DejaVu Sans averages
    about 0.6 em per character)."""
    import textwrap

    return textwrap.wrap(text, width=max(30, int(width_in * 72 / (0.6 * points)) - 4))


def figure_texts(fig: Figure, title: str, claim: str, caption: list[str]) -> None:
    """Title and the ``paper:`` line(s) at the top, each wrapped to the figure's width and
    each line its own text; caption lines at the bottom, above the provenance stamp; the
    panels laid out between them."""
    width, height = fig.get_figwidth(), fig.get_figheight()
    line = 0.16 / height  # one line of 8-point text, in figure fractions
    y = 1 - 0.4 * line
    for text in _wrap(title, width, 9):
        fig.text(0.5, y, text, ha="center", va="top", fontsize=9, weight="bold")
        y -= 1.15 * line
    y -= 0.15 * line
    for text in _wrap(f"paper: {claim}", width, 8):
        fig.text(0.5, y, text, ha="center", va="top", fontsize=8, style="italic", color="0.25")
        y -= line
    lines = [part for text in caption for part in _wrap(text, width, 7)]
    for i, text in enumerate(lines):  # top to bottom, so that the file reads in order
        fig.text(0.01, (1.6 + len(lines) - 1 - i) * line, text, ha="left", va="bottom", fontsize=7)
    fig.tight_layout(rect=(0, (1.8 + len(lines)) * line, 1, y - 0.3 * line))


def write_figure(fig: Figure, path: Path, provenance: str) -> Path:
    """Write a figure laid out by :func:`figure_texts`, with its provenance (SVG text kept
    as text, so a file's title, ``paper:`` line and caption can be read back and searched)."""
    import matplotlib

    with matplotlib.rc_context({"svg.fonttype": "none"}):
        return save_figure(fig, path, provenance, layout=None)


def save(drawn: Drawn, path: Path) -> Path:
    """Write a :class:`Drawn` figure to ``path``."""
    return write_figure(drawn.figure, path, drawn.provenance)


def figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """The paper's Figures 1–6 from the store, per budget (:func:`figure_specs`; the
    paper's claims in :data:`.paper.FIGURES`)."""
    out_dir = Path(out_dir)
    written: list[Path] = []
    for study in STUDIES:
        for budget, part in data.by_budget(study.experiments):
            found = {v.figure: v.verdict for v in verdicts(part, study, budget)}
            for spec in figure_specs(study):
                drawn = draw(part, spec, study, found.get(spec.figure, ""))
                if drawn is not None:
                    written.append(save(drawn, out_dir / f"curricula_{spec.name}_{budget}.{fmt}"))
    return written
