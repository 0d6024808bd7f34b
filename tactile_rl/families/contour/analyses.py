"""Named analyses of the contour study, beside its tables and figures (``FAMILY.analyses``).

``trl report tables`` draws them with the paper's tables; ``--only NAME`` draws one alone:

    trl report tables --only learning --format markdown

* ``learning`` — gaps 4 and 5 of issue 10: what the learners saw and when CLUP stopped
  exploring. From each Q, Q-decay and CLUP run's per-action log (``state``: the
  classifier's state the action was chosen in, ``label``: the ground truth there,
  ``action``: the move in degrees, ``reward``), per budget, medians across seeds:

  1. per learner and ground-truth state, the share of the learning contexts and the
     classifier's accuracy on them (why accuracy "during learning" differs by learner);
  2. per learner and quarter of learning, the reward per action and, for CLUP, the share of
     selections that explored (replayed exactly from the log: ``learners.clup_explored``);
  3. per CLUP seed, its first exploiting selection: before it every selection was forced
     exploration (some arm of the state had N ≤ D(t)).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tactile_rl.analysis.bands import wide_steps
from tactile_rl.families.base import Analysis, ReportData, ReportTable
from tactile_rl.families.contour.learners import clup_explored
from tactile_rl.families.contour.paper import ACTIONS_DEG, STATES
from tactile_rl.families.provenance import code_versions

LEARNERS = ("Q", "Q-decay", "CLUP")
"""The learning experiments whose per-action logs the analysis reads, in the tables' order."""
LOG_KEYS: tuple[str, ...] = ("state", "label", "action", "reward")
"""What a learning run logs per action (``experiment.run``; step = the action's index)."""
QUARTERS = 4


def action_logs(part: ReportData) -> dict[tuple[str, int], pd.DataFrame]:
    """(experiment, seed) → that run's per-action log, columns ``step`` and :data:`LOG_KEYS`
    in action order, for the runs of :data:`LEARNERS` in ``part`` (one budget) that logged
    every key. A seed's later run of the same experiment replaces an earlier one."""
    runs = part.runs[part.runs["experiment"].isin(list(LEARNERS))].sort_values("run_id")
    wide = wide_steps(part.metrics[part.metrics["run_id"].isin(set(runs["run_id"]))], LOG_KEYS)
    out: dict[tuple[str, int], pd.DataFrame] = {}
    for run in runs.itertuples(index=False):
        log = wide[wide["run_id"] == run.run_id].drop(columns="run_id").dropna()
        if len(log):
            out[(str(run.experiment), int(run.seed))] = log.reset_index(drop=True)
    return out


def _of(logs: dict[tuple[str, int], pd.DataFrame], experiment: str) -> list[pd.DataFrame]:
    return [log for (e, _), log in sorted(logs.items()) if e == experiment]


def explored(log: pd.DataFrame) -> np.ndarray:
    """bool per selection of a CLUP log: whether it explored (:func:`clup_explored`)."""
    arms = np.searchsorted(ACTIONS_DEG, log["action"].to_numpy().astype(int))
    return clup_explored(log["state"].to_numpy().astype(int), arms)


def contexts_frame(logs: dict[tuple[str, int], pd.DataFrame]) -> pd.DataFrame:
    """Per learner and ground-truth state (then ``all``): ``seeds``, the median share of the
    learning contexts in that state and the median classifier accuracy on them."""
    rows: list[dict[str, object]] = []
    for experiment in LEARNERS:
        runs = _of(logs, experiment)
        if not runs:
            continue
        for i, name in enumerate(STATES):
            share = [float((r["label"] == i).mean()) for r in runs]
            accuracy = [float((r["state"][r["label"] == i] == i).mean()) for r in runs if (r["label"] == i).any()]
            rows.append({"learner": experiment, "true state": name, "seeds": len(runs),
                         "share of contexts": float(np.median(share)),
                         "classifier accuracy there": float(np.median(accuracy)) if accuracy else np.nan})
        overall = [float((r["state"] == r["label"]).mean()) for r in runs]
        rows.append({"learner": experiment, "true state": "all", "seeds": len(runs), "share of contexts": 1.0,
                     "classifier accuracy there": float(np.median(overall))})
    return pd.DataFrame(rows)


def quarters_frame(logs: dict[tuple[str, int], pd.DataFrame]) -> pd.DataFrame:
    """Per learner and quarter of its actions (``np.array_split`` into 4): the median reward
    per action and, for CLUP, the median share of its selections that explored (blank for
    the Q learners)."""
    rows: list[dict[str, object]] = []
    for experiment in LEARNERS:
        runs = _of(logs, experiment)
        if not runs:
            continue
        flags = [explored(r) for r in runs] if experiment == "CLUP" else []
        for q in range(QUARTERS):
            parts = [np.array_split(np.arange(len(r)), QUARTERS)[q] for r in runs]
            rates = [float(r["reward"].to_numpy()[i].mean()) for r, i in zip(runs, parts, strict=True)]
            shares = [float(f[i].mean()) for f, i in zip(flags, parts, strict=False)]
            rows.append({"learner": experiment, "quarter": q + 1, "seeds": len(runs),
                         "reward per action": float(np.median(rates)),
                         "CLUP: share of selections exploring": float(np.median(shares)) if shares else ""})
    return pd.DataFrame(rows)


def first_exploiting(logs: dict[tuple[str, int], pd.DataFrame]) -> pd.DataFrame:
    """Per CLUP seed: its first selection (from 1) that did not explore — its last selection
    + 1 where every one explored — and how many selections it made."""
    rows = []
    for (experiment, seed), log in sorted(logs.items()):
        if experiment != "CLUP":
            continue
        exploit = np.flatnonzero(~explored(log))
        rows.append({"seed": seed, "selections": len(log),
                     "first exploiting selection": int(exploit[0]) + 1 if exploit.size else len(log) + 1})
    return pd.DataFrame(rows, columns=["seed", "selections", "first exploiting selection"])


def learning_tables(data: ReportData) -> list[ReportTable]:
    """Per budget with per-action logs of Q, Q-decay or CLUP: :func:`contexts_frame`,
    :func:`quarters_frame` and, where CLUP ran, :func:`first_exploiting`."""
    out: list[ReportTable] = []
    for budget, part in data.by_budget(LEARNERS):
        logs = action_logs(part)
        if not logs:
            continue
        provenance = f"{part.provenance(LEARNERS)} · {code_versions(part.runs)}"
        out.append(ReportTable(
            title=f"What the learners saw ({budget}) — share of the learning contexts per true state and the "
                  "classifier's accuracy on them",
            frame=contexts_frame(logs), provenance=provenance,
            note="Medians across seeds of each run's per-action log: the ground truth (label) and the classifier's "
                 "state at each action of learning."))
        out.append(ReportTable(
            title=f"Reward per action by quarter of learning ({budget}), and CLUP's exploring share",
            frame=quarters_frame(logs), provenance=provenance,
            note="Medians across seeds; a run's actions split into 4 quarters. CLUP's exploring selections are "
                 "replayed from its log (learners.clup_explored): selection t explored iff some arm of its state had "
                 "N ≤ D(t) (Eq. 2)."))
        firsts = first_exploiting(logs)
        if len(firsts):
            median = float(np.median(firsts["first exploiting selection"]))
            out.append(ReportTable(
                title=f"CLUP's first exploiting selection per seed ({budget}): median {median:g}",
                frame=firsts, provenance=provenance,
                note="Before it every selection was forced exploration (some arm of the state had N ≤ D(t))."))
    return out


ANALYSES: dict[str, Analysis] = {
    "learning": Analysis(
        description="what the learners saw (contexts and classifier accuracy per true state), reward per "
                    "quarter, CLUP's exploring share and first exploiting selection, from Q, Q-decay and CLUP's "
                    "per-action logs",
        tables=learning_tables, report_keys=LOG_KEYS),
}
"""The contour family's named analyses (``FAMILY.analyses``; ``trl report tables --only NAME``)."""
