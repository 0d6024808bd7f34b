"""The curricula paper's statements about its results, quoted from ``shared/papers/sensor-curricula.txt``.

The paper's Results give Figures 1–6 as images (absent from the text) and no numbers
for success rates; what the text states is listed here, each with where it comes from.
The report prints these beside our measurements; nothing here is read off a picture.
"""

from __future__ import annotations

# The three sensor curricula (Methods → Sensor Curricula), as the settings declare them.
from tactile_rl.families.curricula.settings import CURRICULA as CURRICULA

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

SCRATCH_STATEMENT = "pick-and-place from scratch: no successes and negligible reward gain (Fig. 6)"
"""Results, Figure 6: "a pick-and-place model initialized from scratch with no prior
training achieves no successes and negligible reward gain, even if trained for as many total
timesteps as all phases combined"."""

FIGURES: dict[int, str] = {
    1: "all three curricula have similar final success rates, but developed trains in ≈ 1/5 (1A) "
       "and ≈ 1/4 (1B) of the time all takes",
    2: "close final successes, developed slightly below random and all; developed trained in "
       "< 1/4 of all's time",
    3: "all and developed reach a similar final success, random far below both; developed's "
       "initial reward above all's",
    4: "with each curriculum's Phase 3 offset by its prior training time, developed reaches its "
       "successes much sooner",
    5: "with total training time matched (developed extended), developed reaches the same reward "
       "as all (symlog y)",
    6: "from scratch: no successes and negligible reward gain, even with as many timesteps as all "
       "phases together",
}
"""What the Results' text claims for each of its Figures 1–6 (the figures themselves are
images absent from the text). Our figures print these on a line of their own, marked
``paper:``; their titles say what our plot shows."""

ALL_TRAINING_TIME = "roughly one day"
"""Results: "the all-sensors condition in this work trains in roughly one day" (96 envs,
2 × AMD EPYC 7601)."""

FINAL_SUCCESS_WORD: dict[str, tuple[str, tuple[str, ...]]] = {
    "reach": ("similar", CURRICULA),
    "reach_hold": ("similar", CURRICULA),
    "grasp": ("close", CURRICULA),
    "pick_place": ("similar", ("all", "developed")),
}
"""Per phase, the paper's word for the final successes (:data:`FINAL_SUCCESS_STATEMENTS`) and
the curricula it says it of. Results: Figure 1 "all three curricula have similar final success
rates"; Figure 2 "all three runs had close final successes"; Figure 3 "all and developed
achieve a similar final success rate, with random falling far below both"."""

BELOW: dict[str, tuple[str, str]] = {
    "grasp": ("developed", "slightly below random and all"),
    "pick_place": ("random", "far below all and developed"),
}
"""Per phase, the curriculum the paper places below the others, and how (Results, Figures 2
and 3)."""
