"""``trl plan``: what a study costs before it is queued — CPU-hours per run and in total,
and the wall-clock on a given cluster.

Cost model. A family states the size of a run in its own work units (``Family.work``:
tactile training cycles, curricula timesteps, synthetic steps) and the CPUs a run keeps
busy (``Family.resources``). A run's cost is ``CPU-seconds per unit × units``; the
CPU-seconds per unit are measured:

1. from the finished runs of the same experiment and task in the store (the same budget
   first, else any budget: wall seconds of the run's last attempt × its CPUs / its units;
   the median over runs), else
2. from two short calibration runs that ``plan`` performs itself, in a temporary folder,
   on this machine (``Family.calibration(settings, n)`` gives their settings: the run's own
   network, batch and worker sizes, n = 1 and 2 units); the difference of their times is a
   unit's cost with the set-up (imports, building environments) cancelled. It says so.

Both assume a run's cost grows linearly with its units and that a run with N CPUs
(environment processes) runs N times faster than with one; neither is exact (replay
buffers fill, episodes lengthen as agents learn), so a plan is an estimate, not a promise.
"""

from __future__ import annotations

import heapq
import math
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tactile_rl.families import get_family
from tactile_rl.families.base import Job, MemoryRecorder, run_resources, run_work
from tactile_rl.specs import RunKey, settings_from_json
from tactile_rl.store import RunInfo, RunStatus, Store


@dataclass(frozen=True)
class Throughput:
    cpu_s_per_unit: float
    """CPU-seconds one work unit costs."""
    basis: str
    """Where it comes from: ``measured: …`` or ``calibrated: …``."""


@dataclass(frozen=True)
class PlanRow:
    """One experiment on one task at one budget."""

    experiment: str
    task: str
    budget: str
    runs: int
    cpus_per_run: float
    """CPUs one run reserves (``Family.resources``)."""
    units_per_run: float
    """Work units of one run (``Family.work``)."""
    cpu_hours_per_run: float
    cpu_hours: float
    wall_hours_per_run: float
    """Hours one run takes with its CPUs."""
    basis: str

    def as_json(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment, "task": self.task, "budget": self.budget, "runs": self.runs,
            "cpus_per_run": self.cpus_per_run, "cpu_hours_per_run": self.cpu_hours_per_run,
            "cpu_hours": self.cpu_hours, "wall_hours_per_run": self.wall_hours_per_run, "basis": self.basis,
        }


@dataclass(frozen=True)
class Plan:
    rows: list[PlanRow]
    nodes: int
    cpus_per_node: int
    wall_hours: float
    """Projected wall-clock of every run on ``nodes × cpus_per_node`` (greedy packing)."""

    @property
    def cpu_hours(self) -> float:
        return sum(r.cpu_hours for r in self.rows)


class PlanError(ValueError):
    """A plan cannot be made (a run that fits on no node, a family that cannot run)."""


def with_needs(keys: Sequence[RunKey]) -> list[RunKey]:
    """``keys`` and every run they need (E11 needs E4), each once, needs first."""
    out: dict[tuple[str, str, int, str, str], RunKey] = {}

    def add(key: RunKey) -> None:
        for need in key.needs:
            add(need)
        out.setdefault((key.experiment, key.task, key.seed, key.budget, key.settings_hash), key)

    for key in keys:
        add(key)
    return list(out.values())


def measured_throughput(store: Store | None, family: str, experiment: str, task: str, budget: str) -> Throughput | None:
    """CPU-seconds per unit from finished runs of ``experiment`` on ``task`` (same budget first)."""
    if store is None:
        return None
    runs = [r for r in store.list_runs(family=family)
            if r.experiment == experiment and r.task == task and r.status == RunStatus.DONE
            and r.started_at is not None and r.finished_at is not None]
    same = [r for r in runs if r.budget == budget]
    chosen = same or runs
    if not chosen:
        return None
    fam = get_family(family)
    rates = []
    for r in chosen:
        settings = settings_from_json(family, r.settings)
        seconds = _seconds(r)
        units = run_work(fam, settings)
        if seconds > 0 and units > 0:
            rates.append(seconds * run_resources(fam, settings)["CPU"] / units)
    if not rates:
        return None
    budgets = ", ".join(sorted({r.budget for r in chosen}))
    return Throughput(statistics.median(rates), f"measured: {len(rates)} finished run(s) at {budgets}")


def _seconds(run: RunInfo) -> float:
    assert run.started_at is not None and run.finished_at is not None
    return (run.finished_at - run.started_at).total_seconds()


def calibrate(key: RunKey, log: Callable[[str], None]) -> Throughput:
    """Time short runs of ``key``'s settings on this machine (``Family.calibration`` at 1 and
    2 units): the difference is the cost of a unit without the run's set-up."""
    fam = get_family(key.family)
    if fam.run is None:
        raise PlanError(f"{key.experiment} ({key.family}) cannot run yet, so it cannot be calibrated")
    settings = settings_from_json(key.family, key.settings)
    shorten = getattr(fam, "calibration", None)
    if shorten is None:
        seconds, units, cpus = _time_run(key, settings, log)
        return Throughput(seconds * cpus / max(units, 1e-12),
                          f"calibrated: a {seconds:.1f} s run here (no finished runs in the store)")
    (t1, u1, c1), (t2, u2, c2) = (_time_run(key, shorten(settings, n), log) for n in (1, 2))
    if t2 > t1 and u2 > u1:
        return Throughput((t2 * c2 - t1 * c1) / (u2 - u1),
                          f"calibrated: short runs of {u1:g} and {u2:g} unit(s) here took {t1:.1f} and {t2:.1f} s "
                          "(no finished runs in the store)")
    # Noise larger than a unit (a loaded machine): the longer run, set-up included, as a bound.
    return Throughput(t2 * c2 / max(u2, 1e-12),
                      f"calibrated: a {t2:.1f} s run of {u2:g} unit(s) here, set-up included (no finished runs in the store)")


def _time_run(key: RunKey, settings: Any, log: Callable[[str], None]) -> tuple[float, float, float]:
    """(seconds, work units, CPUs) of one run of ``settings`` in a temporary folder."""
    fam = get_family(key.family)
    assert fam.run is not None
    units = run_work(fam, settings)
    log(f"calibrating {key.experiment}/{key.task}/{key.budget}: a short run of {units:g} work unit(s) on this machine …")
    with tempfile.TemporaryDirectory(prefix="trl-plan-") as tmp:
        job = Job(experiment=key.experiment, family=key.family, task=key.task, seed=key.seed,
                  budget=key.budget, settings=settings, run_dir=Path(tmp) / "run", cache_dir=Path(tmp) / "cache")
        job.run_dir.mkdir()
        job.cache_dir.mkdir()
        t0 = time.perf_counter()
        fam.run(job, MemoryRecorder())
        seconds = time.perf_counter() - t0
    return seconds, units, run_resources(fam, settings)["CPU"]


def make_plan(keys: Sequence[RunKey], store: Store | None, nodes: int, cpus_per_node: int,
              log: Callable[[str], None] = lambda _: None,
              calibrator: Callable[[RunKey, Callable[[str], None]], Throughput] = calibrate) -> Plan:
    """The plan of ``keys`` (and the runs they need) on ``nodes × cpus_per_node`` CPUs."""
    if nodes < 1 or cpus_per_node < 1:
        raise PlanError(f"--nodes and --cpus-per-node must be at least 1, got {nodes} and {cpus_per_node}")
    groups: dict[tuple[str, str, str], list[RunKey]] = {}
    for key in with_needs(keys):
        groups.setdefault((key.experiment, key.task, key.budget), []).append(key)
    rows: list[PlanRow] = []
    durations: list[tuple[float, float]] = []  # (wall hours, CPUs) of every run
    for (experiment, task, budget), group in groups.items():
        first = group[0]
        fam = get_family(first.family)
        settings = settings_from_json(first.family, first.settings)
        cpus = run_resources(fam, settings)["CPU"]
        if cpus > cpus_per_node:
            raise PlanError(f"{experiment}/{task} at {budget}: a run needs {cpus:g} CPUs but a node has "
                            f"{cpus_per_node}; give --cpus-per-node ≥ {math.ceil(cpus)}")
        rate = measured_throughput(store, first.family, experiment, task, budget) or calibrator(first, log)
        units = run_work(fam, settings)
        cpu_h = rate.cpu_s_per_unit * units / 3600.0
        wall_h = cpu_h / cpus
        rows.append(PlanRow(experiment, task, budget, len(group), cpus, units, cpu_h, cpu_h * len(group), wall_h, rate.basis))
        durations.extend((wall_h, cpus) for _ in group)
    return Plan(rows, nodes, cpus_per_node, pack(durations, nodes, cpus_per_node))


def pack(runs: Sequence[tuple[float, float]], nodes: int, cpus_per_node: int) -> float:
    """Wall-clock hours of ``(hours, CPUs)`` runs on ``nodes`` nodes of ``cpus_per_node`` CPUs:
    longest runs first, each started as soon as a node has its CPUs free (Ray's packing
    is no better than this greedy schedule; dependencies between runs are ignored)."""
    pending = sorted(runs, key=lambda r: -r[0])
    free = [float(cpus_per_node)] * nodes
    ends: list[tuple[float, int, float]] = []  # (time, node, cpus) of running runs
    now = 0.0
    while pending:
        started = False
        for i, (hours, cpus) in enumerate(pending):
            node = next((n for n in range(nodes) if free[n] >= cpus), None)
            if node is not None:
                free[node] -= cpus
                heapq.heappush(ends, (now + hours, node, cpus))
                del pending[i]
                started = True
                break
        if not started:
            now, node, cpus = heapq.heappop(ends)
            free[node] += cpus
    return max((t for t, _, _ in ends), default=now)


def summary_line(plan: Plan) -> str:
    return (f"total {_num(plan.cpu_hours)} CPU-hours ({_num(plan.cpu_hours / 24)} CPU-days); on {plan.nodes} node(s) × "
            f"{plan.cpus_per_node} CPUs: {_hours_text(plan.wall_hours)} wall-clock")


def _num(x: float) -> str:
    return f"{x:,.0f}" if x >= 100 else f"{x:.3g}"


def _hours_text(hours: float) -> str:
    return f"{_num(hours / 24)} days" if hours >= 48 else f"{_num(hours)} h"


def rows_json(plan: Plan) -> list[Mapping[str, Any]]:
    return [r.as_json() for r in plan.rows]
