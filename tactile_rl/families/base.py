"""The family contract: what the runner hands a study, and what the study hands back.

A family is a package under ``tactile_rl.families`` whose ``__init__`` defines
``FAMILY: Family``. Families never import the store or the runner: they receive a
:class:`Job` and a :class:`Recorder` and write metrics and artifacts through it.

Settings: each family declares one frozen dataclass (``Family.settings_type``);
the registry (``experiments.toml``) may set only that dataclass's fields, and the
resolved instance is stored whole with each run (``dataclasses.asdict``).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

from tactile_rl.errors import TrlError

if TYPE_CHECKING:  # pandas loads only where frames are built: keeps `trl list` instant
    import pandas as pd

    from tactile_rl.families.costs import CostPart

S = TypeVar("S")

DEFAULT_BUDGETS: tuple[str, ...] = ("tiny", "small", "paper")
"""The budgets, in order, of a registry that declares none (its top-level ``budgets``):
``tiny`` (seconds; CI), ``small`` (minutes on a laptop), ``paper`` (the papers' settings)."""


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
    """One of the registry's budgets (``tiny``, ``small``, ``paper`` where it declares none)."""
    settings: Any
    """The family's frozen settings dataclass, resolved for this experiment, task and budget."""
    run_dir: Path
    """A directory that belongs to this run alone (checkpoints, artifacts)."""
    cache_dir: Path
    """A directory shared by every run of the store (``runs/_cache``), for a plug-in's
    artifacts several runs reuse; a family locks what it writes there. No built-in family
    uses it: what one run makes for others is its own run, handed over by ``needs``
    (contour's classifier, tactile E4 → E11)."""
    resume_from: Path | None = None
    """The last checkpoint an earlier attempt of this run recorded, or None."""
    run_id: int = 0
    """The store's id of the run (for display only)."""
    needs: Mapping[str, Path | None] = field(default_factory=dict)
    """The runs this one needs (the registry's ``needs``), done before it started:
    experiment id → that run's final checkpoint (None if it recorded none)."""
    stop_at: int | None = None
    """The run's stop point (``trl run/queue --stop-at N``), in the family's
    ``Family.stop_unit``: train no further than N (epochs done, chain timesteps), save, and
    raise :class:`StopPointReached`; the run stays resumable. None: to the end."""
    checkpoint_every_s: float = 0.0
    """Wall-clock seconds between the run's checkpoints at least (``--checkpoint-minutes``;
    ``families/loop.py`` ``Checkpoints``); 0: after every epoch or chunk."""


class StopPointReached(Exception):
    """A run reached its stop point (``Job.stop_at``) and saved what a resume needs: the runner
    records it as ``stopped``, not done. Raised by the shared loop (``families/loop.py``)."""

    def __init__(self, mark: int) -> None:
        super().__init__(f"stopped at its stop point ({mark})")
        self.mark = mark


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


KEEP_CHECKPOINTS = 2
"""Checkpoints a run keeps: the newest and the one a resume falls back to."""


def checkpoint_path(run_dir: Path, index: int) -> Path:
    """Where a family writes its ``index``-th checkpoint (an epoch, a chunk of steps): a new
    file each time, ``run_dir/checkpoint-<index>.ckpt`` (the format: ``families/checkpoint.py``).

    A resumed attempt starts from the last *recorded* checkpoint that verifies and first
    deletes the metric rows after the mark recorded with it. Overwriting one path every
    time would let a crash between writing the file and recording it resume from a newer
    file than its mark says, and lose that epoch's metrics. So: write to a new name and
    record it (``recorder.artifact("checkpoint", path)``); the runner then keeps the two
    newest checkpoints (the previous one is the fallback when the newest is damaged) and
    removes the older ones, locally and in run storage.
    """
    return run_dir / f"checkpoint-{index:08d}.ckpt"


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
        """Keep it, and prune older checkpoint files as the runner does (the two newest stay),
        so a family's tests see the run folder a real run leaves."""
        from tactile_rl.families.checkpoint import checkpoint_index, prune_checkpoints

        self.artifacts.append((kind, Path(path)))
        if kind == "checkpoint" and checkpoint_index(Path(path)) is not None:
            prune_checkpoints(Path(path), KEEP_CHECKPOINTS)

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
    ``budgets``: the registry's budgets in its order, which :meth:`by_budget` and
    :meth:`provenance` follow (a stored budget the registry no longer declares comes last).
    ``superseded``: runs left out because their experiment, task and budget have newer runs
    of other settings (``report.build.newest_settings``), the same columns as ``runs``;
    :meth:`provenance` counts them.
    ``attempts``: every attempt of the runs, columns ``run_id, number, started_at, ended_at,
    status`` (``Store.attempts_frame``: when each ran, so a report can tell which runs ran
    side by side); None where the data were built without them.
    ``options``: the family's report options (:class:`ReportOption`) by name, each chosen with
    ``trl report … --option NAME=VALUE`` or at its default; a name the family does not declare
    is absent (read them with :meth:`option`).
    """

    runs: pd.DataFrame
    metrics: pd.DataFrame
    artifacts: pd.DataFrame
    source: str
    budgets: tuple[str, ...] = DEFAULT_BUDGETS
    superseded: pd.DataFrame | None = None
    attempts: pd.DataFrame | None = None
    options: Mapping[str, str] = field(default_factory=dict)

    def option(self, name: str, declared: ReportOption) -> str:
        """The chosen value of the report option ``name`` (``declared``: the family's own
        declaration of it): its default where none was chosen. A value it does not take (set by
        hand on a ReportData built in code) is a :class:`~tactile_rl.errors.SpecError`."""
        from tactile_rl.errors import SpecError

        value = self.options.get(name, declared.default)
        if value not in declared.choices:
            raise SpecError(f"report option {name}={value!r}: choose one of {', '.join(declared.choices)}")
        return value

    def _budget_order(self, names: Iterable[str]) -> list[str]:
        """``names`` in the registry's budget order; budgets it does not declare after them,
        alphabetically."""
        rank = {b: i for i, b in enumerate(self.budgets)}
        return sorted({str(n) for n in names}, key=lambda b: (rank.get(b, len(rank)), b))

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
        for budget in self._budget_order(runs["budget"].unique()):
            part = runs[runs["budget"] == budget]
            ids = set(part["run_id"])
            metrics = self.metrics[self.metrics["run_id"].isin(ids)]
            # A hand-built ReportData may carry an empty artifacts frame without columns.
            artifacts = (
                self.artifacts[self.artifacts["run_id"].isin(ids)]
                if "run_id" in self.artifacts.columns
                else self.artifacts
            )
            older = self._superseded(experiments)
            if older is not None:
                older = older[older["budget"] == budget]
            attempts = None if self.attempts is None else self.attempts[self.attempts["run_id"].isin(ids)]
            out.append((budget, ReportData(part, metrics, artifacts, self.source, self.budgets, older, attempts,
                                           self.options)))
        return out

    def _superseded(self, experiments: Iterable[str] | None) -> pd.DataFrame | None:
        """The left-out runs of ``experiments`` (all where None)."""
        older = self.superseded
        if older is None or experiments is None:
            return older
        return older[older["experiment"].isin(list(experiments))]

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
        """``experiments E1, E2 · budget tiny · seeds 0–4 · store sqlite:///results.db``, and
        ``· unfinished runs, as they stand: 2 running`` where runs not done are in it, and
        ``· 3 runs of older settings left out`` where :attr:`superseded` holds some."""
        runs = self.runs
        if experiments is not None:
            runs = runs[runs["experiment"].isin(list(experiments))]
        exps = ", ".join(sorted(runs["experiment"].unique(), key=_natural_key))
        budgets = ", ".join(self._budget_order(runs["budget"].unique()))
        seeds = sorted(int(s) for s in runs["seed"].unique())
        seed_text = _compact_ranges(seeds)
        text = f"experiments {exps} · budget {budgets} · seeds {seed_text} · store {self.source}"
        if "status" in runs:
            unfinished = runs[runs["status"] != "done"]
            if len(unfinished):
                counts = unfinished["status"].value_counts().sort_index()
                text += " · unfinished runs, as they stand: " + ", ".join(
                    f"{n} {status}" for status, n in counts.items())
        older = self._superseded(experiments)
        if older is not None and len(older):
            older = older[older["budget"].isin(runs["budget"].unique())]
            if len(older):
                text += f" · {len(older)} run{'s' if len(older) != 1 else ''} of older settings left out"
        return text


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


class RunFn(Protocol):
    """``run(job, recorder)``: execute one run, writing through ``recorder``; raise on failure."""

    def __call__(self, job: Job, recorder: Recorder, /) -> None: ...


class TablesFn(Protocol):
    """``tables(data)``: the family's tables from its finished runs."""

    def __call__(self, data: ReportData, /) -> list[ReportTable]: ...


class FiguresFn(Protocol):
    """``figures(data, out_dir, fmt)``: write the family's figures, return their paths."""

    def __call__(self, data: ReportData, out_dir: Path, fmt: str, /) -> list[Path]: ...


@dataclass(frozen=True)
class ReportOption:
    """A choice a family's report takes that is no run's setting: it changes how the stored
    runs are read, never a run (so it stays out of the runs' settings and their identity).
    ``trl report tables|figures|html --option NAME=VALUE`` sets it; the tables, figures and
    analyses read it as ``data.option(NAME, OPTION)``.

    Example: ``ReportOption(("centred", "trailing"), "centred", "where the five-epoch median
    window sits")`` (the tactile report's ``smoothing``)."""

    choices: tuple[str, ...]
    default: str
    help: str
    """One line: what it chooses (``trl report --help`` and the error for a bad value name it)."""

    def __post_init__(self) -> None:
        if self.default not in self.choices:
            raise ValueError(f"ReportOption: default {self.default!r} is not one of {self.choices}")


@dataclass(frozen=True)
class Analysis:
    """A named analysis of a family's runs, beside its tables and figures: a question of the
    study that the paper's tables do not answer (the tactile ``headline``: E1 vs E2 on
    BlockRotateXYZ, as far as the runs have got).

    A family declares its analyses in ``families/<name>/analyses.py`` as ``ANALYSES: dict[str,
    Analysis]`` (name → analysis; the name is what ``--only`` takes, a safe name) and names
    that mapping lazily, ``Family(analyses=lazy("….analyses:ANALYSES"))``. ``trl report
    tables`` and ``trl report figures`` draw every analysis with the family's own tables and
    figures; ``--only NAME`` draws just that one. Each part receives the same
    :class:`ReportData` as the family's ``tables`` / ``figures`` (done runs, and with
    ``--include-unfinished`` the others as they stand), and like them covers one budget per
    table or figure, each carrying ``data.provenance(...)``.
    """

    description: str
    """One line: what it shows and which runs it reads (``trl report`` names it where it
    finds nothing to draw)."""
    tables: TablesFn | None = None
    """``tables(data)``: its tables; None if it draws none."""
    figures: FiguresFn | None = None
    """``figures(data, out_dir, fmt)``: writes its figures, returns their paths; None if none."""
    report_keys: tuple[str, ...] = ()
    """Metric keys (or ``prefix*`` patterns) it reads, added to the family's
    ``report_keys`` in the store's filter (declared beside the code that reads them)."""


Analyses = Mapping[str, Analysis]
"""A family's named analyses: name → :class:`Analysis`, in the order reports draw them."""


@runtime_checkable
class FamilyContract(Protocol):
    """What the runner, the registry and the reports need of a study.

    :class:`Family` is the ready-made implementation every built-in family uses; a
    plug-in may provide any object with these attributes. :func:`check_family` checks an
    object against it (types, the settings dataclass, task names, entry-point signatures).

    Optional, read with ``getattr`` so an object without them still meets the contract:
    ``analyses`` (:class:`Analysis` by name, or a :class:`Lazy` naming that mapping; read
    through :func:`analyses_of`), ``report_options`` (:class:`ReportOption` by name; read
    through :func:`report_options_of`), and :class:`Family`'s run-planning hooks
    (``resources``, ``work``, ``short_settings``, ``check_task``, ``costs``).
    """

    @property
    def name(self) -> str:
        """The family's registry name (``contour``); a safe folder name."""

    @property
    def settings_type(self) -> type:
        """Frozen dataclass of the family's settings; every field has a default."""

    @property
    def run(self) -> RunFn:
        """Execute one run."""

    @property
    def tables(self) -> TablesFn | None:
        """Build the family's tables; None if it has none."""

    @property
    def figures(self) -> FiguresFn | None:
        """Write the family's figures; None if it has none."""

    @property
    def report_keys(self) -> tuple[str, ...] | Lazy | None:
        """Metric keys (or ``prefix*`` patterns) the reports read; None means all. A
        :class:`Lazy` names the report module's declaration (``lazy("pkg.report:REPORT_KEYS")``),
        imported when a report is made; :func:`report_keys_of` reads either form."""

    @property
    def tasks(self) -> tuple[str, ...]:
        """Every task the family knows; the registry may only name these."""

    @property
    def summary_keys(self) -> tuple[tuple[str, str], ...]:
        """What the run summary shows of a stored run: ``(label, metric key)`` pairs, each
        shown as the key's last value (what the run showed live when it ended)."""


@dataclass(frozen=True)
class Family:
    """A study, as the runner and the reports see it (implements :class:`FamilyContract`)."""

    name: str
    settings_type: type
    """Frozen dataclass of the family's settings (the registry's keys)."""
    run: RunFn
    """Execute one run: ``run(job, recorder)``."""
    tables: TablesFn | None = None
    figures: FiguresFn | None = None
    """``figures(data, out_dir, fmt)`` writes files and returns their paths."""
    report_keys: tuple[str, ...] | Lazy | None = None
    """Metric keys (or ``prefix*`` patterns) the reports read; None means all. The built-in
    families declare them in their report module, beside the code that reads them, and name
    that declaration lazily: ``lazy("tactile_rl.families.contour.report:REPORT_KEYS")``."""
    tasks: tuple[str, ...] = field(default=())
    """Every task the family knows; the registry may only name these."""
    summary_keys: tuple[tuple[str, str], ...] = ()
    """``(label, metric key)`` pairs the run summary shows for a run finished earlier
    (``(("reward", "learning/cumulative_reward"),)``): the values its last progress showed."""
    report_options: Mapping[str, ReportOption] = field(default_factory=dict)
    """Choices its report takes (:class:`ReportOption` by name; ``trl report … --option
    NAME=VALUE``), none by default."""
    analyses: Analyses | Lazy | None = None
    """Named analyses beside the tables and figures (:class:`Analysis`; ``trl report …
    --only NAME``), named lazily in a package: ``lazy("….analyses:ANALYSES")``; None: none."""
    resources: Callable[[Any], Mapping[str, float]] | None = None
    """What one run needs, from its settings, in Ray's resource names (``{"CPU": 19}``);
    None: one CPU. The Ray executor reserves it, so that runs are packed onto nodes."""
    work: Callable[[Any], float] | None = None
    """The size of a run in the family's own work units (training cycles, env steps), from
    its settings: ``trl plan`` scales a measured seconds-per-unit by it."""
    short_settings: Callable[[Any, int], Any] | None = None
    """``short_settings(settings, n)``: short settings of about ``n`` work units at the run's
    own per-unit cost. ``trl plan`` times n = 1 and n = 2 when the store holds no finished
    run to measure, and takes the difference (set-up costs cancel); None: it times the
    settings themselves. Used only by families without ``costs``."""
    check_task: Callable[[str, Any], None] | None = None
    """``check_task(task, settings)``: raise ``ValueError`` naming the fault when resolved
    settings cannot serve ``task`` (curricula: a one-phase task whose ``phases`` differ).
    The registry calls it for every experiment, task and budget when it loads, so the
    mismatch is a one-line error then, not a failed run."""
    check_needs: Callable[[str, Any, Mapping[str, Any]], None] | None = None
    """``check_needs(task, settings, needed)``: raise ``ValueError`` naming the fault when the
    runs a run needs (``needed``: experiment id → its settings, resolved for the same task and
    budget) cannot serve it (curricula: a chain that continues a phase-1 run trained
    otherwise). The registry calls it at load for every experiment with ``needs``."""
    stop_unit: str | None = None
    """What ``--stop-at N`` counts for this family's runs (``"epochs"``, ``"timesteps"``), which
    its training loop honours through ``Job.stop_at``; None: its runs have no stop points and
    the CLI refuses ``--stop-at`` for them."""
    costs: Callable[[str, Any], Sequence[CostPart]] | None = None
    """``costs(task, settings)``: one run's cost parts, each with its cost class (the
    settings that change what one item costs) and a way to time a few items
    (``families/costs.py``). ``trl plan`` measures each class once, keeps it in the store
    and reuses it; None: ``short_settings``' short runs, one class per experiment and task."""


def run_resources(family: object, settings: Any) -> dict[str, float]:
    """``{"CPU": n, …}`` that one run of ``family`` with ``settings`` reserves: the family's
    optional ``resources(settings)`` over a default of one CPU (any contract object)."""
    needs = {"CPU": 1.0}
    declared = getattr(family, "resources", None)
    if declared is not None:
        needs.update({k: float(v) for k, v in declared(settings).items()})
    return needs


def report_options_of(family: object) -> Mapping[str, ReportOption]:
    """The report options ``family`` declares (any contract object; none where it has none)."""
    return getattr(family, "report_options", None) or {}


def run_work(family: object, settings: Any) -> float:
    """Work units of one run (the family's optional ``work(settings)``; else 1 per run)."""
    declared = getattr(family, "work", None)
    return float(declared(settings)) if declared is not None else 1.0


SAFE_NAME = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]*")
"""Names that become folder names (families, experiment ids, tasks): letters, digits,
``_``, ``-`` and ``.``, not starting with ``.`` — so no name can climb out of a folder."""


class FamilyError(TrlError, TypeError):
    """An object offered as a family does not meet :class:`FamilyContract`."""


class Lazy:
    """``Lazy("pkg.module:function")``: a function that imports its module on first call.

    Family ``__init__`` modules use it (through :func:`lazy`) so that torch, MuJoCo or
    PyBullet load only when a run or a report is made, never when the registry is read.
    ``resolve()`` imports and returns the target itself (to inspect its signature); the
    target may be a value too (a report module's ``REPORT_KEYS``: :func:`report_keys_of`).
    """

    def __init__(self, target: str) -> None:
        module_name, sep, attr = target.partition(":")
        if not sep or not module_name or not attr:
            raise ValueError(f"lazy target {target!r} must read 'package.module:function'")
        self.target = target
        self.__name__ = attr
        self.__qualname__ = f"lazy({target})"

    def resolve(self) -> Any:
        import importlib

        module_name, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module_name), attr)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.resolve()(*args, **kwargs)

    def __repr__(self) -> str:
        return self.__qualname__


def lazy(target: str) -> Lazy:
    """``lazy("pkg.module:function")``: see :class:`Lazy`."""
    return Lazy(target)


_CALLABLES: tuple[tuple[str, int], ...] = (("run", 2), ("tables", 1), ("figures", 3))
"""Each callable of the contract and how many positional arguments it is called with."""


def check_family(family: object, name: str | None = None, *, resolve_lazy: bool = False) -> FamilyContract:
    """``family`` if it meets :class:`FamilyContract`, else :class:`FamilyError` naming what is wrong.

    Checks the attributes and their types, that ``settings_type`` is a frozen dataclass
    whose fields all have defaults (the registry starts from them), that ``name`` and
    every task are safe folder names, and that ``run`` / ``tables`` / ``figures`` accept
    the contract's positional arguments; its optional ``analyses``, a mapping of safe names
    to :class:`Analysis` whose parts accept the same arguments as the family's own (a lazy
    mapping only with ``resolve_lazy``). ``name``: the name it was registered under,
    which must equal ``family.name``. ``resolve_lazy`` imports :class:`Lazy` targets to
    check their signatures too (slow: it loads the family's simulator).
    """
    label = f"family {name or getattr(family, 'name', family)!r}"
    if not isinstance(family, FamilyContract):
        wanted = ("name", "settings_type", "run", "tables", "figures", "report_keys", "tasks", "summary_keys")
        missing = [a for a in wanted if not hasattr(family, a)]
        raise FamilyError(f"{label}: {type(family).__name__} lacks {', '.join(missing)}; "
                          "define FAMILY = tactile_rl.families.base.Family(...)")
    problems: list[str] = []
    if not isinstance(family.name, str) or not SAFE_NAME.fullmatch(family.name):
        problems.append(f"name {family.name!r} is not a safe name (letters, digits, _ - .)")
    elif name is not None and family.name != name:
        problems.append(f"registered as {name!r} but its name is {family.name!r}")
    problems += _settings_type_problems(family.settings_type)
    problems += _declaration_problems(family, resolve_lazy)
    for attr, n_args in _CALLABLES:
        problems += _callable_problems(attr, getattr(family, attr), n_args, resolve_lazy)
    problems += _analyses_problems(getattr(family, "analyses", None), resolve_lazy)
    if problems:
        raise FamilyError(f"{label}: " + "; ".join(problems))
    return family


def _settings_type_problems(st: object) -> list[str]:
    """A frozen dataclass whose every field has a default, or what it is not."""
    import dataclasses

    if not (isinstance(st, type) and dataclasses.is_dataclass(st)):
        return [f"settings_type {st!r} is not a dataclass"]
    problems = []
    if not st.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        problems.append(f"settings_type {st.__name__} is not frozen (@dataclass(frozen=True))")
    no_default = [f.name for f in dataclasses.fields(st)
                  if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if no_default:
        problems.append(f"settings {', '.join(no_default)} of {st.__name__} have no default")
    return problems


def _declaration_problems(family: FamilyContract, resolve_lazy: bool) -> list[str]:
    """What is wrong with the family's data: ``tasks``, ``report_keys`` (imported with
    ``resolve_lazy`` where lazy) and ``summary_keys``."""
    problems: list[str] = []
    tasks = family.tasks
    if not isinstance(tasks, tuple) or not tasks:
        problems.append(f"tasks must be a non-empty tuple of names, got {tasks!r}")
    else:
        bad = [t for t in tasks if not isinstance(t, str) or not SAFE_NAME.fullmatch(t)]
        if bad:
            problems.append(f"tasks {bad!r} are not safe names (letters, digits, _ - ., not starting with .)")
    keys = family.report_keys
    if isinstance(keys, Lazy) and resolve_lazy:
        try:
            keys = keys.resolve()
        except (ImportError, AttributeError) as exc:
            problems.append(f"report_keys = {keys!r} cannot be loaded ({exc})")
            keys = None
    if keys is not None and not isinstance(keys, Lazy) and not _is_keys(keys):
        problems.append(f"report_keys must be None or a tuple of str, got {keys!r}")
    pairs = family.summary_keys
    if not (isinstance(pairs, tuple) and all(isinstance(p, tuple) and len(p) == 2 and all(isinstance(x, str) for x in p)
                                             for p in pairs)):
        problems.append(f"summary_keys must be a tuple of (label, metric key) pairs, got {pairs!r}")
    return problems


def _callable_problems(attr: str, fn: Any, n_args: int, resolve_lazy: bool) -> list[str]:
    """``fn`` (the family's ``attr``) can be called with ``n_args`` positional arguments, or
    what is wrong; only ``run`` may not be None. A :class:`Lazy` is imported to check it only
    with ``resolve_lazy``."""
    import inspect

    if fn is None:
        return ["run is None; a family needs run(job, recorder)"] if attr == "run" else []
    if not callable(fn):
        return [f"{attr} is not callable"]
    if isinstance(fn, Lazy):
        if not resolve_lazy:
            return []
        try:
            fn = fn.resolve()
        except (ImportError, AttributeError) as exc:
            return [f"{attr} = {fn!r} cannot be loaded ({exc})"]
    try:
        signature = inspect.signature(fn)
    except ValueError:
        return []  # no signature to inspect (a builtin): trust it
    try:
        signature.bind(*range(n_args))
    except TypeError:
        params = ", ".join(signature.parameters)
        return [f"{attr}({params}) cannot be called with {n_args} positional argument(s)"]
    return []


def _analyses_problems(analyses: object, resolve_lazy: bool) -> list[str]:
    """What is wrong with a family's ``analyses``: None, a :class:`Lazy` (imported and checked
    only with ``resolve_lazy``) or a mapping of safe names to analyses, each drawing tables,
    figures or both through callables that take the contract's arguments."""
    if analyses is None or (isinstance(analyses, Lazy) and not resolve_lazy):
        return []
    if isinstance(analyses, Lazy):
        try:
            analyses = analyses.resolve()
        except (ImportError, AttributeError) as exc:
            return [f"analyses = {analyses!r} cannot be loaded ({exc})"]
    if not isinstance(analyses, Mapping):
        return [f"analyses must be a mapping of name → Analysis, got {type(analyses).__name__}"]
    problems: list[str] = []
    for name, analysis in analyses.items():
        label = f"analyses[{name!r}]"
        if not isinstance(name, str) or not SAFE_NAME.fullmatch(name):
            problems.append(f"analysis name {name!r} is not a safe name (letters, digits, _ - .)")
            continue
        if not all(hasattr(analysis, a) for a in ("tables", "figures")):
            problems.append(f"{label} is a {type(analysis).__name__}, not an Analysis(description, tables, figures)")
            continue
        if analysis.tables is None and analysis.figures is None:
            problems.append(f"{label} draws nothing: give it tables, figures or both")
        for attr, n_args in (("tables", 1), ("figures", 3)):
            problems += _callable_problems(f"{label}.{attr}", getattr(analysis, attr), n_args, resolve_lazy)
        keys = getattr(analysis, "report_keys", ())
        if not _is_keys(keys):
            problems.append(f"{label}.report_keys must be a tuple of str, got {keys!r}")
    return problems


def analyses_of(family: object) -> dict[str, Analysis]:
    """``family``'s named analyses (its optional ``analyses``, a :class:`Lazy` declaration
    imported), name → :class:`Analysis` in declaration order; empty where it has none.
    A declaration that is not a mapping is a :class:`FamilyError`."""
    declared = getattr(family, "analyses", None)
    if isinstance(declared, Lazy):
        declared = declared.resolve()
    if declared is None:
        return {}
    if not isinstance(declared, Mapping):
        raise FamilyError(f"family {getattr(family, 'name', family)!r}: analyses must be a mapping of "
                          f"name → Analysis, got {type(declared).__name__}")
    return {str(name): analysis for name, analysis in declared.items()}


def _is_keys(keys: object) -> bool:
    return isinstance(keys, tuple) and all(isinstance(k, str) for k in keys)


def report_keys_of(family: object) -> tuple[str, ...] | None:
    """The metric keys ``family``'s reports read (``report_keys``), a :class:`Lazy`
    declaration imported: a tuple of exact keys and ``prefix*`` patterns, or None (all keys).
    A declaration that is not a tuple of str is a :class:`FamilyError`."""
    keys = getattr(family, "report_keys", None)
    if isinstance(keys, Lazy):
        keys = keys.resolve()
    if keys is not None and not _is_keys(keys):
        raise FamilyError(f"family {getattr(family, 'name', family)!r}: report_keys must be None "
                          f"or a tuple of str, got {keys!r}")
    return keys


def keys_filter(report_keys: Iterable[str] | None) -> Callable[[str], bool]:
    """A predicate: is a metric key one that ``report_keys`` asks for?

    ``report_keys`` as in :attr:`Family.report_keys`: exact keys and ``prefix*``
    patterns; None asks for every key. The store applies the same rule in SQL
    (``Store.metrics_frame(keys=...)``); tests use this to hand a report exactly what the
    store would. Example: ``frame[frame["key"].map(keys_filter(("cumulative_reward", "quarter/*")))]``.
    """
    if report_keys is None:
        return lambda key: True
    exact = {k for k in report_keys if not k.endswith("*")}
    prefixes = tuple(k[:-1] for k in report_keys if k.endswith("*"))
    return lambda key: key in exact or key.startswith(prefixes)


_CHOICE_FIELDS: dict[type, tuple[tuple[str, tuple[Any, ...]], ...]] = {}


def _choice_fields(settings_type: type) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    import dataclasses
    import typing

    if settings_type not in _CHOICE_FIELDS:
        hints = typing.get_type_hints(settings_type)
        _CHOICE_FIELDS[settings_type] = tuple(
            (f.name, typing.get_args(hints[f.name])) for f in dataclasses.fields(settings_type)
            if typing.get_origin(hints[f.name]) is typing.Literal)
    return _CHOICE_FIELDS[settings_type]


def check_choices(settings: Any) -> None:
    """Raise ``ValueError`` for a choice field (a ``Literal``) holding another value: what every
    settings dataclass's ``__post_init__`` calls first, so a settings object built outside the
    registry (a stored run's JSON, a notebook) is checked the same way the registry checks it."""
    for name, choices in _choice_fields(type(settings)):
        value = getattr(settings, name)
        if value not in choices:
            raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")


def as_settings(settings: Any, settings_type: type[S]) -> S:
    """A run's settings as the family's dataclass ``settings_type``: the one way from a mapping
    to a settings object (the registry's layered settings, a stored run's JSON, a notebook's
    dict all come through here).

    The dataclass itself is returned as it is; a mapping of its fields is built into one, its
    lists made tuples (JSON and TOML have no tuples; a tuple field compares and hashes as a
    tuple only then), so that the dataclass's own checks run (choices, ranges, the rules across
    fields: a ``ValueError`` naming the first fault). Anything else is a ``TypeError``.

    Example: ``settings = as_settings(job.settings, ContourSettings)``.
    """
    if isinstance(settings, settings_type):
        return settings
    if isinstance(settings, Mapping):
        return settings_type(**{k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()})
    raise TypeError(f"expected {settings_type.__name__}, got {type(settings).__name__}")
