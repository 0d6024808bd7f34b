"""Pure analysis functions: arrays and frames in, arrays, frames and floats out (no I/O).

* :mod:`~tactile_rl.analysis.curves` — across-seed median / IQR, running median and mean,
  cumulative sums, per-quarter sums.
* :mod:`~tactile_rl.analysis.convergence` — convergence level and epoch, performance and
  sample-efficiency ratios, the tables of tactile-ddpg-her Tables 4–7.
* :mod:`~tactile_rl.analysis.stats` — quartiles, interquartile mean, stratified bootstrap.
* :mod:`~tactile_rl.analysis.progress` — curves of runs still training: settled smoothing,
  first epoch reaching a level, seed-paired differences.
* :mod:`~tactile_rl.analysis.bands` — per-step rows of runs, the median and min–max over the
  seeds that reached each step (and how many did, in words), running sums of a cost.
"""

from tactile_rl.analysis.convergence import (
    convergence_bin,
    convergence_epoch,
    convergence_level,
    convergence_table,
    mean_over_tasks,
    performance_ratio,
    sample_efficiency_ratio,
)
from tactile_rl.analysis.curves import (
    cumulative,
    median_iqr,
    median_smooth,
    moving_average,
    segment_sums,
)
from tactile_rl.analysis.progress import (
    first_reach,
    median_of_pairs,
    paired_differences,
    settled_smooth,
)
from tactile_rl.analysis.stats import iqm, iqm_bootstrap_ci, quartiles

__all__ = [
    "convergence_bin",
    "convergence_epoch",
    "convergence_level",
    "convergence_table",
    "cumulative",
    "first_reach",
    "iqm",
    "iqm_bootstrap_ci",
    "mean_over_tasks",
    "median_iqr",
    "median_of_pairs",
    "median_smooth",
    "moving_average",
    "paired_differences",
    "performance_ratio",
    "quartiles",
    "sample_efficiency_ratio",
    "segment_sums",
    "settled_smooth",
]
