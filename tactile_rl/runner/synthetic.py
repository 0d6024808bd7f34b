"""A synthetic family: a deterministic CPU workload with checkpoints, for the runner itself.

It exercises every runner path without a simulator: batched metrics, checkpoints and
resume, failures, and a worker that dies mid-run. The runner's tests and benchmarks
plug it in with ``TRL_FAMILY_MODULES=synthetic=tactile_rl.runner.synthetic``.

Each step draws from a seeded generator and (``work`` times) multiplies a small matrix
— real CPU work whose amount is set by ``work`` — and logs a running value that a
resumed run must reproduce exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tactile_rl.families.base import Family, Job, Recorder
from tactile_rl.families.costs import CostPart, short_runs


@dataclass(frozen=True)
class SyntheticSettings:
    steps: int = 20
    """Steps of the run."""
    work: int = 0
    """Matrix products (64 × 64) per step: the CPU cost of a step."""
    checkpoint_every: int = 5
    """Steps between checkpoints (0: none)."""
    fail_at_step: int = -1
    """Raise an error at this step (−1: never)."""
    crash_at_step: int = -1
    """Kill the worker process at this step on the first attempt (−1: never)."""
    step_s: float = 0.0
    """Seconds each step sleeps besides its work (stands in for a long step, costs no CPU)."""
    cpus: float = 1.0
    """CPUs a run reserves on a Ray node."""


def run(job: Job, recorder: Recorder) -> None:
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
        for _ in range(s.work):
            matrix = matrix @ matrix + rng.standard_normal((64, 64)) * 1e-3
        if s.step_s:
            time.sleep(s.step_s)
        total += float(np.random.default_rng([job.seed, step]).standard_normal())
        recorder.log(step, {"value": total, "work_checksum": float(matrix[0, 0])})
        recorder.progress(step + 1, s.steps, "synthetic", value=total)
        if s.checkpoint_every and (step + 1) % s.checkpoint_every == 0 and step + 1 < s.steps:
            path = job.run_dir / f"checkpoint-{step + 1}.json"
            path.write_text(json.dumps({"step": step + 1, "total": total}))
            recorder.artifact("checkpoint", path)


def cost_parts(task: str, s: SyntheticSettings) -> list[CostPart]:
    """One part: a step, whose cost class is its work (``steps`` only counts them); timed
    by two short runs of 5 and 10 steps (``families/costs.py``)."""
    def settings_for(n: int) -> SyntheticSettings:
        return dataclasses.replace(s, steps=5 * n, checkpoint_every=0, fail_at_step=-1, crash_at_step=-1)

    job = {"experiment": "calibration", "family": "synthetic", "task": task, "seed": 0, "budget": "calibration"}
    measure = functools.partial(short_runs, run, job, settings_for, lambda x: float(x.steps), "step")
    return [CostPart("step", {"work": s.work, "step_s": s.step_s}, float(s.steps), measure, parallel=True)]


FAMILY = Family(
    name="synthetic", settings_type=SyntheticSettings, run=run, tasks=("work", "rest"),
    summary_keys=(("value", "value"),),
    resources=lambda s: {"CPU": s.cpus},
    work=lambda s: float(s.steps),
    calibration=lambda s, n: dataclasses.replace(s, steps=min(s.steps, 5 * n), fail_at_step=-1, crash_at_step=-1),
    costs=cost_parts,
)

