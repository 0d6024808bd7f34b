"""The CLI in-process: every command, exit codes, one-line errors, an untouched store on bad input."""

from __future__ import annotations

import json
import re
import sqlite3
import sys
from pathlib import Path

import pytest

from tactile_rl.cli import app, main

COMMANDS = [["list"], ["run"], ["queue"], ["worker"], ["plan"], ["status"], ["show"], ["requeue"], ["hold"], ["export"],
            ["report", "tables"], ["report", "figures"], ["version"]]


def trl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(db: Path) -> list[tuple]:
    con = sqlite3.connect(db)
    try:
        return [
            *con.execute("SELECT id, status, attempts FROM runs ORDER BY id").fetchall(),
            con.execute("SELECT count(*) FROM metrics").fetchone(),
        ]
    finally:
        con.close()


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_every_command_has_help_with_an_example(capsys: pytest.CaptureFixture[str], command: list[str]) -> None:
    code, out, _ = trl(capsys, *command, "--help")
    assert code == 0
    assert "Example" in out


def test_every_command_appears_in_the_readme() -> None:
    readme = (Path(__file__).parents[2] / "README.md").read_text()
    for command in COMMANDS:
        assert f"trl {' '.join(command)}" in readme, command


def test_python_cli_py_is_the_same_app() -> None:
    import runpy

    module = runpy.run_path(str(Path(__file__).parents[2] / "cli.py"), run_name="not_main")
    assert module["main"] is main
    assert app.info.name == "trl"


def test_list_shows_every_family_s_experiments(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = trl(capsys, "list")
    assert code == 0
    assert "CLUP" in out and "E11" in out and "developed" in out and "scratch" in out
    assert "contour" in out and "tactile" in out and "curricula" in out and "groups:" in out


def test_run_status_show_export(capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path) -> None:
    code, out, _ = trl(capsys, "run", "S1", "--seeds", "2", "--budget", "tiny")
    assert code == 0, out
    assert "S1/work/seed1/tiny" in out and "done" in out
    code, out, _ = trl(capsys, "run", "S1", "--seeds", "2", "--budget", "tiny")
    assert code == 0 and "2 run(s) already done" in out
    code, out, _ = trl(capsys, "status", "--json")
    payload = json.loads(out)
    assert payload["runs"] == [{"family": "synthetic", "experiment": "S1", "budget": "tiny", "status": "done", "runs": 2,
                                "needs": [], "waiting": 0}]
    code, out, _ = trl(capsys, "show", "1")
    assert code == 0 and "status done" in out and '"steps": 10' in out and "value" in out
    for fmt in ("csv", "parquet"):
        code, out, _ = trl(capsys, "export", "--out", str(tmp_path / fmt), "--format", fmt)
        assert code == 0
        assert (tmp_path / fmt / f"metrics.{fmt}").is_file()
    import pandas as pd

    metrics = pd.read_csv(tmp_path / "csv" / "metrics.csv")
    assert len(metrics) == 2 * 10 * 2


def test_failed_runs_exit_1_and_queue_then_worker(capsys: pytest.CaptureFixture[str], synthetic: Path) -> None:
    code, out, _ = trl(capsys, "run", "S2", "--budget", "tiny")
    assert code == 1 and "synthetic failure at step 3" in out
    code, out, _ = trl(capsys, "queue", "S1", "--seed", "4", "--seed", "7", "--budget", "tiny")
    assert code == 0 and "queued 2 run(s)" in out
    code, out, _ = trl(capsys, "worker")
    # The failed S2 run is not requeued by the worker; the two queued S1 runs run.
    assert code == 0 and "S1/work/seed7/tiny" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "nope", "--budget", "tiny"], "unknown experiment or group 'nope'"),
        (["run", "S1", "--task", "Egg", "--budget", "tiny"], "unknown task 'Egg'"),
        (["run", "S1", "--seeds", "0", "--budget", "tiny"], "--seeds must be at least 1"),
        (["run", "S1", "--seeds", "-3", "--budget", "tiny"], "--seeds must be at least 1"),
        (["run", "S1", "--seed", "-1", "--budget", "tiny"], "non-negative"),
        (["run", "S1", "--budget", "huge"], "unknown budget 'huge'"),
        (["run", "S1", "--workers", "0", "--budget", "tiny"], "--workers must be at least 1"),
        (["run", "E1", "--budget", "tiny"], "unknown experiment"),  # not in this registry
        (["report", "tables", "--format", "xml"], "not a table format"),
        (["report", "tables", "--family", "chess"], "--family 'chess' is unknown"),
        (["show", "999"], "no run with id 999"),
        (["export", "--out", "x", "--format", "xlsx"], "not an export format"),
        (["report", "tables", "contour"], "unexpected extra argument"),
        (["run", "S1", "--seeds", "many"], "Invalid value for '--seeds'"),
        (["run", "S1", "--colour"], "No such option"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_leaves_the_store_unchanged(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    assert trl(capsys, "run", "S1", "--budget", "tiny")[0] == 0
    before = snapshot(tmp_path / "results.db")
    code, out, err = trl(capsys, *args)
    assert code == 2
    assert message in err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert snapshot(tmp_path / "results.db") == before


NO_RUN = """
schema = 1
[families.later]
[families.later.budgets.tiny]
[families.later.budgets.small]
[families.later.budgets.paper]
[[experiments]]
id = "L1"
family = "later"
tasks = ["work"]
"""


@pytest.mark.parametrize("command", [["run", "L1", "--budget", "tiny"], ["list"]])
def test_a_plugin_family_without_run_is_refused_in_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command: list[str]
) -> None:
    module = tmp_path / "later_family.py"
    module.write_text(
        "from dataclasses import dataclass\n"
        "from tactile_rl.families.base import Family\n"
        "@dataclass(frozen=True)\nclass S:\n    pass\n"
        "FAMILY = Family(name='later', settings_type=S, run=None, tasks=('work',))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("TRL_FAMILY_MODULES", "later=later_family")
    (tmp_path / "later.toml").write_text(NO_RUN)
    monkeypatch.chdir(tmp_path)
    code, _, err = trl(capsys, "--experiments", str(tmp_path / "later.toml"),
                       "--db", f"sqlite:///{tmp_path / 'r.db'}", *command)
    assert code == 2
    assert err == ("error: TRL_FAMILY_MODULES entry later=later_family: family 'later': "
                   "run is None; a family needs run(job, recorder)\n")
    assert not (tmp_path / "r.db").exists()


@pytest.mark.parametrize(
    "text",
    ["[[experiments]\nbroken", 'schema = 1\n[families.contour]\nbudgets = 3\n'],
)
def test_malformed_registry_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path, text: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, _, err = trl(capsys, "--experiments", str(path), "list")
    assert code == 2 and str(path) in err


def test_bad_db_urls_exit_2_and_keep_the_file(capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"not sqlite at all" * 64)
    for url, message in [
        (f"sqlite:///{garbage}", "not a database"),
        (f"sqlite:///{tmp_path / 'no' / 'such' / 'dir.db'}", "does not exist"),
        (f"sqlite:///{tmp_path}", "cannot open the store"),  # a directory, not a file
        ("sqlite:////proc/sys/trl.db", "not writable"),
        ("nonsense://", "cannot use this database URL"),
    ]:
        code, _, err = trl(capsys, "--db", url, "run", "S1", "--budget", "tiny")
        assert code == 2, url
        assert message in err, (url, err)
    assert garbage.read_bytes() == b"not sqlite at all" * 64


def test_report_on_an_empty_store_says_nothing_to_report(capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path) -> None:
    code, out, _ = trl(capsys, "report", "tables")
    assert code == 0 and "nothing to report" in out
    code, out, _ = trl(capsys, "report", "figures", "--out", str(tmp_path / "figs"))
    assert code == 0 and "nothing to report" in out
    assert not (tmp_path / "results.db").exists()


def test_every_command_works_on_postgresql(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, pg_url: str
) -> None:
    monkeypatch.setenv("TRL_DB", pg_url)
    code, out, _ = trl(capsys, "status")
    assert code == 0 and "holds no runs yet" in out  # a fresh database is no error
    code, out, _ = trl(capsys, "report", "tables")
    assert code == 0 and "nothing to report" in out
    code, out, _ = trl(capsys, "run", "S1", "--seeds", "3", "--budget", "tiny", "--workers", "2")
    assert code == 0, out
    code, out, _ = trl(capsys, "queue", "S1", "--seed", "5", "--budget", "tiny")
    assert code == 0 and "queued 1 run(s)" in out
    code, out, _ = trl(capsys, "worker")
    assert code == 0 and "S1/work/seed5/tiny" in out
    code, out, _ = trl(capsys, "status", "--json")
    assert json.loads(out)["runs"] == [{"family": "synthetic", "experiment": "S1", "budget": "tiny", "status": "done",
                                        "runs": 4, "needs": [], "waiting": 0}]
    code, out, _ = trl(capsys, "show", "1")
    assert code == 0 and "status done" in out
    code, out, _ = trl(capsys, "export", "--out", str(tmp_path / "exported"))
    assert code == 0 and "metrics.csv (80 rows)" in out
    code, out, _ = trl(capsys, "report", "tables")
    assert code == 0  # the synthetic family's table, read from PostgreSQL
    code, out, err = trl(capsys, "run", "nope", "--budget", "tiny")
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1


def test_a_missing_postgresql_extra_is_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], synthetic: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "psycopg", None)  # an install without .[cluster]
    code, _, err = trl(capsys, "--db", "postgresql+psycopg://trl@127.0.0.1:5432/trl", "status")
    assert code == 2
    assert err == "error: --db postgresql+psycopg://trl@127.0.0.1:5432/trl: the PostgreSQL driver psycopg is not installed; pip install 'tactile-rl[cluster]'\n"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('[[experiments]]\nid = "N"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = "E99"\n',
         "experiment 'N': needs unknown experiment 'E99'"),
        ('[[experiments]]\nid = "N"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = "M"\n'
         '[[experiments]]\nid = "M"\nfamily = "synthetic"\ntasks = ["work"]\nneeds = "N"\n',
         "dependency cycle N → M → N"),
        ('[[experiments]]\nid = "N"\nfamily = "synthetic"\ntasks = ["work", "rest"]\nneeds = "S1"\n',
         "needs 'S1', which has no task 'rest'"),
    ],
)
def test_bad_needs_are_one_line_registry_errors_exit_2_store_unchanged(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path, extra: str, message: str
) -> None:
    assert trl(capsys, "run", "S1", "--budget", "tiny")[0] == 0
    before = snapshot(tmp_path / "results.db")
    synthetic.write_text(synthetic.read_text() + extra)
    for args in (["run", "S1", "--budget", "tiny", "--force"], ["list"]):
        code, _, err = trl(capsys, *args)
        assert code == 2 and message in err and str(synthetic) in err
        assert err.startswith("error: ") and err.count("\n") == 1
    assert snapshot(tmp_path / "results.db") == before


def _age_heartbeat(db: Path, run_id: int, seconds: int) -> None:
    con = sqlite3.connect(db)
    con.execute(f"UPDATE runs SET heartbeat_at = datetime(heartbeat_at, '-{seconds} seconds') WHERE id = ?", (run_id,))
    con.commit()
    con.close()


def test_stale_runs_are_named_by_status_and_run_and_requeue_takes_them(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path
) -> None:
    """Fault 2: runs held by a silent worker still inside its lease are named, with when they
    will be requeued; `trl requeue` takes them at once."""
    from tactile_rl.store import Store

    assert trl(capsys, "queue", "S1", "--seeds", "2", "--budget", "tiny")[0] == 0
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    held = store.claim_next("node7:4242", lease_s=60.0)
    store.close()
    _age_heartbeat(tmp_path / "results.db", held.id, 31)
    code, out, _ = trl(capsys, "status")
    assert code == 0
    line = next(line for line in out.splitlines() if line.startswith("stale:"))
    # Silent for 31 s when aged, more by the time the command looks (a loaded machine may take
    # seconds); either way silence and wait add up to the 60 s lease.
    found = re.search(rf"run {held.id} S1/work/seed0/tiny is held by worker node7:4242, silent for (\d+) s; "
                      r"it is requeued at \d\d:\d\d:\d\d UTC \(in (\d+) s\) unless that worker beats again", line)
    assert found, line
    silent, wait = int(found[1]), int(found[2])
    assert 31 <= silent < 60 and silent + wait in (59, 60, 61)
    assert f"`trl requeue {held.id}` requeues it now" in line
    payload = json.loads(trl(capsys, "status", "--json")[1])
    assert [(s["run"], s["worker"]) for s in payload["stale"]] == [(held.id, "node7:4242")]
    # `trl run` says so too, runs what it can, and leaves the held run to its worker.
    code, out, _ = trl(capsys, "run", "S1", "--seeds", "2", "--budget", "tiny")
    assert "held by worker node7:4242" in out
    assert code == 3 and "1 run(s) not done (running): in progress under another worker (node7:4242)" in out
    assert "S1/work/seed1/tiny" in out
    code, out, _ = trl(capsys, "requeue", "--stale")
    assert code == 0 and f"requeued run {held.id} S1/work/seed0/tiny (taken from worker node7:4242)" in out
    code, out, _ = trl(capsys, "status")
    assert "stale:" not in out
    code, out, _ = trl(capsys, "run", "S1", "--seeds", "2", "--budget", "tiny")
    assert code == 0 and "held by" not in out
    assert json.loads(trl(capsys, "status", "--json")[1])["runs"][0]["runs"] == 2


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["requeue"], "give run ids or --stale"),
        (["requeue", "1", "--stale"], "give run ids or --stale"),
        (["requeue", "99"], "no run with id 99"),
        (["requeue", "1"], "run 1 is done; `trl run … --force` redoes a done run"),
        (["hold"], "give the ids of queued runs"),
        (["hold", "1", "99"], "no run with id 99"),
        (["export", "--out", "/proc/x"], "--out /proc/x: cannot write there"),
        (["report", "figures", "--out", "/proc/sys/x"], "--out /proc/sys/x: cannot write there"),
    ],
)
def test_requeue_and_output_folders_reject_bad_input_in_one_line(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    """Fault 6 among them: an unwritable --out was a traceback and exit 1."""
    assert trl(capsys, "run", "S1", "--budget", "tiny")[0] == 0
    before = snapshot(tmp_path / "results.db")
    code, _, err = trl(capsys, *args)
    assert code == 2
    assert message in err and err.startswith("error: ") and err.count("\n") == 1
    assert snapshot(tmp_path / "results.db") == before


def test_held_runs_wait_while_the_worker_runs_the_others_until_requeued(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path
) -> None:
    assert trl(capsys, "queue", "S1", "--seeds", "3", "--budget", "tiny")[0] == 0
    code, out, _ = trl(capsys, "hold", "1", "2")
    assert code == 0 and "held run 1 S1/work/seed0/tiny: no worker claims it" in out
    assert "`trl requeue 1 2` queues them again" in out
    code, out, _ = trl(capsys, "worker")
    assert code == 0
    assert [row[:2] for row in snapshot(tmp_path / "results.db")[:3]] == [(1, "interrupted"), (2, "interrupted"), (3, "done")]
    code, out, err = trl(capsys, "hold", "3")  # refused, as `trl requeue 3` is (issue 30 part 4)
    assert code == 2 and err.startswith("error: run 3 is done: only queued runs can be held")
    assert trl(capsys, "requeue", "1", "2")[0] == 0
    assert trl(capsys, "worker")[0] == 0
    assert {row[1] for row in snapshot(tmp_path / "results.db")[:3]} == {"done"}


def test_tries_and_seconds_count_every_attempt_of_a_resumed_run(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path
) -> None:
    """Fault 7: after an interrupted run is resumed, tries is 2 and s adds both attempts."""
    from tactile_rl.store import RunStatus, Store

    assert trl(capsys, "queue", "S1", "--budget", "tiny")[0] == 0
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    first = store.claim_next("w1")
    assert store.finish(first.lease, RunStatus.INTERRUPTED)
    con = sqlite3.connect(tmp_path / "results.db")  # the first attempt ran for exactly 90 s, then Ctrl-C
    con.execute("UPDATE attempts SET started_at = '2030-01-01 12:00:00.000000', "
                "ended_at = '2030-01-01 12:01:30.000000' WHERE run_id = ?", (first.id,))
    con.commit()
    con.close()
    code, out, _ = trl(capsys, "run", "S1", "--budget", "tiny")
    assert code == 0
    row = next(line for line in out.splitlines() if "S1/work/seed0/tiny" in line and "│" in line)
    cells = [c.strip() for c in row.split("│") if c.strip()]
    tries, seconds = int(cells[3]), float(cells[4])
    assert tries == 2
    # s: the 90 s set above plus the second attempt's own time, both from stored timestamps
    one, two = store.attempts_of(first.id)
    store.close()
    assert (one.status, one.seconds(one.started_at)) == ("interrupted", 90.0)
    assert two.status == "done" and two.ended_at is not None
    assert seconds == pytest.approx(90.0 + two.seconds(two.ended_at), abs=0.05)
    code, out, _ = trl(capsys, "show", str(first.id))
    assert "attempts 2" in out and "attempt 1: interrupted on w1" in out and "attempt 2: done" in out
