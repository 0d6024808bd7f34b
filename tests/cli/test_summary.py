"""The run summary: runs done earlier show their stored result when a command is repeated."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.store import Store


def _summary_rows(out: str) -> dict[str, str]:
    """label → the row's text after the label (status, tries, seconds, result)."""
    rows = {}
    for line in out.splitlines():
        match = re.search(r"(S\d/work/seed\d+/tiny)\s*[│|]\s*(.*)", line)
        if match:
            rows[match.group(1)] = match.group(2)
    return rows


def test_a_repeated_command_shows_the_stored_result_of_done_runs(
    capsys: pytest.CaptureFixture[str], synthetic: Path, tmp_path: Path
) -> None:
    assert main(["run", "S1", "--seeds", "2", "--budget", "tiny"]) == 0
    first = _summary_rows(capsys.readouterr().out)
    assert main(["run", "S1", "--seeds", "2", "--budget", "tiny"]) == 0
    out = capsys.readouterr().out
    assert "2 run(s) already done" in out
    again = _summary_rows(out)
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    for run in store.list_runs():
        value = store.last_metrics(run.id)["value"][1]
        assert f"value {value:.3g}" in again[run.label]
        assert f"value {value:.3g}" in first[run.label]  # what it showed live, the same
