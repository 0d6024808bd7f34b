"""What a run costs, as parts that ``trl plan`` measures once per cost class and reuses.

A family's optional ``Family.costs(task, settings)`` lists the :class:`CostPart` s of one
run: what it counts (``env step``, ``learner cycle``), how many of them the run does, and
its **cost class** — the settings that change the CPU-seconds of one item (for the tactile
study's env steps: the task and the hand, not the condition's name; for its learner: the
observation size and the network and batch sizes). Runs whose parts share a family, a name
and a class share one measurement; the plan keeps measurements in the store with the
machine and code version they were taken on and reuses them (``runner/plan.py``).

``measure()`` runs the family's own code at the run's sizes for a few items on this
machine and returns the CPU-seconds of one item (:class:`Measurement`), measured with the
process's CPU clock (:func:`cpu_seconds`), so that other jobs sharing the machine inflate
it far less than they would wall-clock time. Families import their simulators only inside
``measure``, so listing the parts of a thousand runs stays cheap.
"""

from __future__ import annotations

import json
import resource
import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Measurement:
    """What one measurement found."""

    cpu_s_per_item: float
    """CPU-seconds of one item on this machine."""
    detail: str
    """What was timed, in words (``300 env steps: 0.39 CPU-s``)."""


@dataclass(frozen=True)
class CostPart:
    """One kind of work a run does, with its count and its cost class."""

    name: str
    """What an item is: ``env step``, ``learner cycle``, ``classifier iteration``."""
    key: Mapping[str, Any]
    """The cost class: every setting that changes the CPU-seconds of one item, as JSON
    values. Parts of one family with the same ``name`` and ``key`` share a measurement."""
    items: float
    """How many items one run does."""
    measure: Callable[[], Measurement]
    """Times a few items of this class here (the family's own code at the run's sizes)."""
    parallel: bool = False
    """Whether the items spread over the CPUs the run reserves (environments stepped in
    subprocesses); False: they run in the run's own process, one after another."""
    shared: str | None = None
    """Runs whose part names the same ``shared`` value do these items once between them (a
    cache they share, such as the contour classifier of a seed): the plan counts them once."""

    @property
    def class_json(self) -> str:
        """The cost class as canonical JSON (how the store keys a measurement)."""
        return canonical_json(self.key)


def canonical_json(value: Mapping[str, Any]) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def cpu_seconds() -> float:
    """CPU-seconds of this process (every thread) and of its children that have ended
    (nanosecond clock for the process; ``os.times`` counts in 10 ms ticks)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def meter_env_cpu(vec: Any) -> list[float]:
    """Wrap ``vec.step_wait`` (an SB3 VecEnv) so that the CPU seconds spent stepping its envs
    add up in the returned one-element list (reset it to 0 to start a new span)."""
    env_cpu = [0.0]
    step_wait = vec.step_wait

    def timed_step_wait() -> Any:
        t0 = cpu_seconds()
        try:
            return step_wait()
        finally:
            env_cpu[0] += cpu_seconds() - t0

    vec.step_wait = timed_step_wait
    return env_cpu


def median_cpu_seconds(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """The median CPU-seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones
    (the median: a call slowed by another job's burst does not move it)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = cpu_seconds()
        fn()
        times.append(cpu_seconds() - t0)
    return statistics.median(times)


class single_torch_thread:  # noqa: N801  (a context manager, used like a function)
    """Run with one torch intra-op thread, as every run does (``WorkerConfig.torch_threads``);
    restores the previous count. Imports torch only when entered."""

    def __enter__(self) -> None:
        import torch

        self._threads = torch.get_num_threads()
        torch.set_num_threads(1)

    def __exit__(self, *exc: object) -> None:
        import torch

        torch.set_num_threads(self._threads)


def short_runs(run: Callable[..., None], job: Mapping[str, Any], settings_for: Callable[[int], Any],
               units: Callable[[Any], float], label: str = "run unit") -> Measurement:
    """CPU-seconds of one work unit from two short runs of the family's own ``run``
    (``settings_for(1)`` and ``settings_for(2)``, each in a temporary folder): the
    difference of their CPU times over the difference of their units, so that set-up
    (imports, building environments) cancels. Where noise hides the difference, the
    longer run's CPU time over its units (set-up included, an upper bound).

    ``job``: the :class:`~tactile_rl.families.base.Job` fields besides ``settings`` and
    the folders (``experiment``, ``family``, ``task``, ``seed``, ``budget``)."""
    import tempfile
    from pathlib import Path

    from tactile_rl.families.base import Job, MemoryRecorder

    measured = []
    for n in (1, 2):
        settings = settings_for(n)
        with tempfile.TemporaryDirectory(prefix="trl-plan-") as tmp:
            run_dir, cache_dir = Path(tmp) / "run", Path(tmp) / "cache"
            run_dir.mkdir()
            cache_dir.mkdir()
            t0 = cpu_seconds()
            run(Job(settings=settings, run_dir=run_dir, cache_dir=cache_dir, **job), MemoryRecorder())
            measured.append((cpu_seconds() - t0, float(units(settings))))
    (c1, u1), (c2, u2) = measured
    if c2 > c1 and u2 > u1:
        return Measurement((c2 - c1) / (u2 - u1), f"short runs of {u1:g} and {u2:g} {label}(s): {c1:.2f} and "
                                                  f"{c2:.2f} CPU-s, the difference per unit")
    return Measurement(c2 / max(u2, 1e-12), f"a short run of {u2:g} {label}(s): {c2:.2f} CPU-s, set-up included")
