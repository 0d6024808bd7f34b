"""The family contract: what the runner hands a study, and what the study hands back.

A family is a package under ``tactile_rl.families`` whose ``__init__`` defines
``FAMILY: Family``. Families never import the store or the runner: they receive a
:class:`Job` and a :class:`Recorder` and write metrics and artifacts through it.

Settings: each family declares one frozen dataclass (``Family.settings_type``);
the registry (``experiments.toml``) may set only that dataclass's fields, and the
resolved instance is stored whole with each run (``dataclasses.asdict``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

if TYPE_CHECKING:  # pandas loads only where frames are built: keeps `trl list` instant
    import pandas as pd

S = TypeVar("S")


@dataclass(frozen=True)
class Job:
    """One run as the family sees it."""

    experiment: str
    """Experiment id from the registry (``Q``, ``E4``, ``developed`` …)."""
    family: str
    """Family name (``contour``, ``tactile``, ``curricula``)."""
    task: str
    """Task the run works on (``bag`` for contour, ``Egg`` … for tactile)."""
    seed: int
    """Seed of every random source of the run."""
    budget: str
    """``tiny``, ``small`` or ``paper``."""
    settings: Any
    """The family's frozen settings dataclass, resolved for this experiment, task and budget."""
    run_dir: Path
    """A directory that belongs to this run alone (checkpoints, artifacts)."""
    cache_dir: Path
    """A directory shared by every run of the store, for artifacts several runs reuse
    (the contour classifier of a seed). Families lock what they write there."""
    resume_from: Path | None = None
    """The last checkpoint an earlier attempt of this run recorded, or None."""
    run_id: int = 0
    """The store's id of the run (for display only)."""


class Recorder(Protocol):
    """Where a family sends what it measures. Writes are batched by the implementation."""

    def log(self, step: int, values: Mapping[str, float]) -> None:
        """Record named scalar values at ``step`` (wall-clock seconds are added here)."""

    def artifact(self, kind: str, path: Path) -> None:
        """Record a file the run produced (``kind``: ``checkpoint``, ``classifier``, ``figure`` …).
        A ``checkpoint`` artifact is what a later attempt receives as ``Job.resume_from``."""

    def progress(self, step: int, total: int | None, label: str = "", **show: float) -> None:
        """Update the live display: current step of ``total`` and a few key values.
        Cheap to call often; implementations throttle."""


class MemoryRecorder:
    """A recorder that keeps everything in memory: for tests and notebooks."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, str, float, float]] = []
        self.artifacts: list[tuple[str, Path]] = []
        self.last_progress: tuple[int, int | None, str, dict[str, float]] | None = None
        self._t0 = time.perf_counter()

    def log(self, step: int, values: Mapping[str, float]) -> None:
        wall = time.perf_counter() - self._t0
        for key, value in values.items():
            self.rows.append((int(step), str(key), float(value), wall))

    def artifact(self, kind: str, path: Path) -> None:
        self.artifacts.append((kind, Path(path)))

    def progress(self, step: int, total: int | None, label: str = "", **show: float) -> None:
        self.last_progress = (step, total, label, dict(show))

    def frame(self) -> pd.DataFrame:
        """Metrics as the store returns them: columns ``step, key, value, wall_s``."""
        import pandas as pd

        return pd.DataFrame(self.rows, columns=["step", "key", "value", "wall_s"])


@dataclass(frozen=True)
class ReportData:
    """What a family's report functions receive: every finished run of the family.

    ``runs``: one row per run, columns ``run_id, experiment, task, seed, budget, status,
    settings`` (settings: dict). ``metrics``: long format, columns ``run_id, step, key,
    value, wall_s``; only the keys the family asked for in ``Family.report_keys`` (all
    keys when that is None). ``artifacts``: columns ``run_id, kind, path``.
    ``source``: a one-line provenance string (store URL) to print on every table/figure.
    """

    runs: pd.DataFrame
    metrics: pd.DataFrame
    artifacts: pd.DataFrame
    source: str

    def by_budget(self, experiments: Iterable[str] | None = None) -> list[tuple[str, ReportData]]:
        """The data split by budget, in budget order: each table and figure covers one budget.

        ``experiments`` keeps only those experiments' runs (and their metrics and
        artifacts); a budget left without runs is dropped. Returns ``[(budget, part)]``
        where ``part`` is a :class:`ReportData` of the same shape as ``self``.

        Example::

            for budget, part in data.by_budget(["Q", "CLUP"]):
                tables.append(table_trials(part))   # one "Table 5 (tiny)" per budget
        """
        runs = self.runs
        if experiments is not None:
            runs = runs[runs["experiment"].isin(list(experiments))]
        out: list[tuple[str, ReportData]] = []
        for budget in sorted(runs["budget"].unique()):
            part = runs[runs["budget"] == budget]
            ids = set(part["run_id"])
            metrics = self.metrics[self.metrics["run_id"].isin(ids)]
            # A hand-built ReportData may carry an empty artifacts frame without columns.
            artifacts = (
                self.artifacts[self.artifacts["run_id"].isin(ids)]
                if "run_id" in self.artifacts.columns
                else self.artifacts
            )
            out.append((str(budget), ReportData(part, metrics, artifacts, self.source)))
        return out

    def joined(self, experiments: Iterable[str] | None = None) -> pd.DataFrame:
        """The metrics with their run's ``experiment, task, seed, budget`` attached.

        Columns ``run_id, step, key, value, wall_s, experiment, task, seed, budget``, one
        row per metric row (``key`` as plain ``str``, so filters and groupings see only
        the keys present). ``experiments`` keeps only those experiments' rows.

        Example::

            joined = data.joined(["E1", "E2"])
            success = joined[joined["key"] == "test/success_rate"]
            curve = median_iqr(success, x="step", y="value", group="seed")
        """
        runs = self.runs
        if experiments is not None:
            runs = runs[runs["experiment"].isin(list(experiments))]
        metrics = self.metrics.copy()
        metrics["key"] = metrics["key"].astype(str)
        return metrics.merge(runs[["run_id", "experiment", "task", "seed", "budget"]], on="run_id", how="inner")

    def provenance(self, experiments: Iterable[str] | None = None) -> str:
        """``experiments E1, E2 · budget tiny · seeds 0–4 · store sqlite:///results.db``."""
        runs = self.runs
        if experiments is not None:
            runs = runs[runs["experiment"].isin(list(experiments))]
        exps = ", ".join(sorted(runs["experiment"].unique(), key=_natural_key))
        budgets = ", ".join(sorted(runs["budget"].unique()))
        seeds = sorted(int(s) for s in runs["seed"].unique())
        seed_text = _compact_ranges(seeds)
        return f"experiments {exps} · budget {budgets} · seeds {seed_text} · store {self.source}"


def _natural_key(text: str) -> tuple[tuple[int, int | str], ...]:
    """Sort key that puts E2 before E10."""
    import re

    return tuple((0, int(part)) if part.isdigit() else (1, part) for part in re.split(r"(\d+)", text) if part)


def _compact_ranges(values: list[int]) -> str:
    """``[0, 1, 2, 4]`` → ``0–2, 4``."""
    if not values:
        return "none"
    parts: list[str] = []
    start = prev = values[0]
    for v in [*values[1:], None]:
        if v is not None and v == prev + 1:
            prev = v
            continue
        parts.append(f"{start}" if start == prev else f"{start}–{prev}")
        if v is not None:
            start = prev = v
    return ", ".join(parts)


@dataclass(frozen=True)
class ReportTable:
    """A table a report prints: ours beside the paper's, with where it came from."""

    title: str
    frame: pd.DataFrame
    provenance: str
    note: str = ""


@dataclass(frozen=True)
class Family:
    """A study, as the runner and the reports see it."""

    name: str
    settings_type: type
    """Frozen dataclass of the family's settings (the registry's keys)."""
    run: Callable[[Job, Recorder], None] | None
    """Execute one run; None while the family cannot run yet (listed as not runnable)."""
    tables: Callable[[ReportData], list[ReportTable]] | None = None
    figures: Callable[[ReportData, Path, str], list[Path]] | None = None
    """``figures(data, out_dir, fmt)`` writes files and returns their paths."""
    report_keys: tuple[str, ...] | None = None
    """Metric keys (or ``prefix*`` patterns) the reports read; None means all."""
    tasks: tuple[str, ...] = field(default=())
    """Every task the family knows; the registry may only name these."""

    @property
    def runnable(self) -> bool:
        return self.run is not None


def lazy(target: str) -> Callable[..., Any]:
    """``lazy("pkg.module:function")``: a function that imports its module on first call.

    Family ``__init__`` modules use it so that torch, MuJoCo or PyBullet load only when a
    run or a report is made, never when the registry is read.
    """
    module_name, _, attr = target.partition(":")

    def call(*args: Any, **kwargs: Any) -> Any:
        import importlib

        return getattr(importlib.import_module(module_name), attr)(*args, **kwargs)

    call.__name__ = attr
    call.__qualname__ = f"lazy({target})"
    return call


def resolve_settings(settings: Any, settings_type: type[S]) -> S:
    """A run's settings as the family's dataclass ``settings_type``.

    The runner hands families the dataclass itself; a mapping of its fields (a stored
    run's JSON, a notebook's dict) is accepted too and built into one, so that the
    dataclass's own checks run. Anything else is a ``TypeError``.

    Example: ``settings = resolve_settings(job.settings, ContourSettings)``.
    """
    if isinstance(settings, settings_type):
        return settings
    if isinstance(settings, Mapping):
        return settings_type(**settings)
    raise TypeError(f"expected {settings_type.__name__}, got {type(settings).__name__}")
