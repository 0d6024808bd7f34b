"""Output that is not a terminal (``trl … > log``, a pipe): nothing is wrapped or cut.

A line prints whole however long it is, and a table wider than any terminal prints at its
full width, every column and every cell in one piece, so that a log can be read (and
matched) whatever the length of the paths in it. The commands run with stdout to a pipe,
and in-process under pytest's capture (also not a terminal).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import update

from tactile_rl.cli import main
from tactile_rl.families.checkpoint import legacy_message
from tactile_rl.store import Store
from tactile_rl.store.models import Run

LONG_ID = ("an-experiment-whose-id-is-as-long-as-the-store-holds-" + "x" * 64)[:64]
"""As long as an id may be (``specs.NAME_LIMITS``: the store's ``runs.experiment`` column)."""
TITLE = "a title that is long enough too, so that this one row of trl list is wider than two hundred columns on its own"
REGISTRY = f"""
schema = 1
[families.synthetic]
[families.synthetic.budgets.tiny]
steps = 10
[families.synthetic.budgets.small]
[families.synthetic.budgets.paper]
[[experiments]]
id = "{LONG_ID}"
family = "synthetic"
title = "{TITLE}"
tasks = ["work"]
"""
COLUMNS = ["experiment", "task", "runs", "steps", "step_sd", "paper_step_sd"]
"""The header of synthetic's report table."""


@pytest.fixture
def env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> dict[str, str]:
    """A registry whose one experiment has :data:`LONG_ID`, in ``tmp_path``; the environment
    set here for in-process commands and returned for subprocesses."""
    (tmp_path / "experiments.toml").write_text(REGISTRY)
    values = {"TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
              "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    for key, value in values.items():
        monkeypatch.setenv(key, value)
    monkeypatch.delenv("TRL_RUNS", raising=False)
    monkeypatch.delenv("COLUMNS", raising=False)
    monkeypatch.chdir(tmp_path)
    return {**os.environ, **values}


def piped(env: dict[str, str], *args: str) -> str:
    """``trl ARGS`` in a subprocess with stdout to a pipe; its stdout (exit 0 asserted)."""
    result = subprocess.run([sys.executable, "-m", "tactile_rl.cli", *args], env=env, capture_output=True,
                            text=True, timeout=300, check=False)  # stdout: a pipe
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def cells(line: str) -> list[str]:
    """The cells of one row of a rich table (heavy header bars or light row bars)."""
    bar = "┃" if "┃" in line else "│"
    return [c.strip() for c in line.split(bar)[1:-1]]


def rows_of(text: str) -> list[list[str]]:
    """Every row of every table in ``text``, header rows included, as lists of cells."""
    return [cells(line) for line in text.splitlines() if line.startswith(("┃", "│"))]


def test_a_long_error_line_and_a_wide_table_print_whole_into_a_pipe(
    env: dict[str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", LONG_ID, "--budget", "tiny", "--seeds", "1"]) == 0
    out, _ = capsys.readouterr()
    assert f"{LONG_ID}/work/seed0/tiny: done in " in out.splitlines()[0]  # the run's line, one line
    listed = (main(["list"]), capsys.readouterr().out)
    assert listed[0] == 0
    assert [LONG_ID, "synthetic", "work", TITLE] in rows_of(listed[1])
    wide = next(line for line in listed[1].splitlines() if LONG_ID in line)
    assert len(wide) > 200, listed[1]  # wider than the 160 columns logs once had, in one piece

    # A run's stored error: one long line, as a refused checkpoint's is (the path in it is long).
    store = Store.open(env["TRL_DB"])
    (run,) = store.list_runs()
    message = legacy_message(tmp_path / "runs" / LONG_ID / "work" / "seed0-tiny" / "checkpoint-5")
    with store.engine.begin() as conn:
        conn.execute(update(Run).where(Run.id == run.id).values(error=message))
    store.close()
    assert len(message) > 300 and "\n" not in message

    shown = piped(env, "show", str(run.id))
    assert f"error: {message}" in shown.splitlines(), shown
    assert f"run {run.id}  {LONG_ID}/work/seed0/tiny  status done  attempts 1" in shown.splitlines(), shown

    tables = piped(env, "report", "tables")
    header = next(line for line in tables.splitlines() if line.startswith("┃"))
    assert cells(header) == COLUMNS, tables  # no column cut off, no header folded
    (row,) = (r for r in rows_of(tables) if r[0] == LONG_ID)
    assert row[1:4] == ["work", "1", "10"], tables
    provenance = f"experiments {LONG_ID} · budget tiny · seeds 0 · store {env['TRL_DB']}"
    assert provenance in tables.splitlines(), tables  # the caption, one line

    status = (main(["status"]), capsys.readouterr().out)
    assert status[0] == 0
    assert ["synthetic", LONG_ID, "tiny", "done", "1", ""] in rows_of(status[1]), status[1]
