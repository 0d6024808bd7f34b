"""The diagnosis of Reach at the paper's 96 envs (issue 16), read from a store.

The runs are registry experiments (``experiments.toml``: group ``phase1`` and group
``reach96``), queued and run by the runner, e.g.::

    trl --db sqlite:///phase1.db queue phase1 reach96 --budget paper --seeds 3
    OMP_NUM_THREADS=1 trl --db sqlite:///phase1.db worker --workers 2

This script only reads what they stored:

- ``updates``: per update (every PPO update a run logged: epochs actually run, approx_kl,
  clip fraction, explained variance, gradient norm before clipping, log σ, value and
  policy loss) as a CSV, and a markdown table per experiment and phase, medians over seeds;
- ``evals``: per experiment and phase, success at any step and at the episode's last step,
  the first timesteps at which success reached 0.8 and 0.9 (median over seeds);
- ``failures``: a run's end-of-phase policy (its ``model`` artifact ``phase_<phase>.ckpt``)
  evaluated deterministically for ``--episodes`` episodes in a fresh env, each episode's
  target azimuth and height recorded beside its outcome, binned;
- ``figure``: log σ, epochs run, explained variance and success against timesteps, one
  line per run, for the experiments named.

Usage::

    python scripts/curricula_reach96.py updates --db sqlite:///phase1.db --out docs/results/curricula-reach96-updates.csv
    python scripts/curricula_reach96.py evals --db sqlite:///phase1.db
    python scripts/curricula_reach96.py failures --db sqlite:///phase1.db --run 1 --phase reach_hold --episodes 300 --out F.csv
    python scripts/curricula_reach96.py figure --db sqlite:///phase1.db --phase reach_hold \
        --experiments phase1-developed phase1-developed-velocity --out docs/img/curricula_reach_hold_sigma.png
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_rl.store import Store, display_url

UPDATE_KEYS = ("epochs_run", "approx_kl", "clip_fraction", "explained_variance", "grad_norm",
               "grad_norm_max", "log_std", "value_loss", "policy_loss", "entropy_loss")
"""What :meth:`CurriculaPPO.train` logs per update under ``<phase>/<key>``."""
EVAL_KEYS = ("success_rate", "success_final_step", "mean_reward", "timesteps", "train_cpu_s")
PHASES = ("reach", "reach_hold")


def _frames(db: str, experiments: Sequence[str] | None,
            run_ids: Sequence[int] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    store = Store.open(db, create=False)
    try:
        runs = store.runs_frame(family="curricula")
        if experiments:
            runs = runs[runs["experiment"].isin(list(experiments))]
        if run_ids:
            runs = runs[runs["run_id"].isin(list(run_ids))]
        keys = [f"{p}/*" for p in PHASES]
        metrics = store.metrics_frame(list(runs["run_id"]), keys) if len(runs) else pd.DataFrame(
            columns=["run_id", "step", "key", "value", "wall_s"])
    finally:
        store.close()
    return runs, metrics


def _wide(runs: pd.DataFrame, metrics: pd.DataFrame, phase: str, keys: Sequence[str]) -> pd.DataFrame:
    """One row per (run, step) of ``phase`` with ``keys`` as columns (nan where not logged)."""
    names = {f"{phase}/{k}": k for k in keys}
    sel = metrics[metrics["key"].isin(list(names))]
    if sel.empty:
        return pd.DataFrame(columns=["run_id", "experiment", "seed", "status", "step", *keys])
    wide = sel.pivot_table(index=["run_id", "step"], columns="key", values="value", aggfunc="last",
                           observed=True).rename(columns=names).reset_index()
    for k in keys:
        if k not in wide:
            wide[k] = np.nan
    meta = runs[["run_id", "experiment", "seed", "status"]]
    return meta.merge(wide, on="run_id")


def per_update(runs: pd.DataFrame, metrics: pd.DataFrame) -> pd.DataFrame:
    """Every update of every run: ``experiment, seed, run_id, phase, update, step`` and
    :data:`UPDATE_KEYS` (``step``: the chain's timesteps after the update)."""
    parts = []
    for phase in PHASES:
        wide = _wide(runs, metrics, phase, UPDATE_KEYS)
        wide = wide[wide["epochs_run"].notna()].sort_values(["run_id", "step"])
        if wide.empty:
            continue
        wide.insert(3, "phase", phase)
        wide.insert(4, "update", wide.groupby("run_id").cumcount() + 1)
        parts.append(wide)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def _fmt(value: float, digits: int = 3) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}g}"


def update_summary(updates: pd.DataFrame, n_epochs: dict[str, int]) -> pd.DataFrame:
    """Per experiment and phase, medians over seeds of each run's: number of updates, mean
    epochs run, share of updates stopped early by the KL rule, first update stopped early,
    median approx_kl and clip fraction, explained variance and log σ at the first and last
    update, mean gradient norm before clipping, and the ratio of the (vf-weighted) value
    loss to the policy loss's magnitude."""
    rows = []
    for (exp, phase), sel in updates.groupby(["experiment", "phase"], sort=False):
        per_run = []
        for _, run in sel.groupby("run_id"):
            full = n_epochs[phase]
            stopped = run["epochs_run"] < full - 1e-9
            first = int(run.loc[stopped, "update"].iloc[0]) if stopped.any() else math.nan
            per_run.append({
                "updates": len(run), "epochs_run": run["epochs_run"].mean(),
                "stopped_early": stopped.mean(), "first_stop": first,
                "approx_kl": run["approx_kl"].median(), "clip_fraction": run["clip_fraction"].median(),
                "ev_first": run["explained_variance"].iloc[0], "ev_last": run["explained_variance"].iloc[-1],
                "log_std_first": run["log_std"].iloc[0], "log_std_last": run["log_std"].iloc[-1],
                "grad_norm": run["grad_norm"].mean(),
                "value_over_policy": (run["value_loss"].abs() / run["policy_loss"].abs()).median(),
            })
        frame = pd.DataFrame(per_run)
        rows.append({"experiment": exp, "phase": phase, "seeds": len(frame),
                     **{c: float(frame[c].median()) for c in frame.columns}})
    return pd.DataFrame(rows)


def eval_summary(runs: pd.DataFrame, metrics: pd.DataFrame) -> pd.DataFrame:
    """Per experiment and phase, medians over seeds: final success (any step, last step),
    best success, first timesteps (phase-local) with success ≥ 0.8 and ≥ 0.9 (nan: half or
    more of the seeds never got there), training CPU seconds of the phase."""
    rows = []
    for phase in PHASES:
        wide = _wide(runs, metrics, phase, EVAL_KEYS)
        wide = wide[wide["success_rate"].notna()].sort_values(["run_id", "step"])
        for exp, sel in wide.groupby("experiment", sort=False):
            per_run = []
            for _, run in sel.groupby("run_id"):
                def first(level: float, run: pd.DataFrame = run) -> float:
                    hit = run[run["success_rate"] >= level]
                    return float(hit["timesteps"].iloc[0]) if len(hit) else math.inf
                per_run.append({
                    "evals": len(run), "final": run["success_rate"].iloc[-1],
                    "final_last_step": run["success_final_step"].iloc[-1],
                    "best": run["success_rate"].max(), "to_0.8": first(0.8), "to_0.9": first(0.9),
                    "timesteps": run["timesteps"].iloc[-1], "train_cpu_s": run["train_cpu_s"].iloc[-1],
                    "finished": run["status"].iloc[0] == "done",
                })
            frame = pd.DataFrame(per_run)
            row = {"experiment": exp, "phase": phase, "seeds": len(frame),
                   "unfinished": int((~frame["finished"]).sum())}
            for c in ("final", "final_last_step", "best", "to_0.8", "to_0.9", "timesteps", "train_cpu_s"):
                m = float(np.median(frame[c]))
                row[c] = m if math.isfinite(m) else math.nan
            row["finals"] = " ".join(f"{v:.2f}" for v in frame["final"])
            rows.append(row)
    return pd.DataFrame(rows)


def markdown(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in frame.iterrows():
        lines.append("| " + " | ".join(_fmt(v) if isinstance(v, float) else str(v) for v in r) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------ failures by target
def failures(db: str, run_id: int, phase: str, episodes: int, n_envs: int, seed: int) -> pd.DataFrame:
    """``episodes`` deterministic episodes of ``phase`` with run ``run_id``'s end-of-phase
    policy: per episode the target's azimuth (rad, atan2 of its x, y about the arm's base),
    height (m), any-step success, last-step success and the closest distance reached."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from tactile_rl.families.curricula.env import CurriculaEnv
    from tactile_rl.families.curricula.ppo import build_model, make_env, read_checkpoint
    from tactile_rl.specs import settings_from_json

    store = Store.open(db, create=False)
    try:
        info = store.get_run(run_id)
        if info is None:
            raise SystemExit(f"error: no run {run_id} in {display_url(db)}; see `trl status`")
        arts = store.artifacts_frame([run_id])
    finally:
        store.close()
    name = f"phase_{phase}.ckpt"
    paths = [p for k, p in zip(arts["kind"], arts["path"], strict=True) if k == "model" and p.endswith(name)]
    if not paths:
        raise SystemExit(f"error: run {run_id} has no {name} (phases it finished: "
                         f"{', '.join(sorted(set(arts[arts['kind'] == 'model']['path'].map(lambda p: Path(p).stem))))})")
    settings = settings_from_json("curricula", info.settings)
    payload = read_checkpoint(Path(paths[-1]), settings, info.seed)
    venv = DummyVecEnv([lambda: make_env(phase, settings.curriculum, settings.dropout_p,
                                         settings.hold_penalty)] * n_envs)
    model = build_model(settings, phase, venv, seed=seed, chain_timesteps_before=0)  # type: ignore[arg-type]
    model.policy.load_state_dict(payload["policy"])
    venv.seed(seed)
    obs = venv.reset()
    envs = [e.unwrapped for e in venv.envs]
    assert all(isinstance(e, CurriculaEnv) for e in envs)
    targets = [np.array(e.target) for e in envs]  # type: ignore[attr-defined]
    closest = np.full(n_envs, np.inf)
    rows: list[dict[str, float]] = []
    while len(rows) < episodes:
        assert isinstance(obs, dict)
        actions, _ = model.predict(obs, deterministic=True)
        obs, _, dones, infos = venv.step(actions)
        for i in range(n_envs):
            d = float(infos[i].get("reward_terms", {}).get("distance", math.nan))
            # The distance term is −d/d_max with d_max = 0.5 m.
            closest[i] = min(closest[i], -0.5 * d if math.isfinite(d) else math.inf)
            if dones[i]:
                t = targets[i]
                rows.append({"azimuth": math.atan2(t[1], t[0]), "height": float(t[2]),
                             "success": float(infos[i].get("is_success", False)),
                             "success_final_step": float(infos[i].get("success_now", False)),
                             "closest_m": float(closest[i])})
                targets[i] = np.array(envs[i].target)  # type: ignore[attr-defined]  # the next episode's
                closest[i] = np.inf
    venv.close()
    return pd.DataFrame(rows[:episodes])


def bin_failures(frame: pd.DataFrame, az_bins: int = 8, h_bins: int = 3) -> pd.DataFrame:
    """Success and count per azimuth bin (of 2π/``az_bins``, centred on 0, ±π at the ends)
    and height tercile."""
    az = np.mod(frame["azimuth"] + math.pi / az_bins, 2 * math.pi) - math.pi / az_bins
    width = 2 * math.pi / az_bins
    frame = frame.assign(az_bin=np.floor((az + math.pi / az_bins) / width).astype(int))
    edges = np.linspace(0.10, 0.25, h_bins + 1)
    frame = frame.assign(h_bin=np.clip(np.digitize(frame["height"], edges) - 1, 0, h_bins - 1))
    rows = []
    for b in range(az_bins):
        sel = frame[frame["az_bin"] == b]
        centre = math.degrees(b * width)
        centre = centre - 360 if centre > 180 else centre
        row: dict[str, object] = {"azimuth (deg)": f"{centre:+.0f}", "episodes": len(sel),
                                  "success": float(sel["success"].mean()) if len(sel) else math.nan,
                                  "last step": float(sel["success_final_step"].mean()) if len(sel) else math.nan}
        for h in range(h_bins):
            sub = sel[sel["h_bin"] == h]
            label = f"h {edges[h]:.2f}–{edges[h + 1]:.2f} m"
            row[label] = f"{sub['success'].mean():.2f} ({len(sub)})" if len(sub) else "—"
        rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------------ figure
def figure(updates: pd.DataFrame, runs: pd.DataFrame, metrics: pd.DataFrame, phase: str,
           experiments: Sequence[str], out: Path, source: str) -> Path:
    from tactile_rl.families.curricula.figures import engineering_ticks
    from tactile_rl.report.figures import pyplot, save_figure

    plt = pyplot()
    evals = _wide(runs, metrics, phase, EVAL_KEYS)
    evals = evals[evals["success_rate"].notna()]
    ups = updates[updates["phase"] == phase]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    colors = dict(zip(experiments, ["tab:green", "tab:red", "tab:blue", "tab:orange", "tab:purple"], strict=False))
    for exp in experiments:
        for seed, run in ups[ups["experiment"] == exp].groupby("seed"):
            x = run["step"] - run["step"].min() + (run["step"].iloc[1] - run["step"].iloc[0] if len(run) > 1 else 0)
            kw = {"color": colors[exp], "alpha": 0.8, "lw": 1.2, "label": exp if seed == run["seed"].min() else None}
            axes[0].plot(x, run["log_std"], **kw)
            axes[1].plot(x, run["epochs_run"], marker=".", **kw)
            axes[2].plot(x, run["explained_variance"], **kw)
        for _seed, run in evals[evals["experiment"] == exp].groupby("seed"):
            axes[3].plot(run["timesteps"], run["success_rate"], color=colors[exp], alpha=0.8, lw=1.2, marker=".")
    for ax, label in zip(axes, ("mean log σ after the update", "epochs run per update",
                                "explained variance (before the update)", "evaluation success (any step)"),
                         strict=True):
        ax.set_xlabel(f"{phase} timesteps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        engineering_ticks(ax, y=False)
    axes[0].legend(fontsize=7)
    names = ", ".join(experiments)
    fig.suptitle(f"Curricula {phase} at 96 envs, per update and per evaluation, one line per seed: {names}",
                 fontsize=9)
    seeds = sorted(set(ups[ups["experiment"].isin(list(experiments))]["seed"]))
    provenance = f"experiments {names} · budget paper · seeds {', '.join(map(str, seeds))} · store {source}"
    return save_figure(fig, out, provenance)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("updates", "evals", "failures", "figure"):
        p = sub.add_parser(name)
        p.add_argument("--db", required=True, help="the store the runs are in (a SQLAlchemy URL)")
        p.add_argument("--experiments", nargs="*", default=None)
        p.add_argument("--out", type=Path, default=None)
        if name != "failures":
            p.add_argument("--runs", nargs="*", type=int, default=None, help="only these run ids")
        if name in ("failures", "figure"):
            p.add_argument("--phase", choices=PHASES, default="reach")
        if name == "failures":
            p.add_argument("--run", type=int, required=True)
            p.add_argument("--episodes", type=int, default=300)
            p.add_argument("--envs", type=int, default=30)
            p.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args(argv)
    if args.command == "failures":
        frame = failures(args.db, args.run, args.phase, args.episodes, args.envs, args.seed)
        if args.out:
            frame.to_csv(args.out, index=False)
        print(f"run {args.run}, {args.phase}, {len(frame)} episodes: success {frame['success'].mean():.3f}, "
              f"at the last step {frame['success_final_step'].mean():.3f}")
        print(markdown(bin_failures(frame)))
        return 0
    runs, metrics = _frames(args.db, args.experiments, args.runs)
    if runs.empty:
        print(f"error: no curricula runs in {display_url(args.db)}", file=sys.stderr)
        return 2
    if args.command == "evals":
        print(markdown(eval_summary(runs, metrics)))
        return 0
    updates = per_update(runs, metrics)
    if args.command == "updates":
        if args.out:
            updates.to_csv(args.out, index=False, float_format="%.6g")
        n_epochs = {"reach": 5, "reach_hold": 5}
        print(markdown(update_summary(updates, n_epochs)))
        return 0
    out = args.out or Path(f"curricula_{args.phase}_diagnosis.png")
    print(figure(updates, runs, metrics, args.phase, args.experiments or sorted(set(updates["experiment"])),
                 out, display_url(args.db)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
