"""Render each curriculum phase's scene for ``docs/curricula.md``: ``docs/img/curricula_<phase>.png``.

Per phase, one seeded episode (seed 3) driven by the scripted controller; four panels:
the scene at reset, the scene mid-task, and the wrist camera's RGB and depth channels at
that moment (the 64 × 64 × 4 observation the policy gets). Rendering: PyBullet
``getCameraImage`` with ``ER_TINY_RENDERER`` in DIRECT mode (CPU).

Run: ``python studies/curricula_scene_figures.py [--out docs/img] [--seed 3]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tactile_rl.families.curricula.env import CurriculaEnv, render_scene  # noqa: E402
from tactile_rl.families.curricula.scripted import controller_for, read_state  # noqa: E402
from tactile_rl.families.curricula.sensors import depth_to_metres  # noqa: E402

MID_TASK_STEP = {"reach": 60, "reach_hold": 60, "grasp": 70, "pick_place": 100}
"""Control step of the 'mid-task' panel: the target reached, the cube lifted, the cube in transport."""
TITLES = {
    "reach": "Reach (1A)", "reach_hold": "Reach-Hold (1B)", "grasp": "Grasp (2)",
    "pick_place": "Pick-and-Place (3)",
}


def _view(env: CurriculaEnv) -> np.ndarray:
    """A third-person view that faces the two tables from the side."""
    src = env.world.base_position("source_table")
    dst = env.world.base_position("dest_table")
    mid = math.atan2(src[1] + dst[1], src[0] + dst[0])
    eye = (0.78 * math.cos(mid - 1.1), 0.78 * math.sin(mid - 1.1), 0.50)
    look = (0.06 * math.cos(mid), 0.06 * math.sin(mid), 0.16)
    return render_scene(env.world.client, width=400, height=300, eye=eye, look_at=look, fov_deg=45.0)


def render_phase(phase: str, seed: int, out_dir: Path) -> Path:
    env = CurriculaEnv(phase, sensors="all")
    try:
        obs, info = env.reset(seed=seed, options={"warm_start": False} if phase == "grasp" else None)
        start = _view(env)
        ctl = controller_for(env)
        ctl.reset()
        for _ in range(MID_TASK_STEP[phase]):
            obs, _, terminated, truncated, info = env.step(ctl.act(read_state(env)).astype(np.float32))
            if terminated or truncated:
                break
        mid = _view(env)
        image = obs["image"]
        fig, axes = plt.subplots(1, 4, figsize=(13, 3.3), gridspec_kw={"width_ratios": [4, 4, 3, 3]})
        axes[0].imshow(start)
        axes[0].set_title(f"{TITLES[phase]}: at reset (seed {seed})", fontsize=9)
        axes[1].imshow(mid)
        axes[1].set_title(f"step {env._steps}, scripted controller", fontsize=9)
        axes[2].imshow(image[..., :3])
        axes[2].set_title("wrist camera RGB (64 × 64)", fontsize=9)
        depth = axes[3].imshow(depth_to_metres(image[..., 3]), cmap="viridis", vmin=0.0, vmax=1.0)
        axes[3].set_title("wrist camera depth (m)", fontsize=9)
        fig.colorbar(depth, ax=axes[3], fraction=0.046, pad=0.04)
        for ax in axes:
            ax.set_xticks([])
            ax.set_yticks([])
        fig.tight_layout()
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / f"curricula_{phase}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        return path
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    for phase in TITLES:
        path = render_phase(phase, args.seed, args.out)
        print(f"{path}  {path.stat().st_size / 1024:.0f} KB")


if __name__ == "__main__":
    main()
