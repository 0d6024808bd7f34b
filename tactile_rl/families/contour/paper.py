"""The contour paper's reference values, quoted from ``shared/papers/contour-following-cmab.txt``.

Each value names the place it comes from. Where the paper contradicts itself or gives
only part of a value, the note says so; nothing here is read off a picture unless the
text states the number.
"""

from __future__ import annotations

STATES = ("high", "center", "low")
"""The classifier's states, index order (Fig. 4a, §2.5): the one source; the testbed, the
learners' metrics and the report import it."""
ACTIONS_DEG = (135, 155, 180, 225, 270)
"""The five 0.75 cm fingertip moves, index order of the action space (Fig. 4b, §2.4)."""

TABLE1_REWARDS_PER_QUARTER: dict[str, tuple[int, int, int, int]] = {
    "q": (61, 49, 33, 37),
    "clup": (48, 65, 58, 70),
}
"""Table 1, 'Sum of Rewards for Each Quarter of Learning' (one run per learner)."""

ACTIONS_TAKEN: dict[str, int] = {"q": 757, "clup": 758}
"""§3.2 / Fig. 7: actions after which the expected rewards are shown."""

CUMULATIVE_REWARD_FINAL: dict[str, int] = {
    k: sum(v) for k, v in TABLE1_REWARDS_PER_QUARTER.items()
}
"""Cumulative reward after the last action: the sum of Table 1's quarters (Q 180, CLUP 241)."""

CROSSOVER_ACTIONS = 300
"""§3.3: 'Q-learning initially outperforms C-MAB learning until approximately 300 actions'."""

CLASSIFIER_ACCURACY: dict[str, float] = {
    "train": 0.89,
    "validation": 0.86,
    "drift_q": 0.71,
    "drift_clup": 0.74,
}
"""§3.1: 89 % training, 86 % validation; §4.2: 71 % (during Q-learning) and 74 % (during
CLUP learning) on new data taken 84 days after the training data."""

POLICY: dict[str, dict[str, int | None]] = {
    "q": {"high": 155, "center": None, "low": 225},
    "clup": {"high": 155, "center": None, "low": 270},
}
"""§3.2: both learners take 155° in 'high'; in 'low' Q takes 225° and CLUP 270°; the
'center' policies are only called 'similar, but not identical' (None: not stated).
Note: §4.4.1 instead says CLUP's policy 'dictated a 180 degree action' for 'low' and
§4.3 names the orange slice of CLUP's low state 225°; §3.2's statement is used here."""

CLUP_LOW_STATE_COUNTS: dict[int, int] = {225: 130, 270: 47}
"""§4.3 / Fig. 7b: CLUP's context-arrival counts in the 'low' state for 225° and 270°
(the other counts are only in the figure)."""

TRIALS: dict[str, tuple[int, int]] = {
    "test_bag": (10, 10),
    "weighted_bag": (5, 7),
    "weighted_bag_end": (3, 5),
    "weighted_bag_even": (2, 2),
    "baseline": (1, 18),
}
"""(closures, trials). §3.4: test bag 10 of 10; §4.4.1: weighted bag 5 of 7, weight at the
end 3 of 5 (so evenly spread 2 of 2 — inferred from the two totals); §4.3.1: the naive
straight-line baseline closed the bag once in 18 trials (zipper and trajectory both 0°)."""

ACTIONS_BEFORE_LOSS: dict[str, float] = {
    "thick_wire": 3.0,
    "thin_wire": 3.0,
    "nylon_rope": 3.0,
}
"""§4.4.2: the wires and the rope were tracked for 'approximately three sequential actions
before loss of contact' (one figure for all three)."""

CONTROL_Z = 0.086
"""§2.3.2: z of D(t) = t^z log t, 'empirically set to 0.086'."""
