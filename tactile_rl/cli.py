"""``trl`` — the command line. Thin: parse, call the library, print.

Domain errors (:class:`SpecError`, :class:`StoreError`, :class:`UsageError`,
:class:`FamilyError`) become a one-line message and exit code 2 in exactly one place,
:func:`main`.
Exit codes (docs/usage.md, "Exit codes"): 0 every run done, 1 a run failed, 2 bad input or a
store that cannot be opened or written, 3 nothing failed but not every run is done (in
progress under another worker, lost to another by fencing, a long run not started), 130
interrupted (Ctrl-C), 143 terminated (SIGTERM).
"""

from __future__ import annotations

import functools
import json
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal, TypeVar, overload

import typer
from rich.console import Console, RenderableType
from typer.core import TyperGroup

from tactile_rl import __version__
from tactile_rl.errors import TrlError

if TYPE_CHECKING:  # the CLI imports these on use, so that `trl --help` stays instant
    from typer._click.core import Command, Context  # the click that Typer ships and runs on

    from tactile_rl.runner.executor import Executor
    from tactile_rl.runner.views import Line
    from tactile_rl.specs import Registry, RunKey
    from tactile_rl.store import EnqueueResult, RunInfo, Store

T = TypeVar("T")
EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_NOT_DONE, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 3, 130, 143


class UsageError(TrlError, ValueError):
    """Bad input that is not about the registry or the store."""


@dataclass
class AppState:
    """Global options, carried on ``ctx.obj``."""

    db: str
    experiments: str | None
    runs_dir: str | None
    debug: bool
    console: Console

    def registry(self) -> Registry:
        from tactile_rl.specs import default_registry_path, load_registry

        return load_registry(default_registry_path(self.experiments))

    @property
    def shown_db(self) -> str:
        """``--db`` as it may be shown or recorded: its password masked (``display_url``)."""
        from tactile_rl.store import display_url

        return display_url(self.db)

    @overload
    def store(self, *, must_exist: Literal[False] = False) -> Store: ...
    @overload
    def store(self, *, must_exist: bool) -> Store | None: ...

    def store(self, *, must_exist: bool = False) -> Store | None:
        """Open the store; with ``must_exist`` None where nothing is stored yet, and nothing
        created (``Store.open_existing``)."""
        from tactile_rl.store import Store

        return Store.open_existing(self.db) if must_exist else Store.open(self.db)

    def reader(self) -> Store | None:
        """The store for a command that only reads it (status, show, export, reports): None
        where nothing is stored yet; a SQLite file is opened read-only, so that a store this
        user cannot write (another's, a read-only mount) is read all the same."""
        from tactile_rl.store import Store

        return Store.open_existing(self.db, read_only=True)

    def runs_root(self) -> str:
        """Where run folders go (``runner.storage.runs_root``)."""
        from tactile_rl.runner.storage import runs_root

        return runs_root(self.runs_dir, self.db)


class _RootGroup(TyperGroup):
    """``trl``: notes a ``--help`` after the command, so that the root callback can fill the
    loaded registry's budgets, groups and families into that help (:func:`_registry_in_help`)."""

    def resolve_command(self, ctx: Context, args: list[str]) -> tuple[str | None, Command | None, list[str]]:
        name, command, rest = super().resolve_command(ctx, args)
        if "--help" in rest:
            ctx.meta["trl.registry_help"] = True
        return name, command, rest


app = typer.Typer(
    name="trl",
    cls=_RootGroup,
    help="Regenerate three tactile / sensor RL studies from one registry into one results database.\n\n"
    "Example: trl run contour --seeds 5 --budget paper && trl report tables",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
report_app = typer.Typer(help="Tables and figures of the papers, ours beside theirs, and a page per study (html).\n\nExample: trl report tables --format markdown", no_args_is_help=True)
app.add_typer(report_app, name="report")
checkpoint_app = typer.Typer(help="Checkpoints of stored runs.\n\nExample: trl checkpoint convert 3", no_args_is_help=True)
app.add_typer(checkpoint_app, name="checkpoint")


LOG_WIDTH = 10_000
"""The console width where output is not a terminal (a log, a pipe): wider than any table
trl prints, so a table prints at its full width (:func:`make_console`)."""


def make_console() -> Console:
    """Where the commands print: a terminal's own width, where rich wraps lines and fits
    tables; elsewhere (a log, a pipe) nothing is cut: lines print whole, however long (rich's
    ``soft_wrap``: no line breaks added), and tables at their full width (:data:`LOG_WIDTH`),
    so a log can be read by a program and holds every column of every table."""
    console = Console()
    if console.is_terminal:
        return console
    return Console(width=LOG_WIDTH, soft_wrap=True)


@app.callback()
def _root(
    ctx: typer.Context,
    db: Annotated[str, typer.Option("--db", envvar="TRL_DB", help="Store URL (any SQLAlchemy URL).")] = "sqlite:///results.db",
    experiments: Annotated[str | None, typer.Option("--experiments", envvar="TRL_EXPERIMENTS", help="Registry file; default ./experiments.toml, else the packaged copy.")] = None,
    runs_dir: Annotated[str | None, typer.Option("--runs-dir", envvar="TRL_RUNS", help="Folder for run directories; default runs/ beside a SQLite store.")] = None,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks.")] = False,
) -> None:
    """Example: trl --db sqlite:///my.db status"""
    console = make_console()
    ctx.obj = AppState(db=db, experiments=experiments, runs_dir=runs_dir, debug=debug, console=console)
    if ctx.meta.get("trl.registry_help"):
        _registry_in_help(ctx.command, ctx.obj)


def _registry_in_help(command: Command, state: AppState) -> None:
    """``trl COMMAND --help``: add the loaded registry's budgets (in order), groups and the
    known families (plug-ins included) to the help of the options that take them. A registry
    that does not load keeps the generic wording; the command itself reports why."""
    from tactile_rl.families import known_families

    try:
        registry = state.registry()
        families = known_families()
    except TrlError:
        return
    extra = {"budget": f" This registry's, in order: {' | '.join(registry.budgets)}.",
             "ids": f" This registry's groups: {', '.join(registry.groups())}.",
             "family": f" Known here: {' | '.join(families)}."}
    commands = [command]
    while commands:
        cmd = commands.pop()
        commands.extend(getattr(cmd, "commands", {}).values())
        for param in cmd.params:
            if param.name in extra and hasattr(param, "help"):
                param.help = (param.help or "") + extra[param.name]


# ----------------------------------------------------------------- shared options
IdsArg = Annotated[list[str], typer.Argument(help="Experiment ids or groups (a family's name stands for its experiments); `trl list` shows both.", show_default=False)]
SeedsOpt = Annotated[int | None, typer.Option("--seeds", help="Run seeds 0 … N−1.")]
SeedOpt = Annotated[list[int] | None, typer.Option("--seed", help="Run this seed (repeatable).")]
BudgetOpt = Annotated[str, typer.Option("--budget", help="One of the budgets the registry declares; `trl list` shows them, in order.")]
TaskOpt = Annotated[list[str] | None, typer.Option("--task", help="Only this task (repeatable).")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Redo runs that are already done.")]
StopAtOpt = Annotated[int | None, typer.Option(
    "--stop-at", help="Stop each run at this point, resumable, in its family's unit (tactile: epochs done; "
                      "curricula: chain timesteps); the same runs continue later with a later --stop-at, "
                      "or without one to their end.", show_default=False)]
CheckpointMinutesOpt = Annotated[float, typer.Option(
    "--checkpoint-minutes", help="Write each run's checkpoint at most every M minutes of wall-clock (and at phase ends, "
                                 "stop points and the end) instead of after every epoch or chunk: for runs whose "
                                 "checkpoints grow to gigabytes (a crash then costs up to M minutes). 0: every epoch.",
    min=0.0)]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", metavar="KEY=VALUE",
    help="Override a setting for this command, repeatable: a TOML value (--set lr_actor=0.0005, --set "
         "'replay=\"pooled\"'; a bare word where the setting is a string: --set replay=pooled), one entry of a "
         "table setting by its dotted name (--set timesteps.reach=1000). Checked as the registry's settings are; "
         "applied last, to every experiment named, and part of the runs' settings and key.",
    show_default=False)]
WorkersOpt = Annotated[int, typer.Option("--workers", help="Worker processes on this machine (local executor), or the CPUs of a local Ray instance.")]


class ExecutorName(StrEnum):
    """Where runs execute."""

    local = "local"
    """Worker processes on this machine (the default)."""
    ray = "ray"
    """Ray tasks: a local Ray instance, or a cluster with --ray-address."""


ExecutorOpt = Annotated[ExecutorName, typer.Option("--executor", help="local (processes on this machine) | ray (a Ray cluster or local instance).")]
PidfileOpt = Annotated[Path | None, typer.Option("--pidfile", help="Write the worker's process id to this file while it runs (stop it with kill $(cat FILE)); refused while a running process holds the file.")]
RayAddressOpt = Annotated[str | None, typer.Option("--ray-address", envvar="TRL_RAY_ADDRESS", help="Ray cluster to join (auto, ray://head:10001, host:6379); none starts a local instance.")]
# trl report tables and trl report figures
FamilyOpt = Annotated[str | None, typer.Option("--family", help="Only this family (built in or plug-in); default every family.")]
UnfinishedOpt = Annotated[bool, typer.Option(
    "--include-unfinished",
    help="Also report runs not done yet (running, queued again, interrupted, failed), read as they stand; "
         "each table and figure then says how many.")]
TableFormatOpt = Annotated[str, typer.Option("--format", help="rich | markdown | csv | latex | json")]
FigureFormatOpt = Annotated[str, typer.Option("--format", help="png | pdf | svg")]
FiguresOutOpt = Annotated[Path, typer.Option("--out", help="Folder for the figure files.")]
SiteOutOpt = Annotated[Path, typer.Option("--out", help="Folder for the pages: index.html and a folder per study.")]
ReportOptionOpt = Annotated[list[str] | None, typer.Option(
    "--option", metavar="NAME=VALUE",
    help="A report option of a family, repeatable (the tactile report's: smoothing=centred|trailing, where "
         "the five-epoch median window sits); an unknown name or value is refused, naming the ones there are.")]
OnlyOpt = Annotated[str | None, typer.Option(
    "--only", metavar="NAME",
    help="Only this named analysis of a family (the tactile study's: headline), not the papers' own; "
         "an unknown name is refused, naming the ones there are.")]


def _seeds(seeds: int | None, seed: list[int] | None) -> list[int]:
    if seeds is not None and seed:
        raise UsageError("give either --seeds N or --seed S …, not both")
    if seed:
        if any(s < 0 for s in seed):
            raise UsageError(f"--seed must be a non-negative integer, got {min(seed)}")
        return list(dict.fromkeys(seed))
    n = 1 if seeds is None else seeds
    if n < 1:
        raise UsageError(f"--seeds must be at least 1, got {n}")
    return list(range(n))


OVERSUBSCRIBED = 4
"""``--workers`` above this many times the CPUs cannot be meant (a typo, a cluster's count):
refused without ``--yes``."""


def machine_cpus() -> int:
    """The CPUs this process may run on (its affinity: a container's or taskset's share)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _check_workers(workers: int, yes: bool, ray_address: str | None = None) -> None:
    """At least one worker; more than this machine's CPUs is said on stderr (the runs then share
    them, each slower), more than :data:`OVERSUBSCRIBED` × the CPUs refused unless ``--yes``.
    With ``--ray-address`` the workers are a cluster's, not this machine's: not counted here."""
    if workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    cpus = machine_cpus()
    if ray_address is not None or workers <= cpus:
        return
    if workers > OVERSUBSCRIBED * cpus and not yes:
        raise UsageError(f"--workers {workers} is more than {OVERSUBSCRIBED} × this machine's {cpus} CPU(s); give "
                         f"--yes to start that many anyway, or fewer: {cpus} use this machine whole")
    print(f"warning: --workers {workers} is more than this machine's {cpus} CPU(s): the runs share them, each "
          "slower, and finish no sooner", file=sys.stderr)


def _queue(
    state: AppState, ids: list[str], seeds: list[int], budget: str, tasks: list[str] | None, force: bool,
    confirm: Callable[[list[RunKey]], None] | None = None, stop_at: int | None = None,
    overrides: list[str] | None = None,
) -> tuple[Store, EnqueueResult, list[RunKey]]:
    """Validate everything, then enqueue: a bad request leaves the store untouched. ``confirm``
    sees the runs first (and may stop the command, then nothing is stored). ``stop_at``: the
    runs' stop point (``--stop-at``), refused for a family whose runs have none. ``overrides``:
    the command's ``--set KEY=VALUE`` (``specs.parse_overrides``)."""
    keys = _expand(state, ids, seeds, budget, tasks, overrides)
    if stop_at is not None:
        _check_stop_at(keys, stop_at)
    if confirm is not None:
        confirm(keys)
    store = state.store()
    _check_runs_dir(state)
    result = store.enqueue(keys, force=force, stop_at=stop_at)
    if result.skipped_stopped:
        state.console.print(f"{len(result.skipped_stopped)} run(s) already stopped at --stop-at {stop_at} or later, "
                            "left as they are.", soft_wrap=True)
    from tactile_rl.runner.views import changed_settings_lines

    _show(state, changed_settings_lines(result.changed_settings), soft_wrap=True)
    return store, result, keys


def _expand(state: AppState, ids: list[str], seeds: list[int], budget: str, tasks: list[str] | None,
            overrides: list[str] | None) -> list[RunKey]:
    """The run keys of a request, with its ``--set`` overrides layered last (``Registry.expand``)."""
    from tactile_rl.specs import parse_overrides

    return state.registry().expand(ids, seeds, budget, tasks, parse_overrides(overrides or []))


def _check_stop_at(keys: list[RunKey], stop_at: int) -> None:
    """``--stop-at`` needs a positive point and families whose training loop honours it."""
    from tactile_rl.families import get_family

    if stop_at < 1:
        raise UsageError(f"--stop-at must be at least 1, got {stop_at}")
    for family in sorted({k.family for k in keys}):
        if getattr(get_family(family), "stop_unit", None) is None:
            raise UsageError(f"--stop-at: the {family} family's runs have no stop points (its runs are short); "
                             "leave --stop-at out for its experiments")


def _show(state: AppState, items: Iterable[Line | RenderableType | None], soft_wrap: bool | None = None) -> None:
    """Print what ``runner.views`` built: each :class:`Line` as it says, tables as they are."""
    from tactile_rl.runner.views import Line

    for item in items:
        if isinstance(item, Line):
            state.console.print(item.text, markup=item.markup, highlight=item.highlight, style=item.style,
                                soft_wrap=soft_wrap)
        elif item is not None:
            state.console.print(item, soft_wrap=soft_wrap)


def _check_runs_dir(state: AppState) -> None:
    from tactile_rl.runner.storage import RunStorage

    RunStorage.of(state.runs_root()).check()


# ----------------------------------------------------------------------- commands
@app.command("list")
def list_cmd(ctx: typer.Context) -> None:
    """Every registered experiment: id, family, tasks, title; then the groups and the budgets.

    Example: trl list
    """
    from tactile_rl.runner.views import experiments_table, registry_lines

    state: AppState = ctx.obj
    registry = state.registry()
    _show(state, [experiments_table(registry), *registry_lines(registry)])


@app.command("run")
def run_cmd(
    ctx: typer.Context,
    ids: IdsArg,
    seeds: SeedsOpt = None,
    seed: SeedOpt = None,
    budget: BudgetOpt = "small",
    task: TaskOpt = None,
    workers: WorkersOpt = 1,
    force: ForceOpt = False,
    executor: ExecutorOpt = ExecutorName.local,
    ray_address: RayAddressOpt = None,
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Start a long local run without asking (its estimate is still printed), and more workers than 4 × this machine's CPUs.")] = False,
    stop_at: StopAtOpt = None,
    checkpoint_minutes: CheckpointMinutesOpt = 0.0,
    set_: SetOpt = None,
) -> None:
    """Queue the runs of experiments and execute them on a local worker pool or on Ray.

    Before a local run that the store's finished runs or cached cost measurements (trl plan) put
    above two hours on this machine, prints the estimate and, on a terminal, asks whether to
    start it (answering no stores nothing, exit 3); --yes does not ask.

    Example: trl run contour --seeds 5 --budget paper --workers 2
    Example: trl run E1 E2 --task BlockRotateXYZ --budget paper --stop-at 70  (later, without --stop-at: on to 300)
    Example: trl run E4 --task Egg --budget tiny --set hidden=64 --set replay=pooled
    Example: trl --db postgresql+psycopg://trl@db/trl run tactile --seeds 5 --budget paper --executor ray --ray-address auto
    """
    state: AppState = ctx.obj
    _check_workers(workers, yes, ray_address)
    confirm = functools.partial(_confirm_long_run, state, workers=workers, force=force, yes=yes) \
        if executor is ExecutorName.local else None
    with _make_executor(state, executor, ray_address, workers) as engine:  # refuses a bad setup before queuing
        store, result, keys = _queue(state, ids, _seeds(seeds, seed), budget, task, force, confirm, stop_at, set_)
        if result.skipped_done:
            state.console.print(f"{len(result.skipped_done)} run(s) already done, skipped (use --force to redo).")
        code = _execute(state, store, result.all_ids, engine, checkpoint_minutes)
    raise typer.Exit(code)


def _interactive() -> bool:
    """Whether a question can be asked: both standard input and output are a terminal."""
    return sys.stdin.isatty() and sys.stdout.isatty()


def _confirm_long_run(state: AppState, keys: list[RunKey], workers: int, force: bool, yes: bool) -> None:
    """Print the estimate of a local run longer than ``LONG_LOCAL_HOURS`` here, from what the
    store holds (never a new measurement); on a terminal without ``--yes``, ask whether to go on.
    No answer stops the command before anything is queued (exit 3: nothing failed, nothing done). Says nothing when the store
    holds nothing about these runs."""
    from tactile_rl.runner.plan import LONG_LOCAL_HOURS, PlanError, local_estimate

    store = state.reader()  # its estimate only reads
    if store is None:
        return
    try:
        estimate = local_estimate(keys, store, workers, force=force)
    except PlanError:
        return
    finally:
        store.close()
    if estimate is None or estimate.wall_hours <= LONG_LOCAL_HOURS:
        return
    state.console.print(f"[yellow]long run:[/] {estimate.text()}", highlight=False, soft_wrap=True)
    if yes or not _interactive():
        return
    if not typer.confirm("Start it?", default=False):
        state.console.print("not started: nothing queued. (--yes starts it without asking; --executor ray runs it on a cluster)")
        raise typer.Exit(EXIT_NOT_DONE)


@app.command("queue")
def queue_cmd(
    ctx: typer.Context,
    ids: IdsArg,
    seeds: SeedsOpt = None,
    seed: SeedOpt = None,
    budget: BudgetOpt = "small",
    task: TaskOpt = None,
    force: ForceOpt = False,
    stop_at: StopAtOpt = None,
    set_: SetOpt = None,
) -> None:
    """Queue runs without executing them; `trl worker` executes them.

    Example: trl queue E1 E2 --seeds 5 --budget tiny --task Egg
    Example: trl queue E1 E2 --seed 0 --budget paper --task BlockRotateXYZ --stop-at 70
    Example: trl queue phase1-all --budget tiny --set timesteps.reach=1000
    """
    state: AppState = ctx.obj
    _, result, _ = _queue(state, ids, _seeds(seeds, seed), budget, task, force, stop_at=stop_at, overrides=set_)
    state.console.print(
        f"queued {len(result.queued)} run(s); {len(result.skipped_done)} already done; "
        f"{len(result.skipped_active)} already queued or running"
    )


@app.command("worker")
def worker_cmd(
    ctx: typer.Context,
    workers: WorkersOpt = 1,
    executor: ExecutorOpt = ExecutorName.local,
    ray_address: RayAddressOpt = None,
    pidfile: PidfileOpt = None,
    checkpoint_minutes: CheckpointMinutesOpt = 0.0,
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Start more workers than 4 × this machine's CPUs without refusing.")] = False,
) -> None:
    """Claim and run queued runs until none are left.

    Example: trl worker --workers 2
    Example: nohup trl worker --workers 2 --pidfile worker.pid > worker.log 2>&1 &   (later: kill $(cat worker.pid))
    Example: trl --db postgresql+psycopg://trl@db/trl worker --executor ray --ray-address auto
    """
    from tactile_rl.runner.pidfile import holding

    state: AppState = ctx.obj
    _check_workers(workers, yes, ray_address)
    with holding(pidfile), _make_executor(state, executor, ray_address, workers) as engine:
        store = state.store()
        _check_runs_dir(state)
        code = _execute(state, store, None, engine, checkpoint_minutes)
    raise typer.Exit(code)


def _make_executor(state: AppState, executor: ExecutorName, ray_address: str | None, workers: int) -> Executor:
    """The executor, checked against the store and run storage before anything is queued."""
    from tactile_rl.runner.orchestrate import make_executor

    engine = make_executor(executor.value, workers, ray_address)
    engine.connect(state.db)
    return engine


def _execute(state: AppState, store: Store, run_ids: list[int] | None, engine: Executor,
             checkpoint_minutes: float = 0.0) -> int:
    """Run the queued runs among ``run_ids`` (all queued runs if None), then print a summary;
    returns the exit code :func:`~tactile_rl.runner.orchestrate.execute_runs` decided.
    ``checkpoint_minutes``: the runs' checkpoint cadence (``--checkpoint-minutes``)."""
    from tactile_rl.runner.orchestrate import execute_runs, summary_rows
    from tactile_rl.runner.progress import ProgressDisplay
    from tactile_rl.runner.views import Line, held_lines, outcome_line, summary_table
    from tactile_rl.runner.worker import WorkerConfig

    config = WorkerConfig(db_url=store.url, runs_root=state.runs_root(), checkpoint_every_s=checkpoint_minutes * 60)
    outcome = execute_runs(
        store, run_ids, engine,
        lambda total: ProgressDisplay(state.console, total_runs=total, live=state.console.is_terminal),
        config, on_held=lambda held: _show(state, held_lines(held), soft_wrap=True),
        on_gone=lambda lines: _show(state, [Line(f"[yellow]requeued:[/] {line}", highlight=False) for line in lines],
                                    soft_wrap=True),
    )
    if not outcome.queued:
        state.console.print("nothing to run: no queued runs.")
    summary = summary_rows(store, outcome.run_ids, outcome.values)
    _show(state, [summary_table(summary), outcome_line(outcome, store, given_runs=run_ids is not None)])
    return int(outcome.code)


@app.command("plan")
def plan_cmd(
    ctx: typer.Context,
    ids: IdsArg,
    seeds: SeedsOpt = None,
    seed: SeedOpt = None,
    budget: BudgetOpt = "small",
    task: TaskOpt = None,
    nodes: Annotated[int, typer.Option("--nodes", help="Nodes of the cluster to plan for.")] = 1,
    cpus_per_node: Annotated[int | None, typer.Option("--cpus-per-node", help="CPUs per node; default this machine's.")] = None,
    remeasure: Annotated[bool, typer.Option("--remeasure", help="Measure every cost class again (after a change to the code or the machine).")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output: one object (totals, rows, measurements).")] = False,
    set_: SetOpt = None,
) -> None:
    """What runs would cost: CPU-hours per run and in total, and the wall-clock on a cluster.

    Each cost class (the settings that change what a run's steps cost) is measured once on
    this machine, on the CPU clock, and kept in the store for the next plan; finished runs
    with the same settings are used as they are. The output lists the cost measurements it used.
    Nothing is queued.

    Example: trl plan tactile --seeds 5 --budget paper --nodes 8 --cpus-per-node 64
    """
    from tactile_rl.runner.plan import make_plan, summary_line
    from tactile_rl.runner.views import plan_tables
    from tactile_rl.store.store import git_revision

    state: AppState = ctx.obj
    keys = _expand(state, ids, _seeds(seeds, seed), budget, task, set_)
    per_node = cpus_per_node or os.cpu_count() or 1
    if nodes < 1 or per_node < 1:
        raise UsageError(f"--nodes and --cpus-per-node must be at least 1, got {nodes} and {per_node}")
    store = state.store()  # cost measurements are kept there
    log = (lambda text: print(text, file=sys.stderr)) if as_json else state.console.print
    try:
        plan = make_plan(keys, store, nodes, per_node, log=log, remeasure=remeasure)
    finally:
        store.close()
    if as_json:
        print(json.dumps(plan.as_json(), indent=2))
        return
    title = f"Plan: budget {budget}, {len({k.seed for k in keys})} seed(s), store {state.shown_db}"
    revision = git_revision() if plan.measurements else None  # which cached measurements older code took
    _show(state, [*plan_tables(plan, title, revision), summary_line(plan)])


@app.command("status")
def status_cmd(ctx: typer.Context, as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False) -> None:
    """Runs in the store by experiment, budget and status.

    Example: trl status --json
    """
    from tactile_rl.runner.views import gone_lines, held_lines, status_table
    from tactile_rl.runner.worker import WorkerConfig

    state: AppState = ctx.obj
    store = state.reader()
    rows = store.status_rows() if store else []
    lease_s = WorkerConfig.lease_s
    if as_json:
        held = store.held_runs(default_lease_s=lease_s) if store else []
        print(json.dumps({"store": state.shown_db, "runs": rows, "stale": [h.as_json() for h in held]}, indent=2))
        return
    if not rows:
        state.console.print(f"the store {state.shown_db} holds no runs yet.")
        return
    state.console.print(status_table(rows, f"Runs in {state.shown_db}"))
    assert store is not None  # it holds runs
    gone, gone_ids = gone_lines(store)
    held = [h for h in store.held_runs(default_lease_s=lease_s) if h.run_id not in gone_ids]
    _show(state, [*gone, *held_lines(held)], soft_wrap=True)


def _store_with_runs(state: AppState, runs: list[int] | None, flag: bool, usage: str, verb: str) -> Store:
    """The store of a command given either run ids or a flag (``usage`` says how), where it holds runs."""
    if bool(runs) == flag:
        raise UsageError(usage)
    store = state.store(must_exist=True)
    if store is None:
        raise UsageError(f"the store {state.shown_db} holds no runs yet; nothing to {verb}")
    return store


def _stored_runs(state: AppState, store: Store, ids: list[int]) -> dict[int, RunInfo]:
    """The runs with these ids; a usage error naming the ids the store does not hold."""
    found = {r.id: r for r in store.list_runs(list(dict.fromkeys(ids)))}
    missing = [i for i in ids if i not in found]
    if missing:
        raise UsageError(f"no run with id {', '.join(map(str, missing))} in {state.shown_db}; `trl status` lists what is stored")
    return found


@checkpoint_app.command("convert")
def checkpoint_convert_cmd(
    ctx: typer.Context,
    runs: Annotated[list[int] | None, typer.Argument(help="Run ids whose old checkpoints to convert.", show_default=False)] = None,
    every: Annotated[bool, typer.Option("--all", help="Every stored run that has an old checkpoint.")] = False,
) -> None:
    """Convert checkpoints written by trl before checkpoint files (folders with pickles) once,
    so their runs resume. Reading them unpickles them, which runs code: convert only
    checkpoints you trust (your own runs). Each becomes ``<folder>.ckpt`` and the store
    records it with its size and sha256; the old folder is then removed.

    Example: trl checkpoint convert 3 7  (or: trl checkpoint convert --all)
    """
    from tactile_rl.runner.legacy import convert_legacy_checkpoints

    state: AppState = ctx.obj
    store = _store_with_runs(state, runs, every, "give run ids or --all (e.g. trl checkpoint convert 3, "
                             "trl checkpoint convert --all)", "convert")
    found = _stored_runs(state, store, runs) if runs else {r.id: r for r in store.list_runs()}
    converted = 0
    for done in convert_legacy_checkpoints(store, found.values()):  # ConversionRefused: one line, exit 2
        state.console.print(f"run {done.run.id} {done.run.label}: {done.folder.name} → {done.file.name}",
                            highlight=False)
        converted += 1
    if not converted:
        state.console.print("nothing to convert: no old checkpoint folders among these runs.")


@app.command("requeue")
def requeue_cmd(
    ctx: typer.Context,
    runs: Annotated[list[int] | None, typer.Argument(help="Run ids (see trl status, trl show).", show_default=False)] = None,
    stale: Annotated[bool, typer.Option("--stale", help="Every running run whose worker has been silent for half its lease.")] = False,
) -> None:
    """Requeue runs by hand: a running run is taken from its worker (whose later writes the
    store refuses); a failed or interrupted run is queued again.

    Example: trl requeue 3 7  (or: trl requeue --stale)
    """
    from tactile_rl.runner.by_hand import requeue_refusal
    from tactile_rl.runner.views import requeue_lines
    from tactile_rl.runner.worker import WorkerConfig

    state: AppState = ctx.obj
    store = _store_with_runs(state, runs, stale, "give run ids or --stale (e.g. trl requeue 3 7, trl requeue --stale)",
                             "requeue")
    if stale:
        ids = [h.run_id for h in store.held_runs(default_lease_s=WorkerConfig.lease_s)]
        if not ids:
            state.console.print("no stale runs: every running run's worker is heartbeating.")
            return
    else:
        ids = list(dict.fromkeys(runs or []))
        found = _stored_runs(state, store, ids)
        refused = requeue_refusal([found[i] for i in ids])
        if refused:
            raise UsageError(refused)
    before = {r.id: r for r in store.list_runs(ids)}
    _show(state, requeue_lines(before, ids, store.requeue(ids)))


@app.command("hold")
def hold_cmd(
    ctx: typer.Context,
    runs: Annotated[list[int] | None, typer.Argument(help="Ids of queued runs (see trl status, trl show).",
                                                     show_default=False)] = None,
) -> None:
    """Hold queued runs back, so that the cores go to the others first: a held run is marked
    interrupted, which no worker claims, keeps its checkpoint, and waits for `trl requeue`.

    Example: trl hold 9 12  (later: trl requeue 9 12)
    """
    from tactile_rl.runner.by_hand import hold_refusal
    from tactile_rl.runner.views import hold_lines

    state: AppState = ctx.obj
    store = _store_with_runs(state, runs, False, "give the ids of queued runs (e.g. trl hold 9 12)", "hold")
    ids = list(dict.fromkeys(runs or []))
    before = _stored_runs(state, store, ids)
    refused = hold_refusal([before[i] for i in ids])
    if refused:  # as `trl requeue` refuses them: nothing is held, exit 2
        raise UsageError(refused)
    _show(state, hold_lines(before, ids, store.hold(ids)))


@app.command("show")
def show_cmd(ctx: typer.Context, run: Annotated[int, typer.Argument(help="Run id (see trl status / the run summary).")]) -> None:
    """A run's settings, timings, attempts, last metrics and artifacts.

    Example: trl show 3
    """
    from tactile_rl.runner.views import run_details

    state: AppState = ctx.obj
    store = state.reader()
    info = store.get_run(run) if store else None
    if store is None or info is None:
        raise UsageError(f"no run with id {run} in {state.shown_db}; `trl status` lists what is stored")
    _show(state, run_details(store, info))


@app.command("export")
def export_cmd(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option("--out", help="Folder to write runs, metrics and artifacts into (tensorboard: a folder per run).")],
    fmt: Annotated[str, typer.Option("--format", help="csv | parquet | tensorboard")] = "csv",
) -> None:
    """Write the store's runs, metrics and artifacts as files, or its runs for TensorBoard.

    tensorboard: one event-file folder per run, every metric at its step and the run and its
    settings as text, for `tensorboard --logdir OUT` (needs the tensorboard package: pip install tensorboard).

    Example: trl export --out exported --format parquet
    Example: trl export --out tb --format tensorboard && tensorboard --logdir tb
    """
    state: AppState = ctx.obj
    if fmt not in ("csv", "parquet", "tensorboard"):
        raise UsageError(f"--format {fmt!r} is not an export format; choose csv, parquet or tensorboard")
    if fmt == "tensorboard":
        from tactile_rl.report.export_tensorboard import missing_tensorboard

        missing = missing_tensorboard()
        if missing:
            raise UsageError(missing)
    _writable_folder(out)
    store = state.reader()
    if store is None:
        state.console.print("nothing to export: the store holds no runs.")
        return
    if fmt == "tensorboard":
        return _export_tensorboard(state, store, out)
    from tactile_rl.report.export import ExportError, write_frames

    try:
        for path, rows in write_frames(store, out, fmt):
            state.console.print(f"wrote {path} ({rows} rows)")
    except ExportError as exc:
        raise UsageError(f"--out {out}: cannot write {exc.path.name} ({exc.cause.strerror or exc.cause})") from None


def _export_tensorboard(state: AppState, store: Store, out: Path) -> None:
    from tactile_rl.report.export_tensorboard import write_tensorboard

    try:
        exported = write_tensorboard(store, out, state.shown_db)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write the TensorBoard runs ({exc.strerror or exc})") from None
    if not exported:
        state.console.print("nothing to export: the store holds no runs.")
        return
    for run in exported:
        state.console.print(f"wrote {run.folder} ({run.scalars} scalars)", markup=False, highlight=False)
    state.console.print(f"{len(exported)} run(s); open them with: tensorboard --logdir {out}", markup=False, highlight=False)


def _report(state: AppState, kind: Literal["table", "figure"], formats: tuple[str, ...], fmt: str,
            family: str | None, include_unfinished: bool, build: Callable[..., Sequence[T]],
            out: Path | None = None, only: str | None = None, options: list[str] | None = None) -> Sequence[T]:
    """Check the options (``only`` against the families' named analyses; that ``out`` can be
    written, where the report writes files), then ``build`` the tables or figures from the store;
    none, after saying so, where nothing is to report."""
    from tactile_rl.report.build import parse_report_options

    _check_family(family)
    if fmt not in formats:
        raise UsageError(f"--format {fmt!r} is not a {kind} format; choose one of {', '.join(formats)}")
    description = _check_only(only, kind, family)
    chosen = parse_report_options(options or [], family)
    store = state.reader()
    if out is not None:
        _writable_folder(out)
    try:
        built = build(store, family=family, include_unfinished=include_unfinished,
                      budgets=state.registry().budgets, only=only, options=chosen) if store else []
    except OSError as exc:
        if out is None:
            raise
        raise UsageError(f"--out {out}: cannot write the {kind}s ({exc.strerror or exc})") from None
    if not built:
        what = "no runs with metrics" if include_unfinished else "no finished runs"
        hint = "" if include_unfinished else " (--include-unfinished reports runs still in progress)"
        if only is not None:
            state.console.print(f"nothing to report: {only} ({description}) found {what} to draw in "
                                f"{state.shown_db}{hint}.", markup=False, highlight=False)
        else:
            state.console.print(f"nothing to report: {what}{' of ' + family if family else ''} in {state.shown_db}{hint}.")
    return built


def _check_only(only: str | None, kind: Literal["table", "figure"], family: str | None) -> str:
    """``--only NAME``: the description of the named analysis that draws ``kind``s (of ``family``),
    or a one-line error naming the ones there are; empty where no name is given."""
    if only is None:
        return ""
    from tactile_rl.report.build import find_analyses

    found = find_analyses(kind, family)
    if only not in found:
        where = f" of {family}" if family else ""
        if not found:
            raise UsageError(f"--only {only!r}: no family{where} has a named analysis that draws {kind}s")
        names = ", ".join(f"{name} ({', '.join(fam for fam, _ in pairs)})" for name, pairs in found.items())
        raise UsageError(f"--only {only!r} is not a named analysis{where} that draws {kind}s; choose one of {names}")
    return "; ".join(analysis.description for _, analysis in found[only])


@report_app.command("tables")
def report_tables(
    ctx: typer.Context,
    family: FamilyOpt = None,
    fmt: TableFormatOpt = "rich",
    include_unfinished: UnfinishedOpt = False,
    only: OnlyOpt = None,
    option: ReportOptionOpt = None,
) -> None:
    """The papers' tables, our numbers beside theirs, and the families' named analyses.

    Example: trl report tables --family contour --format markdown
    (one analysis: trl report tables --only headline --include-unfinished)
    """
    from tactile_rl.report.build import build_tables
    from tactile_rl.report.render import TABLE_FORMATS, render_tables

    state: AppState = ctx.obj
    tables = _report(state, "table", TABLE_FORMATS, fmt, family, include_unfinished, build_tables, only=only,
                     options=option)
    if tables:
        render_tables(tables, fmt, state.console)


@report_app.command("figures")
def report_figures(
    ctx: typer.Context,
    out: FiguresOutOpt = Path("figures"),
    family: FamilyOpt = None,
    fmt: FigureFormatOpt = "png",
    include_unfinished: UnfinishedOpt = False,
    only: OnlyOpt = None,
    option: ReportOptionOpt = None,
) -> None:
    """The papers' figures, redrawn from the store, and the families' named analyses.

    Example: trl report figures --out figures --format pdf
    (one analysis: trl report figures --only headline --include-unfinished)
    """
    from tactile_rl.report.build import build_figures
    from tactile_rl.report.figures import FIGURE_FORMATS

    state: AppState = ctx.obj
    build = functools.partial(build_figures, out_dir=out, fmt=fmt)
    for path in _report(state, "figure", FIGURE_FORMATS, fmt, family, include_unfinished, build, out, only, option):
        state.console.print(f"wrote {path}")


@report_app.command("html")
def report_html(
    ctx: typer.Context,
    out: SiteOutOpt = Path("site"),
    family: FamilyOpt = None,
    include_unfinished: UnfinishedOpt = False,
    option: ReportOptionOpt = None,
) -> None:
    """A static page per study and an index: the paper's tables with ours beside them, each
    value tagged with its basis, every figure with its caption and provenance, what is missing.
    The pages load nothing from the network: open OUT/index.html from the disk.

    Example: trl report html --out site
    """
    import time

    from tactile_rl.report.build import parse_report_options
    from tactile_rl.report.html import build_site

    state: AppState = ctx.obj
    _check_family(family)
    chosen = parse_report_options(option or [], family)
    store = state.reader()
    if store is None:
        state.console.print(f"nothing to report: no store at {state.shown_db}.", markup=False, highlight=False)
        return
    _writable_folder(out)
    started = time.monotonic()
    try:
        site = build_site(store, out, state.registry(), include_unfinished, family, chosen)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write the pages ({exc.strerror or exc})") from None
    for study in site.studies:
        state.console.print(f"wrote {site.pages[study.family]} ({study.status})", markup=False, highlight=False)
    state.console.print(f"wrote {site.index} in {time.monotonic() - started:.1f} s; open it in a browser: "
                        f"{site.index.resolve().as_uri()}", markup=False, highlight=False)


def _writable_folder(out: Path) -> None:
    """Create ``out`` (and parents) and check a file can be written in it, or a one-line error."""
    import tempfile

    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".trl-write-check-"):
            pass
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc}); choose a folder you can write") from None


def _check_family(family: str | None) -> None:
    from tactile_rl.families import known_families

    if family is not None and family not in known_families():
        raise UsageError(f"--family {family!r} is unknown; choose one of {', '.join(known_families())}")


@app.command("version")
def version_cmd() -> None:
    """Print the version.

    Example: trl version
    """
    print(__version__)


def reflowed_help(doc: str) -> str:
    """A command's docstring as its help: the lines of each paragraph joined, so that the
    terminal wraps them at its width (Typer keeps a docstring's own line breaks, which then
    break lines in the middle); each ``Example:`` line and each item of a list starts a line of its own."""
    import inspect

    paragraphs = []
    for paragraph in inspect.cleandoc(doc).split("\n\n"):
        lines: list[str] = []
        for line in paragraph.splitlines():
            if lines and not line.startswith(("Example:", "- ", "* ")):
                lines[-1] += " " + line.strip()
            else:
                lines.append(line.strip())
        paragraphs.append("\n".join(lines))
    return "\n\n".join(paragraphs)


for _typer in (app, report_app, checkpoint_app):
    for _info in _typer.registered_commands:
        if _info.help is None and _info.callback is not None and _info.callback.__doc__:
            _info.help = reflowed_help(_info.callback.__doc__)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``trl`` and ``python cli.py``; domain errors (:class:`TrlError`) → one
    line, exit 2."""
    debug = "--debug" in (argv if argv is not None else sys.argv[1:])
    try:
        code = app(args=argv, prog_name="trl", standalone_mode=False)
    except TrlError as exc:
        if debug:  # the traceback too, and the same line and exit code as without --debug
            import traceback

            traceback.print_exc()
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except typer.Exit as exc:
        return int(exc.exit_code)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except typer.Abort:
        return EXIT_INTERRUPTED
    except Exception as exc:
        # Command-line usage errors (Typer's click): unknown option, extra argument, bad value.
        format_message = getattr(exc, "format_message", None)
        if callable(format_message) and hasattr(exc, "exit_code"):
            command = getattr(getattr(exc, "ctx", None), "command_path", None) or "trl"
            print(f"error: {format_message()} (see {command} --help)", file=sys.stderr)
            return EXIT_BAD_INPUT
        raise
    return code if isinstance(code, int) else EXIT_OK


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
