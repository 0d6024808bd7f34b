"""The curricula paper's statements about its results, quoted from ``shared/papers/sensor-curricula.txt``.

The paper's Results give Figures 1–6 as images (absent from the text) and no numbers
for success rates; what the text states is listed here, each with where it comes from.
The report prints these beside our measurements; nothing here is read off a picture.
"""

from __future__ import annotations

CURRICULA = ("all", "random", "developed")
"""The three sensor curricula (Methods → Sensor Curricula)."""
SCRATCH = "scratch"
"""Pick-and-place from scratch for as many timesteps as all phases (Figure 6)."""

PHASE_TITLES: dict[str, str] = {
    "reach": "Phase 1A (Reach)",
    "reach_hold": "Phase 1B (Reach-Hold)",
    "grasp": "Phase 2 (Grasp)",
    "pick_place": "Phase 3 (Pick-and-Place)",
}

WALL_CLOCK_RATIO_DEVELOPED_ALL: dict[str, tuple[str, float | None]] = {
    "reach": ("≈ 1/5", 1 / 5),
    "reach_hold": ("≈ 1/4", 1 / 4),
    "grasp": ("< 1/4", 1 / 4),
    "pick_place": ("not stated", None),
}
"""Developed's training wall-clock over all's, per phase. Results, Figure 1: "developed
trains in approximately one-fifth (phase 1A) and one-fourth (phase 1B) the time that all
takes"; Figure 2: "it trained in less than one-fourth the time that all took"."""

FINAL_SUCCESS_STATEMENTS: dict[str, str] = {
    "reach": "all three curricula have similar final success rates (Fig. 1)",
    "reach_hold": "all three curricula have similar final success rates (Fig. 1)",
    "grasp": "close final successes; developed slightly below random and all (Fig. 2)",
    "pick_place": "all and developed similar; random far below both (Fig. 3)",
}
"""Results on each phase's final success, in the paper's words."""

FIGURES: dict[int, str] = {
    1: "Phase 1A and 1B: success over time; developed trains in ≈ 1/5 (1A) and ≈ 1/4 (1B) of all's time",
    2: "Phase 2: close final successes, developed slightly below; < 1/4 of all's time",
    3: "Phase 3: all and developed similar final success, random far below; developed's initial reward above all's",
    4: "Phase 3 offset by each curriculum's cumulative prior training time: developed reaches its successes much sooner",
    5: "Reward with total training time matched (developed extended): developed reaches the same reward as all (symlog y)",
    6: "Scratch vs the chain: from scratch no successes and negligible reward gain, even with as many timesteps as all phases",
}
"""What the text says each figure shows (Results, Figures 1–6)."""

ALL_TRAINING_TIME = "roughly one day"
"""Results: "the all-sensors condition in this work trains in roughly one day" (96 envs,
2 × AMD EPYC 7601)."""
