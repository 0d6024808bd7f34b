"""`trl run curricula --budget tiny` through the CLI: the whole chain of every experiment."""

from __future__ import annotations

import json
import re
import sqlite3
from pathlib import Path

import pytest

from tactile_rl.cli import main


def test_scratch_tiny_end_to_end_and_again_skips(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    assert main(["--db", db, "run", "scratch", "--budget", "tiny", "--seeds", "1"]) == 0
    first = capsys.readouterr().out
    assert "scratch/pick_place/seed0/tiny: done" in first
    con = sqlite3.connect(tmp_path / "results.db")
    keys = {k for (k,) in con.execute("SELECT DISTINCT key FROM metrics")}
    kinds = [k for (k,) in con.execute("SELECT kind FROM artifacts")]
    con.close()
    assert "pick_place/success_rate" in keys and not any(k.startswith("reach") for k in keys)
    # the PPO diagnostics of each of the 4 updates (128 timesteps, rollouts of 32), at its step
    con = sqlite3.connect(tmp_path / "results.db")
    epochs = con.execute("SELECT step, value FROM metrics WHERE key = 'pick_place/epochs_run' ORDER BY step").fetchall()
    grad = [v for (v,) in con.execute("SELECT value FROM metrics WHERE key = 'pick_place/grad_norm'")]
    con.close()
    assert [step for step, _ in epochs] == [32, 64, 96, 128]
    assert all(0 < v <= 5 for _, v in epochs) and len(grad) == 4 and all(v > 0 for v in grad)
    assert kinds.count("checkpoint") == 1 and kinds.count("model") == 1
    assert main(["--db", db, "run", "scratch", "--budget", "tiny", "--seeds", "1"]) == 0
    again = capsys.readouterr().out
    assert "already done" in again
    # the summary's result column: what the run showed live, and read back from the store
    # when the command is repeated (the family's summary key, chain/success_rate)
    con = sqlite3.connect(tmp_path / "results.db")
    (last,) = con.execute("SELECT value FROM metrics WHERE key = 'chain/success_rate' ORDER BY step DESC LIMIT 1").fetchone()
    (phase,) = con.execute("SELECT value FROM metrics WHERE key = 'pick_place/success_rate' ORDER BY step DESC LIMIT 1").fetchone()
    con.close()
    assert last == phase
    for out in (first, again):
        row = re.search(r"scratch/pick_place/seed0/tiny\s*│\s*done\s*│[^│]*│[^│]*│\s*(.*?)\s*│", out)
        assert row is not None, out
        assert row.group(1) == f"success {last:.3g}"

    assert main(["--db", db, "report", "tables", "--family", "curricula", "--format", "json"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert tables[0]["title"] == "Curricula — final success per curriculum and phase (tiny)"
    assert tables[0]["provenance"] == f"experiments scratch · budget tiny · seeds 0 · store {db}"
    row = tables[0]["records"][0]  # read from the store: every column the table reads is there
    assert row["train_s"] > 0 and row["train_cpu_s"] > 0 and row["timesteps"] == 128
    assert 0 <= row["success_final_step"] <= row["success"] and "paper" not in row
    assert "paper, Phase 3 (Pick-and-Place): " in tables[0]["note"]
    figures = tmp_path / "figures"
    assert main(["--db", db, "report", "figures", "--family", "curricula", "--out", str(figures),
                 "--format", "svg"]) == 0
    assert [p.name for p in figures.glob("*.svg")] == ["curricula_fig6_scratch_tiny.svg"]
    svg = (figures / "curricula_fig6_scratch_tiny.svg").read_text()
    assert ">Fig. 6 — Pick-and-Place from scratch beside the chains" in svg and ">paper: from scratch" in svg
    assert f"experiments scratch · budget tiny · seeds 0 · store {db}" in svg

    # a run cut off mid-chain keeps its metrics: reported only when asked, and named so
    con = sqlite3.connect(tmp_path / "results.db")
    con.execute("UPDATE runs SET status = 'interrupted'")
    con.commit()
    con.close()
    assert main(["--db", db, "report", "tables", "--family", "curricula"]) == 0
    out = capsys.readouterr().out
    assert "nothing to report: no finished runs of curricula" in out and "--include-unfinished" in out
    assert main(["--db", db, "report", "tables", "--family", "curricula", "--format", "json",
                 "--include-unfinished"]) == 0
    tables = json.loads(capsys.readouterr().out)
    assert tables[0]["provenance"] == (f"experiments scratch · budget tiny · seeds 0 · store {db}"
                                       " · unfinished runs, as they stand: 1 interrupted")
    assert main(["--db", db, "report", "figures", "--family", "curricula", "--out", str(figures),
                 "--format", "svg", "--include-unfinished"]) == 0
    assert "wrote" in capsys.readouterr().out


@pytest.mark.slow
def test_every_curricula_experiment_tiny_end_to_end(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    db = f"sqlite:///{tmp_path / 'results.db'}"
    assert main(["--db", db, "run", "curricula", "--budget", "tiny", "--seeds", "1"]) == 0
    assert capsys.readouterr().out.count(": done in") == 4
