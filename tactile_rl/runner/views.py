"""What the commands show, built from library data as rich renderables; the CLI prints them
and nothing here prints.

A line is a :class:`Line`: its text and how to print it (console markup or not, rich's
highlighting or not), so that what a run or the user wrote (settings, errors, paths) prints as
it is.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from rich.table import Table

from tactile_rl.store import RunStatus

if TYPE_CHECKING:
    from tactile_rl.runner.orchestrate import Outcome, SummaryRow
    from tactile_rl.runner.plan import Plan
    from tactile_rl.specs import Registry
    from tactile_rl.store import HeldRun, RunInfo, Store


@dataclass(frozen=True)
class Line:
    """One line to print (``Console.print(text, markup=…, highlight=…, style=…)``)."""

    text: str
    markup: bool = True
    """Read ``[bold]…[/]`` in ``text`` as console markup."""
    highlight: bool = True
    """Colour numbers, brackets and the like (rich's highlighter)."""
    style: str | None = None

    @classmethod
    def literal(cls, text: str, style: str | None = None) -> Line:
        """Text printed as it is: no markup, no highlighting."""
        return cls(text, markup=False, highlight=False, style=style)


def _table(title: str, columns: Sequence[str], overflow: Literal["fold", "ellipsis"] = "ellipsis") -> Table:
    table = Table(title=title)
    for col in columns:
        table.add_column(col, overflow=overflow)
    return table


# --------------------------------------------------------------------------- trl list
def experiments_table(registry: Registry) -> Table:
    """Every registered experiment: id, family, tasks, title."""
    table = _table(f"Experiments in {registry.path}", ("id", "family", "tasks", "title"))
    for exp in registry.experiments.values():
        table.add_row(exp.id, exp.family, ", ".join(exp.tasks), exp.title)
    return table


def registry_lines(registry: Registry) -> list[Line]:
    """The registry's groups with their members, and its budgets in order."""
    groups = "; ".join(f"{g} = {' '.join(m)}" for g, m in registry.groups().items())
    return [Line("groups: " + groups), Line("budgets, in order: " + ", ".join(registry.budgets))]


# ------------------------------------------------------------------ trl run / worker
def summary_table(rows: Sequence[SummaryRow]) -> Table | None:
    """One line per run (``orchestrate.summary_rows``): status, attempts, seconds, and the
    first three values it last showed, or its error in red; None without rows."""
    if not rows:
        return None
    table = _table("Runs", ("run", "experiment/task/seed/budget", "status", "tries", "s", "result"), "fold")
    for r in rows:
        text = " ".join(f"{k} {v:.3g}" for k, v in list(r.result.items())[:3])
        if r.error is not None:
            text = "[red]" + r.error + "[/]"
        table.add_row(str(r.run_id), r.label, r.status, str(r.tries), f"{r.seconds:.1f}", text)
    return table


def held_lines(held: Sequence[HeldRun]) -> list[Line]:
    """A line per run held by a worker that went silent but is still inside its lease."""
    from tactile_rl.runner.orchestrate import describe_worker
    from tactile_rl.store.store import utcnow

    now = utcnow()
    return [Line(f"[yellow]stale:[/] {h.describe(now, describe_worker(h.worker))}", highlight=False) for h in held]


def gone_lines(store: Store) -> tuple[list[Line], set[int]]:
    """A line per running run whose worker is a process of this host that is gone
    (``runner.liveness``), and their ids: ``trl status`` reads and does not requeue, so it says
    that the next command here does, at once."""
    from tactile_rl.runner.liveness import gone_reason

    gone = {run_id: reason for run_id, worker, claimed_at in store.running_holders()
            if (reason := gone_reason(worker, claimed_at)) is not None}
    labels = {r.id: r.label for r in store.list_runs(list(gone))} if gone else {}
    lines = [Line(f"[yellow]gone:[/] run {i} {labels[i]}: {reason}; the next `trl run` or `trl worker` here requeues "
                  f"it at once (`trl requeue {i}`: now)", highlight=False) for i, reason in gone.items()]
    return lines, set(gone)


def outcome_line(outcome: Outcome, store: Store, given_runs: bool) -> Line | None:
    """After the summary: a stop (Ctrl-C or SIGTERM) and how to resume, or the runs not done;
    None when every run is done or failed. ``given_runs``: the command queued its runs
    (``trl run``), so repeating it resumes them; else (``trl worker``) the interrupted runs
    are named for ``trl requeue``."""
    if outcome.stopped is not None:
        what = "terminated (SIGTERM)" if outcome.stopped == "terminated" else "interrupted"
        if given_runs:
            return Line(f"{what}: running runs are marked interrupted; repeat the command to resume them.")
        stopped = [r.id for r in store.list_runs(outcome.run_ids) if r.status == RunStatus.INTERRUPTED]
        ids = " ".join(map(str, stopped)) or "ID…"
        return Line(f"{what}: running runs are marked interrupted; resume them with `trl requeue {ids}` and `trl worker`.")
    if outcome.unfinished:
        statuses = ", ".join(sorted({r.status for r in outcome.unfinished}))
        workers = sorted({r.worker or "?" for r in outcome.unfinished if r.status == RunStatus.RUNNING})
        if workers:  # exit 3: in progress elsewhere, nothing failed
            return Line(f"{len(outcome.unfinished)} run(s) not done ({statuses}): in progress under another worker "
                        f"({', '.join(workers)}); `trl status` follows them, and the same command, repeated, "
                        "skips them once done.", highlight=False)
        return Line(f"{len(outcome.unfinished)} run(s) not done ({statuses}); repeat the command to finish them.")
    stopped_runs = [r for r in store.list_runs(outcome.run_ids) if r.status == RunStatus.STOPPED] \
        if outcome.run_ids else []
    if stopped_runs:
        points = ", ".join(sorted({str(r.stop_at) for r in stopped_runs}))
        return Line(f"{len(stopped_runs)} run(s) stopped at their stop point ({points}), resumable: the same "
                    "command with a later --stop-at, or without --stop-at, continues them.")
    return None


# --------------------------------------------------------------------------- trl plan
def plan_tables(plan: Plan, title: str, revision: str | None) -> list[Table]:
    """The plan's rows, then (where it used any) its cost measurements; ``revision``: the code's
    git revision now, to say which cached measurements older code took."""
    from tactile_rl.runner.plan import compact, number_text, source_text

    table = _table(title, ("experiment", "task", "runs", "CPUs/run", "CPU-h/run", "CPU-h", "h/run", "basis"), "fold")
    for r in plan.rows:
        hours = number_text(r.wall_hours_per_run) if r.fits else \
            f"[yellow]needs {r.cpus_per_run:g} CPUs, a node has {plan.cpus_per_node}[/] ({number_text(r.wall_hours_per_run)} h on {r.cpus_per_run:g})"
        table.add_row(r.experiment, r.task, str(r.runs), f"{r.cpus_per_run:g}", number_text(r.cpu_hours_per_run),
                      number_text(r.cpu_hours), hours, r.basis)
    if not plan.measurements:
        return [table]
    columns = ("#", "family", "part", "cost class", "CPU-s/item", "CPU-h in plan", "source")
    measured = _table(f"Measurements: CPU-seconds per item on {plan.machine}", columns, "fold")
    for c in plan.measurements:
        measured.add_row(str(c.index), c.family, c.part, compact(c.cost_class), f"{c.cpu_s_per_item:.4g}",
                    number_text(c.cpu_hours), source_text(c, revision))
    return [table, measured]


# ------------------------------------------------------------------------- trl status
def status_table(rows: Sequence[dict[str, Any]], title: str) -> Table:
    """``Store.status_rows``: runs per family, experiment, budget and status, with what they
    need (and how many queued runs wait on it)."""
    table = _table(title, ("family", "experiment", "budget", "status", "runs", "needs"))
    for row in rows:
        needs_text = ", ".join(row["needs"])
        if needs_text and row["waiting"]:
            needs_text += f" ({row['waiting']} waiting)"
        table.add_row(*(str(row[c]) for c in ("family", "experiment", "budget", "status", "runs")), needs_text)
    return table


# ------------------------------------------------------------------- trl run / trl queue
CHANGED_SHOWN = 6
"""How many changed settings the note about them names; the rest are counted."""


def changed_settings_lines(changed: Mapping[str, Sequence[str]]) -> list[Line]:
    """A note per experiment whose new runs have other settings than the store's earlier runs
    of the same seeds (``EnqueueResult.changed_settings``: experiment → the settings that
    differ): the new settings run anew, and reports draw only the newest."""
    lines = []
    for experiment, fields in changed.items():
        shown = ", ".join(fields[:CHANGED_SHOWN])
        if len(fields) > CHANGED_SHOWN:
            shown += f" and {len(fields) - CHANGED_SHOWN} more"
        lines.append(Line(
            f"[yellow]note:[/] {experiment}: the store holds earlier runs of these seeds with other settings "
            f"({shown}); the new settings run anew, and reports draw only the newest settings "
            "(`trl status` lists both).", highlight=False))
    return lines


# ------------------------------------------------------------------------ trl requeue
def requeue_lines(before: dict[int, RunInfo], ids: Sequence[int], requeued: Sequence[int]) -> list[Line]:
    """What ``Store.requeue(ids)`` did: each run requeued and how (``before``: the runs as they
    were), each left as it was, and who runs them now."""
    lines: list[Line] = []
    for i in requeued:
        r = before[i]
        how = f"taken from worker {r.worker}" if r.status == RunStatus.RUNNING else f"was {r.status}"
        lines.append(Line(f"requeued run {i} {r.label} ({how})", highlight=False))
    for i in sorted(set(ids) - set(requeued)):
        lines.append(Line(f"run {i} {before[i].label} is already {before[i].status}", highlight=False))
    if requeued:
        lines.append(Line("`trl worker` (or the `trl run` command that queued them) runs them."))
    return lines


# --------------------------------------------------------------------------- trl hold
def hold_lines(before: dict[int, RunInfo], ids: Sequence[int], held: Sequence[int]) -> list[Line]:
    """What ``Store.hold(ids)`` did: each run held, each left as it was and why, and how to
    release them (``before``: the runs as they were)."""
    lines = [Line(f"held run {i} {before[i].label}: no worker claims it", highlight=False) for i in held]
    for i in sorted(set(ids) - set(held)):
        r = before[i]
        why = (f"; stop its worker (Ctrl-C, SIGTERM) to interrupt it, or `trl requeue {i}` to give it back"
               " to the queue") if r.status == RunStatus.RUNNING else ""
        lines.append(Line(f"run {i} {r.label} is {r.status}, not queued: left as it is{why}", highlight=False))
    if held:
        lines.append(Line(f"`trl requeue {' '.join(map(str, held))}` queues them again (workers claim the lowest id first)."))
    return lines


# --------------------------------------------------------------------------- trl show
def run_details(store: Store, info: RunInfo) -> list[Line | Table]:
    """A run's settings, timings, the runs it needs and that need it, its error and warnings,
    its attempts, its last metrics (a table) and its artifacts."""
    attempts = store.attempts_of(info.id)
    lines: list[Line | Table] = [
        Line(f"[bold]run {info.id}[/]  {info.label}  status [bold]{info.status}[/]  attempts {len(attempts)}"),
        Line(f"worker {info.worker}  created {info.created_at}  started {info.started_at}  "
             f"finished {info.finished_at}  heartbeat {info.heartbeat_at}"),
        Line(f"trl {info.package_version}  git {info.git_revision}  settings hash {info.settings_hash}"),
        Line.literal("settings: " + json.dumps(info.settings, sort_keys=True)),
    ]
    if info.overrides:  # given on the command line, not the registry's
        from tactile_rl.specs import setting_at

        lines.append(Line.literal("from --set: " + ", ".join(f"{name} = {json.dumps(setting_at(info.settings, name))}"
                                                            for name in info.overrides)))
    for dep in store.needs_of(info.id):
        checkpoint = store.last_checkpoint(dep.id)
        lines.append(Line.literal(f"needs run {dep.id} {dep.label} ({dep.status})" + (f", checkpoint {checkpoint}" if checkpoint else "")))
    lines += [Line.literal(f"needed by run {dep.id} {dep.label} ({dep.status})") for dep in store.needed_by(info.id)]
    if info.error:
        lines.append(Line.literal("error: " + info.error))
    lines += [Line.literal("warning: " + line, style="yellow") for line in (info.warning or "").splitlines()]
    for a in attempts:
        ended = f"{a.ended_at:%Y-%m-%d %H:%M:%S}" if a.ended_at else "…"
        lines.append(Line.literal(f"attempt {a.number}: {a.status} on {a.worker}, {a.started_at:%Y-%m-%d %H:%M:%S} → {ended} "
                                  f"({a.seconds(a.ended_at or a.started_at):.1f} s)"))
    last = store.last_metrics(info.id)
    if last:
        table = _table(f"last metrics ({store.metric_count(info.id)} rows)", ("key", "step", "value"))
        for key in sorted(last):
            step, value = last[key]
            table.add_row(key, str(step), f"{value:.6g}")
        lines.append(table)
    lines += artifact_lines(store, info.id)
    return lines


def artifact_lines(store: Store, run_id: int) -> list[Line]:
    """A line per recorded artifact of the run, marked where its file is not there: a checkpoint
    older than the newest ones kept was pruned on purpose; any other missing file is flagged
    (a dependant or a resume that needs it fails). Files in run storage behind a URI are not
    looked for (that would reach the network)."""
    from pathlib import Path

    from tactile_rl.families.base import KEEP_CHECKPOINTS

    rows = list(store.artifacts_frame([run_id]).itertuples(index=False))
    kept = {str(r.path) for r in [r for r in rows if r.kind == "checkpoint"][-KEEP_CHECKPOINTS:]}
    lines = []
    for row in rows:
        path = str(row.path)
        text = f"artifact {row.kind}: {path}"
        if "://" in path or Path(path).exists():
            lines.append(Line.literal(text))
        elif row.kind == "checkpoint" and path not in kept:
            lines.append(Line.literal(f"{text} (pruned: only the newest {KEEP_CHECKPOINTS} checkpoints are kept)",
                                      style="dim"))
        else:
            lines.append(Line.literal(f"{text} — MISSING: no file there", style="red"))
    return lines
