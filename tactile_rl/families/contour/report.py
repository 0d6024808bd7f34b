"""Tables of the contour study, our numbers beside the paper's (figures: ``figures.py``).

``tables(data)`` reads the finished runs of the ``Q``, ``Q-decay`` and ``CLUP``
experiments from a :class:`ReportData` (metric keys as written by ``experiment.run``), and
the classifier table the ``classifier`` runs' accuracies.
Across seeds every value is the median with the interquartile range; the paper ran one
robot once per learner, so its column is a single number. Each budget in the data gets
its own tables. Every row that compares ours with the paper says its ``basis``
(``report.compare``): ``calibrated`` (the testbed was tuned so the value comes out,
``calibration.CALIBRATED``), ``reduced scale`` (a budget below ``paper``: fewer actions,
trials and classifier samples than the paper's), ``emergent`` (neither), or ``not yet
measured`` (a row of the paper's learners, Q or CLUP, that have not run: its cells print
``not run``); the rows of Q-decay (not in the paper) are left out where it has not run, and
the note says so. Each table's ``shows`` line is made from the same values as its rows.
The frame helpers here (``final_values``, ``per_seed``,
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
from tactile_rl.report.compare import (
    CALIBRATED,
    NOT_YET_MEASURED,
    ComparedTable,
    PaperPart,
    not_run_note,
    number,
    scale_basis,
)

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
    "(calibration.CALIBRATED); emergent = not tuned on it, at the paper's settings; reduced "
    "scale = not tuned on it, at a budget below the paper's; not yet measured = the learner "
    "has not run. Calibration runs on seeds "
    f"{', '.join(map(str, CALIBRATION_SEEDS))} only (docs/contour.md, Calibration)."
)
PAPER_PARTS: tuple[PaperPart, ...] = (
    PaperPart("Table 1", "table", "sum of rewards for each quarter of learning", ("Q", "CLUP")),
    PaperPart("Fig. 8", "table", "cumulative reward and where CLUP overtakes Q", ("Q", "CLUP")),
    PaperPart("Classifier accuracy", "table", "the state classifier's accuracy, and after 84 days of drift",
              (CLASSIFIER, "Q", "CLUP")),
    PaperPart("Learned policy", "table", "the best action per state", ("Q", "CLUP")),
    PaperPart("Fig. 7", "table", "expected reward and context arrivals per state-action", ("Q", "CLUP")),
    PaperPart("Task performance", "table", "closures of the learned policy and of the straight line",
              ("Q", "CLUP")),
    PaperPart("Fig. 2", "figure", "CLUP's control function", ("CLUP",)),
    PaperPart("Fig. 7", "figure", "expected reward and arrivals per state, as pies", ("Q", "CLUP")),
    PaperPart("Fig. 8", "figure", "cumulative reward per action", ("Q", "CLUP")),
)
"""The paper's tables and figures this report draws (``trl report html`` names the missing)."""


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


def _present(data: ReportData) -> set[str]:
    """The experiments with runs in ``data``."""
    return set(data.runs["experiment"])


def _budget(data: ReportData) -> str:
    """The budget of ``data`` (one per table: ``by_budget``)."""
    budgets = list(dict.fromkeys(data.runs["budget"]))
    return str(budgets[0]) if len(budgets) == 1 else ", ".join(map(str, budgets))


def _basis(data: ReportData, key: str) -> str:
    """The basis of a row comparing the metric ``key`` with the paper: calibrated where the
    testbed was tuned on it, else by the budget's scale (``report.compare.scale_basis``)."""
    return scale_basis(_budget(data), calibrated=basis(key) == CALIBRATED)


def _compared(data: ReportData, exp: str, key: str) -> str:
    """The basis of a row of ``exp`` that compares ``key`` with the paper ('' when the
    experiment has no paper value: Q-decay; ``not yet measured`` when it has not run)."""
    if exp not in LEARNER_OF:
        return ""
    if exp not in _present(data):
        return NOT_YET_MEASURED
    return _basis(data, key)


def _not_run(data: ReportData, experiments: tuple[str, ...] = EXPERIMENTS) -> str:
    """The note's words on the learners of ``experiments`` that have not run: the paper's
    keep their rows (``not run`` beside the paper's values), Q-decay's are left out."""
    present = _present(data)
    return (not_run_note([e for e in experiments if e in LEARNER_OF], present, "the paper's values beside 'not run'")
            + not_run_note([e for e in experiments if e not in LEARNER_OF], present))


def _ran(data: ReportData, experiments: tuple[str, ...]) -> list[str]:
    """``experiments`` that have runs in ``data``, in that order."""
    present = _present(data)
    return [e for e in experiments if e in present]


def table_rewards_per_quarter(data: ReportData) -> ReportTable:
    """Table 1: sum of rewards per quarter of learning, per learner (Q-decay beside them)."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = []
    shown = [e for e in EXPERIMENTS if e in LEARNER_OF or e in _present(data)]
    for exp in shown:
        learner = LEARNER_OF.get(exp)
        ref = paper.TABLE1_REWARDS_PER_QUARTER[learner] if learner else None
        for q in range(1, 5):
            rows.append(
                {
                    "learner": exp,
                    "quarter": str(q),
                    "paper": float(ref[q - 1]) if ref else float("nan"),
                    "basis": _compared(data, exp, f"quarter/{q}"),
                    **_iqr_columns(per_seed(final, exp, f"quarter/{q}")),
                }
            )
        rows.append(
            {
                "learner": exp,
                "quarter": "total",
                "paper": float(sum(ref)) if ref else float("nan"),
                "basis": _compared(data, exp, "learning/cumulative_reward"),
                **_iqr_columns(per_seed(final, exp, "learning/cumulative_reward")),
            }
        )
    frame = pd.DataFrame(rows)
    return ComparedTable(
        title="Table 1 — sum of rewards for each quarter of learning",
        frame=frame,
        provenance=data.provenance(EXPERIMENTS),
        note="ours: median and interquartile range across seeds; paper: one run per learner "
        f"({paper.ACTIONS_TAKEN['q']} Q / {paper.ACTIONS_TAKEN['clup']} CLUP actions). "
        "Q-decay (not in the paper): Q-learning with ε decaying from 0.8 toward 0.1. "
        + BASIS_LEGEND
        + _not_run(data)
        + _seed_note(data),
        shows=_table1_shows(data, frame),
    )


def _total(frame: pd.DataFrame, learner: str) -> float:
    rows = frame[(frame["learner"] == learner) & (frame["quarter"] == "total")]
    return float(rows["median"].iloc[0]) if len(rows) else float("nan")


def _vs(ours: float, ref: float) -> str:
    """``130 (paper 180)``; ``not run (paper 180)`` where ours is missing."""
    text = "not run" if np.isnan(ours) else number(ours)
    return f"{text} (paper {number(ref)})" if np.isfinite(ref) else text


def _table1_shows(data: ReportData, frame: pd.DataFrame) -> str:
    """Total reward per learner beside the paper's, and whether CLUP ends above Q as in the paper."""
    ref = {e: float(sum(paper.TABLE1_REWARDS_PER_QUARTER[LEARNER_OF[e]])) for e in LEARNER_OF}
    parts = [f"{e} {_vs(_total(frame, e), ref.get(e, float('nan')))}" for e in dict.fromkeys(frame["learner"])]
    line = "total reward over learning (median across seeds): " + ", ".join(parts)
    q, clup = _total(frame, "Q"), _total(frame, "CLUP")
    if np.isfinite(q) and np.isfinite(clup):
        paper_order = ref["CLUP"] > ref["Q"]
        ours_order = "above" if clup > q else "equal to" if clup == q else "below"
        agree = (clup > q) == paper_order and clup != q
        line += f"; CLUP {ours_order} Q, {'as in' if agree else 'unlike'} the paper"
    return line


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
            "basis": _basis(data, "classifier/train_accuracy"),
            **_iqr_columns(seeds_of("classifier/train_accuracy")),
        },
        {
            "measure": "validation accuracy",
            "paper": acc["validation"],
            "basis": _basis(data, "classifier/val_accuracy"),
            **_iqr_columns(seeds_of("classifier/val_accuracy")),
        },
        {
            "measure": "day-84 samples (held out)",
            "paper": (acc["drift_q"] + acc["drift_clup"]) / 2,
            "basis": _basis(data, "classifier/drift_accuracy"),
            **_iqr_columns(seeds_of("classifier/drift_accuracy")),
        },
        {
            "measure": "during Q-learning (day 84)",
            "paper": acc["drift_q"],
            "basis": _compared(data, "Q", "classifier/learning_accuracy"),
            **_iqr_columns(per_seed(final, "Q", "classifier/learning_accuracy")),
        },
        {
            "measure": "during CLUP learning (day 84)",
            "paper": acc["drift_clup"],
            "basis": _compared(data, "CLUP", "classifier/learning_accuracy"),
            **_iqr_columns(per_seed(final, "CLUP", "classifier/learning_accuracy")),
        },
    ]
    frame = pd.DataFrame(rows).set_index("measure", drop=False)
    val, drift = frame.loc["validation accuracy"], frame.loc["day-84 samples (held out)"]
    shows = (f"validation accuracy {_vs(val['median'], val['paper'])}, on day-84 samples "
             f"{_vs(drift['median'], drift['paper'])}: 84 days of drift cost {_drop(val['median'], drift['median'])} "
             f"(paper {number(val['paper'] - drift['paper'], 2)})")
    return ComparedTable(
        title="Classifier accuracy (train / validation / after 84 days of drift)",
        frame=frame.reset_index(drop=True),
        provenance=data.provenance((CLASSIFIER, *PAPER_EXPERIMENTS)),
        note="paper §3.1 and §4.2; the day-84 held-out paper value is the mean of its two "
        "during-learning accuracies (the paper measured drift only during learning). "
        + BASIS_LEGEND
        + _not_run(data, PAPER_EXPERIMENTS)
        + _seed_note(data),
        shows=shows,
    )


def _drop(before: float, after: float) -> str:
    """``0.12`` accuracy lost from ``before`` to ``after`` (``nan`` where either is missing)."""
    return number(before - after, 2) if np.isfinite(before) and np.isfinite(after) else "nan"


def _policy_votes(final: pd.DataFrame, exp: str, state: str) -> tuple[float, str, float]:
    values = per_seed(final, exp, f"policy/{state}")
    if values.size == 0:
        return float("nan"), "", float("nan")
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
            if ref is None and exp not in _present(data):
                continue  # nothing of ours, nothing of the paper's
            mode, spread, share = _policy_votes(final, exp, state)
            rows.append(
                {
                    "learner": exp,
                    "state": state,
                    "paper_deg": float(ref) if ref is not None else float("nan"),
                    "basis": _compared(data, exp, f"policy/{state}") if ref is not None else "",
                    "ours_deg": mode,
                    "agreement": share,
                    "per_seed": spread,
                }
            )
    frame = pd.DataFrame(rows)
    stated = frame[frame["paper_deg"].notna() & frame["ours_deg"].notna()]
    same = stated[stated["paper_deg"] == stated["ours_deg"]]
    shows = (f"our most common best action is the paper's in {len(same)} of the {len(stated)} states "
             "the paper states" + (f" ({', '.join(f'{r.learner} {r.state}' for r in same.itertuples())})"
                                   if len(same) else "")) if len(stated) else ""
    return ComparedTable(
        title="Learned policy — best action per state",
        frame=frame,
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="ours: the most common best action across seeds (agreement: its share of seeds). "
        "paper §3.2; 'center' not stated; §4.4.1 contradicts §3.2 for CLUP 'low' (180°). "
        + BASIS_LEGEND
        + _not_run(data, PAPER_EXPERIMENTS)
        + _seed_note(data),
        shows=shows,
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
                if ref is None and exp not in _present(data):
                    continue  # nothing of ours, nothing of the paper's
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
                        "basis": _compared(data, exp, f"count/{state}/{angle}") if ref is not None else "",
                    }
                )
    frame = pd.DataFrame(rows)
    stated = frame[frame["paper_arrivals"].notna()]
    shows = (f"CLUP's arrivals in the low state (the paper's after {paper.ACTIONS_TAKEN['clup']} actions): "
             + ", ".join(f"{r.action_deg}° {_vs(r.arrivals, r.paper_arrivals)}" for r in stated.itertuples())
             ) if len(stated) else ""
    return ComparedTable(
        title="Fig. 7 — expected reward and context arrivals per state-action",
        frame=frame,
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="median (IQR) across seeds after the last learning action. The paper states only "
        "CLUP's low-state counts for 225° (130) and 270° (47) in its text (§4.3). "
        + BASIS_LEGEND
        + _not_run(data, PAPER_EXPERIMENTS)
        + _seed_note(data),
        shows=shows,
    )


def _basis_trial(trial: str) -> str:
    return "weighted_bag_end" if trial == "weighted_bag (both)" else trial


def _trial_row(
    data: ReportData, final: pd.DataFrame, trial: str, metric: str, ref: float, ref_text: str
) -> dict[str, object]:
    row: dict[str, object] = {
        "trial": trial,
        "measure": metric,
        "paper": ref,
        "paper_text": ref_text,
        "basis": _basis(data, f"trial/{_basis_trial(trial)}/{metric}") if np.isfinite(ref) else "",
    }
    ran = _ran(data, ("CLUP", "Q"))
    for exp in ran:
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
        if exp == ran[0]:
            row["trials"] = float(np.nanmedian(counts)) if counts.size else float("nan")
    return row


def table_trials(data: ReportData) -> ReportTable:
    """Task performance of the learned policy with tactile feedback only, and the baseline."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = [_trial_row(data, final, *spec) for spec in _trial_rows()]
    closed, n = paper.TRIALS["weighted_bag"]
    rows.append(
        _trial_row(
            data, final, "weighted_bag (both)", "closures", float(closed), f"{closed} of {n} (§4.4.1)"
        )
    )
    # like with like (not in the paper): the policy on the industrial bag, the baseline on
    # the test bag
    nan = float("nan")
    rows.append(_trial_row(data, final, "industrial_bag", "closures", nan, "not tested (ours)"))
    rows.append(_trial_row(data, final, "baseline_test_bag", "closures", nan, "not tested (ours)"))
    rows.append(
        _trial_row(data, final, "baseline_test_bag", "aligned_closures", nan, "not tested (ours)")
    )
    frame = pd.DataFrame(rows)
    return ComparedTable(
        title="Task performance of the learned policy (tactile feedback only) and the straight-line baseline",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="paper: the learned CLUP policy, one robot; ours: each run's own learned policy, "
        "median (IQR) across seeds of closures / mean actions before loss per seed. "
        "baseline_<bag>: the straight line (3 trajectories × 3 zipper angles × repeats), the "
        "same trials in the CLUP and Q columns. "
        + BASIS_LEGEND
        + not_run_note(PAPER_EXPERIMENTS, _present(data), "no columns")
        + _seed_note(data),
        shows=_trials_shows(frame),
    )


def _trials_shows(frame: pd.DataFrame) -> str:
    """The test bag's closures by the learned policies and the straight line's on the
    industrial bag, each beside the paper's."""
    def at(trial: str, measure: str = "closures") -> pd.Series | None:
        rows = frame[(frame["trial"] == trial) & (frame["measure"] == measure)]
        return rows.iloc[0] if len(rows) else None

    parts = []
    test, line = at("test_bag"), at("baseline_industrial_bag")
    for row, what in ((test, "on the test bag the learned policy closes"),
                      (line, "on the industrial bag the straight line closes")):
        if row is None:
            continue
        ours = ", ".join(f"{e} {number(row[f'{e}_median'])}" for e in ("CLUP", "Q") if f"{e}_median" in row)
        parts.append(f"{what} {ours} of {number(row['trials'])} (median; paper {row['paper_text'].split(' (')[0]})")
    return "; ".join(parts)


def table_like_with_like(data: ReportData) -> ReportTable:
    """Closure rate of the learned policies and of the straight line, each on both bags."""
    final = final_values(data.joined(EXPERIMENTS))
    rows = []
    policy_ref = paper.TRIALS["test_bag"]
    baseline_ref = paper.TRIALS["baseline"]
    ran = _ran(data, PAPER_EXPERIMENTS)
    for bag in ("industrial_bag", "test_bag"):
        row: dict[str, object] = {"bag": bag}
        for exp in ran:
            row[f"{exp}_policy"] = quartiles(per_seed(final, exp, f"trial/{bag}/closure_rate"))[1]
        row["baseline"] = quartiles(  # the same straight-line trials in every learner's runs
            per_seed(final, ran[0] if ran else "CLUP", f"trial/baseline_{bag}/closure_rate")
        )[1]
        row["paper_policy"] = (
            policy_ref[0] / policy_ref[1] if bag == "test_bag" else float("nan")
        )
        row["paper_baseline"] = (
            baseline_ref[0] / baseline_ref[1] if bag == "industrial_bag" else float("nan")
        )
        # each bag has one paper value: the policy's on the test bag, the line's on the other
        row["basis"] = _basis(
            data, "trial/test_bag/closures" if bag == "test_bag" else "trial/baseline_industrial_bag/closures"
        )
        rows.append(row)
    frame = pd.DataFrame(rows)
    return ComparedTable(
        title="Like with like — closure rate of the learned policy and of the straight line on both bags",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(PAPER_EXPERIMENTS),
        note="median across seeds of each run's closure rate; the paper tested the policy only "
        "on the test bag and the straight line only on the industrial bag (nan: not tested). "
        + BASIS_LEGEND
        + not_run_note(PAPER_EXPERIMENTS, _present(data), "no column")
        + _seed_note(data),
        shows=_like_shows(frame, ran),
    )


def _like_shows(frame: pd.DataFrame, ran: list[str]) -> str:
    """Per bag, whether each learned policy closes more often than the straight line."""
    parts = []
    for row in frame.itertuples(index=False):
        line = float(row.baseline)
        for exp in ran:
            policy = float(getattr(row, f"{exp}_policy"))
            if not (np.isfinite(policy) and np.isfinite(line)):
                continue
            verdict = "above" if policy > line else "level with" if policy == line else "below"
            parts.append(f"{row.bag}: {exp} {number(policy)} {verdict} the line's {number(line)}")
    return "closure rate, learned policy against the straight line — " + "; ".join(parts) if parts else ""


def table_cumulative(data: ReportData) -> ReportTable:
    """Fig. 8 in numbers: final cumulative reward and where CLUP overtakes Q for good."""
    curves = cumulative_curves(data)
    present = _present(data)
    rows = []
    for exp in EXPERIMENTS:
        if exp not in LEARNER_OF and exp not in present:
            continue  # Q-decay, not run: nothing of ours, nothing of the paper's
        curve = curves.get(exp)
        final = (
            float(curve["median"].iloc[-1]) if curve is not None and len(curve) else float("nan")
        )
        learner = LEARNER_OF.get(exp)
        rows.append(
            {
                "measure": f"{exp} cumulative reward at the last action",
                "paper": float(paper.CUMULATIVE_REWARD_FINAL[learner]) if learner else float("nan"),
                "basis": _compared(data, exp, "cumulative_reward"),
                "ours": final,
            }
        )
    for other in ("Q", "Q-decay"):
        learner = LEARNER_OF.get(other)
        if learner is None and not {other, "CLUP"} <= present:
            continue  # no paper value, and one of the two curves not run
        both = {other, "CLUP"} <= present
        rows.append(
            {
                "measure": f"action after which CLUP's median stays ahead of {other}'s",
                "paper": float(paper.CROSSOVER_ACTIONS) if learner else float("nan"),
                "basis": (_compared(data, other, "cumulative_reward") if both else NOT_YET_MEASURED)
                if learner else "",
                "ours": crossover(curves, other),
            }
        )
    frame = pd.DataFrame(rows)
    return ComparedTable(
        title="Fig. 8 — cumulative reward (medians across seeds)",
        frame=frame,
        provenance=data.provenance(EXPERIMENTS),
        note="paper: sum of Table 1; crossover 'approximately 300 actions' (§3.3); nan: "
        "CLUP does not stay ahead to the end. "
        + BASIS_LEGEND
        + _not_run(data)
        + _seed_note(data),
        shows=_cumulative_shows(frame, curves),
    )


def _cumulative_shows(frame: pd.DataFrame, curves: dict[str, pd.DataFrame]) -> str:
    """Where CLUP's median overtakes Q's for good, beside the paper's ≈ 300 actions, and
    after how many of our actions."""
    if not {"Q", "CLUP"} <= set(curves):
        lacking = " and ".join(e for e in ("Q", "CLUP") if e not in curves)
        return f"no crossover to set beside the paper's ≈ {paper.CROSSOVER_ACTIONS} actions: {lacking} not run"
    at = crossover(curves, "Q")
    actions = int(curves["CLUP"]["action"].max())
    paper_at = f"paper: from ≈ {paper.CROSSOVER_ACTIONS} of {paper.ACTIONS_TAKEN['clup']}"
    if np.isnan(at):
        return f"CLUP's median does not stay ahead of Q's to the end of our {actions} actions ({paper_at})"
    return f"CLUP's median stays ahead of Q's from action {int(at)} of our {actions} ({paper_at})"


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
