"""The contour study: closing a ziplock bag by touch, Q-learning vs the CLUP bandit.

Paper: ``shared/papers/contour-following-cmab.txt``. A simulated haptic testbed
(``testbed``), a DNN state classifier (``classifier``), the learners (``learners``), the
experiment entry point (``experiment``), evaluation trials (``trials``) and the report
(``report`` for the tables, ``figures``, the named ``analyses``; reference values in
``paper``, what the testbed was tuned on in ``calibration``). Import-light: torch and the testbed load only
when a run or a report is made.
"""

from __future__ import annotations

from tactile_rl.families.base import Family, lazy
from tactile_rl.families.contour.settings import ContourSettings

FAMILY = Family(
    name="contour",
    settings_type=ContourSettings,
    run=lazy("tactile_rl.families.contour.experiment:run"),
    tables=lazy("tactile_rl.families.contour.report:tables"),
    figures=lazy("tactile_rl.families.contour.figures:figures"),
    report_keys=lazy("tactile_rl.families.contour.report:REPORT_KEYS"),
    analyses=lazy("tactile_rl.families.contour.analyses:ANALYSES"),  # trl report tables --only learning
    tasks=("bag",),
    summary_keys=(("reward", "learning/cumulative_reward"), ("val_accuracy", "classifier/val_accuracy")),
    costs=lazy("tactile_rl.families.contour.costs:cost_parts"),
)
