"""Tables of the contour study, our numbers beside the paper's (figures: ``figures.py``).

``tables(data)`` reads the finished runs of the ``Q``, ``Q-decay`` and ``CLUP``
experiments from a :class:`ReportData` (metric keys as written by ``experiment.run``), and
the classifier table the ``classifier`` runs' accuracies.
Across seeds every value is the median with the interquartile range; the paper ran one
robot once per learner, so its column is a single number. Each budget in the data gets
its own tables. Every row that compares ours with the paper says its ``basis``:
``calibrated`` (the testbed was tuned so the value comes out, ``calibration.CALIBRATED``)
or ``emergent``. The frame helpers here (``final_values``, ``per_seed``,
``cumulative_curves``) are shared with the figures.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tactile_rl.analysis.curves import median_iqr
from tactile_rl.analysis.stats import quartiles
from tactile_rl.families.base import ReportData, ReportTable
from tactile_rl.families.contour import paper
from tactile_rl.families.contour.calibration import CALIBRATION_SEEDS, basis

STATES = paper.STATES
ACTIONS_DEG = paper.ACTIONS_DEG
REPORT_KEYS: tuple[str, ...] = (
    "cumulative_reward",
    "quarter/*",
    "expected_reward/*",
    "count/*",
    "arrivals/*",
    "policy/*",
    "classifier/*",
    "learning/*",
    "trial/*",
)
"""What the tables here and the figures (``figures.py``) read, the store's filter of metric
keys (``Family.report_keys``): per action only ``cumulative_reward`` (Fig. 8); everything
else is one row per run, logged at the end of learning / the trials. A key read but not
declared here would reach the report as no rows: ``tests/families/contour/test_report.py``
runs the tables on exactly these keys and on every key a run logs, and compares."""

EXPERIMENTS = ("Q", "Q-decay", "CLUP")
"""Every experiment of the contour group: Table 1 and Fig. 8 show all three."""
CLASSIFIER = "classifier"
"""The experiment that trains each seed's state classifier: its accuracies are the classifier
table's (it is no learner, so no other table shows it)."""
PAPER_EXPERIMENTS = ("Q", "CLUP")
"""The paper's two learners: the policy, Fig. 7, classifier and trial tables."""
LEARNER_OF = {"Q": "q", "CLUP": "clup"}
"""Experiment → the paper's learner whose values it is compared with (Q-decay: none)."""
BASIS_LEGEND = (
    "basis: calibrated = the testbed was tuned so that this value comes out "
    "(calibration.CALIBRATED); emergent = not tuned on it. Calibration runs on seeds "
    f"{', '.join(map(str, CALIBRATION_SEEDS))} only (docs/contour.md, Calibration)."
)


def _trial_rows() -> list[tuple[str, str, float, str]]:
    """(trial, metric, paper value, what the paper's value is), read from ``paper.py``."""
    trials, loss = paper.TRIALS, paper.ACTIONS_BEFORE_LOSS

    def of(name: str, where: str) -> tuple[float, str]:
        closed, n = trials[name]
        return float(closed), f"{closed} of {n} ({where})"

    rows = [
        ("test_bag", "closures", *of("test_bag", "§3.4")),
        (
            "weighted_bag_even",
            "closures",
            *of("weighted_bag_even", "inferred: weighted in all − at the end, §4.4.1"),
        ),
        ("weighted_bag_end", "closures", *of("weighted_bag_end", "§4.4.1")),
    ]
    rows += [
        (name, "actions_before_loss", float(v), f"≈{v:g} actions (§4.4.2)")
        for name, v in loss.items()
    ]
    closed, n = trials["baseline"]
    rows += [
        ("baseline_industrial_bag", "closures", float(closed), f"{closed} of {n}, at 0°/0° (§4.3.1)"),
        (
            "baseline_industrial_bag",
            "aligned_closures",
            float(closed),
            "the closures had trajectory = zipper = 0°",
        ),
    ]
    return rows


# ------------------------------------------------------------------ frames
def final_values(frame: pd.DataFrame) -> pd.DataFrame:
    """One value per (experiment, seed, key): the last logged step (a resumed run may
    have logged twice)."""
    frame = frame.sort_values("step", kind="stable")
    return frame.groupby(["experiment", "seed", "key"], as_index=False).last()


def per_seed(final: pd.DataFrame, experiment: str, key: str) -> np.ndarray:
    """The values of ``key`` of ``experiment``, one per seed, from ``final_values``."""
    sel = final[(final["experiment"] == experiment) & (final["key"] == key)]
    return sel["value"].to_numpy(dtype=float)


def _iqr_columns(values: np.ndarray) -> dict[str, float]:
    q25, med, q75 = quartiles(values)
    return {"median": med, "q25": q25, "q75": q75, "seeds": float(np.isfinite(values).sum())}


# ------------------------------------------------------------------ tables
def _seed_note(data: ReportData) -> str:
    """A warning when a reported seed is one the testbed was calibrated on."""
    overlap = sorted(set(int(x) for x in data.runs["seed"]) & set(CALIBRATION_SEEDS))
    if not overlap:
        return ""
    return (
        f" WARNING: seed(s) {', '.join(map(str, overlap))} are calibration seeds; "
        "their values are not evidence."
    )


def _compared(exp: str, key: str) -> str:
    """The basis of a row of ``exp`` that compares ``key`` with the paper ('' when the
    experiment has no paper value: Q-decay)."""
    return basis(key) if exp in LEARNER_OF else ""


def table_rewards_per_quarter(data: ReportData) -> ReportTable:
    """Table 1: sum of rewards per quarter of learning, per learner (Q-decay beside them)."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = []
    for exp in EXPERIMENTS:
        learner = LEARNER_OF.get(exp)
        ref = paper.TABLE1_REWARDS_PER_QUARTER[learner] if learner else None
        for q in range(1, 5):
            rows.append(
                {
                    "learner": exp,
                    "quarter": str(q),
                    "paper": float(ref[q - 1]) if ref else float("nan"),
                    "basis": _compared(exp, f"quarter/{q}"),
                    **_iqr_columns(per_seed(final, exp, f"quarter/{q}")),
                }
            )
        rows.append(
            {
                "learner": exp,
                "quarter": "total",
                "paper": float(sum(ref)) if ref else float("nan"),
                "basis": _compared(exp, "learning/cumulative_reward"),
                **_iqr_columns(per_seed(final, exp, "learning/cumulative_reward")),
            }
        )
    return ReportTable(
        title="Table 1 — sum of rewards for each quarter of learning",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="ours: median and interquartile range across seeds; paper: one run per learner "
        f"({paper.ACTIONS_TAKEN['q']} Q / {paper.ACTIONS_TAKEN['clup']} CLUP actions). "
        "Q-decay (not in the paper): Q-learning with ε decaying from 0.8 toward 0.1. "
        + BASIS_LEGEND
        + _seed_note(data),
    )


def table_classifier(data: ReportData) -> ReportTable:
    """Classifier accuracy: training, validation, after 84 days of drift, during learning."""
    final = final_values(data.joined(EXPERIMENTS))
    # The classifier is one per seed, its metrics logged by its own run. A store written
    # before the classifier had a run holds them in every learner run of the seed instead:
    # each seed's value once, the classifier run's first.
    trained = final_values(data.joined((CLASSIFIER, *PAPER_EXPERIMENTS)))
    trained = trained[trained["key"].str.startswith("classifier/")]
    trained = trained.assign(own=trained["experiment"] != CLASSIFIER).sort_values("own", kind="stable")
    shared = trained.groupby(["seed", "key"], as_index=False)["value"].first()

    def seeds_of(key: str) -> np.ndarray:
        return shared[shared["key"] == key]["value"].to_numpy(dtype=float)

    acc = paper.CLASSIFIER_ACCURACY
    rows = [
        {
            "measure": "training accuracy",
            "paper": acc["train"],
            "basis": basis("classifier/train_accuracy"),
            **_iqr_columns(seeds_of("classifier/train_accuracy")),
        },
        {
            "measure": "validation accuracy",
            "paper": acc["validation"],
            "basis": basis("classifier/val_accuracy"),
            **_iqr_columns(seeds_of("classifier/val_accuracy")),
        },
        {
            "measure": "day-84 samples (held out)",
            "paper": (acc["drift_q"] + acc["drift_clup"]) / 2,
            "basis": basis("classifier/drift_accuracy"),
            **_iqr_columns(seeds_of("classifier/drift_accuracy")),
        },
        {
            "measure": "during Q-learning (day 84)",
            "paper": acc["drift_q"],
            "basis": basis("classifier/learning_accuracy"),
            **_iqr_columns(per_seed(final, "Q", "classifier/learning_accuracy")),
        },
        {
            "measure": "during CLUP learning (day 84)",
            "paper": acc["drift_clup"],
            "basis": basis("classifier/learning_accuracy"),
            **_iqr_columns(per_seed(final, "CLUP", "classifier/learning_accuracy")),
        },
    ]
    return ReportTable(
        title="Classifier accuracy (train / validation / after 84 days of drift)",
        frame=pd.DataFrame(rows),
        provenance=data.provenance((CLASSIFIER, *PAPER_EXPERIMENTS)),
        note="paper §3.1 and §4.2; the day-84 held-out paper value is the mean of its two "
        "during-learning accuracies (the paper measured drift only during learning). "
        + BASIS_LEGEND
        + _seed_note(data),
    )


def _policy_votes(final: pd.DataFrame, exp: str, state: str) -> tuple[float, str, float]:
    values = per_seed(final, exp, f"policy/{state}")
    if values.size == 0:
        return float("nan"), "", 0.0
    angles, counts = np.unique(values.astype(int), return_counts=True)
    order = np.argsort(-counts, kind="stable")
    spread = ", ".join(f"{angles[i]}°×{counts[i]}" for i in order)
    return float(angles[order[0]]), spread, float(counts[order[0]] / values.size)


def table_policy(data: ReportData) -> ReportTable:
    """The learned policy: best action per state, per learner (most common across seeds)."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = []
    for exp in PAPER_EXPERIMENTS:
        for state in STATES:
            ref = paper.POLICY[LEARNER_OF[exp]][state]
            mode, spread, share = _policy_votes(final, exp, state)
            rows.append(
                {
                    "learner": exp,
                    "state": state,
                    "paper_deg": float(ref) if ref is not None else float("nan"),
                    "basis": basis(f"policy/{state}") if ref is not None else "",
                    "ours_deg": mode,
                    "agreement": share,
                    "per_seed": spread,
                }
            )
    return ReportTable(
        title="Learned policy — best action per state",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="ours: the most common best action across seeds (agreement: its share of seeds). "
        "paper §3.2; 'center' not stated; §4.4.1 contradicts §3.2 for CLUP 'low' (180°). "
        + BASIS_LEGEND
        + _seed_note(data),
    )


def table_expected_reward(data: ReportData) -> ReportTable:
    """Fig. 7 as numbers: expected reward and context arrivals per state-action."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = []
    for exp in PAPER_EXPERIMENTS:
        for state in STATES:
            for angle in ACTIONS_DEG:
                er = quartiles(per_seed(final, exp, f"expected_reward/{state}/{angle}"))
                n = quartiles(per_seed(final, exp, f"count/{state}/{angle}"))
                ref = (
                    paper.CLUP_LOW_STATE_COUNTS.get(angle)
                    if exp == "CLUP" and state == "low"
                    else None
                )
                rows.append(
                    {
                        "learner": exp,
                        "state": state,
                        "action_deg": angle,
                        "expected_reward": er[1],
                        "er_q25": er[0],
                        "er_q75": er[2],
                        "arrivals": n[1],
                        "paper_arrivals": float(ref) if ref is not None else float("nan"),
                        "basis": basis(f"count/{state}/{angle}") if ref is not None else "",
                    }
                )
    return ReportTable(
        title="Fig. 7 — expected reward and context arrivals per state-action",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="median (IQR) across seeds after the last learning action. The paper states only "
        "CLUP's low-state counts for 225° (130) and 270° (47) in its text (§4.3). "
        + BASIS_LEGEND
        + _seed_note(data),
    )


def _basis_trial(trial: str) -> str:
    return "weighted_bag_end" if trial == "weighted_bag (both)" else trial


def _trial_row(
    final: pd.DataFrame, trial: str, metric: str, ref: float, ref_text: str
) -> dict[str, object]:
    row: dict[str, object] = {
        "trial": trial,
        "measure": metric,
        "paper": ref,
        "paper_text": ref_text,
        "basis": basis(f"trial/{_basis_trial(trial)}/{metric}") if np.isfinite(ref) else "",
    }
    for exp in ("CLUP", "Q"):
        if trial == "weighted_bag (both)":
            even = per_seed(final, exp, "trial/weighted_bag_even/closures")
            end = per_seed(final, exp, "trial/weighted_bag_end/closures")
            values = even + end if even.size == end.size else np.array([])
            counts = per_seed(final, exp, "trial/weighted_bag_even/trials") + per_seed(
                final, exp, "trial/weighted_bag_end/trials"
            )
        else:
            values = per_seed(final, exp, f"trial/{trial}/{metric}")
            counts = per_seed(final, exp, f"trial/{trial}/trials")
        q25, med, q75 = quartiles(values)
        row[f"{exp}_median"], row[f"{exp}_q25"], row[f"{exp}_q75"] = med, q25, q75
        if exp == "CLUP":
            row["trials"] = float(np.nanmedian(counts)) if counts.size else float("nan")
    return row


def table_trials(data: ReportData) -> ReportTable:
    """Task performance of the learned policy with tactile feedback only, and the baseline."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = [_trial_row(final, *spec) for spec in _trial_rows()]
    closed, n = paper.TRIALS["weighted_bag"]
    rows.append(
        _trial_row(
            final, "weighted_bag (both)", "closures", float(closed), f"{closed} of {n} (§4.4.1)"
        )
    )
    # like with like (not in the paper): the policy on the industrial bag, the baseline on
    # the test bag
    nan = float("nan")
    rows.append(_trial_row(final, "industrial_bag", "closures", nan, "not tested (ours)"))
    rows.append(_trial_row(final, "baseline_test_bag", "closures", nan, "not tested (ours)"))
    rows.append(
        _trial_row(final, "baseline_test_bag", "aligned_closures", nan, "not tested (ours)")
    )
    return ReportTable(
        title="Task performance of the learned policy (tactile feedback only) and the straight-line baseline",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="paper: the learned CLUP policy, one robot; ours: each run's own learned policy, "
        "median (IQR) across seeds of closures / mean actions before loss per seed. "
        "baseline_<bag>: the straight line (3 trajectories × 3 zipper angles × repeats), the "
        "same trials in the CLUP and Q columns. "
        + BASIS_LEGEND
        + _seed_note(data),
    )


def table_like_with_like(data: ReportData) -> ReportTable:
    """Closure rate of the learned policies and of the straight line, each on both bags."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = []
    policy_ref = paper.TRIALS["test_bag"]
    baseline_ref = paper.TRIALS["baseline"]
    for bag in ("industrial_bag", "test_bag"):
        row: dict[str, object] = {"bag": bag}
        for exp in PAPER_EXPERIMENTS:
            row[f"{exp}_policy"] = quartiles(per_seed(final, exp, f"trial/{bag}/closure_rate"))[1]
        row["baseline"] = quartiles(
            per_seed(final, "CLUP", f"trial/baseline_{bag}/closure_rate")
        )[1]
        row["paper_policy"] = (
            policy_ref[0] / policy_ref[1] if bag == "test_bag" else float("nan")
        )
        row["paper_baseline"] = (
            baseline_ref[0] / baseline_ref[1] if bag == "industrial_bag" else float("nan")
        )
        # each bag has one paper value: the policy's on the test bag, the line's on the other
        row["basis"] = basis(
            "trial/test_bag/closures" if bag == "test_bag" else "trial/baseline_industrial_bag/closures"
        )
        rows.append(row)
    return ReportTable(
        title="Like with like — closure rate of the learned policy and of the straight line on both bags",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="median across seeds of each run's closure rate; the paper tested the policy only "
        "on the test bag and the straight line only on the industrial bag (nan: not tested). "
        + BASIS_LEGEND
        + _seed_note(data),
    )


def table_cumulative(data: ReportData) -> ReportTable:
    """Fig. 8 in numbers: final cumulative reward and where CLUP overtakes Q for good."""
    curves = cumulative_curves(data)
    rows = []
    for exp in EXPERIMENTS:
        curve = curves.get(exp)
        final = (
            float(curve["median"].iloc[-1]) if curve is not None and len(curve) else float("nan")
        )
        learner = LEARNER_OF.get(exp)
        rows.append(
            {
                "measure": f"{exp} cumulative reward at the last action",
                "paper": float(paper.CUMULATIVE_REWARD_FINAL[learner]) if learner else float("nan"),
                "basis": _compared(exp, "cumulative_reward"),
                "ours": final,
            }
        )
    for other in ("Q", "Q-decay"):
        learner = LEARNER_OF.get(other)
        rows.append(
            {
                "measure": f"action after which CLUP's median stays ahead of {other}'s",
                "paper": float(paper.CROSSOVER_ACTIONS) if learner else float("nan"),
                "basis": _compared(other, "cumulative_reward"),
                "ours": crossover(curves, other),
            }
        )
    return ReportTable(
        title="Fig. 8 — cumulative reward (medians across seeds)",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="paper: sum of Table 1; crossover 'approximately 300 actions' (§3.3); nan: "
        "CLUP does not stay ahead to the end. "
        + BASIS_LEGEND
        + _seed_note(data),
    )


def cumulative_curves(data: ReportData) -> dict[str, pd.DataFrame]:
    """Per experiment: median and IQR across seeds of the cumulative reward per action
    (columns ``action, median, q25, q75, n``; action counted from 1)."""
    joined = data.joined(EXPERIMENTS)
    frame = joined[joined["key"] == "cumulative_reward"]
    out: dict[str, pd.DataFrame] = {}
    for exp in EXPERIMENTS:
        rows = frame[frame["experiment"] == exp]
        if rows.empty:
            continue
        curve = median_iqr(rows, x="step", y="value", group="seed")
        curve["step"] = curve["step"] + 1
        out[exp] = curve.rename(columns={"step": "action"})
    return out


def crossover(curves: dict[str, pd.DataFrame], other: str = "Q") -> float:
    """The first action from which CLUP's median cumulative reward is ≥ ``other``'s to the
    end (nan when it never is, or a curve is missing)."""
    if other not in curves or "CLUP" not in curves:
        return float("nan")
    merged = curves[other].merge(curves["CLUP"], on="action", suffixes=("_q", "_c"))
    if merged.empty:
        return float("nan")
    behind = np.flatnonzero(merged["median_c"].to_numpy() < merged["median_q"].to_numpy())
    if behind.size == 0:
        return float(merged["action"].iloc[0])
    if behind[-1] + 1 >= len(merged):
        return float("nan")
    return float(merged["action"].iloc[behind[-1] + 1])


def tables(data: ReportData) -> list[ReportTable]:
    """Every table of the contour study, per budget in the data."""
    out: list[ReportTable] = []
    # a budget whose learners have no runs yet gets no tables, whatever its classifiers did
    learned = {budget for budget, _ in data.by_budget(EXPERIMENTS)}
    for budget, part in data.by_budget((CLASSIFIER, *EXPERIMENTS)):
        if budget not in learned:
            continue
        out += [
            table_rewards_per_quarter(part),
            table_cumulative(part),
            table_classifier(part),
            table_policy(part),
            table_expected_reward(part),
            table_trials(part),
            table_like_with_like(part),
        ]
    return out
