"""Tables and figures of the contour study, our numbers beside the paper's.

``tables(data)`` and ``figures(data, out_dir, fmt)`` read the finished runs of the
``Q`` and ``CLUP`` experiments from a :class:`ReportData` (metric keys as written by
``experiment.run``). Across seeds every value is the median with the interquartile
range; the paper ran one robot once per learner, so its column is a single number.
Each budget in the data gets its own tables and figures. Plot functions take data and
an ``Axes``; only :func:`figures` writes files (matplotlib, Agg backend).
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
from tactile_rl.families.contour import paper
from tactile_rl.families.contour.learners import control_function
from tactile_rl.report.figures import pyplot, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes

STATES = paper.STATES
ACTIONS_DEG = paper.ACTIONS_DEG
EXPERIMENTS = ("Q", "CLUP")
LEARNER_OF = {"Q": "q", "CLUP": "clup"}
TRIAL_ROWS = (
    # (trial, metric, paper value, what the paper's value is)
    ("test_bag", "closures", 10.0, "10 of 10 (§3.4)"),
    (
        "weighted_bag_even",
        "closures",
        2.0,
        "2 of 2 (inferred: 5 of 7 weighted − 3 of 5 at the end)",
    ),
    ("weighted_bag_end", "closures", 3.0, "3 of 5 (§4.4.1)"),
    ("thick_wire", "actions_before_loss", 3.0, "≈3 actions (§4.4.2)"),
    ("thin_wire", "actions_before_loss", 3.0, "≈3 actions (§4.4.2)"),
    ("nylon_rope", "actions_before_loss", 3.0, "≈3 actions (§4.4.2)"),
    ("baseline", "closures", 1.0, "1 of 18, at 0°/0° (§4.3.1)"),
    ("baseline", "aligned_closures", 1.0, "the one closure had trajectory = zipper = 0°"),
)


# ------------------------------------------------------------------ frames
def _final(frame: pd.DataFrame) -> pd.DataFrame:
    """One value per (experiment, seed, key): the last logged step (a resumed run may
    have logged twice)."""
    frame = frame.sort_values("step", kind="stable")
    return frame.groupby(["experiment", "seed", "key"], as_index=False).last()


def _per_seed(final: pd.DataFrame, experiment: str, key: str) -> np.ndarray:
    sel = final[(final["experiment"] == experiment) & (final["key"] == key)]
    return sel["value"].to_numpy(dtype=float)


def _iqr_columns(values: np.ndarray) -> dict[str, float]:
    q25, med, q75 = quartiles(values)
    return {"median": med, "q25": q25, "q75": q75, "seeds": float(np.isfinite(values).sum())}


# ------------------------------------------------------------------ tables
def table_rewards_per_quarter(data: ReportData) -> ReportTable:
    """Table 1: sum of rewards per quarter of learning, per learner."""
    final = _final(data.joined(EXPERIMENTS))
    rows = []
    for exp in EXPERIMENTS:
        ref = paper.TABLE1_REWARDS_PER_QUARTER[LEARNER_OF[exp]]
        for q in range(1, 5):
            rows.append(
                {
                    "learner": exp,
                    "quarter": str(q),
                    "paper": float(ref[q - 1]),
                    **_iqr_columns(_per_seed(final, exp, f"quarter/{q}")),
                }
            )
        rows.append(
            {
                "learner": exp,
                "quarter": "total",
                "paper": float(sum(ref)),
                **_iqr_columns(_per_seed(final, exp, "learning/cumulative_reward")),
            }
        )
    return ReportTable(
        title="Table 1 — sum of rewards for each quarter of learning",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="ours: median and interquartile range across seeds; paper: one run per learner "
        f"({paper.ACTIONS_TAKEN['q']} Q / {paper.ACTIONS_TAKEN['clup']} CLUP actions).",
    )


def table_classifier(data: ReportData) -> ReportTable:
    """Classifier accuracy: training, validation, after 84 days of drift, during learning."""
    final = _final(data.joined(EXPERIMENTS))
    # the classifier is one per seed: take each seed's value once, from either learner
    per_seed = final[final["key"].str.startswith("classifier/")]
    shared = per_seed.groupby(["seed", "key"], as_index=False)["value"].first()

    def seeds_of(key: str) -> np.ndarray:
        return shared[shared["key"] == key]["value"].to_numpy(dtype=float)

    acc = paper.CLASSIFIER_ACCURACY
    rows = [
        {
            "measure": "training accuracy",
            "paper": acc["train"],
            **_iqr_columns(seeds_of("classifier/train_accuracy")),
        },
        {
            "measure": "validation accuracy",
            "paper": acc["validation"],
            **_iqr_columns(seeds_of("classifier/val_accuracy")),
        },
        {
            "measure": "day-84 samples (held out)",
            "paper": (acc["drift_q"] + acc["drift_clup"]) / 2,
            **_iqr_columns(seeds_of("classifier/drift_accuracy")),
        },
        {
            "measure": "during Q-learning (day 84)",
            "paper": acc["drift_q"],
            **_iqr_columns(_per_seed(final, "Q", "classifier/learning_accuracy")),
        },
        {
            "measure": "during CLUP learning (day 84)",
            "paper": acc["drift_clup"],
            **_iqr_columns(_per_seed(final, "CLUP", "classifier/learning_accuracy")),
        },
    ]
    return ReportTable(
        title="Classifier accuracy (train / validation / after 84 days of drift)",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="paper §3.1 and §4.2; the day-84 held-out paper value is the mean of its two "
        "during-learning accuracies (the paper measured drift only during learning).",
    )


def _policy_votes(final: pd.DataFrame, exp: str, state: str) -> tuple[float, str, float]:
    values = _per_seed(final, exp, f"policy/{state}")
    if values.size == 0:
        return float("nan"), "", 0.0
    angles, counts = np.unique(values.astype(int), return_counts=True)
    order = np.argsort(-counts, kind="stable")
    spread = ", ".join(f"{angles[i]}°×{counts[i]}" for i in order)
    return float(angles[order[0]]), spread, float(counts[order[0]] / values.size)


def table_policy(data: ReportData) -> ReportTable:
    """The learned policy: best action per state, per learner (most common across seeds)."""
    final = _final(data.joined(EXPERIMENTS))
    rows = []
    for exp in EXPERIMENTS:
        for state in STATES:
            ref = paper.POLICY[LEARNER_OF[exp]][state]
            mode, spread, share = _policy_votes(final, exp, state)
            rows.append(
                {
                    "learner": exp,
                    "state": state,
                    "paper_deg": float(ref) if ref is not None else float("nan"),
                    "ours_deg": mode,
                    "agreement": share,
                    "per_seed": spread,
                }
            )
    return ReportTable(
        title="Learned policy — best action per state",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="ours: the most common best action across seeds (agreement: its share of seeds). "
        "paper §3.2; 'center' not stated; §4.4.1 contradicts §3.2 for CLUP 'low' (180°).",
    )


def table_expected_reward(data: ReportData) -> ReportTable:
    """Fig. 7 as numbers: expected reward and context arrivals per state-action."""
    final = _final(data.joined(EXPERIMENTS))
    rows = []
    for exp in EXPERIMENTS:
        for state in STATES:
            for angle in ACTIONS_DEG:
                er = quartiles(_per_seed(final, exp, f"expected_reward/{state}/{angle}"))
                n = quartiles(_per_seed(final, exp, f"count/{state}/{angle}"))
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
                    }
                )
    return ReportTable(
        title="Fig. 7 — expected reward and context arrivals per state-action",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="median (IQR) across seeds after the last learning action. The paper states only "
        "CLUP's low-state counts for 225° (130) and 270° (47) in its text (§4.3).",
    )


def table_trials(data: ReportData) -> ReportTable:
    """Task performance of the learned policy with tactile feedback only, and the baseline."""
    final = _final(data.joined(EXPERIMENTS))
    rows = []
    for trial, metric, ref, ref_text in TRIAL_ROWS:
        row: dict[str, object] = {
            "trial": trial,
            "measure": metric,
            "paper": ref,
            "paper_text": ref_text,
        }
        for exp in ("CLUP", "Q"):
            values = _per_seed(final, exp, f"trial/{trial}/{metric}")
            q25, med, q75 = quartiles(values)
            row[f"{exp}_median"], row[f"{exp}_q25"], row[f"{exp}_q75"] = med, q25, q75
        trials = _per_seed(final, "CLUP", f"trial/{trial}/trials")
        row["trials"] = float(np.nanmedian(trials)) if trials.size else float("nan")
        rows.append(row)
    weighted = (
        _per_seed(final, "CLUP", "trial/weighted_bag_even/closures"),
        _per_seed(final, "CLUP", "trial/weighted_bag_end/closures"),
    )
    if weighted[0].size and weighted[0].size == weighted[1].size:
        both = weighted[0] + weighted[1]
        q25, med, q75 = quartiles(both)
        rows.append(
            {
                "trial": "weighted_bag (both)",
                "measure": "closures",
                "paper": 5.0,
                "paper_text": "5 of 7 (§4.4.1)",
                "CLUP_median": med,
                "CLUP_q25": q25,
                "CLUP_q75": q75,
            }
        )
    return ReportTable(
        title="Task performance of the learned policy (tactile feedback only) and the straight-line baseline",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="paper: the learned CLUP policy, one robot; ours: each run's own learned policy, "
        "median (IQR) across seeds of closures / mean actions before loss per seed.",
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
        rows.append(
            {
                "measure": f"{exp} cumulative reward at the last action",
                "paper": float(paper.CUMULATIVE_REWARD_FINAL[LEARNER_OF[exp]]),
                "ours": final,
            }
        )
    rows.append(
        {
            "measure": "action after which CLUP's median stays ahead of Q's",
            "paper": float(paper.CROSSOVER_ACTIONS),
            "ours": crossover(curves),
        }
    )
    return ReportTable(
        title="Fig. 8 — cumulative reward (medians across seeds)",
        frame=pd.DataFrame(rows),
        provenance=data.provenance(EXPERIMENTS),
        note="paper: sum of Table 1; crossover 'approximately 300 actions' (§3.3).",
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


def crossover(curves: dict[str, pd.DataFrame]) -> float:
    """The first action from which CLUP's median cumulative reward is ≥ Q's to the end
    (nan when it never is, or a curve is missing)."""
    if "Q" not in curves or "CLUP" not in curves:
        return float("nan")
    merged = curves["Q"].merge(curves["CLUP"], on="action", suffixes=("_q", "_c"))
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
    for _, part in data.by_budget(EXPERIMENTS):
        out += [
            table_rewards_per_quarter(part),
            table_cumulative(part),
            table_classifier(part),
            table_policy(part),
            table_expected_reward(part),
            table_trials(part),
        ]
    return out


# ------------------------------------------------------------------ plots
def plot_control_function(ax: Axes, t_max: int, z: float = paper.CONTROL_Z) -> None:
    """Fig. 2: D(t) = t^z ln t against the context arrivals t."""
    t = np.arange(1, max(int(t_max), 2) + 1)
    d = np.asarray(control_function(t, z))
    ax.plot(t, d, color="black", lw=1.5, label=f"D(t) = t^{z:g} ln t")
    ax.step(
        t,
        np.floor(d),
        where="post",
        color="tab:blue",
        lw=0.8,
        alpha=0.7,
        label="⌊D(t)⌋: an arm with N ≤ this is still explored",
    )
    ax.set_xlabel("context arrivals t")
    ax.set_ylabel("control function D(t)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)


def plot_cumulative(ax: Axes, curves: dict[str, pd.DataFrame]) -> None:
    """Fig. 8: cumulative reward per action, median and IQR across seeds, with the
    paper's cumulative sums at the ends of Table 1's quarters."""
    styles = {"Q": ("tab:gray", 1.0), "CLUP": ("tab:red", 2.5)}
    for exp, curve in curves.items():
        color, lw = styles[exp]
        n = int(curve["n"].max())
        ax.plot(
            curve["action"],
            curve["median"],
            color=color,
            lw=lw,
            label=f"{exp} ours (median of {n})",
        )
        ax.fill_between(curve["action"], curve["q25"], curve["q75"], color=color, alpha=0.2, lw=0)
    for exp in EXPERIMENTS:
        learner = LEARNER_OF[exp]
        quarters = np.cumsum(paper.TABLE1_REWARDS_PER_QUARTER[learner])
        ends = [len(s) for s in np.array_split(np.arange(paper.ACTIONS_TAKEN[learner]), 4)]
        color, _ = styles[exp]
        ax.plot(
            np.cumsum(ends),
            quarters,
            ls="none",
            marker="o",
            mfc="white",
            color=color,
            label=f"{exp} paper (Table 1, quarter ends)",
        )
    ax.axvline(
        paper.CROSSOVER_ACTIONS,
        color="black",
        ls=":",
        lw=0.8,
        label="paper: CLUP overtakes Q (≈300 actions)",
    )
    ax.set_xlabel("actions")
    ax.set_ylabel("cumulative reward")
    ax.legend(loc="upper left", fontsize=7)
    ax.grid(alpha=0.3)


def plot_state_pie(
    ax: Axes,
    expected: Sequence[float],
    counts: Sequence[float],
    state: str,
    vmax: float,
    cmap_name: str = "viridis",
) -> None:
    """One pie of Fig. 7: a state; one slice per action coloured by its expected reward,
    the context-arrival count by the slice."""
    import matplotlib as mpl

    cmap = mpl.colormaps[cmap_name]
    norm = mpl.colors.Normalize(vmin=0.0, vmax=max(vmax, 1e-9))
    colors = [cmap(norm(v)) if np.isfinite(v) else (0.8, 0.8, 0.8, 1) for v in expected]
    labels = [
        f"{a}°\nn={c:.0f}" if np.isfinite(c) else f"{a}°"
        for a, c in zip(ACTIONS_DEG, counts, strict=True)
    ]
    ax.pie(
        np.ones(len(ACTIONS_DEG)),
        colors=colors,
        labels=labels,
        startangle=90,
        counterclock=False,
        wedgeprops={"edgecolor": "white"},
        textprops={"fontsize": 7},
    )
    ax.set_title(state, fontsize=9)


def plot_pressure_traces(axes: Sequence[Axes], traces: dict[str, np.ndarray]) -> None:
    """Fig. 6 on four axes: a) the classifier input (19 normalised electrode values),
    b) electrode impedance at 100 Hz, c) fluid pressure at 100 Hz, d) at 2,200 Hz."""
    features = np.asarray(traces["features"])
    axes[0].bar(np.arange(1, features.size + 1), features, color="tab:blue")
    axes[0].set_xlabel("electrode")
    axes[0].set_ylabel("normalised input")
    axes[0].set_title("a) DNN input vector", fontsize=9)
    axes[1].plot(traces["t_100hz_s"], traces["electrodes"], lw=0.7)
    axes[1].set_title("b) electrode impedance (100 Hz)", fontsize=9)
    axes[2].plot(traces["t_100hz_s"], traces["pressure_dc"], color="black", lw=0.8)
    axes[2].set_title("c) fluid pressure (100 Hz)", fontsize=9)
    axes[3].plot(traces["t_2200hz_s"], traces["pressure_ac"], color="black", lw=0.4)
    axes[3].set_title("d) fluid pressure (2,200 Hz)", fontsize=9)
    for ax in axes[1:]:
        ax.set_xlabel("time (s)")


def _median_matrix(final: pd.DataFrame, exp: str, prefix: str) -> np.ndarray:
    out = np.full((len(STATES), len(ACTIONS_DEG)), np.nan)
    for s, state in enumerate(STATES):
        for a, angle in enumerate(ACTIONS_DEG):
            values = _per_seed(final, exp, f"{prefix}/{state}/{angle}")
            if values.size:
                out[s, a] = float(np.median(values))
    return out


def figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """Fig. 2, Fig. 7, Fig. 6 (signals of one simulated action, from the testbed) and
    Fig. 8, per budget in the data; returns the written files."""
    import matplotlib as mpl

    plt = pyplot()

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for budget, part in data.by_budget(EXPERIMENTS):
        prov = part.provenance(EXPERIMENTS)
        actions = [int(s.get("actions", 758)) for s in part.runs["settings"] if isinstance(s, dict)]
        zs = [
            float(s.get("z", paper.CONTROL_Z)) for s in part.runs["settings"] if isinstance(s, dict)
        ]
        z = zs[0] if zs else paper.CONTROL_Z

        fig, ax = plt.subplots(figsize=(5, 3.5))
        plot_control_function(ax, max(actions, default=758), z)
        ax.set_title("Fig. 2 — CLUP control function")
        written.append(save_figure(fig, out_dir / f"contour_fig2_control_function_{budget}.{fmt}", prov))

        final = _final(part.joined(EXPERIMENTS))
        fig, axes = plt.subplots(2, 3, figsize=(9, 6.5))
        for row, exp in enumerate(EXPERIMENTS):
            expected = _median_matrix(final, exp, "expected_reward")
            counts = _median_matrix(final, exp, "count")
            vmax = float(np.nanmax(expected)) if np.isfinite(expected).any() else 1.0
            vmax = max(vmax, 1e-9)
            for s, state in enumerate(STATES):
                plot_state_pie(axes[row, s], expected[s], counts[s], f"{exp} — {state}", vmax)
            sm = mpl.cm.ScalarMappable(norm=mpl.colors.Normalize(0, vmax), cmap="viridis")
            fig.colorbar(
                sm,
                ax=list(axes[row]),
                orientation="vertical",
                fraction=0.03,
                label="expected reward (median)",
            )
        fig.suptitle(
            "Fig. 7 — expected reward per state-action; n = context arrivals (medians)", fontsize=10
        )
        written.append(save_figure(
            fig, out_dir / f"contour_fig7_expected_reward_{budget}.{fmt}",
            prov + " · paper (§4.3): CLUP low 225° n=130, 270° n=47", layout=None,
        ))

        from tactile_rl.families.contour.testbed import ACTIONS_DEG as TESTBED_ACTIONS
        from tactile_rl.families.contour.testbed import pressure_traces

        action = TESTBED_ACTIONS.index(180)
        traces = pressure_traces(action, seed=0)
        fig, axes = plt.subplots(2, 2, figsize=(8, 5.5))
        plot_pressure_traces(list(axes.flat), traces)
        fig.suptitle(
            f"Fig. 6 — one simulated 180° action (industrial bag, day 0, offset "
            f"{float(traces['offset_mm']):.1f} mm: {STATES[int(traces['label'])]})",
            fontsize=10,
        )
        written.append(save_figure(
            fig, out_dir / f"contour_fig6_tactile_signals_{budget}.{fmt}",
            "testbed.pressure_traces(action=180°, seed=0) · not from the store; report of " + prov,
            layout=(0, 0.03, 1, 0.96),
        ))

        fig, ax = plt.subplots(figsize=(6, 4))
        plot_cumulative(ax, cumulative_curves(part))
        ax.set_title("Fig. 8 — cumulative reward, median and IQR across seeds")
        written.append(save_figure(fig, out_dir / f"contour_fig8_cumulative_reward_{budget}.{fmt}", prov))
    return written
