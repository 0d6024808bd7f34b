"""The learning-curve evidence of the tactile study: E1-curve and E2-curve on BlockRotateXYZ.

Reads every E1-curve / E2-curve run in a store, whatever its status (the runs are the
paper's 300-epoch runs, stopped where this machine got to), and draws their test success
per epoch against two time axes, epochs and CPU-hours, beside what the paper reports for
the task: E1 converges at epoch 129 to 0.92, E2 reaches E1's level at epoch 56 (Tables 4
and 5; 3 minutes per epoch on 19 cores = 0.95 core-hours per epoch). Prints a markdown
table of the epochs too.

    python scripts/tactile_learning_curve.py --db sqlite:///longrun.db \\
        --out docs/img/tactile_learning_curve.png

The runs themselves (queued once, then a worker that resumes them after interruptions):

    trl --db sqlite:///longrun.db --runs-dir longrun-runs queue E1-curve E2-curve --budget paper --seed 0
    nice -n 19 trl --db sqlite:///longrun.db --runs-dir longrun-runs worker --workers 2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_rl.families.tactile import paper
from tactile_rl.report.figures import pyplot, save_figure
from tactile_rl.store import Store

EXPERIMENTS = {"E1-curve": "E1", "E2-curve": "E2"}
TASK = "BlockRotateXYZ"
PAPER_CORE_HOURS_PER_EPOCH = 3.0 * 19 / 60
"""The paper's epoch: 3 minutes on 19 cores (§2.4)."""
COLORS = {"E1": "tab:blue", "E2": "black"}


def curves(store: Store) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per run and epoch: test success, mean Q, CPU seconds (cumulative CPU-hours); and the runs."""
    runs = store.runs_frame(family="tactile")
    runs = runs[runs["experiment"].isin(list(EXPERIMENTS)) & (runs["task"] == TASK)]
    keys = ["test/success_rate", "test/mean_q", "train/success_rate", "time/epoch_cpu_s", "time/epoch_s"]
    metrics = store.metrics_frame(list(runs["run_id"]), keys=keys)
    wide = metrics.pivot_table(index=["run_id", "step"], columns="key", values="value",
                               observed=True).reset_index()
    wide = wide.merge(runs[["run_id", "experiment", "seed", "budget", "status"]], on="run_id")
    wide["epoch"] = wide["step"] + 1
    wide = wide.sort_values(["run_id", "epoch"])
    wide["cpu_hours"] = wide.groupby("run_id")["time/epoch_cpu_s"].cumsum() / 3600.0
    return wide, runs


def markdown(wide: pd.DataFrame) -> str:
    lines = ["| run | epoch | test success | train success | mean test Q | epoch CPU min | epoch wall min | CPU-hours so far |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for get in wide.to_dict("records"):
        lines.append(
            f"| {get['experiment']} seed {get['seed']} | {get['epoch']} | {get['test/success_rate']:.3f} | "
            f"{get['train/success_rate']:.3f} | {get['test/mean_q']:.2f} | {get['time/epoch_cpu_s'] / 60:.1f} | "
            f"{get['time/epoch_s'] / 60:.1f} | {get['cpu_hours']:.2f} |")
    return "\n".join(lines)


def figure(wide: pd.DataFrame, runs: pd.DataFrame, source: str, out: Path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    level = paper.LEVELS[TASK]["E1"]
    for exp_id, exp in EXPERIMENTS.items():
        rows = wide[wide["experiment"] == exp_id]
        color = COLORS[exp]
        for _, run in rows.groupby("run_id"):
            label = f"{exp_id} (ours, {len(run)} epochs)"
            axes[0].plot(run["epoch"], run["test/success_rate"], "o-", color=color, ms=3, label=label)
            axes[1].plot(run["cpu_hours"], run["test/success_rate"], "o-", color=color, ms=3, label=label)
        epoch = paper.CONVERGENCE_EPOCHS[TASK][exp]
        axes[0].plot([epoch], [level], marker="*", ms=12, color=color, ls="none",
                     label=f"paper {exp}: reaches {level} at epoch {epoch:g}")
        axes[1].plot([epoch * PAPER_CORE_HOURS_PER_EPOCH], [level], marker="*", ms=12, color=color, ls="none",
                     label=f"paper {exp}: epoch {epoch:g} ≈ {epoch * PAPER_CORE_HOURS_PER_EPOCH:.0f} core-hours")
    per_epoch_h = float(np.median(wide["time/epoch_cpu_s"])) / 3600.0
    for exp in EXPERIMENTS.values():
        epoch = paper.CONVERGENCE_EPOCHS[TASK][exp]
        axes[1].plot([epoch * per_epoch_h], [level], marker="x", ms=9, color=COLORS[exp], ls="none",
                     label=f"paper's epoch {epoch:g} ({exp}) at our {per_epoch_h * 60:.0f} CPU-min per epoch")
    for ax in axes:
        ax.axhline(level, color="tab:blue", ls="--", lw=0.8)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel("test success rate")
        ax.grid(alpha=0.3, which="both")
        ax.set_xscale("log")
    axes[0].set_xlim(0.8, 400)
    axes[0].set_xlabel("epoch (1,900 training episodes each; log scale)", fontsize=8)
    axes[1].set_xlim(min(0.05, float(wide["cpu_hours"].min()) * 0.8 or 0.05), 400)
    axes[1].set_xlabel("CPU-hours (paper: 3 min × 19 cores per epoch; log scale)", fontsize=8)
    axes[0].legend(fontsize=7, loc="center left")
    axes[1].legend(fontsize=7, loc="center left")
    statuses = ", ".join(f"{r.experiment} {r.status}" for r in runs.itertuples(index=False))
    fig.suptitle(f"HandManipulate{TASK}: test success at the paper's per-epoch settings ({statuses})",
                 fontsize=10)
    seeds = ", ".join(str(s) for s in sorted(runs["seed"].unique()))
    budgets = ", ".join(sorted(runs["budget"].unique()))
    provenance = (f"experiments {', '.join(EXPERIMENTS)} · budget {budgets} · seeds {seeds} · "
                  f"store {source} · scripts/tactile_learning_curve.py")
    return save_figure(fig, out, provenance)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", default="sqlite:///longrun.db")
    parser.add_argument("--out", type=Path, default=Path("figures/tactile_learning_curve.png"))
    args = parser.parse_args(argv)
    store = Store.open(args.db, create=False)
    wide, runs = curves(store)
    if wide.empty:
        raise SystemExit(f"error: {args.db} holds no epochs of {', '.join(EXPERIMENTS)} on {TASK} yet")
    print(markdown(wide))
    for exp_id, rows in wide.groupby("experiment"):
        cpu = rows["time/epoch_cpu_s"].to_numpy() / 60
        print(f"\n{exp_id}: {len(rows)} epochs; CPU minutes per epoch median {np.median(cpu):.1f}; "
              f"best test success {rows['test/success_rate'].max():.3f}")
    print(f"\nwrote {figure(wide, runs, args.db, args.out)}")


if __name__ == "__main__":
    main()
