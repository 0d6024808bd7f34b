"""``trl plan``: what a study costs before it is queued — CPU-hours per run and in total,
and the wall-clock on a given cluster.

Cost model. A family lists what one run does as cost parts (``Family.costs``,
``families/costs.py``): items (env steps, learner cycles, classifier iterations), how many
of them, and their **cost class** — the settings that change what one item costs. A run
costs ``Σ items × CPU-seconds per item``. The CPU-seconds per item come from:

1. finished runs in the store with the very same settings (experiment, task, budget and
   settings hash): the median wall-clock of their last attempt × the CPUs they reserved;
   else
2. the store's cost measurements (``store/cost_measurements.py``): one of the class taken
   earlier on this machine (hostname, CPU model, OS) with this package version; else
3. a measurement now: ``CostPart.measure()`` times a few items with the family's own code
   at the run's sizes on the process's CPU clock, and the plan stores it for the next plan.

So a plan measures each class once, however many runs share it (tactile: 8 env classes and
5 learner classes for E1–E11 × 4 tasks), and the next plan measures nothing. A family
without ``costs`` gets one part per experiment and task, measured by two short runs
(``Family.short_settings(settings, n)`` at n = 1 and 2; the difference cancels set-up).

A run's wall-clock is its serial parts plus its parallel parts (``CostPart.parallel``: env
steps in subprocesses) over its CPUs (``Family.resources``). The cluster's wall-clock packs
every run onto ``nodes × cpus_per_node`` (:func:`pack`); runs that need more CPUs than a
node has are named instead, and the CPU-hours are given all the same.

Everything scales linearly with the items, measured items cost what they cost early in a
run (replay buffers fill, episodes change as agents learn), and a run's set-up (imports,
building environments: seconds) is not counted, so a plan is an estimate for long runs:
``docs/results.md`` compares one with measured epochs.
"""

from __future__ import annotations

import functools
import heapq
import json
import math
import os
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime
from typing import TYPE_CHECKING, Any

from tactile_rl.errors import TrlError
from tactile_rl.families import get_family
from tactile_rl.families.base import run_resources, run_work
from tactile_rl.families.costs import CostPart, Measurement, short_runs
from tactile_rl.specs import RunKey, settings_from_json
from tactile_rl.store import RunInfo, RunStatus, Store

if TYPE_CHECKING:
    from tactile_rl.store.cost_measurements import Machine


class PlanError(TrlError, ValueError):
    """A plan cannot be made (bad cluster size, a family that cannot run)."""


@dataclass
class ClassCost:
    """One cost class a plan used, and where its CPU-seconds per item came from."""

    index: int
    """Its number in the plan's output (``#1`` …)."""
    family: str
    part: str
    cost_class: str
    """Canonical JSON."""
    cpu_s_per_item: float
    detail: str
    source: str
    """``measured now`` or ``cached``."""
    measured_at: datetime | None = None
    machine: str = ""
    package_version: str = ""
    git_revision: str | None = None
    load_average: float | None = None
    items: float = 0.0
    """Items of this class in the whole plan."""

    @property
    def cpu_hours(self) -> float:
        return self.items * self.cpu_s_per_item / 3600.0

    def as_json(self) -> dict[str, Any]:
        return {
            "index": self.index, "family": self.family, "part": self.part, "cost_class": json.loads(self.cost_class),
            "cpu_s_per_item": self.cpu_s_per_item, "items": self.items, "cpu_hours": self.cpu_hours,
            "source": self.source, "measured_at": self.measured_at.isoformat() + "Z" if self.measured_at else None,
            "machine": self.machine, "package_version": self.package_version, "git_revision": self.git_revision,
            "load_average": self.load_average, "detail": self.detail,
        }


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
    fits: bool
    """Whether a run fits on one node (its CPUs ≤ the node's)."""
    basis: str
    classes: tuple[int, ...] = ()
    """The cost classes its runs used (``ClassCost.index``)."""

    def as_json(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment, "task": self.task, "budget": self.budget, "runs": self.runs,
            "cpus_per_run": self.cpus_per_run, "units_per_run": self.units_per_run,
            "cpu_hours_per_run": self.cpu_hours_per_run, "cpu_hours": self.cpu_hours,
            "wall_hours_per_run": self.wall_hours_per_run, "fits_on_a_node": self.fits, "basis": self.basis,
            "measurements": list(self.classes),
        }


@dataclass(frozen=True)
class Plan:
    rows: list[PlanRow]
    nodes: int
    cpus_per_node: int
    wall_hours: float | None
    """Projected wall-clock of the runs that fit on a node, on ``nodes × cpus_per_node``
    (greedy packing); None when no run fits."""
    measurements: list[ClassCost] = field(default_factory=list)
    machine: str = ""
    unknown_runs: int = 0
    """Runs left out of ``rows``: a plan made ``cached_only`` found neither finished runs of their
    settings nor a cached measurement of every class they need."""

    @property
    def cpu_hours(self) -> float:
        return sum(r.cpu_hours for r in self.rows)

    @property
    def too_large(self) -> list[PlanRow]:
        """Rows whose runs need more CPUs than a node has."""
        return [r for r in self.rows if not r.fits]

    def as_json(self) -> dict[str, Any]:
        large = self.too_large
        return {
            "cpu_hours": self.cpu_hours, "cpu_days": self.cpu_hours / 24, "nodes": self.nodes,
            "cpus_per_node": self.cpus_per_node, "wall_hours": self.wall_hours,
            "runs_too_large": sum(r.runs for r in large),
            "cpus_per_node_needed": max((math.ceil(r.cpus_per_run) for r in self.rows), default=1),
            "machine": self.machine, "rows": [r.as_json() for r in self.rows],
            "measurements": [c.as_json() for c in self.measurements],
        }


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


def cost_parts(key: RunKey) -> list[CostPart]:
    """The cost parts of one run: its family's ``costs``, else one part for the whole run
    (its work units), timed by short runs (:func:`~tactile_rl.families.costs.short_runs`)."""
    fam = get_family(key.family)
    settings = settings_from_json(key.family, key.settings)
    declared = getattr(fam, "costs", None)
    if declared is not None:
        return list(declared(key.task, settings))
    units = run_work(fam, settings)
    shorten = getattr(fam, "short_settings", None)
    job = {"experiment": key.experiment, "family": key.family, "task": key.task, "seed": key.seed, "budget": key.budget}
    measure = functools.partial(short_runs, fam.run, job,
                                (lambda n: shorten(settings, n)) if shorten is not None else (lambda n: settings),
                                functools.partial(run_work, fam))
    class_key = {"experiment": key.experiment, "task": key.task, "settings": key.settings_hash}
    return [CostPart("run unit", class_key, units, measure, parallel=True)]


def finished_runs(store: Store | None, family: str) -> dict[tuple[str, str, str, str], list[RunInfo]]:
    """Done runs of ``family`` by (experiment, task, budget, settings hash)."""
    out: dict[tuple[str, str, str, str], list[RunInfo]] = {}
    if store is None:
        return out
    for r in store.list_runs(family=family):
        if r.status == RunStatus.DONE and r.started_at is not None and r.finished_at is not None:
            out.setdefault((r.experiment, r.task, r.budget, r.settings_hash), []).append(r)
    return out


def _seconds(run: RunInfo) -> float:
    assert run.started_at is not None and run.finished_at is not None
    return (run.finished_at - run.started_at).total_seconds()


@dataclass
class _RunCost:
    key: RunKey
    cpus: float
    units: float
    cpu_s: float = 0.0
    wall_s: float = 0.0
    basis: str = ""
    classes: list[int] = field(default_factory=list)


def make_plan(keys: Sequence[RunKey], store: Store | None, nodes: int, cpus_per_node: int,
              log: Callable[[str], None] = lambda _: None, *, remeasure: bool = False,
              cached_only: bool = False) -> Plan:
    """The plan of ``keys`` (and the runs they need) on ``nodes × cpus_per_node`` CPUs,
    measuring the cost classes the store does not hold yet (all with ``remeasure``) and
    storing what it measures. With ``cached_only`` it measures nothing (no simulator starts):
    runs it has no finished runs or cached measurements for are left out and counted in
    ``Plan.unknown_runs``.

    In three steps: each run's cost from finished runs of its settings, else its cost parts
    (:func:`_run_costs`); each cost class those parts need, cached or measured now
    (:func:`_class_costs`); the runs' costs from their classes (:func:`_priced`). Then
    rows per experiment, task and budget (:func:`_plan_rows`) and the runs packed onto nodes."""
    from tactile_rl.store.cost_measurements import this_machine

    if nodes < 1 or cpus_per_node < 1:
        raise PlanError(f"--nodes and --cpus-per-node must be at least 1, got {nodes} and {cpus_per_node}")
    machine = this_machine()
    runs, parts_of = _run_costs(keys, store)
    classes = _class_costs(runs, parts_of, store, machine, log, remeasure, cached_only)
    unknown = _priced(runs, parts_of, classes)
    runs = [rc for i, rc in enumerate(runs) if i not in unknown]
    fitting = [(rc.wall_s / 3600.0, rc.cpus) for rc in runs if rc.cpus <= cpus_per_node]
    wall = pack(fitting, nodes, cpus_per_node) if fitting else None
    return Plan(_plan_rows(runs, cpus_per_node), nodes, cpus_per_node, wall,
                sorted(classes.values(), key=lambda c: c.index), machine.describe(), len(unknown))


def _run_costs(keys: Sequence[RunKey], store: Store | None) -> tuple[list[_RunCost], dict[int, list[CostPart]]]:
    """Every run of ``keys`` and the runs they need, with its CPUs and work; its cost measured
    by finished runs of the same settings (the median wall-clock × CPUs) where the store has
    some, else its cost parts (index into the runs → parts) for the classes to price."""
    runs: list[_RunCost] = []
    finished: dict[str, dict[tuple[str, str, str, str], list[RunInfo]]] = {}
    parts_of: dict[int, list[CostPart]] = {}
    for key in with_needs(keys):
        fam = get_family(key.family)
        settings = settings_from_json(key.family, key.settings)
        rc = _RunCost(key, run_resources(fam, settings)["CPU"], run_work(fam, settings))
        if key.family not in finished:
            finished[key.family] = finished_runs(store, key.family)
        done = finished[key.family].get((key.experiment, key.task, key.budget, key.settings_hash), [])
        seconds = [_seconds(r) for r in done if _seconds(r) > 0]
        if seconds:
            rc.wall_s = statistics.median(seconds)
            rc.cpu_s = rc.wall_s * rc.cpus
            rc.basis = f"measured: {len(seconds)} finished run(s) of these settings (wall-clock × CPUs)"
        else:
            parts_of[len(runs)] = cost_parts(key)
        runs.append(rc)
    return runs, parts_of


def _class_costs(runs: list[_RunCost], parts_of: dict[int, list[CostPart]], store: Store | None, machine: Machine,
                 log: Callable[[str], None], remeasure: bool, cached_only: bool
                 ) -> dict[tuple[str, str, str], ClassCost]:
    """Every cost class the parts need, numbered in order of first use: cached, else measured
    now (once) and stored; with ``cached_only`` a class not cached is left out. ``log`` gets one
    ``measuring …`` line per family and part before its first measurement, saying how many
    cost classes of it are measured (the classes themselves are in the plan's table)."""
    from tactile_rl import __version__
    from tactile_rl.store.cost_measurements import add_measurement, find_measurements
    from tactile_rl.store.store import git_revision

    revision = git_revision()
    cached = {} if store is None or remeasure else find_measurements(store, machine, __version__)
    classes: dict[tuple[str, str, str], ClassCost] = {}
    to_measure: dict[tuple[str, str], set[str]] = {}
    for i, parts in parts_of.items():
        for part in parts:
            if (runs[i].key.family, part.name, part.class_json) not in cached and not cached_only:
                to_measure.setdefault((runs[i].key.family, part.name), set()).add(part.class_json)
    announced: set[tuple[str, str]] = set()
    for i, parts in parts_of.items():
        family = runs[i].key.family
        for part in parts:
            ident = (family, part.name, part.class_json)
            if ident in classes:
                continue
            info = cached.get(ident)
            if info is None and cached_only:
                continue
            if info is None:
                if (family, part.name) not in announced:
                    announced.add((family, part.name))
                    n = len(to_measure[(family, part.name)])
                    log(f"measuring {family} {part.name} on this machine: "
                        + (f"{n} cost classes …" if n > 1 else f"{compact(part.class_json)} …"))
                load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
                m: Measurement = part.measure()
                if store is not None:
                    info = add_measurement(store, family, part.name, part.class_json, m.cpu_s_per_item, m.detail,
                                           machine, __version__, revision, load)
                classes[ident] = ClassCost(len(classes) + 1, family, part.name, part.class_json, m.cpu_s_per_item,
                                           m.detail, "measured now", info.measured_at if info else None,
                                           machine.describe(), __version__, revision, load)
            else:
                classes[ident] = ClassCost(len(classes) + 1, family, part.name, part.class_json, info.cpu_s_per_item,
                                           info.detail, "cached", info.measured_at, info.machine.describe(),
                                           info.package_version, info.git_revision, info.load_average)
    return classes


def _priced(runs: list[_RunCost], parts_of: dict[int, list[CostPart]],
            classes: dict[tuple[str, str, str], ClassCost]) -> set[int]:
    """Price each run that has parts from its classes (a part ``shared`` by runs of a seed
    counted once), adding its items to the classes; returns the runs left unknown (a class
    missing)."""
    shared_done: set[tuple[str, str, int, str, str]] = set()
    unknown = {i for i, parts in parts_of.items()
               if any((runs[i].key.family, p.name, p.class_json) not in classes for p in parts)}
    for i, parts in parts_of.items():
        if i in unknown:
            continue
        rc = runs[i]
        serial = parallel = 0.0
        for part in parts:
            cc = classes[(rc.key.family, part.name, part.class_json)]
            if part.shared is not None:
                once = (rc.key.family, part.shared, rc.key.seed, part.name, part.class_json)
                if once in shared_done:
                    continue
                shared_done.add(once)
            cc.items += part.items
            part_s = part.items * cc.cpu_s_per_item
            if part.parallel:
                parallel += part_s
            else:
                serial += part_s
            if cc.index not in rc.classes:
                rc.classes.append(cc.index)
        rc.cpu_s = serial + parallel
        rc.wall_s = serial + parallel / max(rc.cpus, 1.0)
        rc.classes.sort()
        rc.basis = "priced: " + ", ".join(f"#{n}" for n in rc.classes)
    return unknown


def _plan_rows(runs: list[_RunCost], cpus_per_node: int) -> list[PlanRow]:
    """One row per (experiment, task, budget), in the order of its first run."""
    rows: list[PlanRow] = []
    groups: dict[tuple[str, str, str], list[_RunCost]] = {}
    for rc in runs:
        groups.setdefault((rc.key.experiment, rc.key.task, rc.key.budget), []).append(rc)
    for (experiment, task, budget), group in groups.items():
        n = len(group)
        cpu_h = sum(r.cpu_s for r in group) / 3600.0
        cpus = group[0].cpus
        bases = list(dict.fromkeys(r.basis for r in group))
        row_classes = tuple(sorted({c for r in group for c in r.classes}))
        if len(bases) > 1 and row_classes:
            bases = ["priced: " + ", ".join(f"#{c}" for c in row_classes)]
        rows.append(PlanRow(experiment, task, budget, n, cpus, group[0].units, cpu_h / n, cpu_h,
                            sum(r.wall_s for r in group) / 3600.0 / n, cpus <= cpus_per_node, "; ".join(bases),
                            row_classes))
    return rows


def pack(runs: Sequence[tuple[float, float]], nodes: int, cpus_per_node: int) -> float:
    """Wall-clock hours of ``(hours, CPUs)`` runs on ``nodes`` nodes of ``cpus_per_node`` CPUs:
    longest runs first, each started as soon as a node has its CPUs free (Ray's packing
    is no better than this greedy schedule; dependencies between runs are ignored). Every
    run must fit on a node."""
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
            if not ends:
                raise ValueError(f"a run of {pending[0][1]:g} CPUs fits on no node of {cpus_per_node}")
            now, node, cpus = heapq.heappop(ends)
            free[node] += cpus
    return max((t for t, _, _ in ends), default=now)


LONG_LOCAL_HOURS = 2.0
"""``trl run`` on this machine (not on Ray) says what it will cost, and asks on a terminal,
when its estimate is longer than this wall-clock."""


@dataclass(frozen=True)
class LocalEstimate:
    """What the runs of a command that are not done yet cost on this machine, from what the
    store already holds (:func:`local_estimate`)."""

    runs: int
    """Runs estimated."""
    unknown_runs: int
    """Runs left out: nothing in the store says what they cost."""
    from_finished: int
    """Runs estimated from finished runs of the same settings (the others: cached cost measurements)."""
    cpu_hours: float
    wall_hours: float
    """Hours on this machine: ``workers`` runs at a time, on ``cpus`` CPUs."""
    workers: int
    cpus: int

    def text(self) -> str:
        """``40 CPU-hours, about 20 h on this machine (2 workers, 2 CPUs) for 5 runs (…)``."""
        sources = []
        if self.from_finished:
            sources.append(f"finished runs of the same settings for {self.from_finished}")
        if self.from_finished < self.runs:
            sources.append(f"cached cost measurements (trl plan) for {self.runs - self.from_finished}")
        text = (f"{_num(self.cpu_hours)} CPU-hours, about {_hours_text(self.wall_hours)} on this machine "
                f"({self.workers} worker{'s' if self.workers != 1 else ''}, {self.cpus} CPUs) for "
                f"{self.runs} run(s); from {' and '.join(sources)}")
        if self.unknown_runs:
            text += f"; {self.unknown_runs} more run(s) have no estimate yet and are not counted"
        return text


def local_estimate(keys: Sequence[RunKey], store: Store, workers: int, *, force: bool = False,
                   cpus: int | None = None) -> LocalEstimate | None:
    """The runs of ``keys`` and the runs they need that are not done yet (``force``: ``keys``
    themselves also when done) as they would run here, ``workers`` at a time on ``cpus`` CPUs
    (default this machine's): a :func:`make_plan` made ``cached_only``, so from finished runs
    and cached cost measurements only; nothing is measured, no simulator starts. None when nothing
    is left to run or the store says nothing about what is.

    A run's wall-clock here is at least its CPU-hours over this machine's CPUs; the command's
    is its runs packed onto ``workers`` slots (:func:`pack`), and at least all its CPU-hours
    over the CPUs."""
    cpus = cpus or os.cpu_count() or 1

    def ident(k: RunKey) -> tuple[str, str, int, str, str]:
        return (k.experiment, k.task, k.seed, k.budget, k.settings_hash)

    done = {(r.experiment, r.task, r.seed, r.budget, r.settings_hash) for r in store.list_runs()
            if r.status == RunStatus.DONE}
    asked = {ident(k) for k in keys} if force else set()
    todo = [replace(k, needs=()) for k in with_needs(keys) if ident(k) not in done or ident(k) in asked]
    if not todo:
        return None
    plan = make_plan(todo, store, 1, cpus, cached_only=True)
    if not plan.rows:
        return None
    hours = [max(r.wall_hours_per_run, r.cpu_hours_per_run / cpus) for r in plan.rows for _ in range(r.runs)]
    wall = max(pack([(h, 1.0) for h in hours], 1, max(workers, 1)), plan.cpu_hours / cpus)
    finished = sum(r.runs for r in plan.rows if r.basis.startswith("measured"))
    return LocalEstimate(len(hours), plan.unknown_runs, finished, plan.cpu_hours, wall, workers, cpus)


def compact(cost_class: str) -> str:
    """``{"hand":"92 sensors","task":"Egg","batch_size":null}`` → ``hand=92 sensors, task=Egg``:
    a setting whose value is None (the default, not set) is left out of the name."""
    return ", ".join(f"{k}={v}" for k, v in json.loads(cost_class).items() if v is not None)


def wall_text(plan: Plan) -> str:
    """Where the wall-clock goes: the packed hours, and the runs that fit on no node."""
    large = plan.too_large
    need = max((math.ceil(r.cpus_per_run) for r in large), default=0)
    parts = []
    if plan.wall_hours is not None:
        parts.append(f"{_hours_text(plan.wall_hours)} wall-clock" + (" for the runs that fit" if large else ""))
    if large:
        n = sum(r.runs for r in large)
        parts.append(f"{n} run(s) need up to {need} CPUs, more than a node's {plan.cpus_per_node}: no wall-clock "
                     f"for them (give --cpus-per-node ≥ {need})")
    return "; ".join(parts)


def summary_line(plan: Plan) -> str:
    return (f"total {_num(plan.cpu_hours)} CPU-hours ({_num(plan.cpu_hours / 24)} CPU-days); on {plan.nodes} node(s) × "
            f"{plan.cpus_per_node} CPUs: {wall_text(plan)}")


def source_text(c: ClassCost, revision: str | None = None) -> str:
    """``measured now`` or ``cached: measured 2026-12-16 16:30 UTC (code 0.1.0 @ 09b60dc, load 3.2)``."""
    when = f"{c.measured_at:%Y-%m-%d %H:%M} UTC" if c.measured_at else "?"
    code = c.package_version + (f" @ {c.git_revision}" if c.git_revision else "")
    load = f", load {c.load_average:.1f}" if c.load_average is not None else ""
    text = "measured now" if c.source == "measured now" else f"cached: measured {when}"
    text += f" (code {code}{load})"
    if c.source == "cached" and revision and c.git_revision and c.git_revision != revision:
        text += f"; code now at {revision}"
    return text


def _num(x: float) -> str:
    return number_text(x)


def number_text(x: float) -> str:
    """A number as ``trl plan`` prints it, never in exponent notation: from 100 up whole, with
    thousands separators (``1,750``), below it 3 significant digits (``12.3``, ``0.000118``)."""
    if not math.isfinite(x):
        return str(x)
    if abs(x) >= 100:
        return f"{x:,.0f}"
    if x == 0:
        return "0"
    decimals = max(0, 2 - math.floor(math.log10(abs(x))))
    text = f"{x:.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def _hours_text(hours: float) -> str:
    return f"{_num(hours / 24)} days" if hours >= 48 else f"{_num(hours)} h"
