"""Figures of the contour study: Fig. 2, 6, 7 and 8 of the paper, ours beside theirs.

``figures(data, out_dir, fmt)`` draws them per budget from the same runs as the tables
(``report.py``, whose frame helpers it uses); plot functions take data and an ``Axes``;
only :func:`figures` writes files (``families.figures.save_figure``: provenance stamp,
Agg backend). Fig. 6 is drawn from the testbed itself, not from the store.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from tactile_rl.families.base import ReportData
from tactile_rl.families.contour import paper
from tactile_rl.families.contour.learners import control_function
from tactile_rl.families.contour.report import (
    ACTIONS_DEG,
    EXPERIMENTS,
    LEARNER_OF,
    PAPER_EXPERIMENTS,
    STATES,
    cumulative_curves,
    final_values,
    per_seed,
)
from tactile_rl.families.contour.settings import ContourSettings
from tactile_rl.families.figures import pyplot, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes

_FIELDS = {f.name for f in dataclasses.fields(ContourSettings)}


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


STYLES = {"Q": ("tab:gray", 1.0), "Q-decay": ("tab:blue", 1.2), "CLUP": ("tab:red", 2.5)}
"""Fig. 8's line colour and width per experiment (the paper: CLUP thick, Q thin)."""


def plot_cumulative(ax: Axes, curves: dict[str, pd.DataFrame]) -> None:
    """Fig. 8: cumulative reward per action, median and IQR across seeds, with the
    paper's cumulative sums at the ends of Table 1's quarters."""
    for exp in EXPERIMENTS:
        if exp not in curves:
            continue
        curve = curves[exp]
        color, lw = STYLES[exp]
        n = int(curve["n"].max())
        ax.plot(
            curve["action"],
            curve["median"],
            color=color,
            lw=lw,
            label=f"{exp} ours (median of {n})",
        )
        ax.fill_between(curve["action"], curve["q25"], curve["q75"], color=color, alpha=0.2, lw=0)
    for exp, learner in LEARNER_OF.items():
        quarters = np.cumsum(paper.TABLE1_REWARDS_PER_QUARTER[learner])
        ends = [len(s) for s in np.array_split(np.arange(paper.ACTIONS_TAKEN[learner]), 4)]
        color, _ = STYLES[exp]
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


def exploration_rounds(t_max: int, z: float = paper.CONTROL_Z) -> np.ndarray:
    """The context arrivals t ≤ ``t_max`` at which ⌊D(t)⌋ steps up: from then on every arm
    with N = ⌊D(t)⌋ is under-explored again (Eq. 2), so CLUP must try each of them once more
    — the flat stretches of Fig. 8's inset."""
    t = np.arange(2, max(int(t_max), 2) + 1)
    d = np.floor(np.asarray(control_function(t, z)))
    return t[1:][np.diff(d) > 0]


def plot_flat_stretches(ax: Axes, seed_curve: pd.DataFrame, seed: int, z: float) -> None:
    """Fig. 8's inset: one CLUP run's cumulative reward around the last two steps of
    ⌊D(t)⌋ in the run (``seed_curve``: columns ``action, value``)."""
    t_max = int(seed_curve["action"].max())
    rounds = exploration_rounds(t_max, z)
    if rounds.size == 0:
        return
    marks = rounds[-2:]
    lo, hi = max(1, int(marks[0]) - 60), min(t_max, int(marks[-1]) + 90)
    window = seed_curve[(seed_curve["action"] >= lo) & (seed_curve["action"] <= hi)]
    color, _ = STYLES["CLUP"]
    ax.plot(window["action"], window["value"], color=color, lw=1.2)
    for t in marks:
        ax.axvline(float(t), color="black", ls=":", lw=0.7)
    ax.set_title(
        f"CLUP seed {seed}; dotted: ⌊D(t)⌋ steps to {', '.join(str(int(np.floor(control_function(float(t), z)))) for t in marks)}",
        fontsize=6,
    )
    ax.tick_params(labelsize=6)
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
            values = per_seed(final, exp, f"{prefix}/{state}/{angle}")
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
        actions = [
            ContourSettings(**{k: v for k, v in st.items() if k in _FIELDS}).learning_actions
            for st in part.runs["settings"]
            if isinstance(st, dict)
        ]
        t_max = max(actions, default=max(paper.ACTIONS_TAKEN.values()))
        zs = [
            float(s.get("z", paper.CONTROL_Z)) for s in part.runs["settings"] if isinstance(s, dict)
        ]
        z = zs[0] if zs else paper.CONTROL_Z

        fig, ax = plt.subplots(figsize=(5, 3.5))
        plot_control_function(ax, t_max, z)
        ax.set_title("Fig. 2 — CLUP control function")
        written.append(save_figure(fig, out_dir / f"contour_fig2_control_function_{budget}.{fmt}", prov))

        final = final_values(part.joined(EXPERIMENTS))
        fig, axes = plt.subplots(2, 3, figsize=(9, 6.5))
        for row, exp in enumerate(PAPER_EXPERIMENTS):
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
            part.provenance(PAPER_EXPERIMENTS) + " · paper (§4.3): CLUP low 225° n=130, 270° n=47", layout=None,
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
        clup = part.joined(["CLUP"])
        clup = clup[(clup["experiment"] == "CLUP") & (clup["key"] == "cumulative_reward")]
        if not clup.empty:
            first = int(clup["seed"].min())
            one = clup[clup["seed"] == first].sort_values("step")
            one = pd.DataFrame({"action": one["step"].to_numpy() + 1, "value": one["value"]})
            inset = ax.inset_axes((0.62, 0.08, 0.35, 0.32))
            plot_flat_stretches(inset, one, first, z)
        written.append(save_figure(fig, out_dir / f"contour_fig8_cumulative_reward_{budget}.{fmt}", prov))
    return written
