"""The tactile study: touch-sensor ablations E1–E11 on the Shadow hand with DDPG + HER.

Paper: ``shared/papers/tactile-ddpg-her.txt``. Environments (``envs``, ``conditions``,
``dense``, ``sensors``), the agent (``agent``, ``her``, ``normalizer``), the E11 tools
(``activations``, ``probes``), the run entry point (``experiment``) and the report
(``report`` for the tables, ``figures``, the named ``analyses``; reference values in
``paper``). Import-light: torch, MuJoCo and SB3 load only when a run or a report is made.
"""

from __future__ import annotations

from tactile_rl.families.base import Family, ReportOption, lazy
from tactile_rl.families.tactile.paper import PEER_TASKS, TASKS
from tactile_rl.families.tactile.settings import (
    TactileSettings,
    check_task,
    run_resources,
    run_work,
)

REPORT_OPTIONS = {
    "smoothing": ReportOption(
        ("centred", "trailing"), "centred",
        "where the five-epoch median window of the tactile tables and figures sits: centred (the epoch "
        "± 2) or trailing (the epoch and the 4 before)"),
}
"""The tactile report's options (``trl report … --option smoothing=trailing``): a report
choice, never a run's setting (``report.smoothing_align``)."""

FAMILY = Family(
    name="tactile",
    settings_type=TactileSettings,
    run=lazy("tactile_rl.families.tactile.experiment:run"),
    tables=lazy("tactile_rl.families.tactile.report:tables"),
    figures=lazy("tactile_rl.families.tactile.figures:figures"),
    report_keys=lazy("tactile_rl.families.tactile.report:REPORT_KEYS"),
    analyses=lazy("tactile_rl.families.tactile.analyses:ANALYSES"),  # trl report … --only headline
    report_options=REPORT_OPTIONS,  # trl report … --option smoothing=trailing
    tasks=TASKS + PEER_TASKS,  # the paper's four, then FetchPush and FetchReach (E1 only: the agent checks)
    summary_keys=(("test_success", "test/success_rate"),),
    resources=run_resources,
    work=run_work,
    check_task=check_task,
    costs=lazy("tactile_rl.families.tactile.costs:cost_parts"),
    stop_unit="epochs",
)
