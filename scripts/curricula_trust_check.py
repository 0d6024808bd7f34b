"""Trust check of the curricula study's PPO: the developed Phase-1A mask learns Reach (issue #7).

PPO with the paper's Reach (1A) settings (Table 4: lr 3e-4 constant, no entropy bonus,
vf coef 1.0, 5 epochs, target KL 0.05; n_steps 512, batch 256, γ 0.99, λ 0.95, clip 0.2,
grad-norm 0.5; the paper's network) on the developed curriculum's Phase-1A sensors
(proprioception, EE position, target position, distance; no camera, so the frozen CNN's
constant output on a blank image stands in for the image branch), for the paper's 5·10⁵
timesteps. The scale is this machine's: 8 envs in one process instead of 96 (``--n-envs 96``
runs the paper's: the same timesteps in 11 rollouts of 96 × 512 instead of 123 of 8 × 512 (rounded up to whole rollouts)), and
``--evals`` evaluations of ``--episodes`` deterministic episodes on 10 eval envs.

    python scripts/curricula_trust_check.py                       # seeds 0 1 2
    python scripts/curricula_trust_check.py --seeds 0 --out docs/results/curricula-trust.csv
    python scripts/curricula_trust_check.py --plot 'trust*.csv' docs/img/curricula_trust_check.png
    python scripts/curricula_trust_check.py --plot 'all-vs-dev*.csv' fig.png --wall-clock   # runs side by side

The figure's seconds panel is training CPU time, from rows that carry it (``train_cpu_s``;
rows written before it was logged do not): wall-clock is drawn only with ``--wall-clock``,
which states that the runs shared one machine load.

Stops a seed at its first evaluation with success ≥ 0.9 (``--full`` trains all 5·10⁵).
``--curriculum all`` (or ``random``) trains the same Phase 1A with that curriculum's sensors
instead (``all``: camera on, CNN frozen), for the developed / all wall-clock comparison:

    OMP_NUM_THREADS=1 python scripts/curricula_trust_check.py --curriculum all --seeds 0 --full --out all.csv

Prints one row per evaluation and a verdict; exits 1 when a seed's last success is < 0.9.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from tactile_rl.families.base import MemoryRecorder
from tactile_rl.families.curricula.ppo import train_chain
from tactile_rl.families.curricula.settings import CurriculaSettings, Curriculum

THRESHOLD = 0.9
TIMESTEPS = 500_000


def settings(evals: int, episodes: int, curriculum: Curriculum = "developed",
             n_envs: int = 8) -> CurriculaSettings:
    return CurriculaSettings(
        curriculum=curriculum, phases=("reach",), n_envs=n_envs, vec_env="dummy", n_eval_envs=10,
        eval_episodes=episodes, evals_per_phase=evals,
        timesteps={"reach": TIMESTEPS, "reach_hold": 1, "grasp": 1, "pick_place": 1},
    )


def run(seed: int, evals: int, episodes: int, stop_early: bool = True,
        curriculum: Curriculum = "developed", n_envs: int = 8) -> pd.DataFrame:
    """Train one seed; one row per evaluation: ``timesteps, success_rate, mean_reward, train_s``.
    ``stop_early``: stop at the first evaluation with success ≥ 0.9 (the check asks for
    ≥ 90 % *within* 5·10⁵ timesteps)."""
    recorder = MemoryRecorder()

    def reached(values: Mapping[str, float]) -> bool:
        return stop_early and values["reach/success_rate"] >= THRESHOLD

    with tempfile.TemporaryDirectory() as run_dir:
        train_chain(settings(evals, episodes, curriculum, n_envs), seed, recorder, Path(run_dir),
                    stop_when=reached)
    frame = recorder.frame()
    columns = ["timesteps", "success_rate", "success_final_step", "mean_reward", "train_s", "train_cpu_s", "fps"]
    frame = frame[frame["key"].isin([f"reach/{c}" for c in columns])]
    wide = frame.pivot(index="step", columns="key", values="value").reset_index(drop=True)
    wide.columns = [c.split("/", 1)[1] for c in wide.columns]
    wide.insert(0, "seed", seed)
    wide.insert(0, "n_envs", n_envs)
    wide.insert(0, "curriculum", curriculum)
    return wide[["curriculum", "n_envs", "seed", *columns]]


def plot(frames: pd.DataFrame, path: Path, sources: list[str] | None = None,
         wall_clock: bool = False) -> Path:
    """Success rate against timesteps and, where every row has it, against training CPU
    time; one line per curriculum, env count and seed, the 0.9 bar dashed. Wall-clock is
    drawn only with ``wall_clock`` (the caller states the runs shared one machine load: the
    rows do not say); without CPU time and without it, the caption says why there is no
    seconds panel. ``sources``: the names of the CSV files the rows came from, for the
    provenance line."""
    from tactile_rl.families.curricula.figures import engineering_ticks, figure_texts, write_figure
    from tactile_rl.report.figures import pyplot

    frames = frames.copy()
    # rows of CSVs written before --curriculum / --n-envs existed: developed, 8 envs
    frames["curriculum"] = frames.get("curriculum", pd.Series(index=frames.index, dtype=object)).fillna("developed")
    frames["n_envs"] = frames.get("n_envs", pd.Series(index=frames.index, dtype=float)).fillna(8).astype(int)
    cpu = "train_cpu_s" in frames and bool(frames["train_cpu_s"].notna().all())
    xs = [("timesteps", "timesteps")]
    if cpu:
        xs.append(("train_cpu_s", "training CPU time (s)"))
    if wall_clock:
        xs.append(("train_s", "training wall-clock (s), one machine load (as run)"))
    fig, axes = pyplot().subplots(1, len(xs), figsize=(4.2 * len(xs) + 2.2, 4.3), sharey=True, squeeze=False)
    never = []
    for (curriculum, n_envs, seed), frame in frames.groupby(["curriculum", "n_envs", "seed"]):
        label = f"{curriculum}, {n_envs} envs, seed {seed}"
        for ax, (x, _) in zip(axes[0], xs, strict=True):
            ax.plot(frame[x], frame["success_rate"], marker="o", ms=3, label=label)
        best = float(frame["success_rate"].max())
        if best < THRESHOLD:
            never.append(f"{label} (best {best:.2f})")
    for ax, (_, xlabel) in zip(axes[0], xs, strict=True):
        ax.axhline(THRESHOLD, color="0.4", ls="--", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        engineering_ticks(ax, y=False)
    axes[0][0].set_xlim(0, 1.03 * max(TIMESTEPS, float(frames["timesteps"].max())))
    axes[0][0].set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("Reach success rate (any step)")
    axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    curricula = ", ".join(sorted(frames["curriculum"].unique()))
    over = "timesteps" + (" and training CPU time" if cpu else "") + (" and wall-clock" if wall_clock else "")
    caption = []
    if never:
        caption.append(f"never reached the {THRESHOLD:g} bar within the run: " + "; ".join(never) + ".")
    if not cpu and not wall_clock:
        caption.append("no seconds panel: these rows carry wall-clock only, measured under different "
                       "machine loads, so their seconds compare nothing.")
    figure_texts(fig, f"Phase 1A (Reach): PPO success rate against {over}, {curricula} sensors; one line "
                      f"per curriculum, env count and seed; dashed: the trust check's bar {THRESHOLD:g}",
                 "Table 4 trains Reach for 5·10⁵ timesteps on 96 envs; the Results give no Reach "
                 "success rate in numbers", caption)
    seeds = ", ".join(str(s) for s in sorted(frames["seed"].unique()))
    envs = ", ".join(str(n) for n in sorted(frames["n_envs"].unique()))
    origin = " · from " + ", ".join(sources) if sources else ""
    return write_figure(fig, path, f"scripts/curricula_trust_check.py · {curricula} · seeds {seeds} · "
                                   f"{envs} envs, {TIMESTEPS:,} timesteps budget{origin}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--curriculum", choices=["developed", "all", "random"], default="developed",
                        help="whose Phase-1A sensors to train with (the trust check is developed)")
    parser.add_argument("--evals", type=int, default=10, help="evaluations over the 5e5 timesteps")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per evaluation")
    parser.add_argument("--n-envs", type=int, default=8,
                        help="training envs, in one process (the paper: 96; a rollout is n_envs × 512)")
    parser.add_argument("--out", type=Path, default=None, help="also write every row to this CSV")
    parser.add_argument("--full", action="store_true",
                        help="train all 5e5 timesteps instead of stopping at the first evaluation ≥ 0.9")
    parser.add_argument("--plot", type=Path, nargs=2, metavar=("CSVS", "FIGURE"), default=None,
                        help="only draw FIGURE from earlier --out CSVs (a glob, e.g. 'trust*.csv')")
    parser.add_argument("--wall-clock", action="store_true",
                        help="with --plot: also draw wall-clock seconds (only for runs that shared one machine load)")
    args = parser.parse_args(argv)
    if args.plot is not None:
        pattern, figure = args.plot
        files = sorted(Path(pattern).parent.glob(Path(pattern).name))
        if not files:
            print(f"error: no CSV matches {pattern}", file=sys.stderr)
            return 2
        print(plot(pd.concat([pd.read_csv(f) for f in files]), figure, [f.name for f in files],
                   wall_clock=args.wall_clock))
        return 0
    frames, ok = [], True
    for seed in args.seeds:
        t0 = time.perf_counter()
        frame = run(seed, args.evals, args.episodes, stop_early=not args.full,
                    curriculum=args.curriculum, n_envs=args.n_envs)
        frames.append(frame)
        print(frame.to_string(index=False), flush=True)
        final = float(frame["success_rate"].iloc[-1])
        verdict = "ok" if final >= THRESHOLD else "FAIL"
        print(f"seed {seed}: success {final:.2f} at {int(frame['timesteps'].iloc[-1])} timesteps "
              f"(training {frame['train_s'].iloc[-1]:.0f} s, {time.perf_counter() - t0:.0f} s with "
              f"evaluations) -> {verdict}", flush=True)
        ok &= final >= THRESHOLD
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            pd.concat(frames).to_csv(args.out, index=False)
    print("trust check passed" if ok else "trust check FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
