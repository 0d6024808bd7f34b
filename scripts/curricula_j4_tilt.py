"""The J4 tilt-penalty question of Pick-and-Place (issue #7): how much does Table 3's
J4 term cost a normal carry, and does it change which behaviour pays best?

Table 3 charges −15·max(0, q_4 − 0.785) per step while the cube is grasped and lifted
above L_min = 2 cm. With our URDF the gripper points straight down at q_4 ≈ 1.9 rad (the
paper's own warm-start pose), so a top-down carry pays about −17 per step.

For each seed the scripted controller (``scripted.py``) plays three behaviours on the same
episode, and we sum every reward term of ``info["reward_terms"]``:

- ``place``: the full pick-and-place (ends on success);
- ``sit``: grasp, then keep the closing action on the table for the rest of the episode;
- ``hover``: grasp and lift to the controller's hold height, then keep that action.

Printed per behaviour (means over seeds): return, the J4 term's sum, the return without
it, steps where J4 was active and their mean q_4 and per-step penalty, success. A
behaviour that PPO could settle in instead of placing is one whose return beats
``place``'s. Run: ``python scripts/curricula_j4_tilt.py --seeds 10``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd

from tactile_rl.families.curricula.env import CurriculaEnv
from tactile_rl.families.curricula.scripted import ScriptedController, controller_for, read_state

FREEZE_AT: dict[str, str | None] = {"place": None, "sit": "lift", "hover": "transport"}
"""Behaviour → the controller stage at which its last action is held for the rest of the episode."""


def play(env: CurriculaEnv, controller: ScriptedController, seed: int, freeze_at: str | None) -> dict[str, float]:
    """One episode; returns the term sums, return, steps, J4 statistics and success."""
    env.reset(seed=seed)
    controller.reset()
    sums: dict[str, float] = {}
    ret, steps, j4_steps, q4_active = 0.0, 0, 0, []
    frozen: np.ndarray | None = None
    info: dict[str, object] = {}
    while True:
        if frozen is None:
            action = controller.act(read_state(env)).astype(np.float32)
            if freeze_at is not None and controller.stage == freeze_at:
                frozen = action
        else:
            action = frozen
        _, reward, terminated, truncated, info = env.step(action)
        ret += float(reward)
        steps += 1
        terms = info["reward_terms"]
        assert isinstance(terms, dict)
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v)
        if terms.get("j4_tilt", 0.0) != 0.0:
            j4_steps += 1
            q4_active.append(float(env.arm.joint_states()[0][3]))
        if terminated or truncated:
            break
    j4 = sums.get("j4_tilt", 0.0)
    return {"return": ret, "j4_sum": j4, "return_without_j4": ret - j4, "steps": steps,
            "j4_steps": j4_steps, "q4_when_active": float(np.mean(q4_active)) if q4_active else float("nan"),
            "j4_per_active_step": j4 / j4_steps if j4_steps else float("nan"),
            "success": float(bool(info.get("is_success", False))),
            **{f"term/{k}": v for k, v in sums.items()}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--terms", action="store_true", help="also print every term's mean sum")
    args = parser.parse_args(argv)
    env = CurriculaEnv("pick_place", sensors="all")
    controller = controller_for(env)
    rows = []
    for seed in range(args.seeds):
        for name, freeze in FREEZE_AT.items():
            rows.append({"behaviour": name, "seed": seed, **play(env, controller, seed, freeze)})
    env.close()
    frame = pd.DataFrame(rows)
    main_cols = ["return", "j4_sum", "return_without_j4", "steps", "j4_steps", "q4_when_active",
                 "j4_per_active_step", "success"]
    summary = frame.groupby("behaviour", sort=False)[main_cols].mean()
    pd.set_option("display.width", 200)
    print(summary.round(2).to_string())
    if args.terms:
        terms = [c for c in frame.columns if c.startswith("term/")]
        print(frame.groupby("behaviour", sort=False)[terms].mean().round(1).T.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
