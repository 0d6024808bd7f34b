"""``trl run`` before a long local run: the estimate from what the store holds (a cached
measurement, finished runs), never a new measurement; asked on a terminal (a real pty), not
asked with --yes or without a terminal; answering no stores nothing."""

from __future__ import annotations

import io
import os
import pty
import re
import select
import subprocess
import sys
from pathlib import Path

import pytest

from tactile_rl import __version__
from tactile_rl.cli import main
from tactile_rl.runner.plan import cost_parts, local_estimate
from tactile_rl.specs import RunKey, load_registry
from tactile_rl.store import RunStatus, Store
from tactile_rl.store.cost_measurements import add_measurement, measurement_count, this_machine

CPUS = os.cpu_count() or 1


def keys(registry: Path, ids: list[str], seeds: int = 1, budget: str = "tiny") -> list[RunKey]:
    return load_registry(registry).expand(ids, list(range(seeds)), budget)


def cache_measurement(tmp_path: Path, registry: Path, cpu_s_per_step: float) -> Store:
    """A store holding one cost measurement of the synthetic step at the tiny budget (10 steps a
    run), as `trl plan` would have left it on this machine with this code."""
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    (part,) = cost_parts(keys(registry, ["S1"])[0])
    add_measurement(store, "synthetic", part.name, part.class_json, cpu_s_per_step, "10 steps: a test's row",
                    this_machine(), __version__, None)
    return store


def long_line(runs: int, workers: int, hours: float) -> str:
    return (f"long run: {10 * runs:.3g} CPU-hours, about {hours:.3g} h on this machine ({workers} "
            f"worker{'s' if workers != 1 else ''}, {CPUS} CPUs) for {runs} run(s); from cached cost measurements "
            f"(trl plan) for {runs}")


def test_the_estimate_counts_what_is_left_to_run_here(synthetic: Path, tmp_path: Path) -> None:
    store = cache_measurement(tmp_path, synthetic, 3600.0)  # an hour a step: 10 CPU-hours a run
    three = keys(synthetic, ["S1", "S2", "CRASH"])  # one cost class for all three
    est = local_estimate(three, store, workers=1, cpus=4)
    assert est is not None and (est.runs, est.unknown_runs, est.from_finished) == (3, 0, 0)
    assert (est.cpu_hours, est.wall_hours) == pytest.approx((30.0, 30.0))  # one after another
    est = local_estimate(three, store, workers=2, cpus=4)
    assert est is not None and est.wall_hours == pytest.approx(20.0)  # 2 then 1, on 2 workers
    est = local_estimate(three, store, workers=3, cpus=1)
    assert est is not None and est.wall_hours == pytest.approx(30.0)  # one CPU: no faster than its CPU-hours
    # Another cost class (small: work = 5) has no measurement: left out, and said.
    mixed = local_estimate(three + keys(synthetic, ["S1"], budget="small"), store, workers=1, cpus=4)
    assert mixed is not None and (mixed.runs, mixed.unknown_runs) == (3, 1)
    assert mixed.text().endswith("; 1 more run(s) have no estimate yet and are not counted")
    assert local_estimate(keys(synthetic, ["S1"], budget="small"), store, workers=1) is None
    assert measurement_count(store) == 1  # nothing measured
    store.close()


def test_without_a_terminal_the_estimate_is_printed_and_the_run_starts(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = cache_measurement(tmp_path, synthetic, 3600.0)
    assert main(["run", "S1", "S2", "--budget", "tiny", "--seeds", "2", "--workers", "2"]) == 1  # S2 fails by design
    out = capsys.readouterr().out
    assert long_line(4, 2, max(20.0, 40.0 / CPUS)) in " ".join(out.split())
    assert "Start it?" not in out
    assert sorted(r.status for r in store.list_runs()) == ["done", "done", "failed", "failed"]
    assert measurement_count(store) == 1  # the estimate measured nothing

    # Done runs are not counted again; a forced redo is estimated from the finished runs
    # (seconds each), which the measurement does not override: no warning.
    assert main(["run", "S1", "--budget", "tiny", "--seeds", "2"]) == 0
    assert "long run" not in capsys.readouterr().out
    assert main(["run", "S1", "--budget", "tiny", "--seeds", "2", "--force"]) == 0
    assert "long run" not in capsys.readouterr().out
    # S2 failed, so it is to run again, estimated from the measurement.
    assert main(["run", "S2", "--budget", "tiny", "--seeds", "2"]) == 1
    assert long_line(2, 1, 20.0) in " ".join(capsys.readouterr().out.split())
    store.close()


def test_a_store_that_knows_nothing_says_nothing(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "S1", "--budget", "tiny"]) == 0  # no store yet
    assert "long run" not in capsys.readouterr().out
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    assert measurement_count(store) == 0  # the check measured nothing
    assert main(["run", "S1", "--budget", "small"]) == 0  # a store, but nothing about this class
    assert "long run" not in capsys.readouterr().out
    assert measurement_count(store) == 0
    store.close()


def test_an_estimate_under_two_hours_says_nothing(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = cache_measurement(tmp_path, synthetic, 700.0)  # 10 steps × 700 s: 1.9 h, under two hours
    assert main(["run", "S1", "--budget", "tiny"]) == 0
    assert "long run" not in capsys.readouterr().out
    store.close()


def test_yes_prints_the_estimate_and_does_not_ask(
        synthetic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    store = cache_measurement(tmp_path, synthetic, 3600.0)
    monkeypatch.setattr("tactile_rl.cli._interactive", lambda: True)
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # a question would read this and abort (exit 130)
    assert main(["run", "S1", "--budget", "tiny", "--yes"]) == 0
    out = capsys.readouterr().out
    assert long_line(1, 1, 10.0) in " ".join(out.split()) and "Start it?" not in out
    assert [r.status for r in store.list_runs()] == [RunStatus.DONE]
    store.close()


def in_a_terminal(cwd: Path, args: list[str], answer: str) -> tuple[int, str]:
    """Run ``trl ARGS`` with a pty as its terminal; type ``answer`` once it asks. Returns its
    exit code and everything it wrote."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "tactile_rl.cli", *args], cwd=cwd, stdin=slave, stdout=slave,
                            stderr=slave, env={**os.environ, "PYTHONUNBUFFERED": "1"}, close_fds=True)
    os.close(slave)
    seen, answered = b"", False
    try:
        while True:
            ready, _, _ = select.select([master], [], [], 180)
            assert ready, f"trl wrote nothing for 180 s:\n{seen.decode(errors='replace')}"
            try:
                chunk = os.read(master, 4096)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            seen += chunk
            if not answered and b"Start it?" in seen:
                os.write(master, answer.encode() + b"\n")
                answered = True
        code = proc.wait(timeout=180)
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    return code, re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", seen.decode(errors="replace"))


def test_on_a_terminal_no_stores_nothing_and_yes_runs(synthetic: Path, tmp_path: Path) -> None:
    store = cache_measurement(tmp_path, synthetic, 3600.0)
    code, shown = in_a_terminal(tmp_path, ["run", "S1", "--budget", "tiny", "--seeds", "2"], "n")
    flat = " ".join(shown.split())
    assert code == 3, shown  # nothing failed, nothing done
    assert long_line(2, 1, 20.0) in flat and "Start it? [y/N]:" in flat
    assert "not started: nothing queued." in flat
    assert store.list_runs() == [] and not (tmp_path / "runs").exists()  # nothing stored, no run folder

    code, shown = in_a_terminal(tmp_path, ["run", "S1", "--budget", "tiny", "--seeds", "2"], "y")
    assert code == 0, shown
    assert [r.status for r in store.list_runs()] == [RunStatus.DONE, RunStatus.DONE]
    store.close()
