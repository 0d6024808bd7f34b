"""What the docs say about statuses is what the store holds."""

from __future__ import annotations

import re
from pathlib import Path

from tactile_rl.store import AttemptStatus, RunStatus

ARCHITECTURE = (Path(__file__).parents[1] / "docs" / "architecture.md").read_text()


def test_the_run_statuses_the_docs_name_are_run_status_s() -> None:
    """`requeued` is an attempt's status (`trl requeue`); the run itself is queued again."""
    [life] = re.findall(r"Runs move `([^`]+)`", ARCHITECTURE)
    assert set(re.findall(r"[a-z]+", life)) == {s.value for s in RunStatus}
    assert "requeued" not in {s.value for s in RunStatus}


def test_the_attempt_statuses_the_docs_name_are_attempt_status_s() -> None:
    [row] = [line for line in ARCHITECTURE.splitlines() if line.startswith("| `attempts` |")]
    statuses = row.split("one row per claim", 1)[1].split("; the summary", 1)[0]
    named = set(re.findall(r"`([a-z]+)`", statuses))
    assert named == {s.value for s in AttemptStatus}
