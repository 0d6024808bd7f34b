"""Calibration of the testbed: what it was tuned on and on which seeds.

The testbed's free parameters (``contours.py``, ``testbed.py``, ``sensor.py``) were chosen
so that some of the paper's results come out. ``CALIBRATED`` names those results: a
report row that compares one of them with the paper is marked ``calibrated`` (the testbed
was tuned so that this value comes out), every other comparison ``emergent``. Tuning
uses only ``CALIBRATION_SEEDS``, disjoint from the seeds a study reports (``--seeds N``
runs seeds 0 … N−1). ``studies/contour_calibration.py`` measures what the tuning targets.
"""

from __future__ import annotations

CALIBRATION_SEEDS: tuple[int, ...] = (1000, 1001, 1002)
"""The only seeds the testbed was tuned on: the classifier of ``CALIBRATION_SEEDS[0]``
and trial / exploration streams derived from all of them (``calibration_seed`` in
``studies/contour_calibration.py``). A study
reports seeds 0 … N−1 (``trl run contour --seeds N``), so N up to 1000 never overlaps;
the contour report says so in its notes if a reported seed is one of these."""

CALIBRATED: dict[str, str] = {
    "classifier/train_accuracy": "classifier training settings (batch 16, rate, L2) picked "
    "so the paper-setting classifier reaches the paper's 89 % / 86 %",
    "classifier/val_accuracy": "as the training accuracy",
    "classifier/drift_accuracy": "sensor drift chosen so a day-0 classifier loses about "
    "15 points by day 84 (paper 86 % → 71–74 %)",
    "classifier/learning_accuracy": "the same drift",
    "trial/test_bag": "test bag compliance 0.55 and slip 1.0 mm set so the paper's policy "
    "closes it nearly always (paper 10 of 10)",
    "trial/weighted_bag_even": "the weighted bags' slip, squeeze, slope and sag set from "
    "§4.4.1 so the weight at the end closes less often",
    "trial/weighted_bag_end": "as the evenly weighted bag",
    "trial/thick_wire": "round contours' compliance, friction and steep slope set so they "
    "are lost within a few actions (paper ≈ 3)",
    "trial/thin_wire": "as the thick wire",
    "trial/nylon_rope": "as the thick wire",
    "trial/baseline_industrial_bag": "industrial bag slip 1.6 mm set so the straight line fails most of "
    "the time (paper 1 of 18)",
}
"""What the testbed was tuned to produce, by metric key or key prefix (``trial/test_bag``
covers ``trial/test_bag/closures``), and which parameters were tuned for it."""


def basis(key: str) -> str:
    """``calibrated`` if the testbed was tuned so that the metric ``key`` comes out
    (``CALIBRATED``), else ``emergent``."""
    for target in CALIBRATED:
        if key == target or key.startswith(target + "/"):
            return "calibrated"
    return "emergent"
