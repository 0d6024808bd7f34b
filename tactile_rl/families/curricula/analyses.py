"""Named analyses of the curricula study, beside its tables and figures (``FAMILY.analyses``).

``trl report figures`` and ``trl report tables`` draw them with the paper's tables and
figures; ``--only NAME`` draws one alone:

    trl --db sqlite:///phase1.db report tables --only reach96 --include-unfinished --format markdown
    trl --db sqlite:///phase1.db report figures --only reach96 --include-unfinished
    trl report figures --only trust

* ``reach96`` — the diagnosis of Reach at the paper's 96 envs (issue 16): the runs of the
  registry groups ``phase1`` (:data:`PHASE1`) and ``reach96`` (:data:`REACH96`: variants of
  ``phase1-developed`` that each change one thing). Per budget, two tables — per experiment
  and phase, medians over seeds of each run's PPO updates (updates, epochs run, the share
  stopped early by the KL rule and the first such update, approx_kl, clip fraction,
  explained variance and log σ at the first and last update, gradient norm before clipping,
  value loss over |policy loss|), and of its evaluations (final and best success, at any
  step and at the last step, the first phase timesteps at 0.8 and 0.9, timesteps, training
  CPU) — and per phase one figure: log σ, epochs run and explained variance per update,
  success per evaluation, one line per run. (Which targets a policy misses needs its
  checkpoint run in an env, not the store's metrics: ``studies/curricula_reach96_failures.py``.)

* ``trust`` — the trust check of the study's PPO (issue #7): does the developed Phase-1A
  mask learn Reach, success ≥ 0.9 within the paper's 5·10⁵ timesteps? The registry
  experiments ``trust-developed`` and ``trust-all`` (Reach alone; ``--budget small``: 8 envs
  in one process, 10 evaluations of 20 episodes — the check at this machine's scale;
  ``--budget paper``: the paper's 96 envs). Per budget, a table per run (the first
  evaluation at ≥ 0.9, final and best success, training CPU, the verdict) and a figure
  (success against timesteps and training CPU seconds, the 0.9 bar).

Both read the report's runs: done runs, and with ``--include-unfinished`` the others as they
stand; of each experiment only its newest settings (``report.build.newest_settings``), so an
edited registry never pools two configurations in one median.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from tactile_rl.analysis.bands import wide_steps
from tactile_rl.families.base import Analysis, ReportData, ReportTable, as_settings
from tactile_rl.families.curricula import paper
from tactile_rl.families.curricula.settings import CurriculaSettings
from tactile_rl.families.figures import pyplot, save_figure
from tactile_rl.families.provenance import code_versions

if TYPE_CHECKING:
    from matplotlib.axes import Axes

PHASE1: tuple[str, ...] = tuple(f"phase1-{c}" for c in paper.CURRICULA)
"""The registry group ``phase1``: Reach then Reach-Hold at the paper's 96 envs, per curriculum."""
REACH96: tuple[str, ...] = ("reach96-nokl", "reach96-rollout64", "reach96-2m", "phase1-developed-velocity")
"""The registry group ``reach96``: variants of ``phase1-developed``, each changing one thing."""
DIAGNOSED: tuple[str, ...] = (*PHASE1, *REACH96)
PHASES: tuple[str, ...] = ("reach", "reach_hold")
"""The phases the diagnosis reads (the phase-1 chain)."""
UPDATE_KEYS: tuple[str, ...] = ("epochs_run", "approx_kl", "clip_fraction", "explained_variance", "grad_norm",
                                "grad_norm_max", "log_std", "value_loss", "policy_loss", "entropy_loss")
"""What ``CurriculaPPO.train`` logs per update under ``<phase>/<key>``."""
EVAL_KEYS: tuple[str, ...] = ("success_rate", "success_final_step", "mean_reward", "timesteps", "train_cpu_s")
"""What an evaluation logs under ``<phase>/<key>`` (``timesteps``, ``train_cpu_s`` phase-local)."""
REACH96_KEYS: tuple[str, ...] = tuple(f"{p}/{k}" for p in PHASES for k in (*UPDATE_KEYS, *EVAL_KEYS))
LEVELS: tuple[float, ...] = (0.8, 0.9)
"""Success levels whose first phase timesteps the evaluation summary gives."""
LINE_COLORS = ("tab:green", "tab:red", "tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink",
               "tab:gray")


def phase_rows(part: ReportData, phase: str, keys: Sequence[str]) -> pd.DataFrame:
    """One row per run and step of ``phase`` with ``keys`` as columns (nan where a step did
    not log one): ``run_id, experiment, seed, status, step, *keys``, by experiment, seed, step."""
    names = {f"{phase}/{k}": k for k in keys}
    wide = wide_steps(part.metrics, list(names)).rename(columns=names)
    meta = part.runs[["run_id", "experiment", "seed", "status"]]
    columns = ["run_id", "experiment", "seed", "status", "step", *keys]
    if wide.empty:
        return pd.DataFrame(columns=columns)
    return meta.merge(wide, on="run_id")[columns].sort_values(["experiment", "seed", "step"]).reset_index(drop=True)


def per_update(part: ReportData) -> pd.DataFrame:
    """Every PPO update of every run: ``run_id, experiment, seed, status, phase, update, step``
    and :data:`UPDATE_KEYS` (``step``: the chain's timesteps after the update; ``update``
    from 1 per run and phase)."""
    parts = []
    for phase in PHASES:
        rows = phase_rows(part, phase, UPDATE_KEYS)
        rows = rows[rows["epochs_run"].notna()]
        if rows.empty:
            continue
        rows.insert(4, "phase", phase)
        rows.insert(5, "update", rows.groupby("run_id").cumcount() + 1)
        parts.append(rows)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def update_epochs(runs: pd.DataFrame) -> dict[int, dict[str, int]]:
    """run_id → its ``n_epochs`` per phase (the epochs an update runs unless the KL rule stops it)."""
    return {int(r.run_id): {str(phase): int(n) for phase, n in as_settings(r.settings, CurriculaSettings)
                            .n_epochs.items()} for r in runs.itertuples(index=False)}


def update_summary(updates: pd.DataFrame, n_epochs: dict[int, dict[str, int]]) -> pd.DataFrame:
    """Per experiment and phase, medians over seeds of each run's: number of updates, mean
    epochs run, share of updates stopped early by the KL rule (fewer epochs than the run's
    ``n_epochs``), first update stopped early, median approx_kl and clip fraction, explained
    variance and log σ at the first and last update, mean gradient norm before clipping, and
    the median ratio of the (vf-weighted) value loss to the policy loss's magnitude.
    ``first_stop``: the median over the seeds that had one; ``none`` where no seed had one."""
    rows = []
    for (experiment, phase), sel in updates.groupby(["experiment", "phase"], sort=False):
        per_run = []
        for run_id, run in sel.groupby("run_id"):
            stopped = run["epochs_run"] < n_epochs[int(run_id)][str(phase)] - 1e-9
            per_run.append({
                "updates": len(run), "epochs_run": run["epochs_run"].mean(),
                "stopped_early": stopped.mean(),
                "first_stop": int(run.loc[stopped, "update"].iloc[0]) if stopped.any() else math.nan,
                "approx_kl": run["approx_kl"].median(), "clip_fraction": run["clip_fraction"].median(),
                "ev_first": run["explained_variance"].iloc[0], "ev_last": run["explained_variance"].iloc[-1],
                "log_std_first": run["log_std"].iloc[0], "log_std_last": run["log_std"].iloc[-1],
                "grad_norm": run["grad_norm"].mean(),
                "value_over_policy": (run["value_loss"].abs() / run["policy_loss"].abs()).median(),
            })
        frame = pd.DataFrame(per_run)
        row: dict[str, object] = {"experiment": experiment, "phase": phase, "seeds": len(frame),
                                  **{c: float(frame[c].median()) for c in frame.columns}}
        if frame["first_stop"].isna().all():
            row["first_stop"] = "none"  # the KL rule stopped no update of any seed
        rows.append(row)
    return pd.DataFrame(rows)


def _first(run: pd.DataFrame, level: float) -> float:
    """The phase timesteps of ``run``'s first evaluation with success ≥ ``level``; inf if none."""
    hit = run[run["success_rate"] >= level]
    return float(hit["timesteps"].iloc[0]) if len(hit) else math.inf


def eval_summary(part: ReportData) -> pd.DataFrame:
    """Per experiment and phase, medians over seeds: final success (any step, last step),
    best success, first phase timesteps with success ≥ 0.8 and ≥ 0.9 (``not reached``: half
    the seeds or more never got there), timesteps and training CPU seconds of the phase; ``unfinished``
    counts the runs not done, ``finals`` lists each seed's final success."""
    rows = []
    for phase in PHASES:
        evals = phase_rows(part, phase, EVAL_KEYS)
        evals = evals[evals["success_rate"].notna()]
        for experiment, sel in evals.groupby("experiment", sort=False):
            per_run = []
            for _, run in sel.groupby("run_id"):
                per_run.append({
                    "final": run["success_rate"].iloc[-1], "final_last_step": run["success_final_step"].iloc[-1],
                    "best": run["success_rate"].max(),
                    **{f"to_{level:g}": _first(run, level) for level in LEVELS},
                    "timesteps": run["timesteps"].iloc[-1], "train_cpu_s": run["train_cpu_s"].iloc[-1],
                    "finished": run["status"].iloc[0] == "done"})
            frame = pd.DataFrame(per_run)
            row: dict[str, object] = {"experiment": experiment, "phase": phase, "seeds": len(frame),
                                      "unfinished": int((~frame["finished"].astype(bool)).sum())}
            for column in ("final", "final_last_step", "best", *(f"to_{level:g}" for level in LEVELS),
                           "timesteps", "train_cpu_s"):
                median = float(np.median(frame[column]))
                # a first-reach median is inf where half the seeds or more never got there
                row[column] = median if math.isfinite(median) else "not reached"
            row["finals"] = " ".join(f"{v:.2f}" for v in frame["final"])
            rows.append(row)
    return pd.DataFrame(rows)


def _provenance(part: ReportData, experiments: Sequence[str]) -> str:
    return f"{part.provenance(experiments)} · {code_versions(part.runs)}"


def _parts(data: ReportData, experiments: Sequence[str]) -> list[tuple[str, ReportData]]:
    return data.by_budget(experiments)


def _present(part: ReportData, experiments: Sequence[str]) -> list[str]:
    """``experiments`` that have runs in ``part``, in that order."""
    held = set(part.runs["experiment"])
    return [e for e in experiments if e in held]


def reach96_tables(data: ReportData) -> list[ReportTable]:
    """Per budget with runs of :data:`DIAGNOSED`: :func:`update_summary` and :func:`eval_summary`."""
    out: list[ReportTable] = []
    for budget, part in _parts(data, DIAGNOSED):
        provenance = _provenance(part, DIAGNOSED)
        updates = per_update(part)
        if len(updates):
            out.append(ReportTable(
                title=f"Reach diagnosis ({budget}) — PPO updates per experiment and phase, medians over seeds",
                frame=update_summary(updates, update_epochs(part.runs)), provenance=provenance,
                note="Per run: updates, mean epochs run, share of updates the KL rule stopped early (fewer than the "
                     "run's n_epochs) and the first one, median approx_kl and clip fraction, explained variance "
                     "(before the update) and mean log σ (after it) at the first and last update, mean gradient norm "
                     "before clipping, median vf-weighted value loss / |policy loss|; then the median over seeds."))
        evals = eval_summary(part)
        if len(evals):
            out.append(ReportTable(
                title=f"Reach diagnosis ({budget}) — evaluations per experiment and phase, medians over seeds",
                frame=evals, provenance=provenance,
                note="Success at any step of the episode (final, best) and at its last step; to_0.8, to_0.9: the first "
                     "phase timesteps with success ≥ that level (not reached: half the seeds or more never got there); "
                     "train_cpu_s: the phase's training CPU seconds; finals: each seed's final success."))
    return out


def plot_diagnosis(axes: Sequence[Axes], updates: pd.DataFrame, evals: pd.DataFrame,
                   experiments: Sequence[str], phase: str) -> None:
    """Four panels of one phase, one line per run coloured by experiment: mean log σ after
    each update, epochs run per update, explained variance before it (x: phase timesteps
    after the update), and success per evaluation (x: phase timesteps)."""
    from tactile_rl.families.curricula.figures import engineering_ticks

    colors = dict(zip(experiments, LINE_COLORS, strict=False))
    # the chain's timesteps before the phase, per run: an evaluation logs both clocks
    offsets = (evals["step"] - evals["timesteps"]).groupby(evals["run_id"]).first().to_dict() if len(evals) else {}
    for experiment in experiments:
        labelled = False
        for run_id, run in updates[updates["experiment"] == experiment].groupby("run_id"):
            if run_id in offsets:
                x = run["step"] - offsets[run_id]
            else:  # no evaluation yet: count from the first update, one rollout in
                rollout = run["step"].diff().median() if len(run) > 1 else 0.0
                x = run["step"] - run["step"].min() + (rollout if np.isfinite(rollout) else 0.0)
            for ax, column in zip(axes[:3], ("log_std", "epochs_run", "explained_variance"), strict=True):
                ax.plot(x, run[column], color=colors[experiment], alpha=0.8, lw=1.2, marker=".",
                        label=None if labelled else experiment)
                labelled = labelled or ax is axes[2]
        for _, run in evals[evals["experiment"] == experiment].groupby("run_id"):
            axes[3].plot(run["timesteps"], run["success_rate"], color=colors[experiment], alpha=0.8, lw=1.2,
                         marker=".", label=None if labelled else experiment)
            labelled = True
    for ax, label in zip(axes, ("mean log σ after the update", "epochs run per update",
                                "explained variance (before the update)", "evaluation success (any step)"),
                         strict=True):
        ax.set_xlabel(f"{phase} timesteps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        engineering_ticks(ax, y=False)
    axes[0].legend(fontsize=7)


def reach96_figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """``curricula_reach96_<phase>_<budget>.<fmt>`` per budget and phase with updates or
    evaluations of :data:`DIAGNOSED`: :func:`plot_diagnosis` of every such experiment."""
    written: list[Path] = []
    for budget, part in _parts(data, DIAGNOSED):
        updates = per_update(part)
        for phase in PHASES:
            ups = updates[updates["phase"] == phase] if len(updates) else updates
            evals = phase_rows(part, phase, EVAL_KEYS)
            evals = evals[evals["success_rate"].notna()]
            drawn = [e for e in _present(part, DIAGNOSED)
                     if (len(ups) and (ups["experiment"] == e).any()) or (evals["experiment"] == e).any()]
            if not drawn:
                continue
            fig, axes = pyplot().subplots(1, 4, figsize=(15, 3.8))
            plot_diagnosis(axes, ups if len(ups) else pd.DataFrame(columns=["experiment"]), evals, drawn, phase)
            fig.suptitle(f"Curricula {phase} (budget {budget}), per PPO update and per evaluation, one line per run: "
                         f"{', '.join(drawn)}", fontsize=9)
            written.append(save_figure(fig, Path(out_dir) / f"curricula_reach96_{phase}_{budget}.{fmt}",
                                       _provenance(part, drawn)))
    return written


# ------------------------------------------------------------------ the trust check
TRUST: tuple[str, ...] = ("trust-developed", "trust-all")
"""The trust check's registry experiments: Phase 1A (Reach) alone with the developed
curriculum's sensors (the check) and with all sensors (the developed / all comparison)."""
TRUST_LEVEL = 0.9
"""The check's bar: success ≥ 0.9 within the phase's timesteps (the paper's 5·10⁵)."""
TRUST_KEYS: tuple[str, ...] = tuple(f"reach/{k}" for k in ("success_rate", "success_final_step", "timesteps",
                                                            "train_s", "train_cpu_s"))


def trust_rows(part: ReportData) -> pd.DataFrame:
    """One row per evaluation of a trust run: ``run_id, experiment, seed, status, step,
    success_rate, success_final_step, timesteps, train_s, train_cpu_s`` (phase-local)."""
    rows = phase_rows(part, "reach", [k.split("/", 1)[1] for k in TRUST_KEYS])
    return rows[rows["success_rate"].notna()].reset_index(drop=True)


def _seconds(value: object) -> float | str:
    """Seconds as a number, blank where the run did not log them (``train_cpu_s`` in runs
    from before it was logged)."""
    number = float(value)  # type: ignore[arg-type]
    return number if math.isfinite(number) else ""


def trust_frame(rows: pd.DataFrame, budgets: dict[int, int]) -> pd.DataFrame:
    """Per run: evaluations, the phase timesteps and training CPU and wall seconds of its
    first evaluation at ≥ :data:`TRUST_LEVEL` (blank where none), final and best success, its
    timesteps of the ``budgets`` (run_id → the phase's timesteps setting), the training CPU
    and wall seconds of the whole run, and the verdict."""
    out = []
    bar = f"first ≥ {TRUST_LEVEL:g}"
    for (experiment, seed, run_id), run in rows.groupby(["experiment", "seed", "run_id"], sort=True):
        hit = run[run["success_rate"] >= TRUST_LEVEL]
        first = hit.iloc[0] if len(hit) else None
        budget = budgets[int(run_id)]
        done = str(run["status"].iloc[0]) == "done"
        verdict = ("met" if first is not None and float(first["timesteps"]) <= budget
                   else "not met" if done else "not yet")
        last = run.iloc[-1]
        out.append({"experiment": experiment, "seed": int(seed), "status": str(run["status"].iloc[0]),
                    "evaluations": len(run),
                    f"{bar}: timesteps": int(first["timesteps"]) if first is not None else "",
                    f"{bar}: training CPU s": _seconds(first["train_cpu_s"]) if first is not None else "",
                    f"{bar}: training wall s": _seconds(first["train_s"]) if first is not None else "",
                    "final success": float(last["success_rate"]), "best": float(run["success_rate"].max()),
                    "timesteps": int(last["timesteps"]), "of": budget,
                    "training CPU s": _seconds(last["train_cpu_s"]), "training wall s": _seconds(last["train_s"]),
                    "verdict": verdict})
    return pd.DataFrame(out)


def _phase_budgets(runs: pd.DataFrame) -> dict[int, int]:
    return {int(r.run_id): int(as_settings(r.settings, CurriculaSettings).timesteps["reach"])
            for r in runs.itertuples(index=False)}


def trust_tables(data: ReportData) -> list[ReportTable]:
    """Per budget with trust runs: :func:`trust_frame`."""
    out = []
    for budget, part in _parts(data, TRUST):
        rows = trust_rows(part)
        if rows.empty:
            continue
        frame = trust_frame(rows, _phase_budgets(part.runs))
        met = int((frame["verdict"] == "met").sum())
        out.append(ReportTable(
            title=f"Trust check ({budget}) — Reach success ≥ {TRUST_LEVEL:g} within the phase's timesteps: "
                  f"{met} of {len(frame)} runs",
            frame=frame, provenance=_provenance(part, TRUST),
            note="Success at any step of the episode, per evaluation (deterministic episodes on the evaluation envs); "
                 "timesteps phase-local; training CPU: the run's process, collection and updates, evaluations "
                 "excluded. Verdict: met (an evaluation reached the bar within the phase's timesteps), not met (the "
                 "run is done and none did), not yet (still training). Wall seconds are under whatever load the "
                 "machine had (compare them only between runs that shared one); blank: not logged. The paper trains "
                 "Reach for 5·10⁵ timesteps on 96 envs and gives no Reach success rate in numbers; its developed / "
                 "all training-time ratio is ≈ 1/5."))
    return out


def trust_figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """``curricula_trust_<budget>.<fmt>``: each trust run's Reach success against phase
    timesteps and, where the runs logged it, training CPU seconds; the 0.9 bar dashed."""
    from tactile_rl.families.curricula.figures import engineering_ticks

    written = []
    for budget, part in _parts(data, TRUST):
        rows = trust_rows(part)
        if rows.empty:
            continue
        # a seconds panel only where the runs logged CPU time: wall-clock compares nothing across loads
        xs = [("timesteps", "Reach timesteps")]
        if rows["train_cpu_s"].notna().any():
            xs.append(("train_cpu_s", "training CPU seconds (collection and updates)"))
        fig, axes = pyplot().subplots(1, len(xs), figsize=(max(8.0, 5.5 * len(xs)), 4.4), sharey=True,
                                      squeeze=False)
        axes = axes[0]
        styles = dict(zip(TRUST, ("o-", "s--"), strict=True))  # one colour per run, one line style per experiment
        for i, ((experiment, seed), run) in enumerate(rows.groupby(["experiment", "seed"], sort=True)):
            for ax, (x, _) in zip(axes, xs, strict=True):
                ax.plot(run[x], run["success_rate"], styles[str(experiment)], ms=3,
                        color=LINE_COLORS[i % len(LINE_COLORS)], label=f"{experiment} seed {seed}")
        for ax, (_, label) in zip(axes, xs, strict=True):
            ax.axhline(TRUST_LEVEL, color="0.4", ls="--", lw=0.8)
            ax.set_xlabel(label)
            ax.grid(alpha=0.3)
            engineering_ticks(ax, y=False)
        axes[0].set_ylim(-0.02, 1.02)
        axes[0].set_ylabel("Reach success rate (any step)")
        axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
        title = (f"Trust check (budget {budget}): PPO on Phase 1A (Reach), success per evaluation; grey dashed: "
                 f"the bar {TRUST_LEVEL:g}" + ("" if len(xs) > 1 else "; no seconds panel: the runs logged no CPU time"))
        fig.suptitle(textwrap.fill(title, 95), fontsize=9)
        written.append(save_figure(fig, Path(out_dir) / f"curricula_trust_{budget}.{fmt}", _provenance(part, TRUST)))
    return written


ANALYSES: dict[str, Analysis] = {
    "reach96": Analysis(
        description="the diagnosis of Reach at 96 envs (groups phase1 and reach96): PPO updates and evaluations "
                    "per experiment and phase, and log σ, epochs run, explained variance and success per run",
        tables=reach96_tables, figures=reach96_figures, report_keys=REACH96_KEYS),
    "trust": Analysis(
        description="the trust check (trust-developed, trust-all): Reach success ≥ 0.9 within the phase's "
                    "timesteps, per run, against timesteps and training CPU",
        tables=trust_tables, figures=trust_figures, report_keys=TRUST_KEYS),
}
"""The curricula family's named analyses (``FAMILY.analyses``; ``trl report … --only NAME``)."""
