"""A synthetic family: a deterministic CPU workload, and the template a new family copies.

It exercises every runner path without a simulator: batched metrics, checkpoints and
resume, failures, and a worker that dies mid-run. The runner's tests and benchmarks
plug it in with ``TRL_FAMILY_MODULES=synthetic=tactile_rl.runner.synthetic``.

Each step draws from a seeded generator and (``work`` times) multiplies a small matrix
— real CPU work whose amount is set by ``work`` — and logs a running value that a
resumed run must reproduce exactly.

As a template (``docs/architecture.md``, *Adding a family*) it holds, in one file and in
this order, each piece a built-in family keeps in its own module: the settings
(``settings.py``), ``run`` (``experiment.py``), the reference value (``paper.py``), the
report and the metric keys it reads (``report.py``), the figures (``figures.py``), the
cost parts (``costs.py``) and ``FAMILY`` (``__init__.py``). Each fact is written once.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal

import numpy as np

from tactile_rl.families.base import Family, Job, Recorder, ReportData, ReportTable, check_choices
from tactile_rl.families.costs import CostPart, short_runs
from tactile_rl.families.ranges import Range, check_ranges

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.axes import Axes


# ------------------------------------------------------------------ settings
@dataclass(frozen=True)
class SyntheticSettings:
    """What the registry may set (``[families.synthetic]``); the defaults are the "paper's"."""

    steps: Annotated[int, Range(ge=1)] = 20
    """Steps of the run."""
    increment: Literal["normal", "uniform"] = "normal"
    """Each step's increment of ``value``: standard normal, or uniform on [−√3, √3]; both
    have a standard deviation of 1 (:data:`PAPER_STEP_SD`)."""
    work: Annotated[int, Range(ge=0)] = 0
    """Matrix products (64 × 64) per step: the CPU cost of a step."""
    checkpoint_every: Annotated[int, Range(ge=0)] = 5
    """Steps between checkpoints (0: none)."""
    fail_at_step: Annotated[int, Range(ge=-1)] = -1
    """Raise an error at this step (−1: never)."""
    crash_at_step: Annotated[int, Range(ge=-1)] = -1
    """Kill the worker process at this step on the first attempt (−1: never)."""
    step_s: Annotated[float, Range(ge=0)] = 0.0
    """Seconds each step sleeps besides its work (stands in for a long step, costs no CPU)."""
    cpus: Annotated[float, Range(gt=0)] = 1.0
    """CPUs a run reserves on a Ray node."""
    wait_at_step: Annotated[int, Range(ge=-1)] = -1
    """Before this step, wait until the file :attr:`wait_for` exists (−1: never). A test's
    gate: the run is certainly running, its earlier steps logged, until the test creates the
    file; where ``checkpoint_every`` divides the step, the checkpoint recorded just before the
    wait (``checkpoint-<step>``) has flushed those steps to the store, and tells the test the
    run is there. Once the file exists, and for an attempt resumed past the step, nothing waits."""
    wait_for: str = ""
    """The file :attr:`wait_at_step` waits for."""

    HASH_NEUTRAL: ClassVar[dict[str, object]] = {"wait_at_step": -1, "wait_for": ""}
    """Fields added after runs were stored, at the values that behave as before
    (``specs.settings_hash``): stored runs keep their keys."""

    def __post_init__(self) -> None:
        """Each choice (a ``Literal``) by ``base.check_choices``, each number against the
        :class:`~tactile_rl.families.ranges.Range` its annotation declares by ``check_ranges``,
        then the rules across fields, as for every family: a settings object built from a stored
        run's JSON is checked too."""
        check_choices(self)
        check_ranges(self)
        if self.wait_at_step >= 0 and not self.wait_for:
            raise ValueError(f"wait_at_step = {self.wait_at_step}: needs wait_for, the file to wait for")


# ------------------------------------------------------------------ run
def run(job: Job, recorder: Recorder) -> None:
    """One run: ``steps`` steps, ``value`` logged at each, a checkpoint every
    ``checkpoint_every``; from ``job.resume_from`` when an earlier attempt died."""
    s: SyntheticSettings = job.settings
    start, total = 0, 0.0
    if job.resume_from is not None and Path(job.resume_from).is_file():
        state = json.loads(Path(job.resume_from).read_text())
        start, total = int(state["step"]), float(state["total"])
        recorder.log(start, {"resumed_from": float(start)})
    for name, checkpoint in sorted(job.needs.items()):
        # What a run that needs another receives: that run's final checkpoint.
        step = json.loads(Path(checkpoint).read_text())["step"] if checkpoint else -1
        recorder.log(start, {f"needs/{name}/checkpoint_step": float(step)})
    rng = np.random.default_rng([job.seed, start])
    matrix = np.eye(64) * 0.5
    for step in range(start, s.steps):
        if step == s.fail_at_step:
            raise RuntimeError(f"synthetic failure at step {step}")
        if step == s.crash_at_step and job.resume_from is None:
            os._exit(17)  # a worker dying without any cleanup
        if step == s.wait_at_step:
            _wait_for(Path(s.wait_for))
        for _ in range(s.work):
            matrix = matrix @ matrix + rng.standard_normal((64, 64)) * 1e-3
        if s.step_s:
            time.sleep(s.step_s)
        total += _increment(s.increment, np.random.default_rng([job.seed, step]))
        recorder.log(step, {"value": total, "work_checksum": float(matrix[0, 0])})
        recorder.progress(step + 1, s.steps, "synthetic", value=total)
        if s.checkpoint_every and (step + 1) % s.checkpoint_every == 0 and step + 1 < s.steps:
            path = job.run_dir / f"checkpoint-{step + 1}.json"
            path.write_text(json.dumps({"step": step + 1, "total": total}))
            recorder.artifact("checkpoint", path)


def _wait_for(path: Path) -> None:
    """Return once ``path`` exists. Ctrl-C and SIGTERM stop the wait as they stop a step."""
    while not path.exists():
        time.sleep(0.05)


def _increment(kind: str, rng: np.random.Generator) -> float:
    if kind == "uniform":
        return float(rng.uniform(-math.sqrt(3.0), math.sqrt(3.0)))
    return float(rng.standard_normal())


# ------------------------------------------------------------------ paper
PAPER_STEP_SD = 1.0
"""The reference value the table prints beside ours: the standard deviation of one step's
increment of ``value``, whichever ``increment``."""


# ------------------------------------------------------------------ report
REPORT_KEYS: tuple[str, ...] = ("value",)
"""The metric keys :func:`tables` and :func:`figures` read (``Family.report_keys``): the store
hands the report these and no others, so a key read here but not declared reads as no rows."""


def step_spread(data: ReportData) -> pd.DataFrame:
    """Per experiment and task: runs, steps, and the standard deviation of one step's
    increment of ``value`` pooled over seeds, ours beside :data:`PAPER_STEP_SD`."""
    import pandas as pd

    joined = data.joined().sort_values(["run_id", "step"])
    joined = joined[joined["key"] == "value"]
    joined = joined.assign(increment=joined.groupby("run_id")["value"].diff().fillna(joined["value"]))
    rows = [{"experiment": exp, "task": task, "runs": int(part["run_id"].nunique()),
             "steps": int(part["step"].max()) + 1, "step_sd": float(part["increment"].std(ddof=0)),
             "paper_step_sd": PAPER_STEP_SD}
            for (exp, task), part in joined.groupby(["experiment", "task"], sort=True)]
    return pd.DataFrame(rows, columns=["experiment", "task", "runs", "steps", "step_sd", "paper_step_sd"])


def tables(data: ReportData) -> list[ReportTable]:
    """One table per budget: :func:`step_spread`."""
    return [ReportTable(title=f"Synthetic — spread of a step's increment ({budget})",
                        frame=step_spread(part), provenance=part.provenance(),
                        note="ours: over every step of every seed; paper: the increment's own.")
            for budget, part in data.by_budget()]


# ------------------------------------------------------------------ figures
def plot_values(ax: Axes, joined: pd.DataFrame) -> None:
    """``value`` against the step, one line per run (experiment, task and seed)."""
    rows = joined[joined["key"] == "value"].sort_values("step")
    for (exp, task, seed), run_rows in rows.groupby(["experiment", "task", "seed"], sort=True):
        ax.plot(run_rows["step"], run_rows["value"], lw=1.0, label=f"{exp} {task} seed {seed}")
    ax.set_xlabel("step")
    ax.set_ylabel("value")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=6)


def figures(data: ReportData, out_dir: Path, fmt: str) -> list[Path]:
    """One figure per budget, :func:`plot_values`; plot functions take data and an ``Axes``,
    only this one writes files."""
    from tactile_rl.report.figures import pyplot, save_figure

    written: list[Path] = []
    for budget, part in data.by_budget():
        fig, ax = pyplot().subplots(figsize=(6.0, 4.0))
        plot_values(ax, part.joined())
        ax.set_title(f"Synthetic — value per step ({budget})", fontsize=10)
        written.append(save_figure(fig, Path(out_dir) / f"synthetic_value_{budget}.{fmt}", part.provenance()))
    return written


# ------------------------------------------------------------------ costs
def cost_parts(task: str, s: SyntheticSettings) -> list[CostPart]:
    """One part: a step, whose cost class is its work (``steps`` only counts them); timed
    by two short runs of 5 and 10 steps (``families/costs.py``)."""
    def settings_for(n: int) -> SyntheticSettings:
        return dataclasses.replace(s, steps=5 * n, checkpoint_every=0, fail_at_step=-1, crash_at_step=-1,
                                   wait_at_step=-1)

    job = {"experiment": "measurement", "family": "synthetic", "task": task, "seed": 0, "budget": "measurement"}
    measure = functools.partial(short_runs, run, job, settings_for, lambda x: float(x.steps), "step")
    return [CostPart("step", {"work": s.work, "step_s": s.step_s}, float(s.steps), measure, parallel=True)]


# ------------------------------------------------------------------ the family
FAMILY = Family(
    name="synthetic", settings_type=SyntheticSettings, run=run, tasks=("work", "rest"),
    tables=tables, figures=figures, report_keys=REPORT_KEYS,
    summary_keys=(("value", "value"),),
    resources=lambda s: {"CPU": s.cpus},
    work=lambda s: float(s.steps),
    short_settings=lambda s, n: dataclasses.replace(s, steps=min(s.steps, 5 * n), fail_at_step=-1, crash_at_step=-1,
                                                   wait_at_step=-1),
    costs=cost_parts,
    # check_task: none; synthetic's tasks take any settings (curricula's: a one-phase task)
)
