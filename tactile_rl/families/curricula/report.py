"""Tables and figures of the curricula study, our numbers beside the paper's statements.

``tables(data)`` and ``figures(data, out_dir, fmt)`` read the finished runs of ``all``,
``random``, ``developed`` and ``scratch`` from a :class:`ReportData` (metric keys as
:mod:`.ppo` logs them); each budget gets its own.

Curves: at every evaluation the runs of one curriculum share their timesteps (the chain's
chunks are deterministic), so per evaluation we take the median and IQR across seeds of
the value (:func:`~tactile_rl.analysis.curves.median_iqr`) and the median across seeds of
the wall-clock (training seconds: collection plus updates, evaluations excluded). The
paper smooths its curves; we plot the evaluations as measured.

Plot functions take data and an ``Axes``; only :func:`figures` writes files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from tactile_rl.analysis.curves import median_iqr
from tactile_rl.analysis.stats import quartiles
from tactile_rl.families.base import ReportData, ReportTable
from tactile_rl.families.curricula import paper
from tactile_rl.families.curricula.settings import PHASES
from tactile_rl.report.figures import pyplot, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes

CHAIN = paper.CURRICULA
EXPERIMENTS = (*paper.CURRICULA, paper.SCRATCH)
SUCCESS_LEVEL = 0.8
"""Success rate whose first crossing the time-to-level table reports (our choice: the
paper names no level)."""
COLORS = {"all": "tab:blue", "random": "tab:orange", "developed": "tab:green", "scratch": "tab:gray"}

# ------------------------------------------------------------------ frames
def evaluations(data: ReportData, phase: str) -> pd.DataFrame:
    """One row per evaluation of ``phase`` in every run: ``experiment, seed, run_id, step,
    timesteps, train_s, train_cpu_s, chain_train_s, chain_timesteps, success_rate, mean_reward``
    (``timesteps``, ``train_s`` and ``train_cpu_s`` phase-local; ``step`` the chain's
    timesteps; ``train_cpu_s`` nan in stores from before it was logged)."""
    joined = data.joined()
    keys = {f"{phase}/success_rate": "success_rate", f"{phase}/mean_reward": "mean_reward",
            f"{phase}/timesteps": "timesteps", f"{phase}/train_s": "train_s",
            f"{phase}/train_cpu_s": "train_cpu_s"}
    rows = joined[joined["key"].isin(list(keys))]
    columns = ["experiment", "seed", "run_id", "step", "timesteps", "train_s", "train_cpu_s", "chain_train_s",
               "chain_timesteps", "success_rate", "mean_reward"]
    if rows.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
    wide = rows.pivot_table(index=["experiment", "seed", "run_id", "step"], columns="key",
                            values="value", aggfunc="last").rename(columns=keys).reset_index()
    chain = joined[joined["key"].isin(["chain/train_s", "chain/timesteps"])]
    chain = chain.pivot_table(index=["run_id", "step"], columns="key", values="value",
                              aggfunc="last").reset_index()
    chain = chain.rename(columns={"chain/train_s": "chain_train_s", "chain/timesteps": "chain_timesteps"})
    wide = wide.merge(chain, on=["run_id", "step"], how="left")
    for c in columns:
        if c not in wide:
            wide[c] = np.nan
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


def phase_rows(data: ReportData, level: float = SUCCESS_LEVEL) -> pd.DataFrame:
    """Per experiment and phase: seeds, final success (median, q25, q75), final mean reward
    (median), phase timesteps and training seconds, wall and CPU (median), and the median
    over seeds of the first timesteps / wall seconds / CPU seconds at which the success rate
    reached ``level`` (nan where a seed never did: the median then counts it as never, i.e.
    nan if half or more never did)."""
    out = []
    for phase in PHASES:
        evals = evaluations(data, phase)
        for exp in EXPERIMENTS:
            sel = evals[evals["experiment"] == exp]
            if sel.empty:
                continue
            finals = sel.groupby("seed").tail(1)
            q25, med, q75 = quartiles(finals["success_rate"])
            t_level, s_level, c_level = [], [], []
            for _, run in sel.groupby("seed"):
                t_level.append(_first_crossing(run, level, "timesteps"))
                s_level.append(_first_crossing(run, level, "train_s"))
                c_level.append(_first_crossing(run, level, "train_cpu_s"))
            out.append({
                "experiment": exp, "phase": phase, "seeds": int(finals["seed"].nunique()),
                "success": med, "q25": q25, "q75": q75,
                "reward": float(np.median(finals["mean_reward"])),
                "timesteps": float(np.median(finals["timesteps"])),
                "train_s": float(np.median(finals["train_s"])),
                "train_cpu_s": float(np.median(finals["train_cpu_s"])),
                f"timesteps_to_{level:g}": _median_never(t_level),
                f"s_to_{level:g}": _median_never(s_level),
                f"cpu_s_to_{level:g}": _median_never(c_level),
                "paper": paper.FINAL_SUCCESS_STATEMENTS[phase] if exp in CHAIN else
                ("no successes, negligible reward gain (Fig. 6)" if phase == "pick_place" else ""),
            })
    return pd.DataFrame(out)


def _median_never(values: Sequence[float]) -> float:
    """Median where nan means 'never' (counted as +∞); nan if the median is never."""
    arr = np.array([np.inf if np.isnan(v) else v for v in values], dtype=float)
    if arr.size == 0:
        return float("nan")
    m = float(np.median(arr))
    return m if np.isfinite(m) else float("nan")


def ratio_rows(rows: pd.DataFrame, level: float = SUCCESS_LEVEL) -> pd.DataFrame:
    """Per phase: developed's training wall-clock over all's (median seconds of the phase)
    and the same ratio of the seconds to reach ``level``; the same two ratios of training
    CPU time (which other jobs on the machine do not inflate); the paper's ratio beside."""
    out = []
    for phase in PHASES:
        sel = rows[rows["phase"] == phase].set_index("experiment")
        if "developed" not in sel.index or "all" not in sel.index:
            continue
        dev, al = sel.loc["developed"], sel.loc["all"]
        text, _ = paper.WALL_CLOCK_RATIO_DEVELOPED_ALL[phase]
        key, cpu_key = f"s_to_{level:g}", f"cpu_s_to_{level:g}"
        out.append({
            "phase": phase, "developed_s": dev["train_s"], "all_s": al["train_s"],
            "ratio_phase": _ratio(dev["train_s"], al["train_s"]),
            f"ratio_to_{level:g}": _ratio(dev[key], al[key]),
            "cpu_ratio_phase": _ratio(dev["train_cpu_s"], al["train_cpu_s"]),
            f"cpu_ratio_to_{level:g}": _ratio(dev[cpu_key], al[cpu_key]),
            "paper_ratio": text,
        })
    return pd.DataFrame(out)


def _ratio(a: float, b: float) -> float:
    return a / b if b and not np.isnan(b) else float("nan")


# ------------------------------------------------------------------ tables
def tables(data: ReportData) -> list[ReportTable]:
    """Per budget: final success and time to a success level per curriculum and phase;
    the wall-clock ratio developed / all per phase."""
    out: list[ReportTable] = []
    for budget, part in data.by_budget(EXPERIMENTS):
        rows = phase_rows(part)
        if rows.empty:
            continue
        prov = part.provenance(sorted(set(rows["experiment"])))
        out.append(ReportTable(
            f"Curricula — final success per curriculum and phase ({budget})", rows, prov,
            note=f"success: the phase's last evaluation, median across seeds (q25, q75: IQR); reward: "
                 f"mean episode reward there; *_to_{SUCCESS_LEVEL:g}: first evaluation with success ≥ {SUCCESS_LEVEL:g}, median "
                 "over seeds (nan: half or more never got there); train_s: training wall-clock "
                 "(collection + updates) of the phase, train_cpu_s its CPU time; paper: the "
                 "Results' own words."))
        ratios = ratio_rows(rows)
        if not ratios.empty:
            out.append(ReportTable(
                f"Curricula — wall-clock ratio developed / all per phase ({budget})", ratios,
                part.provenance(["all", "developed"]),
                note="ratio_phase: the phase's training seconds, developed over all (medians over "
                     f"seeds); ratio_to_{SUCCESS_LEVEL:g}: the same for the time to reach success "
                     f"{SUCCESS_LEVEL:g}; cpu_*: the same ratios of training CPU time (robust to "
                     "other jobs sharing the machine); paper: Results, Figures 1–2."))
    return out


# ------------------------------------------------------------------ plots
def plot_curves(ax: Axes, curves: dict[str, pd.DataFrame], xlabel: str, ylabel: str,
                offsets: dict[str, float] | None = None) -> None:
    """Median curve and IQR band per experiment; ``offsets`` shift an experiment's x."""
    for exp, c in curves.items():
        if c.empty:
            continue
        x = c["x"].to_numpy(dtype=float) + (offsets or {}).get(exp, 0.0)
        color = COLORS.get(exp, "black")
        ax.plot(x, c["median"], color=color, lw=1.5, marker=".", ms=3,
                label=f"{exp} (n={int(c['n'].max())})")
        ax.fill_between(x, c["q25"].to_numpy(dtype=float), c["q75"].to_numpy(dtype=float),
                        color=color, alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def _panels(part: ReportData, specs: list[tuple[str, str, str, str, str]], experiments: Sequence[str],
            title: str, path: Path, *, symlog: bool = False) -> Path | None:
    """One row of panels; spec = (phase, y, x, xlabel, ylabel)."""
    plt = pyplot()
    present = [e for e in experiments if e in set(part.runs["experiment"])]
    if not present:
        return None
    fig, axes = plt.subplots(1, len(specs), figsize=(4.3 * len(specs), 3.8), squeeze=False)
    drew = False
    for ax, (phase, y, x, xlabel, ylabel) in zip(axes[0], specs, strict=True):
        evals = evaluations(part, phase)
        curves = {e: curve(evals, e, y, x) for e in present}
        drew |= any(not c.empty for c in curves.values())
        plot_curves(ax, curves, xlabel, ylabel)
        if symlog:
            ax.set_yscale("symlog")
        if y == "success_rate":
            ax.set_ylim(-0.02, 1.02)
        ax.set_title(paper.PHASE_TITLES[phase], fontsize=9)
    if not drew:
        plt.close(fig)
        return None
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=9)
    return save_figure(fig, path, part.provenance(present), layout=(0, 0.03, 1, 0.92))


def figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """The paper's Figures 1–6 from the store, per budget (see :data:`.paper.FIGURES`)."""
    out_dir = Path(out_dir)
    written: list[Path | None] = []
    for budget, part in data.by_budget(EXPERIMENTS):
        stem = out_dir / "curricula_fig{n}_{name}_" f"{budget}.{fmt}"
        sec, ts = "training wall-clock (s)", "timesteps"
        written.append(_panels(part, [
            ("reach", "success_rate", "timesteps", ts, "success rate"),
            ("reach", "success_rate", "train_s", sec, "success rate"),
            ("reach_hold", "success_rate", "timesteps", ts, "success rate"),
            ("reach_hold", "success_rate", "train_s", sec, "success rate"),
        ], CHAIN, "Fig. 1 — " + paper.FIGURES[1], Path(str(stem).format(n=1, name="phase1"))))
        for n, phase in ((2, "grasp"), (3, "pick_place")):
            written.append(_panels(part, [
                (phase, "success_rate", "timesteps", ts, "success rate"),
                (phase, "success_rate", "train_s", sec, "success rate"),
                (phase, "mean_reward", "timesteps", ts, "mean episode reward"),
            ], CHAIN, f"Fig. {n} — " + paper.FIGURES[n], Path(str(stem).format(n=n, name=phase))))
        chain_sec = "cumulative training wall-clock of the chain (s)"
        written.append(_panels(part, [
            ("pick_place", "success_rate", "chain_train_s", chain_sec, "success rate"),
            ("pick_place", "mean_reward", "chain_train_s", chain_sec, "mean episode reward"),
        ], CHAIN, "Fig. 4 — " + paper.FIGURES[4], Path(str(stem).format(n=4, name="offset"))))
        written.append(_panels(part, [
            ("pick_place", "mean_reward", "chain_train_s", chain_sec, "mean episode reward (symlog)"),
        ], CHAIN, "Fig. 5 — reward against the chain's total training time (developed not extended here)",
            Path(str(stem).format(n=5, name="matched_time")), symlog=True))
        written.append(_panels(part, [
            ("pick_place", "success_rate", "chain_timesteps", "cumulative timesteps", "success rate"),
            ("pick_place", "mean_reward", "chain_timesteps", "cumulative timesteps", "mean episode reward"),
        ], EXPERIMENTS, "Fig. 6 — " + paper.FIGURES[6], Path(str(stem).format(n=6, name="scratch"))))
    return [p for p in written if p is not None]
