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
``place``'s. First it prints Table 3's per-step reward at a few representative states with
and without the wrist's tilt (``--analytic`` stops there).
Run: ``python studies/curricula_j4_tilt.py --seeds 10``.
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


STATES: tuple[tuple[str, float, float, bool], ...] = (
    # (state, lift ℓ m, D m, base aligned with the destination)
    ("grasped, on the source table", 0.0, 0.283, False),
    ("lifted 8 cm over the source, base facing it", 0.08, 0.283, False),
    ("carried at 8 cm, half-way (D = 0.15), aligned", 0.08, 0.15, True),
    ("carried at 8 cm, near (D = 0.06), aligned", 0.08, 0.06, True),
    ("held 1.5 cm over the destination (D = 0.03)", 0.015, 0.03, True),
)
"""Representative Pick-and-Place states: source table at azimuth 0, destination at 90°
(β = 90°, so D = 0.283 m at the source), cube held in a closed grip (θ_g = 0.35 rad,
both pads touching), no motion, D falling by 1 cm (0.5 cm near the goal) per step
while carried, the lift bonus already paid."""


def analytic() -> pd.DataFrame:
    """Table 3's reward (``rewards.pick_place_reward``) at :data:`STATES`, with the wrist at
    q_4 = 1.9 rad (gripper straight down, our carry) and at q_4 = q_4* = 0.785 (no penalty)."""
    import math

    from tactile_rl.families.curricula.rewards import RewardInputs, pick_place_reward

    dest = (0.2 * math.cos(math.pi / 2), 0.2 * math.sin(math.pi / 2))
    q1_star = math.pi / 2 - math.atan2(*dest)
    zero = np.zeros(5)
    rows = []
    for name, lift, d, aligned in STATES:
        prev = d + (0.01 if 0.1 < d < 0.2 else 0.005) if aligned else d
        row: dict[str, object] = {"state": name}
        for q4 in (1.9, 0.785):
            out = pick_place_reward(RewardInputs(
                action=zero, prev_action=zero, gripper_angle_rad=0.35, grasp_to_cube_m=0.005,
                contacts_left=2, contacts_right=2, cube_lift_m=lift, cube_speed_m_s=0.0,
                cube_to_dest_m=d, prev_cube_to_dest_m=prev, dest_x_m=dest[0], dest_y_m=dest[1],
                q1_rad=q1_star if aligned else 0.0, q4_rad=q4, lift_bonus_earned=True))
            row[f"reward q4={q4}"] = round(out.reward, 1)
            if q4 == 1.9:
                row["j4_tilt"] = round(out.terms["j4_tilt"], 1)
                row["hold_distance"] = round(out.terms["hold_distance"], 1)
                row["lift"] = round(out.terms["lift"], 1)
                row["j1_alignment"] = round(out.terms["j1_alignment"], 1)
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--terms", action="store_true", help="also print every term's mean sum")
    parser.add_argument("--analytic", action="store_true",
                        help="only the per-step reward at representative states (no simulation)")
    args = parser.parse_args(argv)
    pd.set_option("display.width", 200)
    print(analytic().to_string(index=False))
    if args.analytic:
        return 0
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
    print(summary.round(2).to_string())
    if args.terms:
        terms = [c for c in frame.columns if c.startswith("term/")]
        print(frame.groupby("behaviour", sort=False)[terms].mean().round(1).T.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
