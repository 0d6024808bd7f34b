"""The sensor-curricula study: all / random / developed sensor curricula for PPO on a 4-DoF arm.

Paper: ``shared/papers/sensor-curricula.txt``. The environments (``env.py``), the paper's
network (``policy.py``) and the PPO transfer chain (``ppo.py``, run by ``experiment.py``).
"""

from tactile_rl.families.base import Family, lazy
from tactile_rl.families.curricula import registration  # noqa: F401  registers the Gymnasium ids
from tactile_rl.families.curricula.settings import PHASES, CurriculaSettings

# A run trains the whole transfer chain ("chain") or one phase alone (scratch: pick_place).
FAMILY = Family(
    name="curricula",
    settings_type=CurriculaSettings,
    run=lazy("tactile_rl.families.curricula.experiment:run"),
    tasks=("chain", *PHASES),
)
