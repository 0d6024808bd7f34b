"""The tactile paper's reference values, quoted from ``shared/papers/tactile-ddpg-her.txt``.

Tables 4–7 (Melnik et al. 2021, §3): success-rate convergence levels, performance ratios,
convergence epochs and sample-efficiency ratios per experiment and task, exactly as
printed (two digits for levels and ratios), and the rows of Table 8 (E11) that our OCR'd
copy prints legibly. Where a cell is garbled the note says how it was read.

The last section holds the one set of values not from this paper: the peer task FetchPush,
on which the paper's agent is checked against a published run of baselines (issue 15).
"""

from __future__ import annotations

nan = float("nan")

TASKS = ("Egg", "BlockRotateXYZ", "PenRotate", "Block")
"""Row order of Tables 4–7 (HandManipulate Egg, BlockRotateXYZ, PenRotate, Block)."""

EPOCHS: dict[str, int] = {"Egg": 1000, "BlockRotateXYZ": 300, "PenRotate": 1000, "Block": 2000}
"""§2.5: epochs of each task's curve used for the histograms (levels) and Figures 4/6."""

LEGEND: dict[str, str] = {
    "E1": "No sensors",
    "E2": "92 sensors continuous",
    "E3": "92 sensors continuous + noise",
    "E4": "92 sensors Boolean",
    "E5": "16 sensors Boolean",
    "E6": "927 sensors continuous",
    "E7": "92 sensors continuous + no proprio",
    "E8": "92 sensors zero",
    "E9": "92 sensors copy",
    "E10": "92 sensors noise",
}
"""Column headings of Tables 4–7 (the figures' legends)."""

FIGURE4_EXPERIMENTS = ("E1", "E2", "E3", "E4", "E5", "E6", "E7")
"""Tables 4/5 and Figures 4/5."""
FIGURE6_EXPERIMENTS = ("E1", "E8", "E9", "E10")
"""Tables 6/7 and Figure 6 (E1 repeated for reference)."""

LEVELS: dict[str, dict[str, float]] = {
    "Egg": {"E1": 0.82, "E2": 0.83, "E3": 0.84, "E4": 0.85, "E5": 0.85, "E6": 0.86, "E7": 0.05,
            "E8": 0.82, "E9": 0.80, "E10": 0.84},
    "BlockRotateXYZ": {"E1": 0.92, "E2": 0.93, "E3": 0.93, "E4": 0.93, "E5": 0.92, "E6": 0.94,
                       "E7": 0.2, "E8": 0.92, "E9": 0.92, "E10": 0.92},
    "PenRotate": {"E1": 0.27, "E2": 0.32, "E3": 0.32, "E4": 0.31, "E5": 0.3, "E6": 0.31,
                  "E7": 0.18, "E8": 0.28, "E9": 0.29, "E10": 0.27},
    "Block": {"E1": 0.3, "E2": 0.43, "E3": 0.41, "E4": 0.44, "E5": 0.38, "E6": 0.44, "E7": 0.01,
              "E8": 0.34, "E9": 0.29, "E10": 0.27},
}
"""Success-rate convergence level: Table 4 columns 2–8 (E1–E7), Table 6 columns 2–5 (E1,
E8–E10; its E1 column repeats Table 4's). OCR: Table 4's E1 cells read "0.8 .82",
"0.9 92", "0.2 27", "0. .3" — 0.82, 0.92, 0.27, 0.3 (the values Table 6 and §4 repeat)."""

PERFORMANCE_RATIOS: dict[str, dict[str, float]] = {
    "Egg": {"E1": 1.0, "E2": 1.01, "E3": 1.02, "E4": 1.03, "E5": 1.04, "E6": 1.05, "E7": 0.06,
            "E8": 1.00, "E9": 0.98, "E10": 1.02},
    "BlockRotateXYZ": {"E1": 1.0, "E2": 1.01, "E3": 1.01, "E4": 1.01, "E5": 1.0, "E6": 1.01,
                       "E7": 0.21, "E8": 1.00, "E9": 0.99, "E10": 0.99},
    "PenRotate": {"E1": 1.0, "E2": 1.18, "E3": 1.17, "E4": 1.15, "E5": 1.09, "E6": 1.15,
                  "E7": 0.65, "E8": 1.01, "E9": 1.06, "E10": 1.00},
    "Block": {"E1": 1.0, "E2": 1.42, "E3": 1.38, "E4": 1.46, "E5": 1.25, "E6": 1.46, "E7": 0.04,
              "E8": 1.14, "E9": 0.98, "E10": 0.89},
}
"""Performance ratio = level / E1's level: Table 4 columns 9–15, Table 6 columns 6–9."""

MEAN_PERFORMANCE_RATIOS: dict[str, float] = {
    "E1": 1.0, "E2": 1.16, "E3": 1.15, "E4": 1.16, "E5": 1.09, "E6": 1.17, "E7": 0.24,
    "E8": 1.04, "E9": 1.00, "E10": 0.97,
}
"""The "Mean" rows of Tables 4 and 6 (mean of the four tasks' ratios)."""

CONVERGENCE_EPOCHS: dict[str, dict[str, float]] = {
    "Egg": {"E1": 355, "E2": 115, "E3": 110, "E4": 98, "E5": 108, "E6": 115, "E7": float("nan"),
            "E8": 428, "E9": 497, "E10": 280},
    "BlockRotateXYZ": {"E1": 129, "E2": 56, "E3": 64, "E4": 79, "E5": 88, "E6": 47,
                       "E7": float("nan"), "E8": 164, "E9": 152, "E10": 294},
    "PenRotate": {"E1": 125, "E2": 41, "E3": 48, "E4": 58, "E5": 60, "E6": 51, "E7": float("nan"),
                  "E8": 93, "E9": 81, "E10": 144},
    "Block": {"E1": 373, "E2": 181, "E3": 165, "E4": 156, "E5": 182, "E6": 153,
              "E7": float("nan"), "E8": 411, "E9": 494, "E10": 701},
}
"""Convergence epoch (first epoch the smoothed median curve reaches E1's level): Table 5
columns 2–8, Table 7 columns 2–5; nan where E7 never reaches it."""

SAMPLE_EFFICIENCY_RATIOS: dict[str, dict[str, float]] = {
    "Egg": {"E1": 1.0, "E2": 3.09, "E3": 3.23, "E4": 3.62, "E5": 3.29, "E6": 3.09,
            "E7": float("nan"), "E8": 0.83, "E9": 0.71, "E10": 1.27},
    "BlockRotateXYZ": {"E1": 1.0, "E2": 2.3, "E3": 2.02, "E4": 1.63, "E5": 1.47, "E6": 2.75,
                       "E7": float("nan"), "E8": 0.79, "E9": 0.85, "E10": 0.44},
    "PenRotate": {"E1": 1.0, "E2": 3.05, "E3": 2.6, "E4": 2.15, "E5": 2.08, "E6": 2.45,
                  "E7": float("nan"), "E8": 1.34, "E9": 1.54, "E10": 0.87},
    "Block": {"E1": 1.0, "E2": 2.06, "E3": 2.26, "E4": 2.39, "E5": 2.05, "E6": 2.44,
              "E7": float("nan"), "E8": 0.91, "E9": 0.76, "E10": 0.53},
}
"""Sample-efficiency ratio = E1's epoch / epoch: Table 5 columns 9–15, Table 7 columns 6–9."""

MEAN_SAMPLE_EFFICIENCY_RATIOS: dict[str, float] = {
    "E1": 1.0, "E2": 2.62, "E3": 2.53, "E4": 2.45, "E5": 2.22, "E6": 2.68, "E7": float("nan"),
    "E8": 0.97, "E9": 0.97, "E10": 0.78,
}
"""The "Mean" rows of Tables 5 and 7."""

E11_EPISODES_PER_TASK = 100
"""§3, E11: "100 episodes per task, with five different trained weights (5 × 20)"."""

TABLE8_COLUMNS = ("all", "PenRotate", "Egg", "Block", "BlockRotateXYZ")
"""Column order of Table 8's two blocks: activations (columns 2–6), mean Q diff (7–11)."""

TABLE8: dict[str, tuple[tuple[int, int, int, int, int], tuple[float, float, float, float, float]]] = {
    'Palm 0': ((80, 36, 0, 22, 22), (0.12, 0.22, nan, nan, nan)),
    'Palm 1': ((99, 16, 0, 50, 33), (0.12, nan, nan, 0.18, 0.18)),
    'Palm 2': ((270, 0, 0, 144, 126), (0.11, nan, nan, 0.11, 0.11)),
    'Palm 3': ((234, 0, 0, 162, 72), (0.14, nan, nan, 0.18, 0.07)),
    'Palm 4': ((489, 0, 0, 266, 223), (0.09, nan, nan, 0.09, 0.08)),
    'Palm 5': ((875, 0, 210, 358, 307), (0.08, nan, 0.08, 0.08, 0.08)),
    'Palm 6': ((1806, 538, 91, 675, 502), (0.09, 0.11, 0.08, 0.08, 0.07)),
    'Palm 7': ((58, 56, 0, 1, 1), (0.22, 0.22, nan, nan, nan)),
    'IF PP FLB': ((689, 4, 156, 323, 206), (0.1, nan, 0.1, 0.11, 0.06)),
    'IF PP FRB': ((884, 453, 108, 235, 88), (0.11, 0.09, 0.13, 0.2, 0.11)),
    'IF PP FLT': ((1669, 71, 503, 750, 345), (0.11, 0.12, 0.08, 0.14, 0.07)),
    'IF PP FRT': ((1021, 103, 146, 525, 247), (0.19, 0.54, 0.11, 0.18, 0.1)),
    'IF PP BL': ((309, 83, 43, 132, 51), (0.16, 0.21, 0.05, 0.15, 0.15)),
    'IF MP BL': ((7, 5, 0, 1, 1), (nan, nan, nan, nan, nan)),
    'IF MP BR': ((27, 20, 0, 4, 3), (nan, nan, nan, nan, nan)),
    'IF MP Tip': ((570, 41, 25, 395, 109), (0.1, 0.17, 0.23, 0.1, 0.06)),
    'IF DP FL': ((2267, 193, 698, 929, 447), (0.16, 0.22, 0.07, 0.22, 0.14)),
    'IF DP FR': ((1604, 233, 217, 778, 376), (0.19, 0.28, 0.09, 0.25, 0.13)),
    'IF DP BL': ((21, 4, 1, 12, 4), (nan, nan, nan, nan, nan)),
    'IF DP BR': ((113, 49, 0, 49, 15), (0.33, 0.31, nan, 0.44, nan)),
    'IF DP Tip': ((2913, 415, 657, 1197, 644), (0.14, 0.18, 0.06, 0.19, 0.12)),
    'MF PP FLB': ((327, 4, 101, 132, 90), (0.08, nan, 0.12, 0.07, 0.04)),
    'MF PP FRB': ((517, 10, 207, 196, 104), (0.1, nan, 0.06, 0.14, 0.06)),
    'MF PP FLT': ((828, 51, 103, 437, 237), (0.07, 0.16, 0.07, 0.07, 0.04)),
    'MF PP FRT': ((1609, 87, 330, 789, 403), (0.11, 0.16, 0.07, 0.14, 0.09)),
    'MF PP BL': ((253, 83, 17, 128, 25), (0.17, 0.2, nan, 0.14, 0.1)),
    'MF PP BR': ((426, 75, 88, 216, 47), (0.14, 0.11, 0.11, 0.18, 0.16)),
    'MF MP FL': ((1501, 177, 190, 816, 318), (0.05, 0.06, 0.05, 0.06, 0.03)),
    'MF MP BR': ((68, 0, 0, 68, 0), (0.17, nan, nan, 0.17, nan)),
    'MF MP Tip': ((324, 0, 9, 279, 36), (0.1, nan, nan, 0.1, 0.12)),
    'MF DP FR': ((2654, 17, 883, 1201, 553), (0.12, nan, 0.07, 0.17, 0.12)),
    'MF DP BL': ((167, 3, 14, 86, 64), (0.08, nan, nan, 0.09, 0.06)),
    'MF DP BR': ((234, 2, 25, 202, 5), (0.18, nan, 0.12, 0.18, nan)),
    'MF DP Tip': ((3377, 12, 760, 1694, 911), (0.08, nan, 0.05, 0.11, 0.07)),
    'RF PP FLB': ((146, 0, 0, 81, 65), (0.12, nan, nan, 0.12, 0.12)),
    'RF PP FRB': ((262, 7, 13, 137, 105), (0.06, nan, nan, 0.05, 0.04)),
    'RF PP FLT': ((154, 48, 13, 62, 31), (0.18, 0.14, nan, 0.19, 0.14)),
    'RF PP FRT': ((613, 92, 88, 299, 134), (0.1, 0.15, 0.06, 0.1, 0.07)),
    'RF PP BL': ((22, 18, 0, 4, 0), (nan, nan, nan, nan, nan)),
    'RF MP FR': ((522, 15, 115, 245, 147), (0.13, nan, 0.08, 0.1, 0.06)),
    'RF MP BL': ((41, 37, 0, 4, 0), (nan, 0.25, nan, nan, nan)),
    'RF MP BR': ((45, 2, 7, 35, 1), (nan, nan, nan, 0.14, nan)),
    'RF MP Tip': ((311, 82, 63, 108, 58), (0.12, 0.15, 0.08, 0.14, 0.08)),
    'RF DP FL': ((2046, 297, 301, 892, 556), (0.06, 0.05, 0.06, 0.07, 0.05)),
    'RF DP FR': ((1586, 66, 515, 685, 320), (0.06, 0.12, 0.05, 0.07, 0.05)),
    'RF DP BL': ((124, 67, 3, 30, 24), (0.06, 0.06, nan, 0.06, nan)),
    'RF DP BR': ((156, 8, 10, 137, 1), (0.24, nan, nan, 0.22, nan)),
    'RF DP Tip': ((2988, 364, 639, 1307, 678), (0.03, 0.05, 0.03, 0.04, 0.02)),
    'LF M F': ((331, 171, 0, 90, 70), (0.09, 0.07, nan, 0.14, 0.12)),
    'LF PP FLB': ((8, 3, 0, 3, 2), (nan, nan, nan, nan, nan)),
    'LF PP FRB': ((251, 14, 1, 141, 95), (0.12, nan, nan, 0.14, 0.09)),
    'LF PP FLT': ((3, 0, 0, 2, 1), (nan, nan, nan, nan, nan)),
    'LF PP FRT': ((1326, 64, 407, 542, 313), (0.13, 0.29, 0.1, 0.16, 0.09)),
    'LF MP BL': ((1120, 96, 292, 494, 238), (0.07, 0.11, 0.06, 0.07, 0.05)),
    'LF MP BR': ((2839, 345, 536, 1325, 633), (0.07, 0.05, 0.07, 0.09, 0.05)),
    'LF MP Tip': ((3106, 321, 536, 1482, 767), (0.04, 0.05, 0.04, 0.06, 0.03)),
    'LF DP FL': ((60, 47, 5, 5, 3), (0.31, 0.33, nan, nan, nan)),
    'LF DP FR': ((2188, 105, 427, 906, 750), (0.12, 0.1, 0.1, 0.14, 0.13)),
    'LF DP BL': ((90, 16, 22, 34, 18), (0.14, nan, nan, 0.08, nan)),
    'LF DP BR': ((1616, 63, 283, 777, 493), (0.11, 0.06, 0.08, 0.15, 0.1)),
    'LF DP Tip': ((1918, 79, 188, 918, 733), (0.08, 0.11, 0.05, 0.1, 0.08)),
    'TH PP FL': ((1670, 68, 273, 759, 570), (0.14, 0.53, 0.08, 0.18, 0.09)),
    'TH PP FR': ((33, 8, 0, 13, 12), (nan, nan, nan, nan, nan)),
    'TH PP BL': ((430, 4, 36, 274, 116), (0.2, nan, 0.17, 0.25, 0.12)),
    'TH PP BR': ((0, 0, 0, 0, 0), (nan, nan, nan, nan, nan)),
    'TH PP Tip': ((1699, 74, 297, 785, 543), (0.13, 0.33, 0.08, 0.15, 0.09)),
    'TH MP FL': ((2017, 375, 349, 831, 462), (0.14, 0.19, 0.09, 0.15, 0.09)),
    'TH MP FR': ((17, 5, 2, 8, 2), (nan, nan, nan, nan, nan)),
    'TH MP BL': ((621, 68, 35, 378, 140), (0.2, 0.12, 0.16, 0.23, 0.15)),
    'TH MP BR': ((8, 0, 0, 8, 0), (nan, nan, nan, nan, nan)),
    'TH MP Tip': ((982, 163, 169, 483, 167), (0.12, 0.12, 0.11, 0.15, 0.08)),
    'TH DP FL': ((2273, 313, 496, 1035, 429), (0.19, 0.21, 0.1, 0.28, 0.15)),
    'TH DP FR': ((169, 18, 80, 62, 9), (0.23, nan, 0.12, 0.53, nan)),
    'TH DP BL': ((1668, 401, 120, 896, 251), (0.29, 0.2, 0.12, 0.36, 0.26)),
    'TH DP BR': ((223, 2, 17, 162, 42), (0.3, nan, nan, 0.35, 0.13)),
    'TH DP Tip': ((2787, 329, 575, 1467, 416), (0.19, 0.3, 0.08, 0.25, 0.17)),
}
"""Table 8, per sensor (the paper's names): (activations, mean |ΔQ|), each in
:data:`TABLE8_COLUMNS` order. 76 of the 92 rows: those whose ten cells all read as numbers
and whose activation counts add up (``all`` = the sum of the four tasks). Names misread by
the OCR are taken by their position (as in ``docs/tactile.md``): ``IF MP BI``/``BB`` → ``IF MP
BL``/``BR``, ``ME PP BR`` → ``MF PP BR``, ``ME ND EL`` → ``MF MP FL``, ``ME MP BB`` → ``MF MP BR``,
``RE MP FR``/``BI`` → ``RF MP FR``/``BL``, ``LF MP BI`` → ``LF MP BL``. Left out (not legible or
not adding up): IF PP BR (62 ≠ 60 + 110 + 2 + 0), IF PP Tip, IF MP FL, IF MP FR, MF PP Tip,
MF MP FR, MF MP BL, MF DP FL ("1.280"), RF PP BR ("/8"), RF PP Tip, RF MP FL, LF PP BL,
LF PP BR, LF PP Tip, LF MP FL, LF MP FR."""


EPOCH_MINUTES = 3.0
"""Wall-clock minutes of one epoch on the paper's machine (§2.4: "3 min per epoch")."""
EPOCH_CORES = 19
"""The CPU cores one epoch ran on there (§2.3: "a single machine with 19 CPU cores, one
worker per CPU core")."""
EPOCH_CORE_HOURS = EPOCH_MINUTES * EPOCH_CORES / 60
"""Core-hours of one of the paper's epochs: 3 min × 19 cores = 0.95."""


# --- Not the paper's: the agent check on a standard task (issue 15) ---------------------

PEER_TASKS = ("FetchPush", "FetchReach")
"""Tasks of the family that are not the paper's: Gymnasium-Robotics tasks on which the
paper's agent is checked — FetchPush against published runs of OpenAI baselines' HER at the
paper's per-epoch layout (issue 15), FetchReach, the task HER solves fastest, for learning at
all (issue #4). They have no touch sensors, so E1 is their only condition; the report's
tables and figures never read them (they read E1–E11 on :data:`TASKS`)."""

PEER_EPISODE_STEPS: dict[str, int] = {"FetchPush": 50, "FetchReach": 50}
"""T of each peer task: the Fetch tasks' own time limit (so γ = 1 − 1/T = 0.98, as
baselines derives it)."""

FETCHPUSH_BASELINES_591: dict[int, float] = {0: 0.06052631578947369, 8: 0.6868421052631579,
                                             9: 0.8947368421052632}
"""openai/baselines issue #591 ("Is hindsight experience replay(HER) reproducible?"), a
maintainer's (pzhokhov) log of ``baselines.her`` on ``FetchPush-v1`` with ``--num_cpu 19``,
one seed, γ 0.98, 50 cycles × 40 batches, 10 test rollouts: ``test/success_rate`` per
``epoch`` as printed, baselines counting epochs from 0 (so its epoch 8 is the ninth epoch
trained; our stores count epochs trained, step + 1). Only these three epochs of the log
could be read here (excerpts of the thread); its other epochs are left out, not guessed.
380 test episodes per epoch (0.6868… = 261/380)."""
