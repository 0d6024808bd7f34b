"""What the commands print, computed by the library without the CLI: the run summary, the
status rows, where run folders go, opening a store only where one exists, the export's files,
and the tables and lines of ``runner.views`` that the commands print."""

from __future__ import annotations

import io
import os
from datetime import datetime, timedelta
from pathlib import Path

import pytest
from rich.console import Console, RenderableType
from rich.table import Table

from tactile_rl.cli import main
from tactile_rl.report.export import ExportError, write_frames
from tactile_rl.runner import views
from tactile_rl.runner.orchestrate import ExitCode, Outcome, summary_rows
from tactile_rl.runner.plan import ClassCost, Plan, PlanRow
from tactile_rl.runner.storage import runs_root
from tactile_rl.runner.views import Line
from tactile_rl.specs import load_registry
from tactile_rl.store import HeldRun, RunInfo, RunStatus, Store, StoreError


@pytest.fixture
def store(synthetic: Path, capsys: pytest.CaptureFixture[str]) -> Store:
    """S1 done and S2 failed at step 3, one tiny run each."""
    assert main(["run", "S1", "S2", "--budget", "tiny"]) == 1
    capsys.readouterr()
    return Store.open(os.environ["TRL_DB"])


def test_the_summary_rows_hold_what_each_run_showed_or_why_it_failed(store: Store) -> None:
    rows = {r.label.split("/")[0]: r for r in summary_rows(store, [r.id for r in store.list_runs()])}
    done, failed = rows["S1"], rows["S2"]
    assert (done.status, done.tries, done.error) == ("done", 1, None) and done.seconds > 0
    assert done.result == {"value": store.last_metrics(done.run_id)["value"][1]}  # its summary_keys, read back
    assert failed.status == "failed" and failed.error == "RuntimeError: synthetic failure at step 3"
    assert summary_rows(store, []) == []


def test_the_status_rows_count_runs_with_their_needs(store: Store) -> None:
    assert [(r["experiment"], r["status"], r["runs"], r["needs"], r["waiting"]) for r in store.status_rows()] == [
        ("S1", "done", 1, [], 0), ("S2", "failed", 1, [], 0)]


def test_the_export_writes_three_frames_and_names_a_file_it_cannot_write(store: Store, tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    written = list(write_frames(store, tmp_path / "out", "csv"))
    # value and work_checksum per step: S1's 10 steps, S2's 3 before it failed; S1's checkpoint at step 5
    assert [(p.name, n) for p, n in written] == [("runs.csv", 2), ("metrics.csv", 26), ("artifacts.csv", 1)]
    (tmp_path / "a-file").write_text("")
    with pytest.raises(ExportError) as raised:
        list(write_frames(store, tmp_path / "a-file", "parquet"))
    assert raised.value.path.name == "runs.parquet"


def test_open_existing_creates_nothing(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'results.db'}"
    assert Store.open_existing(url) is None and not (tmp_path / "results.db").exists()
    with pytest.raises(StoreError, match="does not exist"):
        Store.open_existing(f"sqlite:///{tmp_path / 'no' / 'results.db'}")
    Store.open(url).close()
    opened = Store.open_existing(url)
    assert opened is not None and opened.has_schema
    opened.close()


def test_run_folders_go_beside_a_sqlite_store_unless_told(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert runs_root(None, "sqlite:///stores/results.db") == str(tmp_path.resolve() / "stores" / "runs")
    assert runs_root(None, "postgresql+psycopg://trl@db/trl") == str(tmp_path.resolve() / "runs")
    assert runs_root("elsewhere", "sqlite:///results.db") == str(tmp_path.resolve() / "elsewhere")
    assert runs_root("s3://bucket/runs", "sqlite:///results.db") == "s3://bucket/runs"


# ------------------------------------------------------------------ runner.views
def text(renderable: RenderableType) -> str:
    """What a table prints on a console without colours, wide enough that no cell wraps."""
    console = Console(file=io.StringIO(), width=300, color_system=None)
    console.print(renderable)
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert isinstance(out, str)
    return out


def cells(table: Table) -> list[list[str]]:
    """The table's rows, cell by cell."""
    columns = [[str(c) for c in col.cells] for col in table.columns]
    return [list(row) for row in zip(*columns, strict=True)]


def test_the_summary_table_shows_three_values_or_the_error_in_red(store: Store) -> None:
    table = views.summary_table(summary_rows(store, [r.id for r in store.list_runs()]))
    assert table is not None and table.title == "Runs"
    done, failed = cells(table)
    assert done[:4] == ["1", "S1/work/seed0/tiny", "done", "1"] and done[5].startswith("value ")
    assert failed[2] == "failed" and failed[5] == "[red]RuntimeError: synthetic failure at step 3[/]"
    assert views.summary_table([]) is None


def test_the_status_table_names_what_queued_runs_wait_on() -> None:
    rows = [{"family": "contour", "experiment": "Q", "budget": "tiny", "status": "queued", "runs": 2,
             "needs": ["classifier"], "waiting": 2},
            {"family": "contour", "experiment": "classifier", "budget": "tiny", "status": "done", "runs": 1,
             "needs": [], "waiting": 0}]
    table = views.status_table(rows, "Runs in here")
    assert table.title == "Runs in here"
    assert cells(table) == [["contour", "Q", "tiny", "queued", "2", "classifier (2 waiting)"],
                            ["contour", "classifier", "tiny", "done", "1", ""]]


def test_the_run_details_print_what_the_run_wrote_as_it_is(store: Store) -> None:
    failed = next(r for r in store.list_runs() if r.status == "failed")
    details = views.run_details(store, failed)
    lines = [d for d in details if isinstance(d, Line)]
    assert lines[0] == Line(f"[bold]run {failed.id}[/]  S2/work/seed0/tiny  status [bold]failed[/]  attempts 1")
    settings = next(line for line in lines if line.text.startswith("settings: "))
    assert not settings.markup and not settings.highlight and '"fail_at_step": 3' in settings.text
    error = next(line for line in lines if line.text.startswith("error: "))
    assert error == Line.literal("error: " + (failed.error or ""))
    assert any(line.text.startswith("attempt 1: failed on ") and line.text.endswith(" s)") for line in lines)
    (metrics,) = [d for d in details if isinstance(d, Table)]
    assert metrics.title == f"last metrics ({store.metric_count(failed.id)} rows)"
    assert [row[:2] for row in cells(metrics)] == [["value", "2"], ["work_checksum", "2"]]  # failed at step 3
    done = next(r for r in store.list_runs() if r.status == "done")
    assert [d.text.split(":")[0] for d in views.run_details(store, done) if isinstance(d, Line)
            and d.text.startswith("artifact ")] == ["artifact checkpoint"]


def test_requeue_lines_say_how_each_run_was_requeued_or_left(store: Store) -> None:
    before = {r.id: r for r in store.list_runs()}
    done, failed = sorted(before)
    assert views.requeue_lines(before, [done, failed], [failed]) == [
        Line(f"requeued run {failed} S2/work/seed0/tiny (was failed)", highlight=False),
        Line(f"run {done} S1/work/seed0/tiny is already done", highlight=False),
        Line("`trl worker` (or the `trl run` command that queued them) runs them.")]
    assert views.requeue_lines(before, [done], []) == [Line(f"run {done} S1/work/seed0/tiny is already done", highlight=False)]


def test_hold_lines_say_which_runs_wait_and_why_others_were_left(store: Store) -> None:
    done = min(r.id for r in store.list_runs())
    queued = store.enqueue(load_registry(Path(os.environ["TRL_EXPERIMENTS"])).expand(["S1"], [1], "tiny")).queued
    before = {r.id: r for r in store.list_runs()}
    (held,) = queued
    assert views.hold_lines(before, [held, done], store.hold([held, done])) == [
        Line(f"held run {held} S1/work/seed1/tiny: no worker claims it", highlight=False),
        Line(f"run {done} S1/work/seed0/tiny is done, not queued: left as it is", highlight=False),
        Line(f"`trl requeue {held}` queues them again (workers claim the lowest id first).")]
    assert store.get_run(held).status == "interrupted"


def test_the_outcome_line_says_how_to_resume_or_finish(store: Store) -> None:
    run = store.list_runs()[0]
    stopped = Outcome(ExitCode.RUN_FAILED, [run.id], {}, [], 1, "terminated", [])
    assert views.outcome_line(stopped, store, given_runs=True) == Line(
        "terminated (SIGTERM): running runs are marked interrupted; repeat the command to resume them.")
    assert views.outcome_line(stopped, store, given_runs=False) == Line(
        "terminated (SIGTERM): running runs are marked interrupted; resume them with `trl requeue ID…` and `trl worker`.")
    unfinished = Outcome(ExitCode.RUN_FAILED, [run.id], {}, [], 1, None, [run, run])
    assert views.outcome_line(unfinished, store, given_runs=True) == Line(
        f"2 run(s) not done ({run.status}); repeat the command to finish them.")
    assert views.outcome_line(Outcome(ExitCode.OK, [], {}, [], 0, None, []), store, given_runs=True) is None


def test_held_lines_name_the_silent_worker() -> None:
    now = datetime.now()
    held = HeldRun(7, "S1/work/seed0/tiny", "host:123", now - timedelta(seconds=40), now + timedelta(seconds=80))
    (line,) = views.held_lines([held])
    assert line.text.startswith("[yellow]stale:[/] run 7 S1/work/seed0/tiny is held by worker host:123, silent for ")
    assert line.markup and not line.highlight


def test_held_lines_ask_the_executor_that_named_a_worker_whose_it_is() -> None:
    from tactile_rl.runner.executor import InlineExecutor, LocalPoolExecutor
    from tactile_rl.runner.orchestrate import describe_worker
    from tactile_rl.runner.ray_executor import RayExecutor, ray_worker_name

    task = ray_worker_name("elsewhere:99", 7)  # a driver on another host: whether it runs is not known here
    assert RayExecutor.describe_worker(task) == describe_worker(task) == "a Ray task of the trl driver elsewhere:99"
    assert describe_worker("host:123") is None  # a local worker's host:pid says itself
    assert InlineExecutor.describe_worker(task) is LocalPoolExecutor.describe_worker(task) is None
    now = datetime.now()
    (line,) = views.held_lines([HeldRun(7, "S1/work/seed0/tiny", task, now - timedelta(seconds=40),
                                        now + timedelta(seconds=80))])
    assert f"is held by worker {task} (a Ray task of the trl driver elsewhere:99), silent for " in line.text


def _run(run_id: int, status: RunStatus, stop_at: int | None = None) -> RunInfo:
    now = datetime.now()
    return RunInfo(run_id, "S1", "synthetic", "work", 0, "tiny", {}, status, 1, None, now, now, now, now, None,
                   "0", None, "h", stop_at=stop_at)


def test_requeue_and_hold_refuse_finished_runs_in_one_line_and_take_the_others() -> None:
    from tactile_rl.runner.by_hand import hold_refusal, requeue_refusal

    failed, done, stopped = _run(1, RunStatus.FAILED), _run(2, RunStatus.DONE), _run(3, RunStatus.STOPPED, stop_at=70)
    assert requeue_refusal([failed, _run(4, RunStatus.RUNNING), _run(5, RunStatus.INTERRUPTED)]) is None
    assert requeue_refusal([failed, done, stopped]) == "run 2 is done; `trl run … --force` redoes a done run"
    assert requeue_refusal([stopped, failed]) == (
        "run 3 is stopped at its stop point (--stop-at 70); the command that queued it with a later --stop-at, "
        "or without --stop-at, continues it")
    assert hold_refusal([_run(4, RunStatus.QUEUED), failed]) is None
    assert hold_refusal([failed, stopped, done]) == "run 3, 2 is stopped: only queued runs can be held; `trl status` lists them"


def test_the_note_about_changed_settings_names_six_and_counts_the_rest() -> None:
    assert views.changed_settings_lines({}) == []
    fields = [f"s{i}" for i in range(8)]
    one, two = views.changed_settings_lines({"E1": ["lr"], "E2": fields})
    assert one == Line("[yellow]note:[/] E1: the store holds earlier runs of these seeds with other settings (lr); the "
                       "new settings run anew, and reports draw only the newest settings (`trl status` lists both).",
                       highlight=False)
    assert "other settings (s0, s1, s2, s3, s4, s5 and 2 more); the new settings" in two.text


def test_the_plan_tables_mark_runs_too_large_for_a_node_and_list_measurements() -> None:
    rows = [PlanRow("E1", "Egg", "paper", 5, 2.0, 1.0, 3.0, 15.0, 1.5, True, "priced: #1", (1,)),
            PlanRow("E2", "Egg", "paper", 5, 16.0, 1.0, 3.0, 15.0, 0.25, False, "priced: #1", (1,))]
    cost = ClassCost(1, "tactile", "env", '{"task":"Egg"}', 0.002, "", "measured now", items=1e6)
    plan = Plan(rows, nodes=2, cpus_per_node=8, wall_hours=4.0, measurements=[cost], machine="here")
    table, measured = views.plan_tables(plan, "Plan: budget paper", revision=None)
    assert table.title == "Plan: budget paper"
    assert cells(table)[0] == ["E1", "Egg", "5", "2", "3", "15", "1.5", "priced: #1"]
    assert cells(table)[1][6] == "[yellow]needs 16 CPUs, a node has 8[/] (0.25 h on 16)"
    assert measured.title == "Measurements: CPU-seconds per item on here"
    assert cells(measured) == [["1", "tactile", "env", "task=Egg", "0.002", "0.556", "measured now (code )"]]
    assert len(views.plan_tables(Plan(rows, 2, 8, 4.0), "no measurements", None)) == 1
    assert "needs 16 CPUs, a node has 8 (0.25 h on 16)" in text(table)  # the markup is read


def test_the_experiments_table_and_the_registry_lines(synthetic: Path) -> None:
    registry = load_registry(synthetic)
    table = views.experiments_table(registry)
    assert table.title == f"Experiments in {registry.path}"
    assert [row[:3] for row in cells(table)] == [["S1", "synthetic", "work"], ["S2", "synthetic", "work"],
                                                 ["CRASH", "synthetic", "work"]]
    groups, budgets = views.registry_lines(registry)
    assert groups.text.startswith("groups: ") and "synthetic = S1 S2 CRASH" in groups.text
    assert budgets == Line("budgets, in order: tiny, small, paper")
