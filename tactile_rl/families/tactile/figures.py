"""Figures of the tactile study: Fig. 4, 5 and 6 of the paper, ours beside theirs (§3).

``figures(data, out_dir, fmt)`` draws them per budget from the same runs and frames as the
tables (``report.py``: :func:`~.report.learning_curves`, :func:`~.report.convergence_rows`,
the smoothing window); plot functions take data and an ``Axes``; only :func:`figures`
writes files (``families.figures.save_figure``: provenance stamp, Agg backend).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from tactile_rl.analysis.curves import SmoothingAlign, median_smooth
from tactile_rl.families.base import ReportData
from tactile_rl.families.figures import pyplot, save_figure
from tactile_rl.families.tactile import paper
from tactile_rl.families.tactile.report import (
    ALIGN_WORDS,
    GROUPS,
    REFERENCE,
    SMOOTHING_WINDOW,
    TASKS,
    convergence_rows,
    learning_curves,
    smoothing_align,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

COLORS: dict[str, str] = {
    "E1": "tab:blue", "E2": "black", "E3": "tab:olive", "E4": "tab:red", "E5": "tab:green",
    "E6": "tab:purple", "E7": "tab:brown", "E8": "black", "E9": "tab:green", "E10": "tab:red",
}
"""Fig. 4's legend colours where its caption names them (blue E1, black, yellow, red,
green); Fig. 6: black E8, green E9, red E10."""


def plot_curves(ax: Axes, curves: dict[str, pd.DataFrame], ylabel: str,
                levels: dict[str, float] | None = None, reference_epochs: dict[str, float] | None = None,
                paper_levels: dict[str, float] | None = None, align: SmoothingAlign = "centred") -> None:
    """Fig. 4/5/6 on one task: per experiment the median curve across seeds and its IQR,
    both median-smoothed over five epochs (window ``align``); dotted lines at each curve's
    convergence level (``levels``), E1's dashed, vertical dashed lines at the convergence
    epochs (``reference_epochs``), and the paper's levels as triangles at the right edge."""
    last = max((int(c["epoch"].max()) for c in curves.values() if len(c)), default=1)
    for exp, curve in curves.items():
        color = COLORS.get(exp, "gray")
        x = curve["epoch"].to_numpy()
        ax.plot(x, median_smooth(curve["median"].to_numpy(), SMOOTHING_WINDOW, align), color=color, lw=1.5,
                label=f"{exp} {paper.LEGEND.get(exp, '')} (n={int(curve['n'].max())})")
        ax.fill_between(x, median_smooth(curve["q25"].to_numpy(), SMOOTHING_WINDOW, align),
                        median_smooth(curve["q75"].to_numpy(), SMOOTHING_WINDOW, align), color=color,
                        alpha=0.15, lw=0)
        if levels and np.isfinite(levels.get(exp, np.nan)):
            ax.axhline(levels[exp], color=color, lw=0.8, ls="--" if exp == REFERENCE else ":")
        if reference_epochs and np.isfinite(reference_epochs.get(exp, np.nan)):
            ax.axvline(reference_epochs[exp], color=color, lw=0.8, ls="--")
        if paper_levels and exp in paper_levels:
            ax.plot([last], [paper_levels[exp]], marker="<", ls="none", color=color, ms=6, mfc="white")
    ax.set_xlabel("epoch")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def _figure(curves: dict[tuple[str, str], pd.DataFrame], experiments: Sequence[str], title: str,
            caption: str, ylabel: str, prov: str, rows: pd.DataFrame | None, path: Path,
            align: SmoothingAlign = "centred") -> Path | None:
    plt = pyplot()
    tasks = [t for t in TASKS if any((t, e) in curves for e in experiments)]
    if not tasks:
        return None
    fig, axes = plt.subplots(1, len(tasks), figsize=(max(4.2 * len(tasks), 7.0), 4.2), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        task_curves = {e: curves[(task, e)] for e in experiments if (task, e) in curves}
        levels = epochs = paper_levels = None
        if rows is not None:
            sel = rows[rows["task"] == task].set_index("experiment")
            levels = sel["level"].to_dict()
            epochs = sel["epoch"].to_dict()
            paper_levels = {e: paper.LEVELS[task][e] for e in task_curves}
        plot_curves(ax, task_curves, ylabel, levels, epochs, paper_levels, align)
        ax.set_title(task, fontsize=10)
    axes[0][0].legend(loc="best", fontsize=6)
    fig.suptitle(title, fontsize=10)
    fig.text(0.5, 0.915, caption, fontsize=7, ha="center", va="top", wrap=True)
    return save_figure(fig, path, prov, layout=(0, 0.03, 1, 0.88))


def _smoothing_caption(align: SmoothingAlign) -> str:
    """How every figure's caption begins: the IQR, and the smoothing window and where it sits."""
    return f"IQR shaded; curves median-smoothed over {SMOOTHING_WINDOW} epochs ({ALIGN_WORDS[align]})."


def figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """Fig. 4 (E1–E7) and Fig. 6 (E1, E8–E10): median test success rate per epoch with IQR
    and convergence lines; Fig. 5: mean test Q of E1–E7 (as the paper's); per budget."""
    align = smoothing_align(data)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for budget, part in data.by_budget():
        success = learning_curves(part)
        mean_q = learning_curves(part, "test/mean_q")
        present = set(part.runs["experiment"])
        for figure, experiments, level_title, _, stem in GROUPS:
            if not present & set(experiments) - ({REFERENCE} if figure == "Fig. 6" else set()):
                continue
            rows = convergence_rows(part, experiments, align)
            path = _figure(success, experiments,
                           f"{figure} — median test success rate across seeds",
                           f"{_smoothing_caption(align)} Dotted: "
                           f"each curve's convergence level; dashed: E1's level and the convergence "
                           f"epochs; ◁: the paper's level ({level_title}).",
                           "success rate", part.provenance(experiments), rows,
                           out_dir / f"tactile_{stem}_success_rate_{budget}.{fmt}", align)
            if path is not None:
                written.append(path)
        trained = [e for e in paper.FIGURE4_EXPERIMENTS if e in present]  # Fig. 5: E1–E7
        path = _figure(mean_q, trained,
                       "Fig. 5 — median mean test Q across seeds",
                       _smoothing_caption(align),
                       "mean Q", part.provenance(trained), None,
                       out_dir / f"tactile_fig5_mean_q_{budget}.{fmt}", align)
        if path is not None:
            written.append(path)
    return written
