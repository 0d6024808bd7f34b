"""The sensor-curricula study: all / random / developed sensor curricula for PPO on a 4-DoF arm.

Paper: ``shared/papers/sensor-curricula.txt``. The environments (``env.py``), the paper's
network (``policy.py``) and the PPO transfer chain (``ppo.py``, run by ``experiment.py``); the
report's tables (``report.py``), figures (``figures.py``) and named analyses (``analyses.py``).
"""

from tactile_rl.families.base import Family, lazy
from tactile_rl.families.curricula import registration  # noqa: F401  registers the Gymnasium ids
from tactile_rl.families.curricula.settings import (
    PHASES,
    CurriculaSettings,
    check_needs,
    check_task,
    run_resources,
    run_work,
)

# A run trains the whole transfer chain ("chain") or one phase alone (scratch: pick_place).
FAMILY = Family(
    name="curricula",
    settings_type=CurriculaSettings,
    run=lazy("tactile_rl.families.curricula.experiment:run"),
    tables=lazy("tactile_rl.families.curricula.report:tables"),
    figures=lazy("tactile_rl.families.curricula.figures:figures"),
    report_keys=lazy("tactile_rl.families.curricula.report:REPORT_KEYS"),
    analyses=lazy("tactile_rl.families.curricula.analyses:ANALYSES"),  # trl report … --only reach96 | trust
    tasks=("chain", *PHASES),
    # the live display's "success" (the phase in training's success rate), read back for done runs
    summary_keys=(("success", "chain/success_rate"),),
    resources=run_resources,
    work=run_work,
    check_task=check_task,
    check_needs=check_needs,
    costs=lazy("tactile_rl.families.curricula.costs:cost_parts"),
    stop_unit="timesteps",
)
