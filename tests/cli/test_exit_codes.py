"""Exit codes that mean what docs/usage.md says (issue 30 part 4): 0 every run done, 1 a run
failed, 2 bad input (with --debug too, and its traceback), 3 nothing failed but runs are in
progress elsewhere (held by another worker, or taken from this one by fencing); trl hold and
trl requeue treat a done run alike."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.store import RunStatus, Store
from tactile_rl.store.models import utcnow
from tests.cli.test_cli import snapshot
from tests.conftest import synthetic_registry


def trl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_done_is_0_and_a_failed_run_is_1(synthetic: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert trl(capsys, "run", "S1", "--budget", "tiny")[0] == 0
    assert trl(capsys, "run", "S1", "--budget", "tiny")[0] == 0  # all done already: skipped, still 0
    code, out, _ = trl(capsys, "run", "S1", "S2", "--budget", "tiny")
    assert code == 1 and "synthetic failure at step 3" in out


def test_runs_in_progress_under_another_worker_are_3_not_1(synthetic: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """A second `trl run` finds one of its runs taken by another worker, alive: it runs the
    rest, fails nothing, and says the run is in progress elsewhere."""
    assert trl(capsys, "queue", "S1", "--seeds", "2", "--budget", "tiny")[0] == 0
    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")
    taken = store.claim_next("other-host:4242", lease_s=60.0)
    assert taken is not None
    code, out, _ = trl(capsys, "run", "S1", "--seeds", "2", "--budget", "tiny")
    assert code == 3, out
    assert ("1 run(s) not done (running): in progress under another worker (other-host:4242); `trl status` "
            "follows them, and the same command, repeated, skips them once done.") in out
    assert {r.id: r.status for r in store.list_runs()} == {taken.id: RunStatus.RUNNING,
                                                          taken.id + 1: RunStatus.DONE}


GATE_STEP = 6


def test_a_worker_fenced_out_of_its_run_is_3_and_says_what_happened(tmp_path: Path) -> None:
    """The run is taken from the worker while it waits at a gate (requeued by hand, claimed by
    another worker): the worker stops it without recording more, says so, counts the time its
    attempt took, and exits 3, as the run is in progress under the other."""
    gate = tmp_path / "gate"
    (tmp_path / "experiments.toml").write_text(synthetic_registry(
        {"steps": 12, "checkpoint_every": 3}, {"GATE": {"wait_at_step": GATE_STEP, "wait_for": str(gate)}}))
    env = {**os.environ, "TRL_FAMILY_MODULES": "synthetic=tactile_rl.runner.synthetic",
           "TRL_EXPERIMENTS": str(tmp_path / "experiments.toml"), "TRL_DB": f"sqlite:///{tmp_path / 'results.db'}"}
    store = Store.open(env["TRL_DB"])
    proc = subprocess.Popen([sys.executable, "-m", "tactile_rl.cli", "run", "GATE", "--budget", "tiny"], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 300  # a bound on a broken run, not a wait anything relies on
        while not [r for r in store.list_runs() if r.status == RunStatus.RUNNING
                   and (c := store.last_checkpoint(r.id)) is not None and c.name == f"checkpoint-{GATE_STEP}.json"]:
            assert proc.poll() is None and time.monotonic() < deadline, "the run never reached its gate"
            time.sleep(0.1)
        (run,) = store.list_runs()
        assert store.requeue([run.id]) == [run.id]
        other = store.claim_next("other-host:4242", [run.id], lease_s=60.0)
        assert other is not None
        released = utcnow()
        gate.touch()
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, out
    assert "this worker lost the run" in out
    assert ("GATE/work/seed0/tiny: this worker lost the run (it was requeued; now running under other-host:4242); "
            "stopped without recording more") in out
    line = next(line for line in out.splitlines() if ": lost to another worker" in line)
    assert line.startswith("GATE/work/seed0/tiny: lost to another worker (now running under other-host:4242) after ")
    # The fenced attempt's time counts until the worker stopped (after the gate), not until
    # the requeue that took the run from it.
    first = store.attempts_of(run.id)[0]
    assert first.worker != "other-host:4242" and first.ended_at is not None and first.ended_at >= released
    assert "in progress under another worker (other-host:4242)" in out
    assert store.list_runs()[0].status == RunStatus.RUNNING and store.list_runs()[0].worker == "other-host:4242"


def test_hold_and_requeue_refuse_a_done_run_alike(synthetic: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert trl(capsys, "run", "S1", "--budget", "tiny")[0] == 0
    db = tmp_path / "results.db"
    before = snapshot(db)
    for command, head in (("hold", "error: run 1 is done: only queued runs can be held"),
                          ("requeue", "error: run 1 is done; `trl run … --force` redoes a done run")):
        code, out, err = trl(capsys, command, "1")
        assert code == 2, (command, out, err)
        assert err.startswith(head) and len(err.strip().splitlines()) == 1
        assert snapshot(db) == before


def test_debug_keeps_exit_2_for_bad_input_and_prints_the_traceback(synthetic: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = trl(capsys, "--debug", "run", "NOPE", "--budget", "tiny")
    assert code == 2
    assert err.startswith("Traceback (most recent call last):")
    assert err.strip().splitlines()[-1].startswith("error: unknown experiment or group 'NOPE'")
    code, _, err = trl(capsys, "run", "NOPE", "--budget", "tiny")
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
