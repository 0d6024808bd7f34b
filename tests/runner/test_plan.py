"""``trl plan``: cost from finished runs in the store, else from a calibration run; packing onto nodes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.runner.plan import pack
from tactile_rl.store import Store


def test_packing_fills_every_node_longest_runs_first() -> None:
    assert pack([(1.0, 1)] * 4, nodes=2, cpus_per_node=1) == 2.0
    assert pack([(1.0, 1)] * 4, nodes=1, cpus_per_node=4) == 1.0
    assert pack([(3.0, 2), (1.0, 1), (1.0, 1), (1.0, 1)], nodes=1, cpus_per_node=3) == 3.0
    assert pack([], nodes=3, cpus_per_node=8) == 0.0


def test_plan_measures_finished_runs_and_scales_them_by_work(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "S1", "--seeds", "2", "--budget", "tiny"]) == 0
    capsys.readouterr()
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    runs = store.list_runs()
    assert all(r.finished_at is not None and r.started_at is not None for r in runs)
    seconds = sorted((r.finished_at - r.started_at).total_seconds() for r in runs)  # type: ignore[operator]
    before = store.metric_count()

    assert main(["plan", "S1", "--seeds", "5", "--budget", "paper", "--json"]) == 0
    out = capsys.readouterr()
    (row,) = json.loads(out.out)
    assert {"experiment", "task", "runs", "cpu_hours_per_run", "cpu_hours"} <= row.keys()
    assert (row["experiment"], row["task"], row["runs"]) == ("S1", "work", 5)
    assert row["basis"] == "measured: 2 finished run(s) at tiny"
    # median seconds per step of the tiny runs (10 steps) × the paper run's 60 steps
    assert row["cpu_hours_per_run"] == pytest.approx(sum(seconds) / 2 / 10 * 60 / 3600)
    assert row["cpu_hours"] == pytest.approx(5 * row["cpu_hours_per_run"])
    assert "calibrating" not in out.err
    assert store.metric_count() == before and len(store.list_runs()) == 2  # nothing queued


def test_plan_calibrates_when_the_store_has_no_finished_run_and_says_so(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["plan", "S1", "--seeds", "3", "--budget", "paper", "--nodes", "2", "--cpus-per-node", "1"]
    assert main([*args, "--json"]) == 0
    out = capsys.readouterr()
    assert "calibrating S1/work/paper: a short run of 5 work unit(s)" in out.err
    assert "calibrating S1/work/paper: a short run of 10 work unit(s)" in out.err
    (row,) = json.loads(out.out)
    assert row["basis"].startswith("calibrated: ") and row["basis"].endswith("(no finished runs in the store)")
    assert row["runs"] == 3 and row["cpu_hours"] > 0
    assert main(args) == 0
    assert "on 2 node(s) × 1 CPUs" in capsys.readouterr().out
    assert not (tmp_path / "results.db").exists()  # planning stores nothing


def test_a_run_larger_than_a_node_is_a_one_line_error(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    registry = synthetic.read_text().replace('id = "S1"\nfamily = "synthetic"\ntasks = ["work"]',
                                             'id = "S1"\nfamily = "synthetic"\ntasks = ["work"]\nsettings = { cpus = 19 }')
    synthetic.write_text(registry)
    code = main(["plan", "S1", "--budget", "paper", "--cpus-per-node", "16"])
    err = capsys.readouterr().err
    assert code == 2
    assert err == "error: S1/work at paper: a run needs 19 CPUs but a node has 16; give --cpus-per-node ≥ 19\n"
