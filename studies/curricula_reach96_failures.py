"""Which Reach targets a policy misses (issue 16): a run's end-of-phase policy evaluated in a
fresh env, each episode's target beside its outcome, binned by azimuth and height.

The curricula analysis ``reach96`` (``trl report tables --only reach96``) reads what the runs
stored; this asks a question the metrics cannot answer, so it loads the run's checkpoint (its
``model`` artifact ``phase_<phase>.ckpt``) and plays ``--episodes`` deterministic episodes::

    python studies/curricula_reach96_failures.py --db sqlite:///phase1.db --run 3 --phase reach \
        --episodes 300 --out docs/results/curricula-reach96-failures-run3.csv

Printed: the success over all episodes, and a markdown table per azimuth bin (45°, centred on
0, ±π at the q1 joint's stop) and height tercile. The answer: docs/results/curricula-training.md,
"Reach at the paper's 96 envs", *Failures by target*.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_rl.store import Store, display_url

PHASES = ("reach", "reach_hold")


def _fmt(value: float, digits: int = 3) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}g}"


def markdown(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in frame.iterrows():
        lines.append("| " + " | ".join(_fmt(v) if isinstance(v, float) else str(v) for v in r) + " |")
    return "\n".join(lines)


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--db", required=True, help="the store the run is in (a SQLAlchemy URL)")
    parser.add_argument("--run", type=int, required=True, help="the run whose checkpoint to play")
    parser.add_argument("--phase", choices=PHASES, default="reach")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--envs", type=int, default=30)
    parser.add_argument("--seed", type=int, default=12345, help="the evaluation envs' seed (the targets)")
    parser.add_argument("--out", type=Path, default=None, help="also write every episode to this CSV")
    args = parser.parse_args(argv)
    frame = failures(args.db, args.run, args.phase, args.episodes, args.envs, args.seed)
    if args.out:
        frame.to_csv(args.out, index=False)
    print(f"run {args.run}, {args.phase}, {len(frame)} episodes: success {frame['success'].mean():.3f}, "
          f"at the last step {frame['success_final_step'].mean():.3f}")
    print(markdown(bin_failures(frame)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
