"""Gaps 4 and 5 of issue 10, measured on a store of contour runs: what the learners saw and
when CLUP stopped exploring.

    python scripts/contour_learning_analysis.py --db sqlite:///contour.db [--budget paper]

Reads each done Q, Q-decay and CLUP run's per-action log (``state``: the classifier's
state the action was chosen in, ``label``: the ground truth there, ``action``: the move,
``reward``) and prints, as medians across seeds:

1. per learner and ground-truth state: the share of the learning contexts and the
   classifier's accuracy on them (why accuracy "during learning" differs by learner);
2. per learner and per quarter of learning: the reward per action and, for CLUP, the share
   of selections that explored (replayed exactly from the log, ``learners.clup_explored``);
3. per CLUP seed, its first exploiting selection: before it, every selection was forced
   exploration (some arm of the state had N ≤ D(t)).
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from tactile_rl.families.contour.learners import clup_explored
from tactile_rl.families.contour.paper import ACTIONS_DEG, STATES
from tactile_rl.store import RunStatus, Store

EXPERIMENTS = ("Q", "Q-decay", "CLUP")
KEYS = ("state", "label", "action", "reward")


def per_run_logs(store: Store, budget: str) -> dict[tuple[str, int], pd.DataFrame]:
    """(experiment, seed) → the run's per-action log, columns ``step`` and ``KEYS``."""
    runs = store.runs_frame(family="contour", statuses=[RunStatus.DONE])
    runs = runs[(runs["budget"] == budget) & runs["experiment"].isin(EXPERIMENTS)]
    metrics = store.metrics_frame(runs["run_id"].tolist(), keys=list(KEYS))
    out: dict[tuple[str, int], pd.DataFrame] = {}
    for run in runs.itertuples():
        rows = metrics[metrics["run_id"] == run.run_id]
        wide = rows.pivot_table(index="step", columns="key", values="value", aggfunc="last")
        out[(str(run.experiment), int(run.seed))] = wide.sort_index().reset_index()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", required=True, help="store URL, e.g. sqlite:///contour.db")
    parser.add_argument("--budget", default="paper")
    args = parser.parse_args()
    logs = per_run_logs(Store.open(args.db, create=False), args.budget)
    if not logs:
        raise SystemExit(f"error: no done contour runs at budget {args.budget!r} in {args.db}")
    seeds = sorted({s for _, s in logs})
    print(f"store {args.db} · budget {args.budget} · seeds {seeds}\n")

    print("| learner | true state | share of contexts | classifier accuracy there |")
    print("|---|---|---|---|")
    for exp in EXPERIMENTS:
        runs = [log for (e, _), log in logs.items() if e == exp]
        if not runs:
            continue
        for i, name in enumerate(STATES):
            share = [float((r["label"] == i).mean()) for r in runs]
            acc = [float((r["state"][r["label"] == i] == i).mean()) for r in runs]
            print(f"| {exp} | {name} | {np.median(share):.3f} | {np.median(acc):.3f} |")
        overall = [float((r["state"] == r["label"]).mean()) for r in runs]
        print(f"| {exp} | all | 1 | {np.median(overall):.3f} |")

    print("\n| learner | quarter | reward per action | CLUP: share of selections exploring |")
    print("|---|---|---|---|")
    for exp in EXPERIMENTS:
        runs = [log for (e, _), log in logs.items() if e == exp]
        for q in range(4):
            rates, explored = [], []
            for r in runs:
                parts = np.array_split(np.arange(len(r)), 4)[q]
                rates.append(float(r["reward"].to_numpy()[parts].mean()))
                if exp == "CLUP":
                    arms = np.searchsorted(ACTIONS_DEG, r["action"].to_numpy().astype(int))
                    flags = clup_explored(r["state"].to_numpy().astype(int), arms)
                    explored.append(float(flags[parts].mean()))
            cell = f"{np.median(explored):.2f}" if explored else ""
            print(f"| {exp} | {q + 1} | {np.median(rates):.3f} | {cell} |")

    firsts = []
    for (e, _), r in logs.items():
        if e != "CLUP":
            continue
        arms = np.searchsorted(ACTIONS_DEG, r["action"].to_numpy().astype(int))
        flags = clup_explored(r["state"].to_numpy().astype(int), arms)
        exploit = np.flatnonzero(~flags)
        firsts.append(int(exploit[0]) + 1 if exploit.size else len(flags))
    print(f"\nCLUP's first exploiting selection, per seed: {firsts} (median {np.median(firsts):.0f})")


if __name__ == "__main__":
    main()
