"""`trl run contour --budget tiny`, then `trl report tables` / `figures`, through the CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tactile_rl.cli import main


def test_contour_tiny_end_to_end(capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    assert main(["--db", db, "run", "contour", "--budget", "tiny", "--seeds", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count(": done in") == 8  # the classifier, Q, CLUP and Q-decay × 2 seeds
    # each seed's classifier is its own run, done before the learners that need it
    order = [line.split(":")[0] for line in out.splitlines() if ": done in" in line]
    for seed in (0, 1):
        first = order.index(f"classifier/bag/seed{seed}/tiny")
        assert all(order.index(f"{exp}/bag/seed{seed}/tiny") > first for exp in ("Q", "CLUP", "Q-decay"))

    # One classifier per seed, trained once (its run's checkpoint) and shared by the learners.
    classifiers = sorted((tmp_path / "runs" / "classifier").rglob("*.ckpt"))
    assert len(classifiers) == 2
    assert not (tmp_path / "runs" / "_cache").exists() or not any((tmp_path / "runs" / "_cache").iterdir())

    assert main(["--db", db, "report", "tables", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    titles = [t["title"] for t in tables]
    assert any(t.startswith("Table 1") for t in titles)
    for t in tables:
        assert "budget tiny" in t["provenance"] and "seeds 0–1" in t["provenance"] and db in t["provenance"]
    table1 = next(t for t in tables if t["title"].startswith("Table 1"))
    assert "paper" in table1["columns"] and len(table1["rows"]) == 15
    # every row that compares ours with the paper carries its basis
    for t in tables:
        if "basis" in t["columns"]:
            assert t["records"] == [dict(zip(t["columns"], row, strict=True)) for row in t["rows"]]
            for record in t["records"]:
                compared = any(record[c] is not None for c in t["columns"]
                               if c.startswith("paper") and c != "paper_text")
                assert (record["basis"] in ("calibrated", "emergent", "reduced scale")) == compared

    assert main(["--db", db, "report", "tables", "--format", "markdown", "--family", "contour"]) == 0
    assert re.search(r"^\| learner +\|", capsys.readouterr().out, re.MULTILINE)  # columns are padded

    figures = tmp_path / "figures"
    assert main(["--db", db, "report", "figures", "--out", str(figures), "--format", "svg"]) == 0
    written = sorted(figures.glob("*.svg"))
    assert len(written) >= 3
    assert any("budget tiny" in p.read_text() for p in written)

    # Repeating the command skips what is done.
    assert main(["--db", db, "run", "contour", "--budget", "tiny", "--seeds", "2"]) == 0
    assert "8 run(s) already done" in capsys.readouterr().out
